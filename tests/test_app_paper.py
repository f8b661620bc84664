"""The paper's claims (docs/law.md, section 4), measured by the plant's ground truth, with the app
flying the plant over real MAVLink sockets: both autopilot flavours, all three detection
sources, both backends."""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path

os.environ["MAVLINK20"] = "1"

import pytest
from flights import assert_setpoints_finite_and_in_limits, expect_paper_bounds, paper_config
from pymavlink import mavutil

from companion.evaluation.bounds import D_SLACK_M, paper_bounds
from companion.evaluation.flight import Flight, fly
from sim_bridge.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
SUDDEN_TURN = ROOT / "sim_bridge" / "data" / "sudden-turn.toml"
TEST_SCENARIOS = Path(__file__).parent / "scenarios"


def assert_lockstep_contract(tlog: Path) -> None:
    """Every setpoint carries the time_boot_ms of a LOCAL_POSITION_NED we received, and every
    state from the first setpoint on is answered by one with its stamp."""
    conn = mavutil.mavlink_connection(str(tlog))
    states: list[int] = []
    stamps: set[int] = set()
    while (m := conn.recv_match(type=["LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"])) is not None:
        if m.get_type() == "LOCAL_POSITION_NED":
            states.append(m.time_boot_ms)
        else:
            assert m.time_boot_ms in states
            stamps.add(m.time_boot_ms)
    answered_from = min(stamps)
    due = [t for t in states if t >= answered_from]
    assert set(due) <= stamps


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_sudden_turn_keeps_d_in_R_to_R_plus_Rmax_and_e2_within_theta_max(
    autopilot: str, tmp_path: Path
) -> None:
    cfg = paper_config()
    flight = await fly(Flight(load_scenario(SUDDEN_TURN), cfg, autopilot, lockstep=True,
                              log_dir=tmp_path))  # fmt: skip
    r = flight.report
    e3 = r["alignment_error_rad"]["max_abs"]  # < pi/2: behind the target (Property 1)
    assert r["offboard_fraction"] == 1.0
    # The stream starts before OFFBOARD/GUIDED (PX4 needs it; ArduPilot ignores it until
    # GUIDED, which the plant counts as "mode"); nothing is ever refused for what it says.
    assert set(r["refused_setpoints"]) <= {"mode"}
    assert flight.app.tracker.mode.value == "TRACK"
    # For the GCS: d, e1, e2 as NAMED_VALUE_FLOAT, transitions as STATUSTEXT; the streams asked for.
    counters = flight.plant.counters
    assert counters["in_NAMED_VALUE_FLOAT"] > 3 * 5 * 50  # 3 values at 5 Hz for most of 60 s
    assert counters["in_STATUSTEXT"] >= len(flight.app.tracker.transitions)
    assert counters["in_COMMAND_LONG"] >= 7  # SET_MESSAGE_INTERVAL for each stream, DO_SET_MODE
    assert_setpoints_finite_and_in_limits(tmp_path / "mavlink.tlog", cfg)
    assert_lockstep_contract(tmp_path / "mavlink.tlog")
    # Every state answered: 50 Hz on PX4's 16/24 ms stamps too (the old rate rule gave 27 Hz).
    assert r["setpoint_rate_hz"] > 48.0
    broken = (f"|e3| max {e3:.3f} rad >= pi/2",) if e3 >= math.pi / 2 else ()
    expect_paper_bounds(r, paper_bounds(cfg), broken)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_straight_target_drives_e1_and_e2_to_zero(autopilot: str) -> None:
    cfg = paper_config()
    r = (await fly(Flight(load_scenario(SCENARIOS / "straight.toml"), cfg, autopilot, lockstep=True))).report
    d = r["distance_m"]
    assert d["min"] >= cfg.law.R - D_SLACK_M and d["max"] <= cfg.law.R + D_SLACK_M
    assert d["rms_error"] < 0.05
    assert r["pointing_error_rad"]["max_abs"] < 0.02
    assert r["in_view_fraction"] == 1.0


@pytest.mark.parametrize("source", ["geo", "follow_target"])
async def test_geo_and_follow_target_sources_track_the_turn(source: str) -> None:
    cfg = paper_config()
    scenario = load_scenario(TEST_SCENARIOS / f"sudden-turn-{source}.toml")
    assert scenario.camera.source == source
    flight = await fly(Flight(scenario, cfg, "px4", lockstep=True))
    assert flight.app.tracker.counters.detections > 500
    expect_paper_bounds(flight.report, paper_bounds(cfg))


async def test_mavsdk_backend_flies_the_turn_on_px4() -> None:
    cfg = paper_config()
    # MAVSDK stamps setpoints with its own clock, so no lockstep; and the run is wall-clocked,
    # so keep PX4's 1 s offboard timeout at 0.5 s of wall time on a loaded machine.
    flight = await fly(Flight(load_scenario(TEST_SCENARIOS / "turn-32s.toml"), cfg, "px4", speedup=2.0,
                              backend="mavsdk"))  # fmt: skip
    assert flight.app.backend.name == "mavsdk"
    # The MAVSDK path is wall-clocked (MAVSDK's own re-send at 20 Hz besides ours), so the
    # nose lags a little more than on the lockstep path: 0.02 rad (1.1 deg) of slack on e2.
    b = paper_bounds(cfg)
    assert flight.report["offboard_fraction"] == 1.0
    expect_paper_bounds(flight.report, replace(b, e2_max_rad=b.e2_max_rad + 0.02))
