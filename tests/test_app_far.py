"""Issue 18 item 1 over MAVLink: the app engaged far from the car, on the plant over UDP.

- From d = 100 m on each flavour, the nose turned away, the car driving off across the line of
  sight at 6 m/s and swerving later, a FOLLOW_TARGET beacon (the real fly-away's was a geo
  beacon 25 m off): the paper's law and the predictive law (the one that flew away).
- `--arm --takeoff --engage` from the ground, every law, both flavours: the car 40 m off drives
  away at once while the vehicle arms and climbs (the plant's repro of the real flight engaged
  at 93 m this way), the gimbal found and the autopilot's limits read on the way.

Both are judged on the plant's ground-truth trace by tests/far_starts.Judge, the same rule as
the models' property test, its clock and its start (tests/far_starts.Start) taken at the app's
first engaged step (controller.csv).
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path

import pytest
from far_starts import AUTOPILOTS, LAWS, Judge, Rule, Start, band, law_config

from companion.app import Bringup
from companion.config import Config
from companion.control.autopilot_limits import LIMIT_PARAMS
from companion.evaluation.flight import TRACE_NAME, Flight, FlightResult, fly
from companion.telemetry import CSV_NAME, read_csv
from sim_bridge.scenario import Scenario, load_scenario

SCEN = Path(__file__).parent / "scenarios"
TAKEOFF_M = 10.0
# The bring-up waits on the autopilot's answers, not on setpoints: lockstep (which steps on each
# setpoint) cannot carry it, so these flights run on the plant's clock at this speed-up.
BRINGUP_SPEEDUP = 5.0


def engaged_at_s(log_dir: Path) -> float:
    """The vehicle time of the app's first engaged step (its controller.csv)."""
    csv_log = read_csv(log_dir / CSV_NAME)
    t = [t for t, e in zip(csv_log["t_s"], csv_log["engaged"], strict=True) if e]
    assert t, "the app never engaged"
    return float(t[0])


def start_at(autopilot: str, row: dict[str, str]) -> Start:
    """The Rule's start: the plant's truth at one trace row, the vehicle at the origin."""
    f = {k: float(v) for k, v in row.items() if k != "mode"}
    dn, de = f["target_north"] - f["north"], f["target_east"] - f["east"]
    return Start(autopilot, math.hypot(dn, de), math.atan2(de, dn), f["yaw"], f["target_speed"],
                 f["target_heading"], math.hypot(f["vn"], f["ve"]), math.atan2(f["ve"], f["vn"]))  # fmt: skip


def judged(log_dir: Path, autopilot: str, law_name: str, cfg: Config) -> Judge:
    """The plant's trace from the app's engagement on through the rule, t counted from there."""
    t0 = engaged_at_s(log_dir)
    edges = band(law_name, cfg)
    judge: Judge | None = None
    with (log_dir / TRACE_NAME).open(newline="") as f:
        for row in csv.DictReader(f):
            t = float(row["t_s"])
            if t < t0:
                continue
            judge = judge or Judge(Rule.of(start_at(autopilot, row), cfg, edges), edges)
            dn = float(row["target_north"]) - float(row["north"])
            de = float(row["target_east"]) - float(row["east"])
            d = math.hypot(dn, de)
            toward = (float(row["vn"]) * dn + float(row["ve"]) * de) / max(d, 1e-9)
            if judge.add(t - t0, d, toward):
                break
    assert judge is not None, "no trace after the app engaged"
    return judge


def config(autopilot: str, law_name: str) -> Config:
    cfg = law_config(autopilot)
    return replace(cfg, law_name=law_name)


async def fly_and_judge(
    tmp_path: Path, autopilot: str, law_name: str, scenario: Scenario, cfg: Config | None = None, **kw: object
) -> FlightResult:
    cfg = cfg or config(autopilot, law_name)
    result = await fly(Flight(scenario, cfg, autopilot, log_dir=tmp_path, **kw))  # type: ignore[arg-type]
    judge = judged(tmp_path, autopilot, law_name, cfg)
    assert judge.settled and not judge.approach, f"{law_name} on {autopilot}: {judge.verdict()}"
    return result


@pytest.mark.parametrize("law_name", ["paper", "predictive"])
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
async def test_engaged_100_m_off_the_app_closes_into_the_band(
    tmp_path: Path, autopilot: str, law_name: str
) -> None:
    await fly_and_judge(tmp_path, autopilot, law_name, load_scenario(SCEN / "far-100m.toml"), lockstep=True)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
async def test_engaged_100_m_off_with_the_follow_angle_held_the_app_still_closes_into_the_band(
    tmp_path: Path, autopilot: str
) -> None:
    """The follow angle (90 deg, gain 0.5) waits for the band: far off, d times the car's turn
    rate would swamp the approach."""
    cfg = config(autopilot, "predictive")
    cfg = replace(cfg, follow=replace(cfg.follow, angle=math.pi / 2, gain=0.5))
    scenario = load_scenario(SCEN / "far-100m.toml")
    await fly_and_judge(tmp_path, autopilot, "predictive", scenario, cfg, lockstep=True)


@pytest.mark.parametrize("law_name", LAWS)
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
async def test_arm_takeoff_engage_from_the_ground_closes_on_a_car_driving_off(
    tmp_path: Path, autopilot: str, law_name: str
) -> None:
    result = await fly_and_judge(tmp_path, autopilot, law_name, load_scenario(SCEN / "far-ground.toml"),
                                 speedup=BRINGUP_SPEEDUP, start_airborne=False,
                                 bringup=Bringup(TAKEOFF_M, readiness_wait_s=1.0))  # fmt: skip
    # The default configuration's discovery on this path too: the plant's gimbal taken, the
    # flavour's limit parameters read (the bring-up sends no setpoints, but the app listens).
    tracker = result.app.tracker
    assert tracker.gimbal.moves and tracker.gimbal.manager is not None
    assert set(tracker.limit_reading.values) == set(LIMIT_PARAMS[autopilot])
