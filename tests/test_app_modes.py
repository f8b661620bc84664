"""The mode machine against the plant over sockets: occlusion, link loss, pilot takeover,
shutdown by signal, and the SITL bring-up (--arm --takeoff)."""

from __future__ import annotations

import asyncio
import math
import signal
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from mavlink_peer import free_udp_port

from companion.app import Bringup
from companion.config import Config, load_config
from companion.evaluation.bounds import PAPER_CONFIG
from companion.evaluation.flight import Flight, fly
from companion.telemetry import CSV_NAME, read_csv
from companion.tracking.modes import Mode
from sim_bridge import Plant, PlantConfig
from sim_bridge.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCEN = Path(__file__).parent / "scenarios"
PX4_HOLD = "AUTO.LOITER"
HOLD_MODES = {"px4": PX4_HOLD, "ardupilot": "BRAKE"}


def config(**tracker: float | bool | str) -> Config:
    cfg = load_config(PAPER_CONFIG)
    return replace(cfg, tracker=replace(cfg.tracker, **tracker))


def in_order(transitions: list[tuple[str, str]], wanted: list[tuple[str, str]]) -> bool:
    it = iter(transitions)
    return all(w in it for w in wanted)


async def test_occlusion_coasts_then_holds_then_tracks_again(tmp_path: Path) -> None:
    cfg = config(detection_timeout_s=0.3, coast_s=1.5, search_s=0.0)  # HOLD itself, not SEARCH first
    occlusion = Flight(load_scenario(SCEN / "occlusion.toml"), cfg, "px4", lockstep=True, log_dir=tmp_path)
    flight = await fly(occlusion)
    tr = flight.app.tracker
    assert in_order(tr.transitions, [("TRACK", "COAST"), ("COAST", "HOLD"), ("HOLD", "TRACK")])
    assert tr.mode == Mode.TRACK
    rows = read_csv(tmp_path / CSV_NAME)
    hidden = [i for i, t in enumerate(rows["t_s"]) if 10.0 <= t < 14.0]  # type: ignore[operator]
    modes = [rows["mode"][i] for i in hidden]
    assert modes[0] == "TRACK" and "COAST" in modes and modes[-1] == "HOLD"
    last_hold = max(i for i in hidden if rows["mode"][i] == "HOLD")
    # HOLD: zero horizontal velocity (reached under the acceleration limit), yaw kept.
    assert math.hypot(rows["vx"][last_hold], rows["vy"][last_hold]) == 0.0  # type: ignore[arg-type]
    assert rows["yaw_rate"][last_hold] == 0.0
    coast = [i for i in hidden if rows["mode"][i] == "COAST"]
    # COAST follows the prediction: still moving with the target.
    assert math.hypot(rows["vx"][coast[0]], rows["vy"][coast[0]]) > 3.0  # type: ignore[arg-type]
    assert flight.report["distance_m"]["max"] < 40.0  # it caught up again


