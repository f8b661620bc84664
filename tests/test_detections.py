"""Detections to measurements, checked against the plant's own, independent camera model."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest

from companion import events as ev
from companion.estimation import detections as det
from companion.mavlink.decode import (
    FOLLOW_TARGET_POS,
    FOLLOW_TARGET_VEL,
    GIMBAL_FLAG_YAW_IN_EARTH_FRAME,
    GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME,
    Decoder,
    gimbal_yaw_in_earth_frame,
)
from companion.mavlink.wire import mavlink2
from companion.values import CameraConfig, Measurement
from sim_bridge.models.camera import Camera, project
from sim_bridge.models.gimbal import GimbalPose, camera_to_ned, quaternion
from sim_bridge.models.vehicle import VehicleState

CAM = CameraConfig()
SIM_CAM = Camera()  # same intrinsics as CameraConfig's defaults
HOME = det.Home(47.397742, 8.545594, 488.0)


def _pose(v: VehicleState) -> det.VehiclePose:
    return det.VehiclePose(v.north, v.east, v.down, v.roll, v.pitch, v.yaw)


@pytest.mark.parametrize(
    ("roll", "pitch", "yaw", "pan", "tilt", "tn", "te"),
    [
        (0.0, 0.0, 0.0, 0.0, 45.0, 10.0, 0.0),
        (5.0, -8.0, 30.0, 0.0, 45.0, 12.0, 9.0),
        (-10.0, 4.0, -120.0, 20.0, 35.0, -9.0, -15.0),
    ],
)
def test_fixed_mount_ray_meets_the_ground_where_the_plant_projected_the_target(
    roll: float, pitch: float, yaw: float, pan: float, tilt: float, tn: float, te: float
) -> None:
    v = VehicleState(north=1.0, east=2.0, down=-10.0, roll=math.radians(roll), pitch=math.radians(pitch),
                     yaw=math.radians(yaw))  # fmt: skip
    pose = GimbalPose(math.radians(pan), math.radians(tilt))
    px = project(SIM_CAM, v, pose, tn, te, 0.0)
    assert px is not None and 0 <= px[0] <= 1 and 0 <= px[1] <= 1
    cam = CameraConfig(pan_deg=pan, tilt_deg=tilt)
    r = det.camera_to_ned_fixed(_pose(v), cam)
    m = det.image_point_to_measurement(3.0, px[0], px[1], r, _pose(v), cam)
    assert m is not None
    assert (m.north, m.east) == (pytest.approx(tn, abs=1e-6), pytest.approx(te, abs=1e-6))
    assert m.t_s == 3.0 and m.vel is None


def test_a_car_on_ground_above_home_is_placed_there_only_with_that_ground_height() -> None:
    # The plant's camera sees a car on ground 3 m above home from 10 m above home, 45 deg down.
    v = VehicleState(north=0.0, east=0.0, down=-10.0)
    px = project(SIM_CAM, v, GimbalPose(0.0, math.radians(45.0)), 5.0, 1.0, -3.0)
    assert px is not None
    r = det.camera_to_ned_fixed(_pose(v), CAM)
    on_ground = det.image_point_to_measurement(1.0, px[0], px[1], r, _pose(v), CAM, ground_down_m=-3.0)
    at_home = det.image_point_to_measurement(1.0, px[0], px[1], r, _pose(v), CAM, ground_down_m=0.0)
    assert on_ground is not None and at_home is not None
    assert (on_ground.north, on_ground.east) == (pytest.approx(5.0, abs=1e-6), pytest.approx(1.0, abs=1e-6))
    # Flat ground at home height puts it along the same ray, 10/7 as far: the error the key removes.
    assert (at_home.north, at_home.east) == (pytest.approx(50.0 / 7.0), pytest.approx(10.0 / 7.0))
    # Ground at or above the vehicle: no intersection.
    assert det.image_point_to_measurement(1.0, px[0], px[1], r, _pose(v), CAM, ground_down_m=-10.0) is None


def terrain_report(spacing: int, current_height: float) -> object:
    return mavlink2.MAVLink_terrain_report_message(473977420, 85455940, spacing, 500.0, current_height, 0, 10)


def test_terrain_report_is_decoded_and_bad_or_unknown_heights_are_counted_and_dropped() -> None:
    d = Decoder()
    assert d.decode(terrain_report(100, 12.5)) == ev.TerrainHeight(12.5)
    for bad in (math.nan, math.inf, -1.0, 0.0, 1e9):
        assert d.decode(terrain_report(100, bad)) is None
    assert d.decode(terrain_report(0, 0.0)) is None  # ArduPilot without terrain data
    assert d.counters == {"invalid_terrain_report": 5, "terrain_unknown": 1}


def test_gimbal_quaternion_in_earth_frame_gives_the_same_point() -> None:
    v = VehicleState(north=0.0, east=0.0, down=-12.0, roll=0.05, pitch=-0.1, yaw=0.7)
    pose = GimbalPose(0.3, math.radians(50))
    r_true = camera_to_ned(v.roll, v.pitch, v.yaw, pose.pan, pose.tilt)
    q = quaternion(r_true)
    r = det.camera_to_ned_gimbal(q, gimbal_yaw_in_earth_frame(GIMBAL_FLAG_YAW_IN_EARTH_FRAME), v.yaw)
    np.testing.assert_allclose(r, r_true, atol=1e-9)
    # The same camera attitude, yaw reported relative to the vehicle's heading.
    q_rel = quaternion(det._rot_z(-v.yaw) @ r_true)
    r2 = det.camera_to_ned_gimbal(q_rel, gimbal_yaw_in_earth_frame(GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME), v.yaw)
    np.testing.assert_allclose(r2, r_true, atol=1e-9)


def test_covariance_grows_with_range_and_pixel_noise() -> None:
    pose = det.VehiclePose(0.0, 0.0, -10.0, 0.0, 0.0, 0.0)
    r = det.camera_to_ned_fixed(pose, CAM)
    near = det.image_point_to_measurement(0.0, 0.5, 0.5, r, pose, CAM)
    far = det.image_point_to_measurement(0.0, 0.5, 0.1, r, pose, CAM)  # toward the horizon
    noisy = det.image_point_to_measurement(0.0, 0.5, 0.5, r, pose, CameraConfig(noise_px=20.0))
    assert near is not None and far is not None and noisy is not None
    assert far.north > near.north
    assert np.linalg.det(far.cov_pos) > 4 * np.linalg.det(near.cov_pos)
    assert np.trace(noisy.cov_pos) > np.trace(near.cov_pos)
    assert np.all(np.linalg.eigvalsh(near.cov_pos) > 0)
    # Range along the line of sight is the long axis.
    w, vecs = np.linalg.eigh(far.cov_pos)
    assert abs(vecs[:, np.argmax(w)][0]) > 0.9


@pytest.mark.parametrize(("px", "py"), [(0.5, 0.0), (math.nan, 0.5), (1.5, 0.5), (-0.1, 0.5)])
def test_rays_that_miss_the_ground_or_bad_points_give_nothing(px: float, py: float) -> None:
    pose = det.VehiclePose(0.0, 0.0, -10.0, 0.0, 0.0, 0.0)
    cam = CameraConfig(tilt_deg=20.0)  # the top of a 50 deg image looks above the horizon
    r = det.camera_to_ned_fixed(pose, cam)
    assert det.image_point_to_measurement(0.0, px, py, r, pose, cam) is None


def test_vehicle_below_ground_gives_nothing() -> None:
    pose = det.VehiclePose(0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    r = det.camera_to_ned_fixed(pose, CAM)
    assert det.image_point_to_measurement(0.0, 0.5, 0.5, r, pose, CAM) is None


def test_geo_status_to_local_ned_with_home_offset_and_velocity() -> None:
    home = det.Home(HOME.lat_deg, HOME.lon_deg, HOME.alt_m, north_m=2.0, east_m=-1.0)
    lat, lon, _ = pymap3d.ned2geodetic(30.0, -20.0, 0.0, home.lat_deg, home.lon_deg, home.alt_m)
    m = det.geo_to_measurement(
        5.0, round(lat * 1e7), round(lon * 1e7), home.alt_m, 0.8, (1.0, 2.0, 0.0), math.nan, home, CAM
    )
    assert m is not None
    assert m.north == pytest.approx(32.0, abs=0.02) and m.east == pytest.approx(-21.0, abs=0.02)
    np.testing.assert_allclose(m.cov_pos, np.eye(2) * 0.64)
    assert m.vel == (1.0, 2.0) and m.cov_vel is not None


def test_geo_status_without_accuracy_uses_configured_noise_and_no_velocity() -> None:
    m = det.geo_to_measurement(0.0, 473977420, 85455940, math.nan, math.nan, None, math.nan, HOME, CAM)
    assert m is not None
    np.testing.assert_allclose(m.cov_pos, np.eye(2) * CAM.geo_noise_m**2)
    assert m.vel is None
    assert det.geo_to_measurement(0.0, 10**10, 0, 0.0, 1.0, None, 1.0, HOME, CAM) is None


def test_follow_target_needs_the_position_bit_and_uses_velocity_only_with_its_bit() -> None:
    def measured(caps: int) -> Measurement | None:
        msg = mavlink2.MAVLink_follow_target_message(
            1000, caps, 473977420, 85455940, 488.0, [3.0, 4.0, 0.0], [0.0] * 3, [1.0, 0.0, 0.0, 0.0],
            [0.0] * 3, [0.0] * 3, 0,
        )  # fmt: skip
        e = Decoder().decode(msg)
        if e is None:
            return None
        assert isinstance(e, ev.FollowTarget)
        return det.follow_target_to_measurement(
            1.0, e.lat_e7, e.lon_e7, e.alt_m, e.vel_ned_m_s, e.position_cov, HOME, CAM
        )

    assert measured(0) is None
    pos_only, both = measured(FOLLOW_TARGET_POS), measured(FOLLOW_TARGET_POS | FOLLOW_TARGET_VEL)
    assert pos_only is not None and pos_only.vel is None
    assert both is not None and both.vel == (3.0, 4.0)


@pytest.mark.parametrize(
    "sender_offset_s", [-4.0, 0.0, 7200.0, 1.766e9], ids=["boot", "same", "hours", "unix"]
)
def test_a_sender_clock_dates_by_arrival_and_keeps_its_own_spacing(sender_offset_s: float) -> None:
    clock = det.SenderClock()
    arrivals = [(10.0, 0.010), (10.1, 0.030), (10.2, 0.010), (10.2, 0.060)]  # (sent, delay), vehicle s
    dated = [clock.vehicle_time(sent + sender_offset_s, sent + delay) for sent, delay in arrivals]
    # The first message sets the offset; the 30 ms one is dated by its own stamp, 10 ms after
    # sending; the last one is a copy of the third, 50 ms late: the third's time.
    assert dated == pytest.approx([10.010, 10.110, 10.210, 10.210], abs=1e-3)  # drift: 1 ms per s


def test_a_sender_clock_that_steps_is_learnt_again() -> None:
    clock = det.SenderClock()
    clock.vehicle_time(100.0, 10.0)
    # The sender restarted: its arrival again.
    assert clock.vehicle_time(0.1, 10.1) == pytest.approx(10.1, abs=1e-3)
    assert clock.vehicle_time(0.2, 10.25) == pytest.approx(10.2, abs=1e-3)


def test_a_sender_that_leaves_the_stamp_0_is_dated_by_each_arrival() -> None:
    clock = det.SenderClock()
    # Not the first arrival for all of them (a constant stamp would look like one message
    # sent once and held up ever longer), nor the estimator's "a copy" for every later one.
    assert [clock.vehicle_time(0.0, t) for t in (10.0, 10.1, 10.2)] == [10.0, 10.1, 10.2]


def test_a_sender_on_the_vehicle_clock_is_dated_by_its_stamp_others_by_arrival() -> None:
    # Stamps never more than the 50 ms latency behind their arrival: the vehicle's clock (the
    # plant's camera; the arrival itself is the last state's time, up to a state period old).
    synced = det.SenderClock()
    assert [synced.capture_time(t, t + 0.03, 0.05) for t in (10.0, 10.1)] == pytest.approx([10.0, 10.1])
    booted_late = det.SenderClock()  # 4 s behind: arrival less the latency
    assert booted_late.capture_time(6.0, 10.03, 0.05) == pytest.approx(9.98)
    ahead = det.SenderClock()  # ahead of the vehicle: it arrived before its stamp, not vehicle time
    assert ahead.capture_time(10.02, 10.0, 0.05) == pytest.approx(9.95)
    unstamped = det.SenderClock()
    assert unstamped.capture_time(0.0, 10.0, 0.05) == pytest.approx(9.95)
