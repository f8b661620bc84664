"""Stopping the commands with a signal (issue 21), as a user or a script does: `companion demo`
interrupted by Ctrl-C (SIGINT) ends at once with exit 130 and says so, no verdict; `sim-bridge`
stopped by SIGINT or SIGTERM (also started in the background, where a shell script leaves
SIGINT ignored) writes its report and trace and exits 0."""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import pytest
from processes import Proc


async def test_ctrl_c_during_the_demo_ends_it_at_once_with_130_and_says_interrupted(tmp_path: Path) -> None:
    p = await Proc.start(
        sys.executable, "-m", "companion", "demo", "--out", str(tmp_path / "demo"), "--port", "0",
        "--plant-port", "0",
    )  # fmt: skip
    try:
        await p.wait_line("engaged: vehicle in OFFBOARD")
        sent_s = time.monotonic()
        p.proc.send_signal(signal.SIGINT)
        rc, out, err = await p.finish(30.0)
        took_s = time.monotonic() - sent_s
    finally:
        await p.kill()
    assert rc == 130, err
    assert "demo interrupted (SIGINT)" in err, err
    assert "Traceback" not in err and "Exception" not in err, err
    assert "lost" not in err and out == "", err
    # The safe stop confirmed: the hold mode asked for and acknowledged by the plant.
    assert "safe stop: AUTO.LOITER requested and acknowledged" in err, err
    assert took_s < 10.0, took_s


def ignore_sigint() -> None:
    """What a shell script's `&` does to the job it starts (no job control: SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("started", ["foreground", "background"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
async def test_sim_bridge_stopped_by_a_signal_writes_its_report(
    tmp_path: Path, sig: signal.Signals, started: str
) -> None:
    report_path, trace_path = tmp_path / "report.json", tmp_path / "trace.csv"
    p = await Proc.start(
        str(Path(sys.executable).parent / "sim-bridge"), "--scenario", "sudden-turn", "--listen",
        "udp:127.0.0.1:0", "--out", "127.0.0.1:9", "--duration", "600", "--report", str(report_path),
        "--trace", str(trace_path),
        preexec_fn=ignore_sigint if started == "background" else None,
    )  # fmt: skip
    try:
        await p.wait_line("plant up")
        p.proc.send_signal(sig)
        rc, out, err = await p.finish(15.0)
    finally:
        await p.kill()
    assert rc == 0, err
    assert f"sim-bridge: {sig.name}: stopping at t = " in err, err
    assert "Traceback" not in err, err
    summary = json.loads(out)
    report = json.loads(report_path.read_text(encoding="utf-8"))
    assert report["stopped_by"] == summary["stopped_by"] == sig.name
    assert 0.0 <= report["duration_s"] < 600.0
    assert trace_path.read_text(encoding="utf-8").startswith("t_s")


async def test_ctrl_c_during_arm_and_takeoff_says_the_bring_up_was_cut_short() -> None:
    from mavlink_peer import free_udp_port

    app_port, plant_port = free_udp_port(), free_udp_port()
    bin_ = Path(sys.executable).parent
    plant = await Proc.start(
        str(bin_ / "sim-bridge"), "--scenario", "sudden-turn", "--listen", f"udp:127.0.0.1:{plant_port}",
        "--out", f"127.0.0.1:{app_port}", "--duration", "600",
    )  # fmt: skip
    app = await Proc.start(
        str(bin_ / "companion"),
        "run",
        "--connect",
        f"udpin://127.0.0.1:{app_port}",
        "--arm",
        "--takeoff",
        "10",
        "--no-record",
    )
    try:
        await app.wait_line("bring-up: waiting until px4 can arm")
        app.proc.send_signal(signal.SIGINT)
        rc, _, err = await app.finish(30.0)
        plant.proc.send_signal(signal.SIGTERM)
        await plant.finish(30.0)
    finally:
        await app.kill()
        await plant.kill()
    assert rc == 0, err
    assert "bring-up cut short by SIGINT (" in err, err
    assert "safe stop: the app was not in command; no mode change" in err, err
