"""The estimator's contract: input checks, gating, loss, confirmed re-initialisation, look-ahead, numerics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from estimator_tracks import DT_S, POS_SIGMA_M, detections, lane_change, truth_of
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.estimation.confirmation import ConfirmationParams
from companion.estimation.estimator import MODELS, RESULTS, EstimatorParams, TargetEstimator
from companion.values import Measurement
from sim_bridge.models.target import Segment, TargetModel, sample_track

COV = np.eye(2) * POS_SIGMA_M**2
M = ConfirmationParams().m


def _fed(model: str, track: str = "straight", until_s: float = 5.0) -> TargetEstimator:
    est = TargetEstimator(EstimatorParams(model=model))
    truth = truth_of(track)
    for d in detections(truth, seed=3):
        if d.measurement.t_s > until_s:
            break
        est.update(d.measurement)
    return est


def _same(a: object, b: object) -> bool:
    return repr(a) == repr(b)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("model", "kalman"),
        ("gate_probability", 1.0),
        ("lost_after_s", 0.0),
        ("lost_pos_sigma_m", math.nan),
        ("min_speed_m_s", -1.0),
        ("ct_yaw_accel_psd_rad2_s3", ()),
        ("mode_stay_probability", 1.5),
    ],
)
def test_params_reject_bad_values_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        EstimatorParams(**{field: value})  # type: ignore[arg-type]


@pytest.mark.parametrize("model", MODELS)
def test_no_estimate_before_the_first_detection_then_initialised(model: str) -> None:
    est = TargetEstimator(EstimatorParams(model=model))
    assert est.estimate(0.0) is None
    assert est.update(Measurement(0.0, 3.0, 4.0, COV)) == "initialised"
    e = est.estimate(0.0)
    assert e is not None
    assert (e.target.north, e.target.east) == (3.0, 4.0)
    assert not e.heading_valid


@pytest.mark.parametrize(
    "m",
    [
        Measurement(1.0, math.nan, 0.0, COV),
        Measurement(math.inf, 0.0, 0.0, COV),
        Measurement(1.0, 0.0, 0.0, np.array([[1.0, 2.0], [2.0, 1.0]])),  # not positive definite
        Measurement(1.0, 0.0, 0.0, np.array([[1.0, 0.5], [0.0, 1.0]])),  # not symmetric
        Measurement(1.0, 0.0, 0.0, np.eye(3)),
        Measurement(1.0, 0.0, 0.0, COV, vel=(1.0, 2.0), cov_vel=None),
        Measurement(1.0, 0.0, 0.0, COV, vel=(math.nan, 2.0), cov_vel=COV),
    ],
)
def test_invalid_input_is_counted_and_dropped(m: Measurement) -> None:
    est = _fed("imm", until_s=0.9)
    before = est.estimate(1.0)
    assert est.update(m) == "invalid"
    assert est.counters["invalid"] == 1
    assert _same(est.estimate(1.0), before)


@pytest.mark.parametrize("model", MODELS)
def test_a_detection_not_newer_than_the_last_fused_one_is_dropped(model: str) -> None:
    est = _fed(model, until_s=2.0)
    e = est.estimate(2.0)
    assert e is not None
    last = e.last_update_s
    for t in (last, last - 0.5):
        assert est.update(Measurement(t, e.target.north + 0.3, e.target.east, COV)) == "out_of_order"
    assert est.counters["out_of_order"] == 2
    assert _same(est.estimate(2.0), e)


@pytest.mark.parametrize("model", MODELS)
def test_estimate_predicts_without_changing_the_filter(model: str) -> None:
    truth = truth_of("sudden_turn")
    dets = detections(truth, seed=5)
    asked, quiet = (
        TargetEstimator(EstimatorParams(model=model)),
        TargetEstimator(EstimatorParams(model=model)),
    )
    for d in dets:
        asked.update(d.measurement)
        quiet.update(d.measurement)
        for ahead_s in (0.0, 0.05, 0.3, 2.0):
            asked.estimate(d.measurement.t_s + ahead_s)
    t_end = dets[-1].measurement.t_s
    assert _same(asked.estimate(t_end + 0.1), quiet.estimate(t_end + 0.1))
    e0, e1 = quiet.estimate(t_end), quiet.estimate(t_end + 1.0)
    assert e0 is not None and e1 is not None
    moved = math.hypot(e1.target.north - e0.target.north, e1.target.east - e0.target.east)
    assert moved == pytest.approx(5.0, abs=0.5)  # it predicts: 1 s at 5 m/s
    assert e1.cov[0, 0] > e0.cov[0, 0]  # and the uncertainty grows


@pytest.mark.parametrize("model", MODELS)
def test_an_outlier_is_rejected_and_leaves_the_track_untouched(model: str) -> None:
    est = _fed(model, until_s=5.0)
    e = est.estimate(5.0)
    assert e is not None
    t = e.last_update_s + DT_S
    assert est.update(Measurement(t, e.target.north + 30.0, e.target.east, COV)) == "outlier"
    assert est.counters["outlier"] == 1
    assert _same(est.estimate(5.5), _fed(model, until_s=5.0).estimate(5.5))


def test_a_fake_car_35_m_beside_an_evasive_one_is_rejected_every_time() -> None:
    """The wide live gate still keeps a second car out: it drives 35 m beside the 12 m/s +-60
    deg/s swerving one and is detected in every third frame; each of its detections is an
    outlier and each of the real car's is fused."""
    truth = sample_track(lane_change(12.0, 60.0, 0.75), 19.0, 1.0 / 15.0)
    est = TargetEstimator(EstimatorParams())
    results: dict[str, list[str]] = {"real": [], "fake": []}
    for k, d in enumerate(detections(truth, seed=7)):
        m, s = d.measurement, truth[k]
        if k > 45 and k % 3 == 0:
            side = s.heading + math.pi / 2.0
            fake = Measurement(m.t_s, s.north + 35.0 * math.cos(side), s.east + 35.0 * math.sin(side), COV)
            results["fake"].append(est.update(fake))
        results["real"].append(est.update(m))
    assert len(results["fake"]) >= 80 and set(results["fake"]) == {"outlier"}
    assert results["real"][0] == "initialised" and set(results["real"][1:]) == {"accepted"}


