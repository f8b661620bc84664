"""Camera, gimbal and beacon: what is seen, when it leaves, how it is stamped, on the wire."""

from __future__ import annotations

import asyncio
import dataclasses
import math

import numpy as np
import pymap3d
import pytest
from mavlink_peer import SCENARIO, MavClient, of
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge import Plant, PlantConfig, load_scenario
from sim_bridge.autopilot.timing import PX4_SIH
from sim_bridge.models.camera import Camera, CameraModel, in_view, project
from sim_bridge.models.gimbal import Gimbal, GimbalPose, camera_to_ned
from sim_bridge.models.target import TargetTruth
from sim_bridge.models.vehicle import VehicleState

CAM = Camera()
LEVEL = VehicleState(north=0.0, east=0.0, down=-10.0)
POSE = GimbalPose(0.0, math.radians(45.0))


def truth(north: float, east: float, visible: bool = True) -> TargetTruth:
    return TargetTruth(0.0, north, east, 0.0, 5.0, 0.0, 0.0, visible)


def test_a_ground_point_on_the_optical_axis_is_the_image_centre() -> None:
    u, v = project(CAM, LEVEL, POSE, 10.0, 0.0, 0.0)  # 45 deg down from 10 m: 10 m ahead
    assert (u, v) == (pytest.approx(0.5), pytest.approx(0.5))
    assert project(CAM, LEVEL, POSE, -10.0, 0.0, 0.0) is None  # behind the camera
    assert not in_view(CAM, LEVEL, POSE, truth(40.0, 0.0), 0.0)  # above the top edge
    assert not in_view(CAM, LEVEL, POSE, truth(10.0, 12.0), 0.0)  # beyond the right edge


def test_the_airframe_tilt_moves_the_image_point_of_a_fixed_mount() -> None:
    pitched = dataclasses.replace(LEVEL, pitch=math.radians(-10.0))  # nose down, accelerating
    rolled = dataclasses.replace(LEVEL, roll=math.radians(10.0))  # right wing down
    u0, v0 = project(CAM, LEVEL, POSE, 10.0, 0.0, 0.0)
    _, vp = project(CAM, pitched, POSE, 10.0, 0.0, 0.0)
    ur, _ = project(CAM, rolled, POSE, 10.0, 0.0, 0.0)
    assert vp < v0 - 0.05  # the camera looks further down: the point climbs in the image
    assert ur > u0 + 0.02  # rolled right: the down-looking axis swings left, the point moves right


def test_detections_leave_latency_late_with_their_capture_time_and_not_when_occluded() -> None:
    cam = dataclasses.replace(CAM, rate_hz=10.0, latency_s=0.1, noise_px=0.0)
    model = CameraModel(cam, np.random.default_rng(0))
    model.capture(0.0, LEVEL, POSE, truth(10.0, 0.0))
    assert model.due(0.08) == []
    (det,) = model.due(0.1)
    assert det.capture_t_s == 0.0 and (det.point_x, det.point_y) == (pytest.approx(0.5), pytest.approx(0.5))
    model.capture(0.02, LEVEL, POSE, truth(10.0, 0.0))  # not a frame time at 10 Hz
    model.capture(0.1, LEVEL, POSE, truth(10.0, 0.0, visible=False))  # occluded
    model.capture(0.2, LEVEL, POSE, truth(40.0, 0.0))  # out of view
    assert model.due(10.0) == [] and model.captures == 1


def test_dropouts_false_hits_and_noise_follow_the_scenario_and_the_seed() -> None:
    def run(cam: Camera, seed: int) -> list[tuple[float, float, bool]]:
        model = CameraModel(cam, np.random.default_rng(seed))
        for k in range(300):
            model.capture(k / cam.rate_hz, LEVEL, POSE, truth(10.0, 0.0))
        return [(d.point_x, d.point_y, d.false_hit) for d in model.due(1e9)]

    noisy = dataclasses.replace(CAM, noise_px=4.0, dropout=0.3, false_rate=0.1)
    a = run(noisy, 5)
    assert a == run(noisy, 5) and a != run(noisy, 6)
    assert 150 < len(a) < 270  # about 70 % of 300 kept
    false = [p for p in a if p[2]]
    assert 5 < len(false) < 50
    true_x = np.array([p[0] for p in a if not p[2]])
    assert np.std(true_x * CAM.width_px) == pytest.approx(4.0, rel=0.25)


