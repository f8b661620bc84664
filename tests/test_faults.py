"""Faults the app survives, each flown against the plant over real UDP, most through a relay
(sim_bridge.faults.FaultRelay) that stalls, duplicates, reorders or injects on the way.
The harness, `fly_relayed`, is in flights.py.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import os
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

os.environ["MAVLINK20"] = "1"
import pymap3d
import pytest
from flights import (
    app_port,
    at_plant_time,
    autopilot_codec,
    expect_paper_bounds,
    fly_relayed,
    paper_config,
    short_turn,
    start_app,
    start_plant,
)
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.app import App
from companion.commands import cli
from companion.evaluation.bounds import paper_bounds
from sim_bridge import Plant
from sim_bridge.faults import FaultRelay

# PX4 leaves OFFBOARD after COM_OF_LOSS_T = 1 s without a setpoint; a quarter of that leaves a
# loaded test machine room and still proves the stream never paused.
MAX_SETPOINT_GAP_S = 0.25


def setpoint_gaps_s(tlog: Path) -> list[float]:
    """Wall-clock gaps between the setpoints the app sent, from its .tlog (8-byte us stamps)."""
    conn = mavutil.mavlink_connection(str(tlog))
    stamps = []
    while (m := conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        stamps.append(m._timestamp)
    return [b - a for a, b in itertools.pairwise(stamps)]


# ---- link faults -------------------------------------------------------------------------


async def test_stalled_link_1s_then_burst_keeps_the_stream_zeroes_it_and_tracks_again(tmp_path: Path) -> None:
    cfg = paper_config()

    async def stall(plant: Plant, app: App, relay: FaultRelay) -> None:
        await at_plant_time(plant, 12.0)
        relay.faults.hold = True
        await asyncio.sleep(1.0)  # the stall is wall time: the app's watchdogs are wall clock
        relay.release()

    f = await fly_relayed(short_turn(), cfg, stall, log_dir=tmp_path)
    t = f.app.tracker
    assert f.relay.counters["burst_datagrams"] > 10
    assert t.counters.watchdog_setpoints > 0.5 * cfg.tracker.setpoint_rate_hz * 0.5  # zeroed, not silent
    assert max(setpoint_gaps_s(tmp_path / "mavlink.tlog")) < MAX_SETPOINT_GAP_S
    assert ("TRACK", "LINK_LOST") not in t.transitions and t.mode.value == "TRACK"
    assert f.rc == 0
    expect_paper_bounds(f.report, paper_bounds(cfg))


async def test_link_cut_shorter_than_link_timeout_zeroes_the_stream_and_tracks_again(tmp_path: Path) -> None:
    cfg = paper_config()

    async def cut(plant: Plant, app: App, relay: FaultRelay) -> None:
        await at_plant_time(plant, 12.0)
        relay.faults.cut = True
        await asyncio.sleep(0.5 * cfg.tracker.link_timeout_s)
        relay.faults.cut = False

    f = await fly_relayed(short_turn(), cfg, cut, log_dir=tmp_path)
    t = f.app.tracker
    assert f.relay.counters["cut"] > 50
    assert t.counters.watchdog_setpoints > 0.5 * cfg.tracker.setpoint_rate_hz * 0.5
    assert "LINK_LOST" not in {b for _, b in t.transitions} and t.mode.value == "TRACK" and t.engaged
    assert f.rc == 0


async def test_link_cut_longer_than_link_timeout_stops_commanding_for_good(tmp_path: Path) -> None:
    cfg = paper_config()
    sent_at_loss: list[int] = []

    async def cut(plant: Plant, app: App, relay: FaultRelay) -> None:
        await at_plant_time(plant, 12.0)
        relay.faults.cut = True
        await asyncio.sleep(cfg.tracker.link_timeout_s + 0.5)
        assert app.tracker.mode.value == "LINK_LOST"
        sent_at_loss.append(app.tracker.counters.setpoints + app.tracker.counters.watchdog_setpoints)
        relay.faults.cut = False

    # Lockstep waits answer_timeout_s per unanswered step: short, so the silent part is quick.
    f = await fly_relayed(short_turn(), cfg, cut, log_dir=tmp_path, answer_timeout_s=0.005)
    t = f.app.tracker
    assert t.mode.value == "LINK_LOST" and not t.engaged
    # The link came back before the end: not one more setpoint, the autopilot's
    # failsafe (PX4: offboard loss -> its hold mode) flies the vehicle.
    assert t.counters.setpoints + t.counters.watchdog_setpoints == sent_at_loss[0]
    assert f.plant.autopilot.mode != "OFFBOARD"
    assert f.rc == 0


async def test_plant_restart_with_a_new_boot_time_resets_the_filter_and_waits_for_the_pilot() -> None:
    cfg = paper_config()
    cfg = replace(cfg, tracker=replace(cfg.tracker, retake_control=True))
    scenario = short_turn(20.0)
    app, app_task = await start_app(cfg, scenario, "px4", None)
    relay = FaultRelay(("127.0.0.1", 0), ("127.0.0.1", app_port(app)))
    await relay.start()
    reports = []

    async def pilot_hands_back(plant: Plant) -> None:
        """The rebooted autopilot is in its hold mode; the pilot selects OFFBOARD again."""
        await asyncio.wait_for(_until(lambda: app.tracker.mode.value == "PILOT"), 20.0)
        while plant.autopilot.mode != "OFFBOARD":
            plant.autopilot.request_mode("OFFBOARD", plant.clock.t_s)  # the RC mode switch
            k = plant.clock.step_index
            await plant.wait_until(lambda p, k=k: p.clock.step_index > k, timeout_s=5.0)

    try:
        for restart in (False, True):
            plant = await start_plant(scenario, relay, "px4", lockstep=True, speedup=10.0)
            relay.plant_addr = ("127.0.0.1", plant.bound_port or 0)
            pilot = asyncio.get_running_loop().create_task(pilot_hands_back(plant)) if restart else None
            try:
                reports.append(await plant.run_until_done())
            finally:
                await plant.stop()
            if pilot is not None:
                pilot.result()
    finally:
        app.stop.set()
        rc = await asyncio.wait_for(app_task, 10.0)
        relay.close()
    t = app.tracker
    assert rc == 0
    assert t.est.counters["initialised"] == 2  # the second vehicle's time went back: fresh filter
    # Not in OFFBOARD after its reboot: the app stops commanding until the pilot hands back.
    assert ("TRACK", "PILOT") in t.transitions and ("PILOT", "WAIT_TARGET") in t.transitions
    assert t.mode.value == "TRACK" and t.engaged
    assert reports[1]["offboard_fraction"] > 0.5


async def test_a_stale_state_with_time_boot_ms_going_back_neither_resets_nor_steers() -> None:
    cfg = paper_config()
    codec = autopilot_codec()
    resets: list[int] = []

    async def stale(plant: Plant, app: App, relay: FaultRelay) -> None:
        await at_plant_time(plant, 12.0)
        before = app.tracker.est.counters["initialised"]
        ms = plant.clock.time_boot_ms - 5000
        relay.inject(codec.local_position_ned_encode(ms, 500.0, 500.0, -10.0, 0.0, 0.0, 0.0).pack(codec))
        await at_plant_time(plant, 14.0)
        resets.append(app.tracker.est.counters["initialised"] - before)

    f = await fly_relayed(short_turn(), cfg, stale)
    assert resets == [0] and f.app.tracker.counters.stale_states == 1
    assert f.app.tracker.mode.value == "TRACK"
    expect_paper_bounds(f.report, paper_bounds(cfg))


async def test_duplicated_and_reordered_datagrams_are_flown_through_within_the_paper_bounds() -> None:
    cfg = paper_config()

    async def shuffle(plant: Plant, app: App, relay: FaultRelay) -> None:
        relay.faults.duplicate_p = 0.2
        relay.faults.reorder_p = 0.1

    # A reordered state reaches the app only after the next datagram: the lockstep wait for
    # its answer times out, kept short here.
    f = await fly_relayed(short_turn(), cfg, shuffle, seed=3, answer_timeout_s=0.01)
    assert f.relay.counters["duplicated"] > 500 and f.relay.counters["reordered"] > 200
    t = f.app.tracker
    # A duplicated state is not a second control step.
    assert t.counters.control_steps <= f.plant.clock.step_index + 1
    assert t.est.counters["out_of_order"] > 0  # duplicated detections refused by their stamp
    assert t.mode.value == "TRACK" and f.rc == 0
    expect_paper_bounds(f.report, paper_bounds(cfg))


async def test_a_1khz_detection_storm_does_not_stall_the_stream_or_the_track(tmp_path: Path) -> None:
    cfg = paper_config()
    per_frame = round(1000.0 / short_turn().camera.rate_hz)

    async def storm(plant: Plant, app: App, relay: FaultRelay) -> None:
        await at_plant_time(plant, 10.0)
        relay.faults.storm = {mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_IMAGE_STATUS: per_frame}
        await at_plant_time(plant, 25.0)
        relay.faults.storm = {}

    f = await fly_relayed(short_turn(), cfg, storm, log_dir=tmp_path)
    t = f.app.tracker
    # 15 s x 15 Hz x 66 copies were sent; the kernel drops what a loaded machine does not read
    # in time (5,808 of 14,850 arrived on a 2-core machine at load 5): the storm reached the app.
    assert t.est.counters["out_of_order"] > 20 * per_frame
    assert max(setpoint_gaps_s(tmp_path / "mavlink.tlog")) < MAX_SETPOINT_GAP_S
    assert t.mode.value == "TRACK"
    expect_paper_bounds(f.report, paper_bounds(cfg))


async def test_one_false_geo_detection_a_kilometre_away_is_too_fast_and_changes_nothing() -> None:
    cfg = paper_config()
    scenario = short_turn(source="geo")
    cam = autopilot_codec(100)

    async def false_hit(plant: Plant, app: App, relay: FaultRelay) -> None:
        await at_plant_time(plant, 15.0)
        h = scenario.home
        lat, lon, alt = pymap3d.ned2geodetic(1000.0, 0.0, 0.0, h.lat_deg, h.lon_deg, h.alt_m)
        msg = cam.camera_tracking_geo_status_encode(
            mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE, round(lat * 1e7), round(lon * 1e7), alt,
            0.5, 0.5, 0.0, 0.0, 0.0, 0.25, 1000.0, 0.0, math.nan,
        )  # fmt: skip
        relay.inject(msg.pack(cam))

    f = await fly_relayed(scenario, cfg, false_hit)
    clean = await fly_relayed(scenario, cfg)
    t = f.app.tracker
    # A geo fix has no camera range; 1 km from a live track is faster than any car (plausibility):
    # counted, never offered to the estimator.
    assert t.counters.detections_too_fast == 1
    assert t.counters.detections_out_of_range == 0
    assert t.est.counters["outlier"] == 0 and t.est.counters["reinitialised"] == 0
    assert clean.app.tracker.est.counters["outlier"] == 0
    for key in ("min", "max", "rms_error"):
        assert f.report["distance_m"][key] == pytest.approx(clean.report["distance_m"][key], abs=0.01)


async def test_autopilot_refusing_offboard_gets_bounded_retries_and_a_clear_message(tmp_path: Path) -> None:
    cfg = paper_config()
    cfg = replace(cfg, tracker=replace(cfg.tracker, command_timeout_s=0.2))

    async def refuse(plant: Plant, app: App, relay: FaultRelay) -> None:
        plant.autopilot.refused_modes = {"OFFBOARD"}

    f = await fly_relayed(short_turn(), cfg, refuse, log_dir=tmp_path)
    conn = mavutil.mavlink_connection(str(tmp_path / "mavlink.tlog"))
    set_modes = 0
    notices = []
    while (m := conn.recv_match(type=["COMMAND_LONG", "STATUSTEXT"])) is not None:
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE:
            set_modes += 1
        elif m.get_type() == "STATUSTEXT" and m.get_srcComponent() == cfg.vehicle.own_compid:
            notices.append(m.text)
    assert set_modes == cfg.tracker.command_retries + 1
    # The app's STATUSTEXT names the result and the autopilot's own reason.
    assert any("request offboard failed: DENIED (OFFBOARD refused)" in n for n in notices)
    assert f.report["offboard_fraction"] == 0.0
    assert f.app.tracker.mode.value == "TRACK" and f.rc == 0


def test_a_missing_serial_device_is_one_line_and_exit_1(capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["run", "--connect", "serial:///dev/companion-no-such-tty:57600", "--no-record"])
    err = capsys.readouterr().err
    assert rc == 1
    assert err.count("\n") == 1 and "/dev/companion-no-such-tty" in err and "cannot open" in err


async def test_a_serial_device_unplugged_mid_flight_ends_the_app_with_one_line_and_exit_1() -> None:
    master, slave = os.openpty()  # the pty's slave is the "USB serial adapter"
    dev = os.ttyname(slave)
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.commands.cli", "run", "--connect", f"serial://{dev}:57600",
        "--no-record", stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert proc.stderr is not None
    codec = autopilot_codec()
    heartbeat = codec.heartbeat_encode(2, 12, 0, 0, 4).pack(codec)

    async def autopilot() -> None:
        while True:
            os.write(master, heartbeat)
            await asyncio.sleep(0.1)  # a 10 Hz heartbeat, the autopilot's own pace

    beat = asyncio.get_running_loop().create_task(autopilot())
    try:
        while b"autopilot is px4" not in await asyncio.wait_for(proc.stderr.readline(), 60.0):
            pass
    finally:
        beat.cancel()
    os.close(master)  # unplugged
    os.close(slave)
    try:
        err = (await asyncio.wait_for(proc.stderr.read(), 10.0)).decode()
        rc = await asyncio.wait_for(proc.wait(), 5.0)
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    assert rc == 1
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("companion: error: ") and dev in last


async def _until(cond: Callable[[], bool]) -> None:
    """Wait for a condition that an event sets; checked on each loop pass the app makes."""
    while not cond():
        await asyncio.sleep(0.01)