async def test_link_drop_goes_link_lost_and_never_re_engages() -> None:
    cfg = config(link_timeout_s=0.5)
    marks: dict[str, float] = {}

    async def after_the_link_returns(plant: Plant, app: object) -> None:
        await plant.wait_until(lambda p: p.truth.t_s >= 24.0, timeout_s=60.0)  # link back at 23 s
        marks["setpoints"] = plant.setpoints_received
        marks["commands"] = plant.counters["in_COMMAND_LONG"]
        marks["heartbeat_seen_s"] = app.tracker.modes.last_heartbeat_s  # type: ignore[attr-defined]

    flight = await fly(Flight(load_scenario(SCEN / "link-drop.toml"), cfg, "px4", speedup=5.0),
                       plant_hook=after_the_link_returns)  # fmt: skip
    tr = flight.app.tracker
    assert tr.mode == Mode.LINK_LOST
    assert tr.transitions[-1][1] == "LINK_LOST"
    assert flight.plant.counters["dropped_link_down"] > 0
    # The link did come back (heartbeats again), yet no setpoint and no mode request followed.
    heard_s = tr.modes.last_heartbeat_s
    assert heard_s is not None and heard_s > marks["heartbeat_seen_s"]
    assert flight.plant.setpoints_received == marks["setpoints"]
    assert flight.plant.counters["in_COMMAND_LONG"] == marks["commands"]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_pilot_takeover_goes_pilot_and_sends_no_further_setpoints(autopilot: str) -> None:
    marks: dict[str, int] = {}

    async def when_pilot(plant: Plant, app: object) -> None:
        await plant.wait_until(lambda p: app.tracker.mode == Mode.PILOT, timeout_s=60.0)  # type: ignore[attr-defined]
        marks["setpoints"] = plant.setpoints_received
        marks["commands"] = plant.counters["in_COMMAND_LONG"]

    flight = await fly(Flight(load_scenario(SCEN / "pilot-takeover.toml"), config(), autopilot, speedup=5.0),
                       plant_hook=when_pilot)  # fmt: skip
    tr = flight.app.tracker
    assert tr.mode == Mode.PILOT and not tr.engaged
    assert flight.plant.autopilot.mode == flight.plant.autopilot.pilot_mode
    # At most the datagrams already in the socket when the heartbeat told us; then silence.
    assert flight.plant.setpoints_received - marks["setpoints"] <= 2
    assert flight.plant.counters["in_COMMAND_LONG"] == marks["commands"]  # no retake


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_sigterm_switches_to_hold_and_exits_0(autopilot: str) -> None:
    port = free_udp_port()
    plant = Plant(
        load_scenario(SCEN / "long-straight.toml"),
        PlantConfig(
            autopilot=autopilot,
            listen="udp:127.0.0.1:0",
            out=(f"127.0.0.1:{port}",),
            speedup=5.0,
            start_airborne=True,
        ),
    )
    await plant.start()
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.commands.cli", "run", "--connect", f"udpin://127.0.0.1:{port}",
        "--engage", "--config", str(PAPER_CONFIG), "--no-record",
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert proc.stderr is not None
    lines: list[str] = []
    listening = asyncio.Event()

    async def read_log(stream: asyncio.StreamReader) -> None:
        # Drained to the end (a full pipe would block the app); the plant starts once the app
        # listens, so that its start-up time (imports: seconds on a loaded machine) is not
        # flown at 5x while the car drives out of reach.
        while line := (await stream.readline()).decode():
            lines.append(line)
            if "waiting for the autopilot" in line:
                listening.set()

    reader = asyncio.get_running_loop().create_task(read_log(proc.stderr))
    run: asyncio.Task[object] | None = None
    try:
        await asyncio.wait_for(listening.wait(), 60.0)
        run = asyncio.get_running_loop().create_task(plant.run_until_done())
        offboard = "OFFBOARD" if autopilot == "px4" else "GUIDED"
        await plant.wait_until(lambda p: p.autopilot.mode == offboard, timeout_s=60.0)
        await plant.wait_until(lambda p: p.setpoints_received > 100, timeout_s=30.0)
        proc.send_signal(signal.SIGTERM)
        rc = await asyncio.wait_for(proc.wait(), 20.0)
        await asyncio.wait_for(reader, 5.0)
        err = "".join(lines)
        assert rc == 0, err
        assert plant.autopilot.mode == HOLD_MODES[autopilot]
        assert plant.autopilot.mode_history[-2:] == [offboard, HOLD_MODES[autopilot]]
        assert "Traceback" not in err and "shutting down" in err
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        reader.cancel()
        if run is not None:
            run.cancel()
        await plant.stop()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_arm_and_takeoff_bring_up_then_tracking(autopilot: str) -> None:
    """From the ground: wait until armable, (ArduPilot: GUIDED confirmed), arm, take off,
    then engage and track."""
    marks: dict[str, bool] = {}

    async def watch(plant: Plant, app: object) -> None:
        await plant.wait_until(lambda p: p.autopilot.armed, timeout_s=60.0)
        marks["armed"] = True

    cfg = config()
    scenario = load_scenario(SCEN / "bring-up.toml")
    flight = await fly(Flight(scenario, cfg, autopilot, speedup=5.0, start_airborne=False, engage=False,
                              bringup=Bringup(10.0, readiness_wait_s=1.0)), plant_hook=watch)  # fmt: skip
    tr = flight.app.tracker
    assert marks.get("armed")
    assert tr.engaged and tr.mode == Mode.TRACK
    offboard = "OFFBOARD" if autopilot == "px4" else "GUIDED"
    assert offboard in flight.plant.autopilot.mode_history
    assert flight.report["offboard_fraction"] > 0.5
