"""Image detections on the terrain the autopilot reports (issue 21), over MAVLink against the
plant: a TERRAIN_REPORT from the autopilot's address moves where the app places the car."""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import pytest
from flights import at_plant_time, autopilot_codec, fly_relayed, paper_config, short_turn

from companion.app import App
from companion.evaluation.flight import Flight, fly
from sim_bridge import Plant
from sim_bridge.faults import FaultRelay

REPORT_FROM_S = 12.0  # the straight before the turn (20 s): the car where the camera sees it
CLAIMED_TERRAIN_UP_M = 4.0  # the report puts the ground this far above home (the car is at home height)
SAMPLE_PERIOD_S = 0.5


def range_ratio(plant: Plant, app: App) -> float:
    """The app's estimated horizontal range to the car over the true one."""
    rec = app.tracker.report.last_record
    assert rec is not None and math.isfinite(rec.target_north)
    v, car = plant.vehicle.state, plant.target.state
    est = math.hypot(rec.target_north - v.north, rec.target_east - v.east)
    return est / math.hypot(car.north - v.north, car.east - v.east)


async def test_a_terrain_report_moves_the_image_detections_onto_that_ground(
    caplog: pytest.LogCaptureFixture,
) -> None:
    ratios: dict[str, list[float]] = {"before": [], "after": []}

    async def hook(plant: Plant, app: App, relay: FaultRelay) -> Any:
        codec = autopilot_codec()
        t_s = 8.0
        while True:
            await at_plant_time(plant, t_s)
            if t_s >= REPORT_FROM_S:
                height_m = -plant.vehicle.state.down - CLAIMED_TERRAIN_UP_M
                relay.inject(codec.terrain_report_encode(473977420, 85455940, 100, 500.0, height_m, 0, 10)
                             .pack(codec))  # fmt: skip
            if t_s < REPORT_FROM_S:
                ratios["before"].append(range_ratio(plant, app))
            elif t_s >= REPORT_FROM_S + 3.0:  # the track moved over to the new ground
                ratios["after"].append(range_ratio(plant, app))
            t_s += SAMPLE_PERIOD_S

    caplog.set_level(logging.INFO, logger="companion")
    flight = await fly_relayed(short_turn(duration_s=20.0), paper_config(), hook)
    assert flight.rc == 0
    before = sum(ratios["before"]) / len(ratios["before"])
    after = sum(ratios["after"]) / len(ratios["after"])
    # From 10 m up, ground 4 m higher than it is: each ray is cut at 6/10 of its true range.
    assert before == pytest.approx(1.0, abs=0.05), ratios
    assert after == pytest.approx(0.6, abs=0.05), ratios
    counters = flight.app.backend.counters()
    assert not counters.get("decode_invalid_terrain_report") and not counters.get("decode_terrain_unknown")
    said = [r.getMessage() for r in caplog.records if "on the terrain TERRAIN_REPORT gives" in r.getMessage()]
    assert len(said) == 1, said


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
async def test_the_app_asks_ardupilot_for_terrain_reports_and_flies_on_them(
    autopilot: str, caplog: pytest.LogCaptureFixture
) -> None:
    """ArduPilot streams TERRAIN_REPORT to a companion port only when asked: the app asks at the
    first state, the plant's ArduPilot streams it at 1 Hz, and the detections stay on the true
    ground (the plant's flat ground at home height). PX4 has no terrain report: not asked."""
    ratios: list[float] = []
    streamed: dict[str, int] = {}

    async def hook(plant: Plant, app: App, relay: FaultRelay) -> Any:
        t_s = 10.0
        while True:
            await at_plant_time(plant, t_s)
            streamed["steps"] = plant._stream_steps.get("TERRAIN_REPORT", 0)
            ratios.append(range_ratio(plant, app))
            t_s += SAMPLE_PERIOD_S

    caplog.set_level(logging.INFO, logger="companion")
    flight = await fly_relayed(short_turn(duration_s=16.0), paper_config(), hook, autopilot=autopilot)
    assert flight.rc == 0
    terrain = flight.app.tracker.intake.terrain
    said = [r.getMessage() for r in caplog.records if "on the terrain TERRAIN_REPORT gives" in r.getMessage()]
    if autopilot == "ardupilot":
        assert streamed["steps"] == 50, streamed  # 1 Hz of the 50 Hz state
        assert terrain is not None and terrain.t_s > 14.0  # still reported near the end
        assert terrain.down_m == pytest.approx(0.0, abs=1e-3)  # home's height: the true ground
        assert len(said) == 1, said
    else:
        assert streamed["steps"] == 0 and terrain is None and not said
    assert sum(ratios) / len(ratios) == pytest.approx(1.0, abs=0.05), ratios


async def test_the_mavsdk_backend_asks_for_terrain_reports_too(tmp_path: Path) -> None:
    # MAVSDK stamps setpoints with its own clock: a speed-up the autopilot's timeout keeps
    # on a loaded machine (as tests/test_app_camera_limits.py's MAVSDK flight).
    flight = Flight(short_turn(duration_s=6.0), paper_config(), "ardupilot", speedup=2.0, backend="mavsdk",
                    log_dir=tmp_path)  # fmt: skip
    result = await fly(flight)
    assert result.app.backend.name == "mavsdk"
    assert result.plant._stream_steps["TERRAIN_REPORT"] == 50
    assert result.app.tracker.intake.terrain is not None
