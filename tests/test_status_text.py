"""The status line and the summary as a person reads them (issue 21): `no target` instead of
`d=  nanm e2=  +nandeg`, `v_t=course not yet known` instead of the stopped car the law is
handed while the estimator's course is not valid, `true`/`false` as TOML writes them."""

from __future__ import annotations

import io
import logging
import math
from pathlib import Path

import pytest
from flights import paper_config, short_turn

from companion.actions import Record
from companion.evaluation.flight import Flight, fly
from companion.telemetry import STATUS_LOG_PERIOD_S, Telemetry, read_csv, status_line

NAN = math.nan


def record(distance: float, course_known: bool = True, speed: float = 5.0) -> Record:
    target = (NAN,) * 5 if math.isnan(distance) else (20.0, 0.0, 0.0, speed, 0.0)
    geo = (distance, 10.0 - distance, 0.002, 0.0, 0.0)
    return Record(3.4, "TRACK", 0.0, 0.0, -10.0, 0.0, *target, *geo, 0.0, 0.0, 0.0, 0.0, True, course_known)


def test_no_target_is_said_not_nan() -> None:
    line = status_line(record(NAN), 50.0)
    assert "no target" in line and "nan" not in line, line


def test_a_course_not_yet_known_is_said_not_a_stopped_car() -> None:
    assert "v_t=course not yet known" in status_line(record(23.6, False, 0.0), 50.0)
    assert "d= 23.6m e2=  +0.1deg v_t= 5.0m/s" in status_line(record(23.6), 50.0)


async def test_a_flight_records_when_its_course_became_known_and_says_true(tmp_path: Path) -> None:
    result = await fly(Flight(short_turn(6.0), paper_config(), "px4", lockstep=True, log_dir=tmp_path))
    csv = read_csv(tmp_path / "controller.csv")
    known = [k for k, d in zip(csv["course_known"], csv["distance"], strict=True) if not math.isnan(d)]
    # From acquisition the course is first unknown (the law flies a stopped car), then known.
    assert known[0] == 0.0 and known[-1] == 1.0, known[:5]
    summary = result.app.tracker.summary()
    assert "engaged=true" in summary and "nan" not in summary and "True" not in summary, summary


def test_without_a_terminal_the_status_is_logged_every_ten_seconds(caplog: pytest.LogCaptureFixture) -> None:
    # issue 21: in Docker or under systemd there was no periodic status at all.
    piped = Telemetry(None, None, io.StringIO())  # live not asked, not a terminal
    asked_off = Telemetry(None, False, io.StringIO())  # a flight in a test: nothing
    with caplog.at_level(logging.INFO, logger="companion"):
        for wall_s in (0.0, 5.0, 10.1, 15.0, 20.2):
            piped.record(record(23.6), wall_s)
            asked_off.record(record(23.6), wall_s)
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("status: ")]
    assert len(lines) == 3 == round(20.2 // STATUS_LOG_PERIOD_S) + 1, lines
    assert lines[0].startswith("status: TRACK       t=    3.4s d= 23.6m"), lines


async def test_the_counters_at_exit_keep_what_is_ignored_apart_from_what_went_wrong(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # issue 21: a clean run's `rx_wrong_address=1, rx_filtered_source=122` read like errors.
    with caplog.at_level(logging.INFO, logger="companion"):
        await fly(Flight(short_turn(3.0), paper_config(), "px4", lockstep=True))
    lines = [r.getMessage() for r in caplog.records]
    counters = next(m for m in lines if m.startswith("counters: "))
    ignored = next(m for m in lines if m.startswith("ignored, as on any shared link (not errors"))
    assert "rx_filtered_source=" in ignored and "rx_filtered_source" not in counters, (counters, ignored)
    assert "vehicle_rx_messages=" in counters, counters
