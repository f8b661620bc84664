"""Plausibility (companion.estimation.plausibility): farther than the camera sees, or faster than
any target relative to the track, is invalid; the tracker counts it and the estimator never
sees it. Pure, no network."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pymap3d
import pytest

from companion import events as ev
from companion.config import Config
from companion.estimation import plausibility
from companion.estimation.estimator import EstimatorParams, TargetEstimator
from companion.tracker import Tracker
from companion.values import GRAVITY_M_S2, CameraConfig, Measurement

COV = np.eye(2) * 0.25


def test_the_default_range_is_the_highest_ray_the_camera_can_see() -> None:
    cam = CameraConfig()
    cap = 10.0 / math.tan(math.radians(plausibility.MIN_DEPRESSION_DEG))
    assert plausibility.default_max_range_m(cam, 10.0, True, 4.0) == pytest.approx(cap)  # 114.3 m
    # The default camera's top edge (45 - 25 = 20 deg) minus the airframe's 22 deg at 4 m/s^2: the cap.
    assert plausibility.default_max_range_m(cam, 10.0, False, 4.0) == pytest.approx(cap)
    steep = replace(cam, tilt_deg=80.0, vfov_deg=40.0)  # top edge 60 deg, 38 deg with the airframe's tilt
    top = 60.0 - math.degrees(math.atan2(4.0, GRAVITY_M_S2))
    want = 10.0 / math.tan(math.radians(top))
    assert plausibility.default_max_range_m(steep, 10.0, False, 4.0) == pytest.approx(want)
    assert plausibility.default_max_range_m(steep, 20.0, False, 4.0) == pytest.approx(
        2.0 * plausibility.default_max_range_m(steep, 10.0, False, 4.0)
    )


def _track() -> TargetEstimator:
    est = TargetEstimator(EstimatorParams())
    for k in range(30):
        t = k / 15.0
        est.update(Measurement(t, 20.0 + 5.0 * t, 0.0, COV))
    return est


def test_a_detection_farther_than_the_range_is_out_of_range() -> None:
    m = Measurement(2.0, 130.0, 0.0, COV)
    assert plausibility.implausible(m, (0.0, 0.0), 114.0, None, 40.0) == plausibility.OUT_OF_RANGE
    assert plausibility.implausible(m, (20.0, 0.0), 114.0, None, 40.0) is None


def test_a_detection_the_track_could_not_reach_at_40_m_s_is_too_fast_and_one_it_could_is_not() -> None:
    est = _track()
    t_last = 29 / 15.0
    t = t_last + 1 / 15.0
    e = est.estimate(t)
    assert e is not None
    near = Measurement(t, e.target.north + 2.0, e.target.east, COV)
    far = Measurement(t, e.target.north + 35.0, e.target.east, COV)
    assert plausibility.implausible(near, (0.0, 0.0), 114.0, e, 40.0) is None
    assert plausibility.implausible(far, (0.0, 0.0), 114.0, e, 40.0) == plausibility.TOO_FAST
    # The same 35 m once the track has been quiet for a second: a car at 40 m/s gets there.
    later = est.estimate(t_last + 1.0)
    assert later is not None
    far_later = Measurement(t_last + 1.0, later.target.north + 35.0, later.target.east, COV)
    assert plausibility.implausible(far_later, (0.0, 0.0), 114.0, later, 40.0) is None


def test_the_tracker_counts_implausible_detections_and_the_estimator_never_sees_them() -> None:
    cfg = Config()
    tr = Tracker(cfg, TargetEstimator(EstimatorParams()))
    tr.on_home(ev.HomePosition(47.0, 8.0, 400.0, 0.0, 0.0, 0.0))
    h = tr.intake.geo_home
    assert h is not None

    def geo(north: float, east: float) -> ev.GeoDetection:
        lat, lon, _ = pymap3d.ned2geodetic(north, east, 0.0, h.lat_deg, h.lon_deg, h.alt_m)
        return ev.GeoDetection(round(lat * 1e7), round(lon * 1e7), h.alt_m, 0.5, (5.0, 0.0, 0.0), 0.2)

    for k in range(41):
        t = k * 0.02
        tr.on_attitude(ev.Attitude(t, 0.0, 0.0, 0.0))
        tr.on_local_position(ev.LocalPosition(t, round(t * 1000), 0.0, 0.0, -10.0, 0.0, 0.0, 0.0), t)
        if k % 3 == 0 and k < 40:
            tr.on_detection(geo(20.0 + 5.0 * t, 0.0))
    accepted = dict(tr.est.counters)
    tr.on_detection(geo(500.0, 0.0))  # 500 m away: no camera range for a fix, but no car gets there
    tr.on_detection(geo(20.0 + 5.0 * 0.8, 35.0))  # 35 m beside the track, 40 ms after its last detection
    assert (tr.counters.detections_out_of_range, tr.counters.detections_too_fast) == (0, 2)
    assert tr.est.counters == accepted
    assert tr.counter_values()["detections_too_fast"] == 2
    pose = tr.intake.poses[-1].pose
    # The camera's range (114 m at 10 m) is an image detection's only; a configured range is every source's.
    assert tr.intake._max_range_m(pose, 0.8, image=True) == pytest.approx(114.3, abs=0.1)
    assert tr.intake._max_range_m(pose, 0.8, image=False) == math.inf
    fixed = Tracker(replace(cfg, detections=replace(cfg.detections, max_range_m=300.0)), tr.est)
    assert fixed.intake._max_range_m(pose, 0.8, image=False) == 300.0


def test_a_geo_fix_far_beyond_the_cameras_range_is_taken() -> None:
    """A GPS beacon has no camera range: a fix 500 m off (114 m is the camera's) reaches the
    estimator, so that a vehicle far from the car can find it again."""
    cfg = Config()
    tr = Tracker(cfg, TargetEstimator(EstimatorParams()))
    tr.on_home(ev.HomePosition(47.0, 8.0, 400.0, 0.0, 0.0, 0.0))
    h = tr.intake.geo_home
    assert h is not None
    lat, lon, _ = pymap3d.ned2geodetic(500.0, 0.0, 0.0, h.lat_deg, h.lon_deg, h.alt_m)
    tr.on_attitude(ev.Attitude(0.0, 0.0, 0.0, 0.0))
    tr.on_local_position(ev.LocalPosition(0.0, 0, 0.0, 0.0, -10.0, 0.0, 0.0, 0.0), 0.0)
    tr.on_detection(ev.GeoDetection(round(lat * 1e7), round(lon * 1e7), h.alt_m, 0.5, (5.0, 0.0, 0.0), 0.2))
    assert (tr.counters.detections_out_of_range, tr.counters.detections_too_fast) == (0, 0)
    assert tr.counters.detections == 1
