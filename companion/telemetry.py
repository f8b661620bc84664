"""Observability of a run: the controller CSV, the live status line, the setpoint rate.

The .tlog of all MAVLink is written by the links (companion.mavlink.tlog); this module writes
`controller.csv` (one row per control step: tracker.Record's fields) next to it and the
shutdown counters as `counters.json`, and on a terminal redraws one status line (mode, d, e2,
target speed, setpoint rate) a few times a second; without a terminal (Docker, systemd, a
pipe) the same line is logged every STATUS_LOG_PERIOD_S instead. Times are the app's clock's
(companion.clocks): the wall clock on a real flight.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import operator
import sys
from collections import deque
from dataclasses import fields
from pathlib import Path
from typing import Any, TextIO

from companion.actions import Record

CSV_NAME = "controller.csv"
TLOG_NAME = "mavlink.tlog"
COUNTERS_NAME = "counters.json"  # written at shutdown
STATUS_PERIOD_S = 0.25
STATUS_LOG_PERIOD_S = 10.0  # without a terminal: the status line logged this often (wall s)

log = logging.getLogger("companion")
CSV_COLUMNS = tuple(f.name for f in fields(Record))
# One CSV row per control step: plain attribute reads (dataclasses.astuple deep-copies each field).
_ROW = operator.attrgetter(*CSV_COLUMNS)


class SetpointRate:
    """Setpoints per second of the app's clock over its last second."""

    def __init__(self) -> None:
        self._times: deque[float] = deque()

    def sent(self, now_s: float) -> None:
        self._times.append(now_s)
        while self._times and self._times[0] < now_s - 1.0:
            self._times.popleft()

    def hz(self, now_s: float) -> float:
        while self._times and self._times[0] < now_s - 1.0:
            self._times.popleft()
        return float(len(self._times))


class Telemetry:
    def __init__(self, log_dir: Path | None, live: bool | None = None, stream: TextIO | None = None):
        self.stream = stream or sys.stderr
        self.live = self.stream.isatty() if live is None else live
        # Not asked either way and no terminal (Docker, systemd): the status as a log line.
        self.log_status = live is None and not self.live
        self.rate = SetpointRate()
        self._last_status_s = -math.inf
        self._csv_file: TextIO | None = None
        self._csv: Any = None  # csv.writer has no public type
        self._log_dir = log_dir
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            self._csv_file = (log_dir / CSV_NAME).open("w", newline="", encoding="utf-8")
            self._csv = csv.writer(self._csv_file)
            self._csv.writerow(CSV_COLUMNS)

    def record(self, rec: Record, now_s: float) -> None:
        if self._csv is not None:
            self._csv.writerow(_ROW(rec))
        if self.live and now_s - self._last_status_s >= STATUS_PERIOD_S:
            self._last_status_s = now_s
            self.stream.write("\r" + status_line(rec, self.rate.hz(now_s)) + "\x1b[K")
            self.stream.flush()
        elif self.log_status and now_s - self._last_status_s >= STATUS_LOG_PERIOD_S:
            self._last_status_s = now_s
            log.info("status: %s", status_line(rec, self.rate.hz(now_s)))

    def save_counters(self, counters: dict[str, int]) -> None:
        """The shutdown counters as COUNTERS_NAME, for `companion plot`'s summary."""
        if self._log_dir is not None:
            text = json.dumps(counters, indent=1, sort_keys=True) + "\n"
            (self._log_dir / COUNTERS_NAME).write_text(text, encoding="utf-8")

    def clear_line(self) -> None:
        """Before a log line on a terminal: leave the status line."""
        if self.live:
            self.stream.write("\r\x1b[K")

    def close(self) -> None:
        if self.live:
            self.stream.write("\n")
        if self._csv_file is not None:
            self._csv_file.close()


def status_line(rec: Record, rate_hz: float) -> str:
    return (
        f"{rec.mode:<11} t={rec.t_s:7.1f}s {rec.target_text(aligned=True)} "
        f"setpoints={rate_hz:4.0f}Hz{' engaged' if rec.engaged else ''}"
    )


def read_csv(path: Path) -> dict[str, list[float | str]]:
    """controller.csv back as columns: floats, except mode (str). A column an older version did
    not write (detections) is absent."""
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = reader.fieldnames or ()
    columns = [c for c in CSV_COLUMNS if c in header]
    out: dict[str, list[float | str]] = {c: [] for c in columns}
    for row in rows:
        for c in columns:
            v = row[c]
            if c == "mode":
                out[c].append(v)
            elif c in ("engaged", "course_known"):
                out[c].append(1.0 if v == "True" else 0.0)
            else:
                out[c].append(float(v))
    return out
