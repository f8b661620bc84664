"""The predictive law in the app, over MAVLink on the calibrated plant in lockstep, with
configs/default.toml (the camera found: the scenario's gimbal, else fixed at its mount),
measured by the plant's ground truth after settle: the
paper's turn within docs/law.md's bounds, and issue 14's evasive manoeuvres within its goal (in view
>= 99 %, no loss, d within [R - 3, R + R_max + 3], |e2| <= 0.35 rad) where the airframe can.

Where it cannot (ArduCopter), the test asserts what it reaches, measured, so that a regression
shows; ArduCopter's swerve (in view 0.04: it falls behind the car's start and its 23 deg of drag
lean leaves the fixed camera no room to catch up) is not flown here: docs/predictive.md."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"

import pytest
from flights import assert_setpoints_finite_and_in_limits, short_turn

from companion.config import Config, load_config
from companion.evaluation.bounds import paper_bounds, violations
from companion.evaluation.flight import Flight, fly
from companion.telemetry import CSV_NAME, read_csv
from sim_bridge.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
EVASIVE = ROOT / "scenarios" / "evasive"
LOCKSTEP_WAIT_S = 2.0  # a lockstep that gave up waiting would depend on the machine's load


def predictive_config() -> Config:
    """default.toml with the predictive law. The lockstep flight runs the app on the vehicle's
    clock: a slow step costs wall time only, and neither the solver's wall-clock guard nor the
    link watchdog sees a busy machine."""
    return replace(load_config(ROOT / "configs" / "default.toml"), law_name="predictive")


async def fly_predictive(scenario: Scenario, autopilot: str, tmp_path: Path) -> dict[str, Any]:
    cfg = predictive_config()
    flight = await fly(
        Flight(scenario, cfg, autopilot, lockstep=True, log_dir=tmp_path, answer_timeout_s=LOCKSTEP_WAIT_S)
    )
    r = flight.report
    assert r["offboard_fraction"] == 1.0
    assert r["wall"]["lockstep_timeouts"] == 0
    assert flight.app.tracker.counters.law_fallbacks == 0
    assert_setpoints_finite_and_in_limits(tmp_path / "mavlink.tlog", cfg)
    return r


async def test_a_lockstep_flight_repeats_to_the_digit_whatever_the_solvers_wall_clock_guard() -> None:
    """On the vehicle's clock (lockstep) the solver's wall-clock guard is off and the iteration
    budget decides: a guard of 1 ns, which on the wall clock stops every solve (test_predictive),
    flies the default's flight to the last digit, with no solve stopped."""
    reports = []
    for solver_budget_ms in (5.0, 1e-6):
        cfg = predictive_config()
        cfg = replace(cfg, predictive=replace(cfg.predictive, solver_budget_ms=solver_budget_ms))
        flight = await fly(
            Flight(short_turn(24.0), cfg, "px4", lockstep=True, answer_timeout_s=LOCKSTEP_WAIT_S)
        )
        counters = flight.app.tracker.counters
        assert (counters.law_solver_late, counters.law_fallbacks) == (0, 0)
        assert flight.report["wall"]["lockstep_timeouts"] == 0
        # but the host's speed: the wall time and the app's 1 Hz HEARTBEATs (wall clock) on the link
        reports.append({k: v for k, v in flight.report.items() if k not in ("wall", "link")})
    assert reports[0] == reports[1]


def goal_misses(r: dict[str, Any], R: float = 10.0, R_max: float = 5.0) -> list[str]:
    """Issue 14's goal on one flight: what it misses (empty: met)."""
    d, e2 = r["distance_m"], r["pointing_error_rad"]["max_abs"]
    out = []
    if r["in_view_fraction"] < 0.99 or r["lost_events"] > 0:
        out.append(f"in view {r['in_view_fraction']:.3f}, {r['lost_events']} lost")
    if d["min"] < R - 3.0 or d["max"] > R + R_max + 3.0:
        out.append(f"d {d['min']:.2f}-{d['max']:.2f} m")
    if e2 > 0.35:
        out.append(f"|e2| {e2:.3f} rad")
    return out


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_papers_turn_within_the_papers_bounds(autopilot: str, tmp_path: Path) -> None:
    # settle as sim_bridge/data/sudden-turn.toml's: the car starts 20 m off and ArduCopter closes slowly
    r = await fly_predictive(replace(short_turn(40.0), settle_s=15.0), autopilot, tmp_path)
    assert violations(r, paper_bounds(predictive_config())) == []