def test_gimbal_slews_at_its_rate_limit_to_the_commanded_pitch_and_yaw() -> None:
    g = Gimbal(0.0, math.radians(45.0))
    assert g.command(math.radians(-90.0), math.radians(30.0), math.nan, math.nan, 0)
    for _ in range(25):  # 0.5 s
        g.step(0.02, 0.0, 0.0, 0.0)
    assert math.degrees(g.pose.tilt) == pytest.approx(75.0, abs=0.1)  # 60 deg/s
    assert math.degrees(g.pose.pan) == pytest.approx(30.0, abs=0.1)  # reached at 90 deg/s
    for _ in range(25):
        g.step(0.02, 0.0, 0.0, 0.0)
    assert math.degrees(g.pose.tilt) == pytest.approx(90.0)
    assert not g.command(math.nan, math.nan, math.nan, math.nan, 0)
    # Earth-frame yaw: the mount turns against the vehicle's heading to hold it.
    g.command(math.nan, math.radians(30.0), math.nan, math.nan, 16)
    for _ in range(100):
        g.step(0.02, 0.0, 0.0, math.radians(20.0))
    assert math.degrees(g.pose.pan) == pytest.approx(10.0, abs=0.1)


def test_with_pitch_lock_the_gimbal_holds_the_line_of_sight_against_the_airframes_lean() -> None:
    """GIMBAL_MANAGER_FLAGS_PITCH_LOCK: the pitch is the horizon's (a stabilising gimbal); the
    airframe pitched 20 deg nose down and rolled 10 deg, the line of sight stays 45 deg down,
    30 deg right of the heading. Without the flag the same pitch is the tilt axis's own."""
    roll, pitch, yaw = math.radians(10.0), math.radians(-20.0), math.radians(50.0)
    g = Gimbal(0.0, math.radians(45.0))
    assert g.command(math.radians(-45.0), math.radians(30.0), math.nan, math.nan, 8 | 32)
    for _ in range(100):  # 2 s: settled at its rates
        g.step(0.02, roll, pitch, yaw)
    x, y, z = camera_to_ned(roll, pitch, yaw, g.pose.pan, g.pose.tilt)[:, 0]
    assert math.degrees(math.atan2(z, math.hypot(x, y))) == pytest.approx(45.0, abs=0.01)
    assert math.degrees(math.atan2(y, x)) == pytest.approx(80.0, abs=0.01)
    body = Gimbal(0.0, math.radians(45.0))
    body.command(math.radians(-45.0), math.radians(30.0), math.nan, math.nan, 32)
    for _ in range(100):
        body.step(0.02, roll, pitch, yaw)
    assert math.degrees(body.pose.tilt) == pytest.approx(45.0)  # the axis's own: 45 deg off the body


async def run_with_camera(cam: Camera, duration_s: float = 3.0) -> tuple[Plant, MavClient]:
    scenario = dataclasses.replace(load_scenario(SCENARIO), camera=cam)
    scenario = dataclasses.replace(scenario, target=dataclasses.replace(scenario.target, north=10.0))
    client = await MavClient.udp()
    cfg = PlantConfig(listen="udp:127.0.0.1:0", out=(f"127.0.0.1:{client.port}",), speedup=10.0,
                      start_airborne=True, duration_s=duration_s)  # fmt: skip
    plant = Plant(scenario, cfg)
    await plant.start()
    try:
        await plant.run_until_done()
        await client.wait_for(
            lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms == duration_s * 1000
        )
    finally:
        await plant.stop()
        client.close()
    return plant, client


