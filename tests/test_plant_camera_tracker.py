"""The plant's camera with its own tracker (scenario tracker = "commanded"): camera protocol v2's
track and stop commands, on the model and over MAVLink."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest
from mavlink_peer import MavClient, of
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge import Plant, PlantConfig, load_scenario
from sim_bridge.models.camera_tracker import ACCEPTED, INVALID, NOT_THERE, CameraTracker
from sim_bridge.scenario import ScenarioError, parse_scenario

SCENARIO = Path(__file__).parent / "scenarios" / "camera-tracker.toml"
CAMERA = 100
ACTIVE = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
ERROR = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ERROR


def test_a_point_locks_on_only_within_its_radius_of_the_car() -> None:
    tracker = CameraTracker(1280, 720)
    car = (0.55, 0.5)  # 64 px right of the centre
    assert tracker.track_point(0.0, 0.5, 0.5, 0.04, car) == NOT_THERE  # 51 px
    assert not tracker.tracking
    assert tracker.track_point(1.0, 0.5, 0.5, 0.06, car) == ACCEPTED  # 77 px
    assert tracker.mode == "point"
    assert tracker.track_point(2.0, 0.5, 0.5, 0.06, None) == NOT_THERE  # the car not seen now
    assert tracker.tracking  # a refused command leaves the lock as it was
    assert tracker.track_point(3.0, 1.5, 0.5, 0.1, car) == INVALID
    assert [e.what for e in tracker.history] == ["refused", "point", "refused"]


def test_a_rectangle_locks_on_a_car_inside_it_and_a_stop_or_a_loss_ends_the_track() -> None:
    tracker = CameraTracker(1280, 720)
    assert tracker.track_rectangle(0.0, (0.6, 0.4, 0.8, 0.6), (0.5, 0.5)) == NOT_THERE
    assert tracker.track_rectangle(0.0, (0.6, 0.4, 0.4, 0.6), (0.5, 0.5)) == INVALID  # corners swapped
    assert tracker.track_rectangle(1.0, (0.4, 0.4, 0.6, 0.6), (0.5, 0.5)) == ACCEPTED
    tracker.stop(2.0)
    assert tracker.track_rectangle(3.0, (0.4, 0.4, 0.6, 0.6), (0.5, 0.5)) == ACCEPTED
    tracker.lose(4.0)
    assert not tracker.tracking
    assert [e.what for e in tracker.history] == ["refused", "rectangle", "stopped", "rectangle", "lost"]


def test_a_beacon_has_no_tracker_to_command() -> None:
    data: dict[str, Any] = {
        "name": "x",
        "duration_s": 1.0,
        "target": {"segment": [{"duration_s": 1.0, "speed": 1.0}]},
        "camera": {"source": "follow_target", "tracker": "commanded"},
    }
    with pytest.raises(ScenarioError, match=r"camera\.tracker"):
        parse_scenario(data)


class CameraPeer:
    """A ground station's view of the plant's camera: commands to component 100, and waits."""

    def __init__(self, plant: Plant, client: MavClient) -> None:
        self.plant = plant
        self.client = client

    async def command(self, cmd: int, *params: float) -> int:
        start = len(self.client.log)
        self.client.command(cmd, *params, compid=CAMERA)
        ack = await self.client.wait_for(
            lambda m: of("COMMAND_ACK", CAMERA)(m) and m.command == cmd, start=start
        )
        return int(ack.result)

    async def statuses(self, n: int, status: int) -> list[Any]:
        """The next n CAMERA_TRACKING_IMAGE_STATUS with this tracking_status, from now on."""
        start, found = len(self.client.log), []
        while len(found) < n:
            msg = await self.client.wait_for(of("CAMERA_TRACKING_IMAGE_STATUS", CAMERA), 30.0, start)
            start = self.client.log.index(msg, start) + 1
            if msg.tracking_status == status:
                found.append(msg)
        return found

    async def until(self, t_s: float) -> None:
        await self.plant.wait_until(lambda p: p.clock.t_s >= t_s, 60.0)


async def test_the_plants_camera_tracks_only_what_it_is_told_to_and_stops_when_told_or_lost() -> None:
    client = await MavClient.udp()
    cfg = PlantConfig(listen="udp:127.0.0.1:0", out=(f"127.0.0.1:{client.port}",), speedup=4.0,
                      start_airborne=True)  # fmt: skip
    async with Plant(load_scenario(SCENARIO), cfg) as plant:
        flown = asyncio.get_running_loop().create_task(plant.run_until_done())
        try:
            await fly_the_camera(CameraPeer(plant, client))
            if flown.done():
                flown.result()  # a plant that failed fails the test
        finally:
            flown.cancel()
            client.close()


async def fly_the_camera(cam: CameraPeer) -> None:
    plant, client = cam.plant, cam.client
    heartbeat = await client.wait_for(of("HEARTBEAT", CAMERA))
    assert heartbeat.type == mavlink.MAV_TYPE_CAMERA
    assert await cam.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION) == 0
    info = await client.wait_for(of("CAMERA_INFORMATION", CAMERA))
    assert info.flags & mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_POINT
    assert info.flags & mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE
    await cam.until(1.0)
    assert plant.detections_sent == 0  # the car in view, but nobody asked for a track
    # A point where the car is not: FAILED; at the image centre, where it waits: tracked.
    track_point = mavlink.MAV_CMD_CAMERA_TRACK_POINT
    assert await cam.command(track_point, 0.9, 0.2, 0.05) == mavlink.MAV_RESULT_FAILED
    assert await cam.command(track_point, 0.5, 0.5, 0.05) == mavlink.MAV_RESULT_ACCEPTED
    for status in await cam.statuses(5, ACTIVE):
        assert abs(status.point_x - 0.5) < 0.02 and abs(status.point_y - 0.5) < 0.02
    # Stopped: what was captured before the stop may still leave (latency), then nothing.
    assert await cam.command(mavlink.MAV_CMD_CAMERA_STOP_TRACKING) == mavlink.MAV_RESULT_ACCEPTED
    stopped_s = plant.clock.t_s
    await cam.until(stopped_s + 0.2)
    sent = plant.detections_sent
    await cam.until(stopped_s + 1.0)
    assert plant.detections_sent == sent
    # Locked on again by a rectangle; the car drives off at 8 s and out of the frame's top.
    assert await cam.command(mavlink.MAV_CMD_CAMERA_TRACK_RECTANGLE, 0.4, 0.4, 0.6, 0.6) == 0
    await cam.statuses(1, ACTIVE)
    (lost,) = await cam.statuses(1, ERROR)
    assert lost.tracking_mode == mavlink.CAMERA_TRACKING_MODE_NONE
    tracker = plant.camera.tracker
    assert tracker is not None and not tracker.tracking
    assert [e.what for e in tracker.history] == ["refused", "point", "stopped", "rectangle", "lost"]
    assert tracker.history[-1].t_s > 8.0
    lost_s = plant.clock.t_s
    await cam.until(lost_s + 1.0)
    tail = client.log[client.log.index(lost) + 1 :]
    assert not [m for m in tail if of("CAMERA_TRACKING_IMAGE_STATUS")(m)]  # silent once it lost the car