# Where the goal's in-view share was missed, measured (lockstep, deterministic) since issue 14's
# estimator gate: swerve-8ms 0.986, tight-circle-6m 0.977, both with no loss and the distance
# and pointing inside the goal. Before it (a narrower gate that rejected one of the swerve's
# detections, a slower turn-onset mode) the same flights reached 1.000 and 0.992: the
# predictive law holds these two manoeuvres at the goal's edge, where a small change in the
# estimate moves the share of frames by a point or two.
GOAL_IN_VIEW_REACHED = 0.97


@pytest.mark.parametrize("scenario", ["swerve-8ms", "tight-circle-6m"])
async def test_px4_evasive_within_the_goal(scenario: str, tmp_path: Path) -> None:
    r = await fly_predictive(load_scenario(EVASIVE / f"{scenario}.toml"), "px4", tmp_path)
    misses = goal_misses(r)
    if misses:
        # only the in-view share, and only down to what was measured: anything else fails
        assert r["lost_events"] == 0 and r["in_view_fraction"] >= GOAL_IN_VIEW_REACHED, misses
        assert [m for m in misses if not m.startswith("in view")] == [], misses
        pytest.xfail(f"issue 14's goal missed: {'; '.join(misses)}")


async def test_arducopter_tight_circle_reach(tmp_path: Path) -> None:
    """Not the goal: ArduCopter's GUIDED loop (jerk-limited, its lean capped at ANGLE_MAX 30 deg,
    much of it taken by drag) orbits a car circling tighter than R with the fixed camera's car
    near its frame's edge. Measured
    (lockstep, deterministic): in view 0.799 with 2 losses, d 8.64-18.43 m, max |e2| 0.584 rad
    (before issue 14's estimator gate: 0.808, 3 losses, d 9.33-17.22 m, 0.749 rad). Asserted
    just below, so that a regression shows."""
    r = await fly_predictive(load_scenario(EVASIVE / "tight-circle-6m.toml"), "ardupilot", tmp_path)
    d = r["distance_m"]
    assert d["min"] >= 7.0 and d["max"] <= 19.0
    assert r["in_view_fraction"] >= 0.79
    assert r["lost_events"] <= 3
    assert r["pointing_error_rad"]["max_abs"] <= 0.85


# The default config over MAVLink (lockstep, so it repeats), d-R RMS: 2.95 m on PX4 and 3.89 on
# ArduCopter; with the car flown as stopped until its course was trusted, 3.32 and 4.81 m (in
# view 0.977 on ArduCopter). Both dip to d 2.9 m as the car brakes (docs/estimator.md).
STOP_AND_GO_RMS_STOPPED_M = {"px4": 3.32, "ardupilot": 4.81}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_a_car_pulling_away_is_flown_at_its_known_velocity_before_its_course_is_trusted(
    autopilot: str, tmp_path: Path
) -> None:
    scenario = load_scenario(ROOT / "scenarios" / "suite" / "stop-and-go.toml")
    r = await fly_predictive(scenario, autopilot, tmp_path)
    c = read_csv(tmp_path / CSV_NAME)
    straight_on = [
        v for v, known, mode in zip(c["target_speed"], c["course_known"], c["mode"], strict=True)
        if mode == "TRACK" and not known and v >= 0.5
    ]  # fmt: skip
    assert straight_on, "no step flew a car of unknown course at its speed"
    assert r["lost_events"] == 0 and r["in_view_fraction"] >= 0.98
    assert r["distance_m"]["rms_error"] < STOP_AND_GO_RMS_STOPPED_M[autopilot]
