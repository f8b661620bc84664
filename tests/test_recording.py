"""Every flight recorded (issue 21): `companion run` records into a dated folder of its own
under telemetry.flights_dir, the oldest deleted at start to keep the cap (never a folder the app
did not make), and `companion plot` turns a flight into its figures and a one-page summary."""

from __future__ import annotations

import json
import logging
import math
import re
import signal
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from mavlink_peer import free_udp_port
from processes import Proc

from companion import recordings
from companion.commands import cli
from companion.commands.run import recording_dir
from companion.config import TelemetryConfig
from companion.telemetry import read_csv

BIN = Path(sys.executable).parent
FLIGHT_NAME = re.compile(r"\d{4}-\d\d-\d\dT\d\d-\d\d-\d\dZ")
FIGURES = ("trajectory.png", "distance.png", "errors.png", "commands.png")
T0 = datetime(2026, 12, 21, 17, 47, 49, tzinfo=UTC)


def summary_value(summary: str, what: str) -> str:
    """The value of summary.md's table row `| what | value |`."""
    row = next(line for line in summary.splitlines() if line.startswith(f"| {what} |"))
    return row.split("|")[2].strip()


async def test_a_run_against_the_plant_leaves_a_dated_flight_that_plot_summarises(tmp_path: Path) -> None:
    root = tmp_path / "flights"
    cfg = tmp_path / "rec.toml"
    cfg.write_text(f'[law]\nlaw = "paper"\n[telemetry]\nflights_dir = "{root}"\n', encoding="utf-8")
    app_port = free_udp_port()
    app = await Proc.start(
        str(BIN / "companion"), "run", "--connect", f"udpin://127.0.0.1:{app_port}", "--engage",
        "--config", str(cfg),
    )  # fmt: skip
    procs = [app]
    try:
        await app.wait_line("waiting for the autopilot")  # listening: the plant's first second is heard
        plant = await Proc.start(
            str(BIN / "sim-bridge"), "--scenario", "sudden-turn", "--airborne", "--listen",
            "udp:127.0.0.1:0", "--out", f"127.0.0.1:{app_port}", "--duration", "10",
        )  # fmt: skip
        procs.append(plant)
        await app.wait_line("engaged: vehicle in OFFBOARD")
        rc, _, plant_err = await plant.finish(60.0)
        assert rc == 0, plant_err
        app.proc.send_signal(signal.SIGINT)
        rc, _, err = await app.finish(30.0)
    finally:
        for p in procs:
            await p.kill()
    assert rc == 0, err
    (flight,) = root.iterdir()
    assert FLIGHT_NAME.fullmatch(flight.name), flight
    assert f"recording: into {flight}" in err, err
    assert (flight / recordings.MARKER_NAME).is_file()
    assert (flight / "mavlink.tlog").stat().st_size > 10_000
    counters = json.loads((flight / "counters.json").read_text(encoding="utf-8"))
    assert counters["setpoints"] > 100

    assert cli.main(["plot", str(root)]) == 0  # the root: its newest flight
    for name in FIGURES:
        assert (flight / "figures" / name).stat().st_size > 10_000
    summary = (flight / "summary.md").read_text(encoding="utf-8")
    c = read_csv(flight / "controller.csv")
    t = np.array(c["t_s"], dtype=float)
    d = np.array(c["distance"], dtype=float)
    d = d[np.isfinite(d)]
    assert summary_value(summary, "duration") == f"{t[-1] - t[0]:.1f} s ({len(t)} control steps)"
    assert summary_value(summary, "d min / median / max") == (
        f"{d.min():.2f} m / {np.median(d):.2f} m / {d.max():.2f} m"
    )
    e1 = np.array(c["e1"], dtype=float)
    e1 = e1[np.isfinite(e1)]
    assert summary_value(summary, "d - R RMS") == f"{math.sqrt(np.mean(e1**2)):.2f} m"
    e2 = np.abs(np.array(c["e2"], dtype=float))
    assert summary_value(summary, "max abs(e2)") == f"{math.degrees(np.nanmax(e2)):.1f} deg"
    assert summary_value(summary, "setpoints sent") == str(counters["setpoints"])
    # Engaged for most of the 10 s, the car in view throughout: shares the CSV bears out.
    engaged = float(summary_value(summary, "engaged").removesuffix(" %"))
    rows_engaged = 100.0 * float(np.mean(np.array(c["engaged"]) > 0.5))
    assert engaged > 50.0 and abs(engaged - rows_engaged) < 2.0, (engaged, rows_engaged)
    assert float(summary_value(summary, "in view (a detection taken within 1 s)").removesuffix(" %")) > 80.0
    mode_s = [float(summary_value(summary, f"time in {m}").split(" s")[0]) for m in dict.fromkeys(c["mode"])]
    assert abs(sum(mode_s) - (t[-1] - t[0])) < 0.05 * len(mode_s) + 1e-6, mode_s


