"""MAVSDK's camera plugin (mavsdk 4.x, an independent MAVLink peer) finds the plant's tracking
camera (scenario [camera] tracker = "commanded") and starts and stops its tracker."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from mavlink_peer import free_udp_port
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.camera import CameraAsync
from mavsdk.plugins.camera import CameraError

from sim_bridge import Plant, PlantConfig, load_scenario

SCENARIO = Path(__file__).parent / "scenarios" / "camera-tracker.toml"
CAMERA = 100


async def test_mavsdks_camera_plugin_starts_the_plants_tracker_on_the_car_and_stops_it() -> None:
    port = free_udp_port()
    cfg = PlantConfig(listen="udp:127.0.0.1:0", out=(f"127.0.0.1:{port}",), speedup=2.0, start_airborne=True)
    plant = Plant(load_scenario(SCENARIO), cfg)
    await plant.start()
    run = asyncio.create_task(plant.run_until_done())
    try:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as ms:
            await ms.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await ms.first_autopilot(10.0)
            assert system is not None
            camera = CameraAsync(system)
            async for cameras in camera.subscribe_camera_list():
                if any(c.component_id == CAMERA for c in cameras.cameras):
                    break
            with pytest.raises(CameraError):
                await camera.track_point(CAMERA, 0.9, 0.2, 0.05)  # nothing there: FAILED
            await camera.track_point(CAMERA, 0.5, 0.5, 0.1)
            await plant.wait_until(lambda p: p.detections_sent >= 5, 30.0)
            await camera.track_stop(CAMERA)
    finally:
        run.cancel()
        await plant.stop()
    tracker = plant.camera.tracker
    assert tracker is not None
    assert [e.what for e in tracker.history] == ["refused", "point", "stopped"]