@pytest.mark.parametrize("model", MODELS)
def test_a_jumped_target_is_followed_once_the_track_is_quiet_and_m_detections_confirm_it(model: str) -> None:
    p = ConfirmationParams()
    est = _fed(model, until_s=5.0)
    e = est.estimate(5.0)
    assert e is not None
    jumped = np.array([e.target.north + 40.0, e.target.east - 20.0])
    vel = np.array([3.0, 4.0])
    results = []
    for k in range(1, 20):
        t = e.last_update_s + k * DT_S
        results.append(est.update(Measurement(t, *(jumped + vel * k * DT_S), COV)))
        if results[-1] == "reinitialised":
            break
    # Never before the track has been quiet for quiet_s (the first M are confirmed earlier).
    assert results[-1] == "reinitialised" and results[:-1] == ["outlier"] * (len(results) - 1)
    assert (len(results) - 1) * DT_S < p.quiet_s <= len(results) * DT_S
    t_new = e.last_update_s + len(results) * DT_S
    e2 = est.estimate(t_new)
    assert e2 is not None
    assert (e2.target.north, e2.target.east) == pytest.approx(jumped + vel * len(results) * DT_S, abs=0.6)
    assert e2.target.speed == pytest.approx(5.0, abs=1.0)  # the candidate's velocity carried over


