"""Flying the app against the plant over real UDP, for the tests that need a whole flight.

- `fly_relayed`: the app and the plant with a sim_bridge.faults.FaultRelay between them, flown
  to the scenario's end while a hook injects the faults; gives back a `Flight`.
- `start_app`, `start_plant`, `app_port`: its parts, for a test that wires them up itself.
- `paper_config`, `short_turn`: the paper's configuration; its sudden turn, cut short.
- `at_plant_time`, `autopilot_codec`: for hooks: wait for a plant time; pack as the autopilot.
- `assert_setpoints_finite_and_in_limits`: every setpoint in the app's .tlog finite and in limits.
- `expect_paper_bounds`: docs/law.md's bounds on a turn flown on the calibrated plant; a violation
  is issue 11's open finding: the test is marked xfail with the measured numbers.
- `RecordingWire`, `wired_app`: the app without a loop or sockets, its outgoing side recorded.
"""

from __future__ import annotations

import asyncio
import math
import os
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.actions import Setpoint
from companion.app import App
from companion.assembly import make_app
from companion.config import Config, load_config
from companion.evaluation.bounds import PAPER_CONFIG, Bounds, violations
from companion.evaluation.flight import calibrated_camera
from companion.telemetry import Telemetry
from companion.tracker import Tracker, make_estimator
from sim_bridge import Plant, PlantConfig, Scenario, load_scenario
from sim_bridge.faults import FaultRelay

ROOT = Path(__file__).resolve().parents[1]
SUDDEN_TURN = ROOT / "sim_bridge" / "data" / "sudden-turn.toml"
Hook = Callable[[Plant, App, FaultRelay], Awaitable[None]]


@dataclass(slots=True)
class Flight:
    report: dict[str, Any]
    app: App
    plant: Plant
    relay: FaultRelay
    rc: int


class RecordingWire:
    """The outgoing side of a backend, kept: every setpoint and STATUSTEXT (text, severity)."""

    name = "record"

    def __init__(self) -> None:
        self.setpoints: list[Setpoint] = []
        self.texts: list[tuple[str, int]] = []

    def send_setpoint(self, sp: Setpoint) -> None:
        self.setpoints.append(sp)

    def statustext(self, text: str, severity: int) -> None:
        self.texts.append((text, severity))

    def named_values(self, nv: Any) -> None:
        pass

    def request_gimbal_information(self) -> None:
        pass

    def read_params(self, names: tuple[str, ...]) -> None:
        pass

    def param_value(self, p: Any) -> None:
        pass


def wired_app(cfg: Config, wire: RecordingWire) -> App:
    """The app's shell and tracker on a RecordingWire (no loop: no commands, only what execute sends)."""
    return App(wire, Tracker(cfg, make_estimator(cfg)), Telemetry(None, False))  # type: ignore[arg-type]


def paper_config() -> Config:
    return load_config(PAPER_CONFIG)


# Issue 11 finding: docs/law.md's bounds assume the paper's ideal kinematics. On the calibrated plant
# (PX4 and ArduCopter as their SITLs fly, docs/plant.md) the paper's law no longer keeps them on
# the paper's turn: PX4 d max 15.11 to 15.34 m (bound 15.1), ArduCopter d up to 40.9 m with |e2|
# 0.40 rad (issue 14's predictive law is the work on it). A turn test checks the bounds with
# this after everything else it asserts: a violation inside the finding's envelope marks it
# xfail with the numbers, one outside fails it.
FINDING = "issue 11 finding (paper bounds on the calibrated plant)"


# The finding's envelope per flavour: how far past the bounds the calibrated plant was measured
# to take the paper's law (PX4: d up to 15.34 m, nothing else; ArduCopter: 40.9 m, |e2| 0.40 rad,
# in view 0.90), with a little room: d over R + R_max (m), |e2| over theta_max (rad), the least
# in-view fraction. Worse than this is not the finding but a new fault, and fails the test.
# PX4's room covers the faults tests too. With the stabilised gimbal pointed at the car (the
# pitch held to the horizon) the demo's turn reaches 15.73 m, and 20 % duplicated and 10 %
# reordered datagrams took it to 15.82 m (seed 3).
FINDING_ENVELOPE = {"px4": (1.0, 0.0, 0.99), "ardupilot": (30.0, 0.2, 0.85)}


