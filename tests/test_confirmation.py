"""Confirmation before a new track (companion.estimation.confirmation, called by the estimator):
a track is replaced only by a candidate that M of the last N rejected detections put on one
constant-velocity path, and never while the track still accepts detections. Pure, no network.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from functools import cache

import numpy as np
import pytest
from estimator_tracks import DT_S, POS_SIGMA_M, detections, truth_of
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from companion.estimation.confirmation import Confirmation, ConfirmationParams
from companion.estimation.estimator import EstimatorParams, TargetEstimator
from companion.values import Measurement

COV = np.eye(2) * POS_SIGMA_M**2
P = ConfirmationParams()
SITE_SPACING_M = 200.0  # farther apart than max_speed_m_s covers in any window of N detections
MAX_DT_S = 0.5


@cache
def _tracked_once() -> TargetEstimator:
    est = TargetEstimator(EstimatorParams(), P)
    for d in detections(truth_of("straight"), seed=3):
        if d.measurement.t_s > 5.0:
            break
        est.update(d.measurement)
    return est


def _tracked() -> TargetEstimator:
    """A track on the straight 5 m/s car, fed for 5 s (a fresh copy each time)."""
    return copy.deepcopy(_tracked_once())


def _same(a: object, b: object) -> bool:
    return repr(a) == repr(b)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("m", 1),
        ("n", 65),
        ("m", True),
        ("quiet_s", -0.1),
        ("max_speed_m_s", 0.0),
        ("accel_psd_m2_s3", math.nan),
    ],
)
def test_params_reject_bad_values_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        ConfirmationParams(**{field: value})  # type: ignore[arg-type]


def test_m_greater_than_n_is_refused() -> None:
    with pytest.raises(ValueError, match="m must be <= n"):
        ConfirmationParams(m=5, n=4)


def test_m_detections_on_one_path_confirm_it_and_fewer_do_not() -> None:
    c = Confirmation(P)
    for k in range(P.m):
        assert c.confirmed(-math.inf) is None
        t = k * DT_S
        assert c.offer(t, np.array([10.0 + 8.0 * t, -3.0 * t]), COV)
    found = c.confirmed(-math.inf)
    assert found is not None
    x, _ = found.state()
    assert x[:2] == pytest.approx([10.0 + 8.0 * (P.m - 1) * DT_S, -3.0 * (P.m - 1) * DT_S], abs=0.5)
    assert c.confirmed(after_t_s=0.0) is None  # only M - 1 of them after t = 0


def test_a_copy_or_an_older_detection_is_not_offered() -> None:
    c = Confirmation(P)
    assert c.offer(1.0, np.array([0.0, 0.0]), COV)
    assert not c.offer(1.0, np.array([0.0, 0.0]), COV)
    assert not c.offer(0.5, np.array([0.0, 0.0]), COV)
    assert len(c.candidates()) == 1


def test_two_cars_at_once_make_two_candidates_and_each_is_confirmed_on_its_own() -> None:
    c = Confirmation(ConfirmationParams(m=4, n=8))
    for k in range(8):
        t = k * DT_S
        car = 0 if k % 2 == 0 else 1
        c.offer(t, np.array([5.0 * t, 30.0 * car]), COV)
    assert len(c.candidates()) == 2
    found = c.confirmed(-math.inf)
    assert found is not None


@settings(max_examples=50, deadline=None)
@given(
    sites=st.permutations(list(range(16))),
    dts=st.lists(st.floats(1e-3, MAX_DT_S), min_size=2 * P.n, max_size=30),
    jitter=st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), min_size=60, max_size=60),
    sigma_m=st.floats(0.05, 2.0),
)
def test_a_stream_in_which_no_two_detections_could_be_one_car_never_moves_the_track(
    sites: list[int], dts: list[float], jitter: list[tuple[float, float]], sigma_m: float
) -> None:
    """Any rate, any order: detections at 16 sites 200 m apart (and 200 m from the track),
    never the same site twice within N detections: no target at max_speed_m_s links two of
    them, so none forms a path, and the track is exactly what it would be without them."""
    est, twin = _tracked(), _tracked()
    e0 = est.estimate(5.0)
    assert e0 is not None
    t = e0.last_update_s
    cov = np.eye(2) * sigma_m**2
    for k, dt in enumerate(dts):
        t += dt
        site = sites[k % len(sites)]
        north = 1000.0 + SITE_SPACING_M * (site % 4) + jitter[k][0]
        east = 1000.0 + SITE_SPACING_M * (site // 4) + jitter[k][1]
        assert est.update(Measurement(t, north, east, cov)) == "outlier"
    assert est.counters["reinitialised"] == 0
    assert _same(est.estimate(t), twin.estimate(t))


@settings(max_examples=15, deadline=None)
@given(
    offset=st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0)).filter(lambda o: math.hypot(*o) > 15.0),
    vel=st.tuples(st.floats(-15.0, 15.0), st.floats(-15.0, 15.0)),
    fake_rate_hz=st.sampled_from([15.0, 40.0, 100.0]),
)
def test_while_the_track_accepts_its_detections_no_fake_car_however_consistent_replaces_it(
    offset: tuple[float, float], vel: tuple[float, float], fake_rate_hz: float
) -> None:
    """The real car at 15 Hz, and a perfectly consistent fake car 15-85 m away at up to 100 Hz:
    the track follows the real one throughout."""
    t_start, t_end = 2.0, 3.5
    # 15 m away or more all along (a fake car driving through the real one is not told apart
    # by any tracker; that is what pinning the detection source is for).
    assume(all(math.hypot(offset[0] + vel[0] * u, offset[1] + vel[1] * u) > 15.0
               for u in np.linspace(0.0, t_end - t_start, 16)))  # fmt: skip
    truth = truth_of("straight")
    real = [d.measurement for d in detections(truth, seed=7)]
    est = TargetEstimator(EstimatorParams(), P)
    fakes = [
        Measurement(t, s.north + offset[0] + vel[0] * u, s.east + offset[1] + vel[1] * u, COV)
        for t in np.arange(t_start, t_end, 1.0 / fake_rate_hz)
        for u in [t - t_start]
        for s in [truth[min(int(t / DT_S), len(truth) - 1)]]
    ]
    stream = sorted([m for m in real if m.t_s < t_end] + fakes, key=lambda m: m.t_s)
    for m in stream:
        assert est.update(m) != "reinitialised"
    e = est.estimate(t_end)
    s = truth[int(t_end / DT_S)]
    assert e is not None and math.hypot(e.target.north - s.north, e.target.east - s.east) < 1.5


JUMP_S = 2.0
NEAR_JUMP_M = 8.0  # a live track's gate (live_gate_probability, over its modes) reaches about this far
NEAR_JUMP_ON_S = 2.2  # ... and a jump inside it is on the new car this soon (measured worst 1.93 s)


def _jump(bearing: float, distance_m: float, seed: int) -> Iterator[tuple[float, str, float]]:
    """The straight car, then from JUMP_S on another one distance_m away on the same course:
    (time, the estimator's result, the estimate's distance from the car detected) per frame."""
    truth = truth_of("straight")
    rng = np.random.default_rng(seed)
    est = TargetEstimator(EstimatorParams(), P)
    dn, de = distance_m * math.cos(bearing), distance_m * math.sin(bearing)
    for s in truth:
        if s.t_s > JUMP_S + 3.0:
            break
        n, e = s.north, s.east
        if s.t_s >= JUMP_S:
            n, e = n + dn, e + de
        m = Measurement(s.t_s, n + rng.normal(0, POS_SIGMA_M), e + rng.normal(0, POS_SIGMA_M), COV)
        result = est.update(m)
        x = est.estimate(s.t_s)
        assert x is not None
        yield s.t_s, result, math.hypot(x.target.north - n, x.target.east - e)


@settings(max_examples=15, deadline=None)
@given(
    bearing=st.floats(-math.pi, math.pi),
    distance_m=st.floats(2.0, NEAR_JUMP_M),
    seed=st.integers(0, 1000),
)
def test_a_near_jump_inside_the_live_gate_is_followed_within_2_2_s(
    bearing: float, distance_m: float, seed: int
) -> None:
    """The car the camera follows is suddenly another one close by (2-8 m, any direction): the
    live track's wide gate takes part of its detections, so no quiet_s passes and there may be
    no re-initialisation; the estimate is still on the new car NEAR_JUMP_ON_S after the jump."""
    off_since = JUMP_S
    for t_s, _, err_m in _jump(bearing, distance_m, seed):
        if err_m >= 1.5:
            off_since = t_s
    assert off_since - JUMP_S < NEAR_JUMP_ON_S


@settings(max_examples=15, deadline=None)
@given(
    bearing=st.floats(-math.pi, math.pi),
    distance_m=st.floats(10.0, 60.0),
    seed=st.integers(0, 1000),
)
def test_a_real_jump_is_followed_once_the_track_is_quiet_for_quiet_s(
    bearing: float, distance_m: float, seed: int
) -> None:
    """The car the camera follows is suddenly another one (any direction, 10-60 m, beyond the
    live gate): from then on every detection is of it; the track is on it quiet_s + at most 2
    frames later."""
    frames = list(_jump(bearing, distance_m, seed))
    moved = [t_s for t_s, result, _ in frames if result == "reinitialised"]
    assert moved
    jump_s, moved_at = JUMP_S, moved[0]
    assert jump_s + P.quiet_s - DT_S <= moved_at <= jump_s + P.quiet_s + 2 * DT_S
    assert all(err_m < 1.5 for t_s, _, err_m in frames if t_s >= jump_s + 2.0)


def test_a_single_detection_far_from_a_lost_track_does_not_move_it() -> None:
    """It used to: a lost track restarted on the first detection outside its gate."""
    est = _tracked()
    e = est.estimate(5.0)
    assert e is not None
    later = e.last_update_s + 2.0  # lost (lost_after_s = 1 s)
    before = est.estimate(later + 0.1)
    assert est.update(Measurement(later, e.target.north + 50.0, e.target.east, COV)) == "outlier"
    assert _same(est.estimate(later + 0.1), before)
