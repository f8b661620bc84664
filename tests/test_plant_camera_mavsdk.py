"""MAVSDK's camera plugin (mavsdk 4.x, an independent MAVLink peer) finds the plant's tracking
camera (scenario [camera] tracker = "commanded") and starts and stops its tracker."""

from __future__ import annotations

from pathlib import Path

import pytest
from mavlink_peer import mavsdk_on_plant
from mavsdk.asyncio.plugins.camera import CameraAsync
from mavsdk.plugins.camera import CameraError

from sim_bridge import load_scenario

SCENARIO = Path(__file__).parent / "scenarios" / "camera-tracker.toml"
CAMERA = 100


async def test_mavsdks_camera_plugin_starts_the_plants_tracker_on_the_car_and_stops_it() -> None:
    async with mavsdk_on_plant(load_scenario(SCENARIO), speedup=2.0, start_airborne=True) as (plant, system):
        camera = CameraAsync(system)
        async for cameras in camera.subscribe_camera_list():
            if any(c.component_id == CAMERA for c in cameras.cameras):
                break
        with pytest.raises(CameraError):
            await camera.track_point(CAMERA, 0.9, 0.2, 0.05)  # nothing there: FAILED
        await camera.track_point(CAMERA, 0.5, 0.5, 0.1)
        await plant.wait_until(lambda p: p.detections_sent >= 5, 30.0)
        await camera.track_stop(CAMERA)
    tracker = plant.camera.tracker
    assert tracker is not None
    assert [e.what for e in tracker.history] == ["refused", "point", "stopped"]
