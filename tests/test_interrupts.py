"""Stopping the commands with a signal (issue 21), as a user or a script does: `companion demo`
interrupted by Ctrl-C (SIGINT) ends at once with exit 130 and says so, no verdict; `sim-bridge`
stopped by SIGINT or SIGTERM (also started in the background, where a shell script leaves
SIGINT ignored) writes its report and trace and exits 0."""

from __future__ import annotations

import asyncio
import json
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


class Proc:
    """A command's process with its stderr read line by line as it comes."""

    def __init__(self, proc: asyncio.subprocess.Process) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._changed = asyncio.Event()
        assert proc.stderr is not None
        self.reader = asyncio.get_running_loop().create_task(self._read(proc.stderr))

    @classmethod
    async def start(cls, *argv: str, preexec_fn: Callable[[], None] | None = None) -> Proc:
        proc = await asyncio.create_subprocess_exec(
            *argv, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, preexec_fn=preexec_fn
        )
        return cls(proc)

    async def _read(self, stream: asyncio.StreamReader) -> None:
        while line := (await stream.readline()).decode():
            self.lines.append(line)
            self._changed.set()

    async def wait_line(self, text: str, timeout_s: float = 60.0) -> None:
        async def scan() -> None:
            while not any(text in line for line in self.lines):
                self._changed.clear()
                await self._changed.wait()

        await asyncio.wait_for(scan(), timeout_s)

    async def finish(self, timeout_s: float) -> tuple[int, str, str]:
        """Exit code, stdout, stderr."""
        assert self.proc.stdout is not None
        out = await asyncio.wait_for(self.proc.stdout.read(), timeout_s)
        rc = await asyncio.wait_for(self.proc.wait(), timeout_s)
        await asyncio.wait_for(self.reader, 5.0)
        return rc, out.decode(), "".join(self.lines)

    async def kill(self) -> None:
        if self.proc.returncode is None:
            self.proc.kill()
            await self.proc.wait()
        self.reader.cancel()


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
