"""A TCP autopilot that is not up yet (issue 21): the app keeps trying, as MAVProxy and QGC do,
and says so; docs/sitl-ardupilot.md's recipe for the built-in plant works in either order
(the plant, as ArduCopter SITL, starts its clock when its TCP client connects). Both commands
run as their own processes over real TCP on 127.0.0.1."""

from __future__ import annotations

import csv
import signal
import socket
import sys
from pathlib import Path

import pytest
from processes import Proc

BIN = Path(sys.executable).parent


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # nothing listens there once it is closed


def app_argv(port: int, *extra: str) -> list[str]:
    return [str(BIN / "companion"), "run", "--connect", f"tcp://127.0.0.1:{port}", "--no-record", *extra]


def plant_argv(port: int, trace: Path) -> list[str]:
    # docs/sitl-ardupilot.md's plant line, on a free port, 8 s (before the report's settle_s:
    # the trace has every step), the GCS output out of the way.
    return [
        str(BIN / "sim-bridge"), "--scenario", "sudden-turn", "--autopilot", "ardupilot", "--airborne",
        "--listen", f"tcp:127.0.0.1:{port}", "--out", "127.0.0.1:9", "--duration", "8",
        "--trace", str(trace),
    ]  # fmt: skip


@pytest.mark.parametrize("first", ["app", "plant"])
async def test_the_ardupilot_plant_recipe_tracks_whichever_starts_first(tmp_path: Path, first: str) -> None:
    port, trace_path = free_tcp_port(), tmp_path / "trace.csv"
    app_cmd = app_argv(port, "--config", "paper", "--engage")
    procs: list[Proc] = []
    try:
        if first == "app":
            app = await Proc.start(*app_cmd)
            procs.append(app)
            await app.wait_line(
                "cannot connect (Connection refused); is the autopilot up? retrying every 1 s"
            )
            plant = await Proc.start(*plant_argv(port, trace_path))
            procs.append(plant)
            await app.wait_line("connected after")
        else:
            plant = await Proc.start(*plant_argv(port, trace_path))
            procs.append(plant)
            await plant.wait_line("the scenario starts when a TCP client connects")
            app = await Proc.start(*app_cmd)
            procs.append(app)
        await app.wait_line("engaged: vehicle in GUIDED")
        rc, _, err = await plant.finish(60.0)
        assert rc == 0, err
        # The plant's end closes the TCP link: the app stops with that one error (exit 1).
        rc, _, app_err = await app.finish(30.0)
    finally:
        for p in procs:
            await p.kill()
    assert rc == 1 and f"companion: error: tcp://127.0.0.1:{port}: connection lost" in app_err, app_err
    assert "Traceback" not in app_err, app_err
    with trace_path.open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["t_s"]) >= 7.9
    in_view = sum(r["in_view"] in ("1", "True") for r in rows) / len(rows)
    d_max = max(float(r["distance_m"]) for r in rows)
    # The bug: the car had driven off before the app came, d 95-120 m, never in view. In view
    # 56 % here: from 2.8 s to 6.8 s the ArduCopter plant pitches 0.5 rad nose down closing
    # the 20 m start, and its mount tilts with the airframe (the app asks an earth-frame pitch).
    assert in_view > 0.5 and rows[-1]["in_view"] in ("1", "True"), in_view
    assert d_max < 30.0 and float(rows[-1]["distance_m"]) < 15.0, d_max


async def test_ctrl_c_while_a_tcp_autopilot_is_awaited_stops_at_once(tmp_path: Path) -> None:
    app = await Proc.start(*app_argv(free_tcp_port()))
    try:
        await app.wait_line("retrying every 1 s until it answers (Ctrl-C stops)")
        app.proc.send_signal(signal.SIGINT)
        rc, _, err = await app.finish(10.0)
    finally:
        await app.kill()
    assert rc == 0, err
    assert "stopped before the link to the autopilot opened" in err, err
    assert "Traceback" not in err, err


async def test_a_tcp_autopilot_not_up_within_connect_timeout_is_one_error_and_exit_1(tmp_path: Path) -> None:
    cfg = tmp_path / "tcp.toml"
    cfg.write_text("[vehicle]\nconnect_timeout_s = 2\n", encoding="utf-8")
    port = free_tcp_port()
    app = await Proc.start(*app_argv(port, "--config", str(cfg)))
    try:
        rc, _, err = await app.finish(20.0)
    finally:
        await app.kill()
    assert rc == 1, err
    assert "retrying every 1 s for up to 2 s" in err, err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert errors == [
        f"companion: error: tcp://127.0.0.1:{port}: cannot open (Connection refused; gave up after 1 s)"
    ], err
    assert "Traceback" not in err, err
