"""The camera's own tracker over MAVLink (issue 21): the app starts it when it takes command
(`[camera] start_tracker = "on_engage"`) and stops it at the safe stop; with "off" a ground
station starts it and the app tracks what the camera then reports. The plant's camera is a
MAVLink camera with a tracker (scenario `[camera] tracker = "commanded"`)."""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from dataclasses import replace
from pathlib import Path

import pytest
from mavlink_peer import MavClient, free_udp_port, of
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.app import App
from companion.config import Config, load_config
from companion.evaluation.bounds import PAPER_CONFIG
from companion.evaluation.flight import Flight, FlightResult, fly
from companion.tracking.modes import Mode
from sim_bridge import Plant, load_scenario

SCENARIO = load_scenario(Path(__file__).parent / "scenarios" / "camera-tracker.toml")
PX4_OFFBOARD = (1, 6, 0)  # DO_SET_MODE: custom mode, PX4 main mode OFFBOARD
CAMERA = 100


def config(start_tracker: str) -> Config:
    cfg = load_config(PAPER_CONFIG)
    return replace(cfg, camera=replace(cfg.camera, start_tracker=start_tracker))


class Pilot:
    """A ground station on the plant's port (sysid 255): it selects OFFBOARD once the app's
    stream has run a second, as a pilot who framed the car would, and may command the camera."""

    def __init__(self, plant_port: int) -> None:
        self.plant_port = plant_port
        self.gcs: MavClient | None = None

    async def __call__(self, plant: Plant, app: App) -> None:
        self.gcs = await MavClient.udp(remote=("127.0.0.1", self.plant_port), sysid=255, compid=190)
        await plant.wait_until(lambda p: p.setpoints_received >= 60, 60.0)
        self.gcs.command(mavlink.MAV_CMD_DO_SET_MODE, *PX4_OFFBOARD)
        assert await self.gcs.ack(mavlink.MAV_CMD_DO_SET_MODE) == mavlink.MAV_RESULT_ACCEPTED

    def close(self) -> None:
        if self.gcs is not None:
            self.gcs.close()


GcsHook = Callable[[Plant, Pilot], Awaitable[None]]  # what the ground station does once OFFBOARD


async def fly_with_pilot(
    cfg: Config, also: GcsHook | None = None, backend: str = "pymavlink"
) -> FlightResult:
    """The camera-tracker scenario on PX4, the app engaged by the Pilot (and also, if given)."""
    port = free_udp_port()
    pilot = Pilot(port)

    async def hook(plant: Plant, app: App) -> None:
        await pilot(plant, app)
        if also is not None:
            await also(plant, pilot)

    try:
        lockstep = backend == "pymavlink"  # MAVSDK stamps its setpoints with its own clock: a speed-up
        how = Flight(SCENARIO, cfg, "px4", lockstep=lockstep, speedup=3.0, backend=backend, engage=False,
                     plant_port=port)  # fmt: skip
        flight = await fly(how, hook)
    finally:
        pilot.close()
    return flight


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
async def test_on_engage_the_app_starts_the_cameras_tracker_tracks_and_stops_it_at_the_safe_stop(
    backend: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, "companion")
    flight = await fly_with_pilot(config("on_engage"), backend=backend)
    tr, plant = flight.app.tracker, flight.plant
    tracker = plant.camera.tracker
    assert tracker is not None
    # Started by the app's MAV_CMD_CAMERA_TRACK_POINT at the image centre, where the car waits.
    assert tracker.history[0].what == "point" and tracker.history[0].t_s < 8.0
    assert ("WAIT_TARGET", "TRACK") in tr.transitions and tr.mode == Mode.TRACK
    assert tr.counters.detections > 200  # 15 Hz for most of 22 s, through the source filter
    assert flight.report["in_view_fraction"] > 0.9
    # The safe stop: the hold mode, and the track the app started, stopped (not lost).
    assert [e.what for e in tracker.history] == ["point", "stopped"]
    assert not tr.camera_track.started
    said = caplog.text
    assert said.index("engaged: vehicle in OFFBOARD") < said.index("camera: tracking the image centre")
    assert said.index("WAIT_TARGET -> TRACK") < said.index("camera: tracker stopped")
    assert plant.counters["in_STATUSTEXT"] >= 2  # the answers went to the ground station too


async def test_without_the_app_asking_a_ground_station_starts_the_tracker_and_the_app_tracks() -> None:
    async def gcs_tracks_the_centre(plant: Plant, pilot: Pilot) -> None:
        assert pilot.gcs is not None
        pilot.gcs.command(mavlink.MAV_CMD_CAMERA_TRACK_POINT, 0.5, 0.5, 0.1, compid=CAMERA)
        ack = await pilot.gcs.wait_for(lambda m: of("COMMAND_ACK", CAMERA)(m) and m.command == 2004)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED

    flight = await fly_with_pilot(config("off"), gcs_tracks_the_centre)
    tr, plant = flight.app.tracker, flight.plant
    assert tr.mode == Mode.TRACK and tr.counters.detections > 200
    assert [e.what for e in plant.camera.tracker.history] == ["point"]  # the app left it alone


async def test_with_start_tracker_off_and_nobody_asking_the_camera_reports_nothing() -> None:
    flight = await fly_with_pilot(config("off"))
    tr, plant = flight.app.tracker, flight.plant
    assert tr.engaged and tr.mode == Mode.WAIT_TARGET and tr.counters.detections == 0
    assert plant.detections_sent == 0 and plant.camera.tracker.history == []
