"""Issue 18 item 1 over MAVLink: the app engaged far from the car, on the plant over UDP.

- From d = 100 m on each flavour, the nose turned away, the car driving off across the line of
  sight at 6 m/s and swerving later, a FOLLOW_TARGET beacon (the real fly-away's was a geo
  beacon 25 m off): the paper's law and the predictive law (the one that flew away).
- `--arm --takeoff --engage` from the ground, every law, both flavours: the car 40 m off drives
  away at once while the vehicle arms and climbs (the plant's repro of the real flight engaged
  at 93 m this way), the gimbal found and the autopilot's limits read on the way.

Both are judged on the plant's ground truth, step by step, by tests/far_starts.Judge, the same
rule as the models' property test, its clock and its start (tests/far_starts.Start) taken at the
first step the app is engaged on; the flight ends at the verdict.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from far_starts import AUTOPILOTS, LAWS, Judge, Rule, Start, band, law_config

from companion.app import App, Bringup
from companion.config import Config
from companion.control.autopilot_limits import LIMIT_PARAMS
from companion.evaluation.flight import Flight, FlightResult, fly
from sim_bridge import Plant
from sim_bridge.report import Sample
from sim_bridge.scenario import Scenario, load_scenario

SCEN = Path(__file__).parent / "scenarios"
TAKEOFF_M = 10.0
# The bring-up waits on the autopilot's answers, not on setpoints: lockstep (which steps on each
# setpoint) cannot carry it, so these flights run on the plant's clock at this speed-up.
BRINGUP_SPEEDUP = 5.0
VERDICT_WAIT_S = 600.0  # wall s: a guard; the scenario's end comes first


def start_of(autopilot: str, s: Sample) -> Start:
    """The Rule's start: the plant's truth at one step, the vehicle at the origin."""
    v, car = s.vehicle, s.target
    dn, de = car.north - v.north, car.east - v.east
    return Start(autopilot, math.hypot(dn, de), math.atan2(de, dn), v.yaw, car.speed, car.heading,
                 math.hypot(v.vn, v.ve), math.atan2(v.ve, v.vn))  # fmt: skip


class LiveJudge:
    """The Rule applied to the plant's truth as it steps, t counted from the first step on
    which the app is engaged; the flight is ended once the Judge has its verdict (flying on
    would not change it: it is final)."""

    def __init__(self, autopilot: str, law_name: str, cfg: Config) -> None:
        self.autopilot, self.cfg, self.edges = autopilot, cfg, band(law_name, cfg)
        self.judge: Judge | None = None
        self.t0_s = math.nan
        self._last_t_s = -math.inf

    def done(self, plant: Plant, app: App) -> bool:
        """Plant.wait_until's predicate (after every step and every input): the verdict is in."""
        s = plant.truth
        if s.t_s <= self._last_t_s:
            return False
        self._last_t_s = s.t_s
        if self.judge is None:
            if not app.tracker.engaged:
                return False
            self.t0_s = s.t_s
            self.judge = Judge(Rule.of(start_of(self.autopilot, s), self.cfg, self.edges), self.edges)
        dn, de = s.target.north - s.vehicle.north, s.target.east - s.vehicle.east
        d = math.hypot(dn, de)
        toward = (s.vehicle.vn * dn + s.vehicle.ve * de) / max(d, 1e-9)
        return self.judge.add(s.t_s - self.t0_s, d, toward)

    async def until_judged(self, plant: Plant, app: App) -> None:
        """The flight's plant hook: stop the app (and so the flight) at the verdict."""
        await plant.wait_until(lambda p: self.done(p, app), VERDICT_WAIT_S)
        app.stop.set()


def config(autopilot: str, law_name: str) -> Config:
    cfg = law_config(autopilot)
    return replace(cfg, law_name=law_name)


async def fly_and_judge(
    tmp_path: Path, autopilot: str, law_name: str, scenario: Scenario, cfg: Config | None = None, **kw: object
) -> FlightResult:
    cfg = cfg or config(autopilot, law_name)
    live = LiveJudge(autopilot, law_name, cfg)
    flight = Flight(scenario, cfg, autopilot, log_dir=tmp_path, **kw)  # type: ignore[arg-type]
    result = await fly(flight, live.until_judged)
    judge = live.judge
    assert judge is not None, f"{law_name} on {autopilot}: the app never engaged"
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
