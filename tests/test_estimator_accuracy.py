"""Issue 3's accuracy claims for the default model, on tracks from sim_bridge's target model.

15 Hz detections, 0.5 m (1 sigma) position noise, seeded. Bounds that the issue leaves to us
are the measured values (bench/bench_estimator.py, docs/estimator.md) with some margin.
"""

from __future__ import annotations

import pytest
from estimator_tracks import (
    DEGRADED,
    OCCLUSION_S,
    accuracy,
    detections,
    image_detections,
    lane_change,
    mean_accuracy,
    mean_nees,
    occlusion_response,
    run,
    seeded_run,
    truth_of,
    turn_response,
)
from scipy.stats import chi2

from companion.estimation.estimator import EstimatorParams
from sim_bridge.models.target import sample_track

DEFAULT = EstimatorParams()
SEEDS = range(10)


@pytest.mark.parametrize("seed", SEEDS)
def test_straight_5_m_s_speed_within_0_2_m_s_and_course_within_3_deg_rms_after_3_s(seed: int) -> None:
    truth = truth_of("straight")
    acc = accuracy(run(DEFAULT, truth, detections(truth, seed)), from_s=3.0)
    assert acc.speed_rms_m_s < 0.2
    assert acc.course_rms_deg < 3.0


@pytest.mark.xdist_group("sudden_turn_runs")
def test_sudden_30_deg_s_turn_rate_within_20_percent_in_1_5_s_without_50_percent_overshoot() -> None:
    r = turn_response(DEFAULT, range(40))
    assert r.settle_s <= 1.5  # the mean estimate stays within 20 % from here on
    assert r.settle_s < 1.33  # issue 14: below the 1.33 s of the tuning before it
    assert r.peak_ratio <= 1.5
    assert r.within_by_1_5_s >= 0.9  # each run's own estimate (measured 36 of 40)
    assert r.settled_rms_deg_s < 9.0  # the noise around it, per run (measured 7.9)


@pytest.mark.parametrize(
    ("track", "pos_m", "speed_m_s", "course_deg", "yaw_rate_deg_s"),
    [
        # measured by the bench (20 seeds, default model): 0.40, 0.42, 15.2, 35.7
        ("zigzag", 0.6, 0.6, 22.0, 44.0),
        # measured: 0.37, 0.80, 6.4, 4.2
        ("stop_and_go", 0.6, 1.2, 9.0, 6.0),
        # measured: 0.43, 0.93, 17.2, 9.9 (the course is unobservable early in the ramp)
        ("acceleration", 0.7, 1.3, 22.0, 12.0),
    ],
)
def test_manoeuvres_keep_the_errors_within_the_stated_bounds(
    track: str, pos_m: float, speed_m_s: float, course_deg: float, yaw_rate_deg_s: float
) -> None:
    acc = mean_accuracy(DEFAULT, track, SEEDS)
    assert acc.pos_rms_m < pos_m
    assert acc.speed_rms_m_s < speed_m_s
    assert acc.course_rms_deg < course_deg
    assert acc.yaw_rate_rms_deg_s < yaw_rate_deg_s


@pytest.mark.xdist_group("sudden_turn_runs")
@pytest.mark.parametrize("track", ["straight", "sudden_turn"])
def test_dropouts_latency_and_outliers_cost_at_most_1_5x_the_clean_errors(track: str) -> None:
    injected = rejected = accepted = fused = 0
    for seed in SEEDS:
        res = seeded_run(DEFAULT, track, seed, DEGRADED)
        injected += res.outliers_injected
        accepted += res.outliers_accepted
        rejected += res.results["outlier"]
        fused += res.results["accepted"]
    assert injected > 50
    assert accepted == 0  # every false hit 20-50 m away was gated out...
    assert injected <= rejected <= injected + 0.01 * fused  # ...and counted; < 1 % true hits lost
    clean = mean_accuracy(DEFAULT, track, SEEDS)
    degraded = mean_accuracy(DEFAULT, track, SEEDS, DEGRADED)
    assert degraded.speed_rms_m_s <= 1.5 * clean.speed_rms_m_s
    assert degraded.course_rms_deg <= 1.5 * clean.course_rms_deg
    assert degraded.yaw_rate_rms_deg_s <= 1.5 * clean.yaw_rate_rms_deg_s


@pytest.mark.xdist_group("sudden_turn_runs")
def test_position_nees_over_50_runs_is_inside_the_chi_square_95_percent_bounds() -> None:
    runs = 50
    nees = mean_nees(DEFAULT, "sudden_turn", range(runs))
    lo, hi = (chi2.ppf(q, 2 * runs) / runs for q in (0.025, 0.975))
    assert lo <= nees.mean() <= hi


def test_a_5_s_occlusion_is_flagged_lost_in_time_and_recovers_within_1_s() -> None:
    assert OCCLUSION_S[1] - OCCLUSION_S[0] == 5.0
    for seed in range(10):
        r = occlusion_response(DEFAULT, seed)
        assert r.lost_after_s <= DEFAULT.lost_after_s + 1.0 / 15.0 + 1e-9  # the tick after the bound
        assert r.recovered_after_s <= 1.0  # measured: at most 0.53 s


SWERVE_LEG_DEG = 45.0  # each leg of a double lane change turns the car this far


@pytest.mark.parametrize(
    ("speed_m_s", "yaw_rate_deg_s", "rate_hz"),
    [(8.0, 40.0, 10.0), (10.0, 60.0, 15.0), (12.0, 60.0, 10.0), (12.0, 60.0, 15.0)],
)
def test_an_evasive_car_keeps_every_detection_through_two_double_lane_changes(
    speed_m_s: float, yaw_rate_deg_s: float, rate_hz: float
) -> None:
    """Issue 14: no detection of the real car rejected and no re-initialisation on swerves of
    +-40-60 deg/s at 8-12 m/s, 10-15 Hz, 0.5 m noise (bench/bench_estimator.py runs the grid)."""
    leg_s = SWERVE_LEG_DEG / yaw_rate_deg_s
    truth = sample_track(lane_change(speed_m_s, yaw_rate_deg_s, leg_s), 13.0 + 8.0 * leg_s, 1.0 / rate_hz)
    for seed in range(4):
        res = run(DEFAULT, truth, detections(truth, seed))
        assert res.results["initialised"] == 1
        assert res.results["outlier"] == res.results["reinitialised"] == 0
        assert res.results["accepted"] == len(truth) - 1


@pytest.mark.parametrize("follow_r_m", [10.0, 15.0])
def test_an_evasive_car_seen_by_a_nose_camera_keeps_every_detection(follow_r_m: float) -> None:
    """The same through the app's image path: a fixed camera on a vehicle follow_r_m behind the
    12 m/s +-60 deg/s car, 10 Hz, the ground point from an attitude off by 1 deg."""
    leg_s = SWERVE_LEG_DEG / 60.0
    for seed in range(3):
        truth, dets = image_detections(lane_change(12.0, 60.0, leg_s), 13.0 + 8.0 * leg_s, seed, follow_r_m)
        res = run(DEFAULT, truth, dets)
        assert len(dets) > 0.9 * len(truth)
        assert res.results["outlier"] == res.results["reinitialised"] == 0