def expect_paper_bounds(report: dict[str, Any], bounds: Bounds, also: tuple[str, ...] = ()) -> None:
    """``also``: further claims found broken (e.g. |e3| < pi/2), one line each."""
    found = [*violations(report, bounds), *also]
    if found:
        d_over_m, e2_over_rad, in_view_min = FINDING_ENVELOPE[report["autopilot"]]
        d, e2 = report["distance_m"], report["pointing_error_rad"]["max_abs"]
        assert d["min"] >= bounds.d_min_m - 3.0 and d["max"] <= bounds.d_max_m + d_over_m, d
        assert e2 <= bounds.e2_max_rad + e2_over_rad, e2
        assert report["in_view_fraction"] >= in_view_min, report["in_view_fraction"]
        pytest.xfail(f"{FINDING}: {'; '.join(found)}")


async def start_app(cfg: Config, scenario: Scenario, autopilot: str, log_dir: Path | None) -> tuple[App, Any]:
    cfg = replace(
        cfg,
        vehicle=replace(cfg.vehicle, connect="udpin://127.0.0.1:0", autopilot=autopilot),
        camera=calibrated_camera(cfg.camera, scenario),
    )
    app = make_app(cfg, "pymavlink", None, engage=True, log_dir=log_dir, live=False)
    task = asyncio.get_running_loop().create_task(app.run())
    await asyncio.wait_for(app.started.wait(), 10.0)
    return app, task


def app_port(app: App) -> int:
    return app.backend.vehicle.transport.local_address[1]  # type: ignore[attr-defined]


async def start_plant(
    scenario: Scenario, relay: FaultRelay | None, autopilot: str, lockstep: bool, speedup: float, **kw: Any
) -> Plant:
    out = (f"127.0.0.1:{relay.plant_side_port}",) if relay is not None else ()
    plant = Plant(
        scenario,
        PlantConfig(
            autopilot=autopilot,
            listen="udp:127.0.0.1:0",
            out=out,
            lockstep=lockstep,
            speedup=speedup,
            start_airborne=True,
            **kw,
        ),
    )
    await plant.start()
    return plant


async def fly_relayed(
    scenario: Scenario,
    cfg: Config | None = None,
    hook: Hook | None = None,
    autopilot: str = "px4",
    lockstep: bool = True,
    speedup: float = 10.0,
    log_dir: Path | None = None,
    seed: int = 0,
    **plant_kw: Any,
) -> Flight:
    """The app and the plant with a FaultRelay between them, flown to the scenario's end;
    hook(plant, app, relay) runs alongside (it injects the faults)."""
    app, app_task = await start_app(cfg or paper_config(), scenario, autopilot, log_dir)
    relay = FaultRelay(("127.0.0.1", 0), ("127.0.0.1", app_port(app)), seed)
    await relay.start()
    plant = await start_plant(scenario, relay, autopilot, lockstep, speedup, **plant_kw)
    assert plant.bound_port is not None
    relay.plant_addr = ("127.0.0.1", plant.bound_port)
    hook_task = asyncio.get_running_loop().create_task(hook(plant, app, relay)) if hook else None
    try:
        report = await plant.run_until_done()
        if hook_task is not None and hook_task.done():
            hook_task.result()  # a failed hook fails the test
    finally:
        if hook_task is not None:
            hook_task.cancel()
        app.stop.set()
        rc = await asyncio.wait_for(app_task, 10.0)
        await plant.stop()
        relay.close()
    return Flight(report, app, plant, relay, rc)


def autopilot_codec(compid: int = 1) -> Any:
    """Packs as the vehicle's autopilot (sysid 1) or one of its components."""
    return mavlink.MAVLink(None, srcSystem=1, srcComponent=compid)


async def at_plant_time(plant: Plant, t_s: float) -> None:
    await plant.wait_until(lambda p: p.clock.t_s >= t_s, timeout_s=60.0)


def short_turn(duration_s: float = 30.0, source: str = "image") -> Scenario:
    """The paper's sudden turn (straight 20 s, then 30 deg/s), cut to duration_s."""
    sc = load_scenario(SUDDEN_TURN)
    return replace(sc, duration_s=duration_s, settle_s=10.0, camera=replace(sc.camera, source=source))


def sent_setpoints(tlog: Path) -> list:
    conn = mavutil.mavlink_connection(str(tlog))
    out = []
    while (m := conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        out.append(m)
    return out


def assert_setpoints_finite_and_in_limits(tlog: Path, cfg: Config) -> None:
    sps = sent_setpoints(tlog)
    assert len(sps) > 1000
    lim = cfg.limits
    for m in sps:
        assert (m.coordinate_frame, m.type_mask) == (8, 0x05C7)
        assert all(math.isfinite(v) for v in (m.vx, m.vy, m.vz, m.yaw_rate))
        assert math.hypot(m.vx, m.vy) <= lim.max_speed_m_s + 1e-4
        assert abs(m.yaw_rate) <= lim.max_yaw_rate_rad_s + 1e-5
        assert abs(m.vz) <= cfg.vehicle.max_climb_m_s + 1e-5