async def test_image_detections_come_after_a_gimbal_status_stamped_with_the_capture_time() -> None:
    plant, client = await run_with_camera(dataclasses.replace(CAM, rate_hz=10.0, latency_s=0.1))
    log = client.log
    images = [i for i, m in enumerate(log) if m.get_type() == "CAMERA_TRACKING_IMAGE_STATUS"]
    assert len(images) >= 20 and plant.detections_sent == len(images)
    for i in images:
        stamp = log[i - 1]
        assert stamp.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS" and stamp.get_srcComponent() == 154
        assert log[i].get_srcComponent() == 100
        # Released with the first state at least 0.1 s newer than the capture (PX4's states
        # are 16 or 24 ms apart): the state before it is younger than that, the one after not.
        before = next(m for m in reversed(log[:i]) if m.get_type() == "LOCAL_POSITION_NED")
        after = next(m for m in log[i:] if m.get_type() == "LOCAL_POSITION_NED")
        assert before.time_boot_ms < stamp.time_boot_ms + 100 <= after.time_boot_ms
        assert 0.0 <= log[i].point_x <= 1.0 and 0.0 <= log[i].point_y <= 1.0
        # 45 deg down, level hover: the quaternion is a pure pitch of -45 deg.
        w, x, y, z = stamp.q
        assert math.degrees(2 * math.atan2(y, w)) == pytest.approx(-45.0, abs=0.5)
        assert abs(x) < 0.01 and abs(z) < 0.01


async def test_geo_detections_carry_the_target_position_within_the_noise() -> None:
    plant, client = await run_with_camera(
        dataclasses.replace(CAM, source="geo", noise_m=1.0, rate_hz=5.0, latency_s=0.0)
    )
    geo = [m for m in client.log if m.get_type() == "CAMERA_TRACKING_GEO_STATUS"]
    assert len(geo) >= 10
    h = plant.scenario.home
    last = geo[-1]
    n, e, _ = pymap3d.geodetic2ned(last.lat * 1e-7, last.lon * 1e-7, last.alt, h.lat_deg, h.lon_deg, h.alt_m)
    tgt = plant.truth.target
    assert math.hypot(n - tgt.north, e - tgt.east) < 5.0 and last.h_acc == 1.0
    assert math.hypot(last.vel_n, last.vel_e) == pytest.approx(5.0, abs=2.5)


async def test_follow_target_beacon_reports_at_its_rate_out_of_view_too() -> None:
    cam = dataclasses.replace(CAM, source="follow_target", rate_hz=2.0, tilt_deg=-60.0)  # looking at the sky
    plant, client = await run_with_camera(cam, duration_s=5.0)
    beacon = [m for m in client.log if of("FOLLOW_TARGET")(m)]
    # Captured at the first plant step (PX4's state stamps) at or after each 0.5 s.
    steps = [PX4_SIH.state_time_s(k) * 1000.0 for k in range(300)]
    due = [round(next(t for t in steps if t >= 500 * k - 1e-6)) for k in range(len(beacon))]
    assert [m.timestamp for m in beacon] == due and len(beacon) >= 9
    assert beacon[0].est_capabilities == 0b11
    assert plant.ground_truth.in_view_n == 0


async def test_gimbal_manager_commands_on_the_wire_are_acked_and_point_the_camera() -> None:
    client = await MavClient.udp()
    cfg = PlantConfig(listen="udp:127.0.0.1:0", out=(f"127.0.0.1:{client.port}",), speedup=10.0,
                      start_airborne=True, duration_s=600.0)  # fmt: skip
    plant = Plant(load_scenario(SCENARIO), cfg)
    await plant.start()
    run = asyncio.create_task(plant.run_until_done())
    try:
        await client.wait_for(of("HEARTBEAT", 154))
        client.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -80.0, 20.0, math.nan, math.nan, 0, 0, 0,
                       compid=154)  # fmt: skip
        assert await client.ack(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW) == mavlink.MAV_RESULT_ACCEPTED
        ack = next(m for m in reversed(client.log) if m.get_type() == "COMMAND_ACK")
        assert ack.get_srcComponent() == 154
        await plant.wait_until(lambda p: abs(math.degrees(p.gimbal.pose.tilt) - 80.0) < 0.01, 10)
        assert math.degrees(plant.gimbal.pose.pan) == pytest.approx(20.0)
        client.send(client.mav.gimbal_manager_set_pitchyaw_encode(1, 1, 0, 0, math.radians(-30.0), math.nan,
                                                                  math.nan, math.nan))  # fmt: skip
        await plant.wait_until(lambda p: abs(math.degrees(p.gimbal.pose.tilt) - 30.0) < 0.01, 10)
        assert math.degrees(plant.gimbal.pose.pan) == pytest.approx(20.0)  # NaN yaw: unchanged
    finally:
        run.cancel()
        client.close()
        await plant.stop()