@pytest.mark.parametrize("model", MODELS)
def test_track_is_lost_after_the_configured_time_and_reacquired_far_away_once_confirmed(
    model: str,
) -> None:
    p = EstimatorParams(model=model)
    est = _fed(model, until_s=5.0)
    e = est.estimate(5.0)
    assert e is not None
    last = e.last_update_s
    fresh = est.estimate(last + 0.5 * p.lost_after_s)
    lost = est.estimate(last + p.lost_after_s + 0.01)
    assert fresh is not None and not fresh.is_lost and fresh.quality > 0.0
    assert lost is not None and lost.is_lost and lost.quality == 0.0
    far = (lost.target.north + p.reinit_distance_m + 2.0, lost.target.east)
    t0 = last + p.lost_after_s + 0.05
    results = [est.update(Measurement(t0 + k * DT_S, *far, COV)) for k in range(M)]
    assert results == ["outlier"] * (M - 1) + ["reinitialised"]  # one far detection alone: never


@pytest.mark.parametrize("model", MODELS)
def test_a_non_finite_prediction_resets_the_track_instead_of_returning_nan(model: str) -> None:
    est = _fed(model, until_s=3.0)
    assert est.estimate(1e120) is None  # Q ~ dt^3 overflows
    assert est.counters["resets"] == 1
    assert est.estimate(3.0) is None
    assert est.update(Measurement(3.5, 0.0, 0.0, COV)) == "initialised"


@pytest.mark.parametrize("model", MODELS)
def test_a_non_finite_update_resets_and_restarts_on_the_detection(model: str) -> None:
    est = _fed(model, until_s=3.0)
    assert est.update(Measurement(1e120, 7.0, 8.0, COV)) == "reinitialised"
    assert est.counters["resets"] == 1
    e = est.estimate(1e120)
    assert e is not None
    assert (e.target.north, e.target.east) == pytest.approx((7.0, 8.0))


@pytest.mark.parametrize("model", MODELS)
def test_a_velocity_measurement_is_fused(model: str) -> None:
    est = TargetEstimator(EstimatorParams(model=model))
    cov_v = np.eye(2) * 0.1**2
    for k in range(10):
        t = k * DT_S
        m = Measurement(t, 3.0 * t, 4.0 * t, COV, vel=(3.0, 4.0), cov_vel=cov_v)
        assert est.update(m) in ("initialised", "accepted")
    e = est.estimate(9 * DT_S)
    assert e is not None
    assert e.target.speed == pytest.approx(5.0, abs=0.2)
    assert e.target.heading == pytest.approx(math.atan2(4.0, 3.0), abs=0.05)
    assert e.heading_valid


# The default model only: CTRV's course 1-sigma holds at 0.13 rad on a straight, 0.63 m/s across
# at 5 m/s, so its velocity is never flagged known (and its laws fly as before the flag).
@pytest.mark.parametrize("model", ["imm"])
def test_the_velocity_is_flagged_known_only_while_its_error_is_within_its_sigma(model: str) -> None:
    params = EstimatorParams(model=model)
    est = TargetEstimator(params)
    truth = truth_of("straight")
    errors = []
    for d, s in zip(detections(truth, seed=3), truth, strict=True):
        est.update(d.measurement)
        e = est.estimate(s.t_s)
        assert e is not None
        if s.t_s == 0.0:
            assert not e.velocity_valid  # a new track: its velocity is the prior's
        if e.velocity_valid:
            t = e.target
            dn = t.speed * math.cos(t.heading) - s.speed * math.cos(s.heading)
            de = t.speed * math.sin(t.heading) - s.speed * math.sin(s.heading)
            errors.append(math.hypot(dn, de))
    assert len(errors) > 0.7 * len(truth)
    assert math.sqrt(np.mean(np.square(errors))) <= params.velocity_valid_sigma_m_s
    lost = est.estimate(truth[-1].t_s + 2.0 * params.lost_after_s)
    assert lost is not None and lost.is_lost and not lost.velocity_valid