async def test_a_run_that_heard_no_vehicle_leaves_no_flight_for_plot_to_pick(tmp_path: Path) -> None:
    root = tmp_path / "flights"
    older = recordings.new_flight(root, T0)  # an earlier flight: still the newest after this run
    cfg = tmp_path / "rec.toml"
    cfg.write_text(f'[telemetry]\nflights_dir = "{root}"\n', encoding="utf-8")
    app = await Proc.start(
        str(BIN / "companion"), "run", "--connect", f"udpin://127.0.0.1:{free_udp_port()}",
        "--config", str(cfg),
    )  # fmt: skip
    try:
        await app.wait_line("no HEARTBEAT from the autopilot")  # running, told what to check
        app.proc.send_signal(signal.SIGINT)
        rc, _, err = await app.finish(30.0)
    finally:
        await app.kill()
    assert rc == 0, err
    assert [f.path for f in recordings.flights(root)] == [older]
    assert "recording: no vehicle state came;" in err and "removed" in err, err


def make_flights(root: Path, n: int, mb_each: float) -> list[Path]:
    out = []
    for i in range(n):
        path = recordings.new_flight(root, T0 + timedelta(hours=i))
        (path / "controller.csv").write_bytes(b"x" * int(mb_each * recordings.MB))
        out.append(path)
    return out


def test_the_cap_deletes_the_oldest_flights_and_never_a_foreign_folder(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    root = tmp_path / "flights"
    old = make_flights(root, 4, 0.4)
    # Not the app's: a dated folder without the marker, a marked folder without a flight's name.
    unmarked = root / "2000-01-01T00-00-00Z"
    unmarked.mkdir()
    (unmarked / "big.bin").write_bytes(b"x" * 3 * recordings.MB)
    renamed = root / "keep-this"
    renamed.mkdir()
    (renamed / recordings.MARKER_NAME).write_text("copied\n")
    caplog.set_level(logging.INFO, logger="companion")
    tm = TelemetryConfig(flights_dir=str(root), keep_mb=1.0)
    new = recording_dir(tm, None, False, T0 + timedelta(days=1))
    assert new is not None and new.name == "2026-12-22T17-47-49Z" and new.is_dir()
    assert [p.exists() for p in old] == [False, False, True, True]  # 1.6 MB -> 0.8 MB
    assert unmarked.is_dir() and renamed.is_dir()
    deleted = [r.getMessage() for r in caplog.records if "deleted" in r.getMessage()]
    assert len(deleted) == 2 and str(old[0]) in deleted[0] and "under 1 MB" in deleted[0], deleted
    assert recordings.newest(root) == new


def test_a_second_flight_in_the_same_second_gets_a_suffix_and_sorts_after(tmp_path: Path) -> None:
    paths = [recordings.new_flight(tmp_path, T0) for _ in range(11)]
    assert paths[0].name == "2026-12-21T17-47-49Z" and paths[1].name == "2026-12-21T17-47-49Z-1"
    assert [f.path for f in recordings.flights(tmp_path)] == paths  # -10 after -9


def test_log_dir_writes_exactly_there_and_no_record_or_an_empty_root_writes_nothing(tmp_path: Path) -> None:
    tm = TelemetryConfig(flights_dir=str(tmp_path / "flights"))
    assert recording_dir(tm, str(tmp_path / "here"), False, T0) == tmp_path / "here"
    assert recording_dir(TelemetryConfig(log_dir=str(tmp_path / "cfg")), None, False, T0) == tmp_path / "cfg"
    assert recording_dir(tm, None, True, T0) is None
    assert recording_dir(TelemetryConfig(flights_dir=""), None, False, T0) is None
    assert not (tmp_path / "flights").exists()


def test_a_root_that_cannot_be_written_flies_without_recording_and_says_so(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder\n")
    caplog.set_level(logging.INFO, logger="companion")
    assert recording_dir(TelemetryConfig(flights_dir=str(blocker / "flights")), None, False, T0) is None
    assert any("recording: off" in r.getMessage() and r.levelno == logging.WARNING for r in caplog.records)


@pytest.mark.parametrize("case", ["no such dir", "empty dir", "bad csv", "no steps"])
def test_plot_of_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    target = tmp_path / "flights"
    if case != "no such dir":
        target.mkdir()
    if case in ("bad csv", "no steps"):
        flight = recordings.new_flight(target, T0)
        text = "t_s,mode\nnot a number,TRACK\n" if case == "bad csv" else "t_s,mode\n"
        (flight / "controller.csv").write_text(text, encoding="utf-8")
    assert cli.main(["plot", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("companion: error: ") and "Traceback" not in err, err