# The default model only: the CTRV's polar covariance stays confident in a heading that
# wanders while the target brakes (docs/estimator.md, stop-and-go row).
@pytest.mark.parametrize("model", ["imm"])
def test_a_stopped_target_holds_its_heading_flagged_invalid_with_no_turn_rate(model: str) -> None:
    truth = truth_of("stop_and_go")  # course 60 deg, stopped from 8.5 s to 12.5 s
    est = TargetEstimator(EstimatorParams(model=model))
    stopped = []
    for d, s in zip(detections(truth, seed=2), truth, strict=True):
        est.update(d.measurement)
        e = est.estimate(s.t_s)
        if 9.5 <= s.t_s <= 12.5:
            assert e is not None
            stopped.append(e)
    assert stopped
    assert all(e.target.yaw_rate == 0.0 for e in stopped if e.target.speed < 0.5)
    invalid = [e for e in stopped if not e.heading_valid]
    assert len(invalid) > 0.8 * len(stopped)
    assert all(abs(math.remainder(e.target.heading - math.radians(60.0), math.tau)) < 0.35 for e in invalid)


@pytest.mark.parametrize("model", MODELS)
def test_course_through_the_wrap_at_pi_has_no_2pi_jump(model: str) -> None:
    # southbound (course pi) and turning across +-pi both ways
    legs = [Segment(4.0, 5.0), Segment(2.0, 5.0, 0.3), Segment(4.0, 5.0, -0.3), Segment(4.0, 5.0)]
    truth = sample_track(TargetModel(0.0, 0.0, math.pi - 0.2, legs), 14.0, DT_S)
    est = TargetEstimator(EstimatorParams(model=model))
    worst = 0.0
    for d, s in zip(detections(truth, seed=4), truth, strict=True):
        est.update(d.measurement)
        e = est.estimate(s.t_s)
        assert e is not None
        if s.t_s > 3.0:
            worst = max(worst, abs(math.remainder(e.target.heading - s.heading, math.tau)))
            assert -math.pi <= e.target.heading <= math.pi
    assert worst < math.radians(30.0)


_finite = st.floats(-1e3, 1e3)
_any = st.one_of(_finite, st.just(math.nan), st.just(math.inf), st.floats(-1e9, 1e9))


@settings(max_examples=150, deadline=None)
@given(
    model=st.sampled_from(MODELS),
    steps=st.lists(
        st.tuples(st.floats(-0.2, 1.0), _any, _any, st.floats(-1.0, 100.0), st.booleans()),
        min_size=1,
        max_size=40,
    ),
)
def test_any_input_sequence_gives_known_results_and_finite_estimates(
    model: str, steps: list[tuple[float, float, float, float, bool]]
) -> None:
    est = TargetEstimator(EstimatorParams(model=model))
    t = 0.0
    for dt, n, e, var, with_vel in steps:
        t += dt
        cov = np.eye(2) * var
        m = Measurement(t, n, e, cov, vel=(n, e) if with_vel else None, cov_vel=cov if with_vel else None)
        assert est.update(m) in RESULTS
        out = est.estimate(t + 0.1)
        if out is not None:
            vals = [
                out.target.north,
                out.target.east,
                out.target.heading,
                out.target.speed,
                out.target.yaw_rate,
                out.quality,
            ]
            assert all(math.isfinite(v) for v in vals)
            assert np.all(np.isfinite(out.cov))
            assert out.target.speed >= 0.0 and 0.0 <= out.quality <= 1.0
            # symmetric and PSD to rounding at the matrix's own scale (1e17 m^2 after a wild fix)
            scale = max(1.0, float(np.abs(out.cov).max()))
            assert np.allclose(out.cov, out.cov.T, atol=1e-12 * scale)
            assert np.linalg.eigvalsh(out.cov).min() >= -1e-9 * scale
    assert sum(est.counters[r] for r in RESULTS) == len(steps)
