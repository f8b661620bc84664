"""`companion plot DIR`: the paper-style figures (companion.evaluation.figures) and a one-page
summary (summary.md, companion.evaluation.flight_log) from a run's logs.

DIR is a flight folder holding controller.csv (`companion run` records one per flight under
`telemetry.flights_dir`; `--log-dir DIR` and `companion demo` write one too), or that root: its
newest flight. If the plant's ground-truth trace (trace.csv, sim_bridge's format) is there too,
the figures' positions and errors are the truth and the commands are the controller's, matched
by time; otherwise everything is the controller's own view (estimated target). The summary is
always the controller's view.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

from companion import recordings
from companion.errors import UsageError
from companion.evaluation import flight_log
from companion.evaluation.figures import write_figures
from companion.evaluation.flight import TRACE_NAME
from companion.telemetry import COUNTERS_NAME, CSV_NAME, read_csv

SUMMARY_NAME = "summary.md"
# What the figures and the summary read (an older controller.csv may lack the others).
NEEDED_COLUMNS = (
    "t_s", "mode", "north", "east", "target_north", "target_east", "distance", "e1", "e2", "e3",
    "vx", "vy", "yaw_rate", "engaged",
)  # fmt: skip


def _floats(rows: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows])


def flight_dir(path: Path) -> Path:
    """The run DIR names: DIR itself if it holds controller.csv, else its newest flight folder;
    UsageError if it is neither."""
    if not path.is_dir():
        raise UsageError(f"{path}: no such directory")
    if (path / CSV_NAME).is_file():
        return path
    newest = recordings.newest(path)
    if newest is None:
        raise UsageError(
            f"{path}: no {CSV_NAME} and no flight folders (`companion run` records them under "
            "telemetry.flights_dir, or into --log-dir DIR)"
        )
    return newest


def controller_columns(log_dir: Path) -> dict[str, list[float | str]]:
    """DIR's controller.csv as columns; UsageError if it is missing, unreadable or empty."""
    path = log_dir / CSV_NAME
    if not path.is_file():
        raise UsageError(f"{log_dir}: no {CSV_NAME} (write one with `companion run --log-dir DIR`)")
    try:
        c = read_csv(path)
    except (ValueError, KeyError, csv.Error, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not a controller.csv ({exc})") from None
    missing = [k for k in NEEDED_COLUMNS if k not in c]
    if missing:
        raise UsageError(f"{path}: not a controller.csv (no {', '.join(missing)})")
    if not c["t_s"]:
        raise UsageError(f"{path}: no control steps recorded")
    return c


def _counters(log_dir: Path) -> dict[str, int] | None:
    path = log_dir / COUNTERS_NAME
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not a counters file ({exc})") from None
    if not isinstance(data, dict) or not all(isinstance(v, int) for v in data.values()):
        raise UsageError(f"{path}: not a counters file (expected names and whole numbers)")
    return data


def run_series(log_dir: Path) -> dict[str, list[float]]:
    """The figures' series from DIR (see the module docstring); UsageError if DIR has no run."""
    c = controller_columns(log_dir)
    t_c = np.array(c["t_s"], dtype=float)
    speed = np.hypot(np.array(c["vx"], dtype=float), np.array(c["vy"], dtype=float))
    yaw_rate = np.array(c["yaw_rate"], dtype=float)
    trace = log_dir / TRACE_NAME
    if not trace.is_file():
        return {
            "t_s": list(t_c),
            "north": [float(x) for x in c["north"]],
            "east": [float(x) for x in c["east"]],
            "target_north": [float(x) for x in c["target_north"]],
            "target_east": [float(x) for x in c["target_east"]],
            "distance": [float(x) for x in c["distance"]],
            "e2": [float(x) for x in c["e2"]],
            "e3": [float(x) for x in c["e3"]],
            "cmd_speed": list(speed),
            "cmd_yaw_rate": list(yaw_rate),
        }
    with trace.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    t = _floats(rows, "t_s")
    # The command in force at each truth sample: the latest one at or before it.
    idx = np.clip(np.searchsorted(t_c, t, side="right") - 1, 0, len(t_c) - 1)
    before = t < t_c[0]
    cmd_speed = np.where(before, 0.0, speed[idx])
    cmd_yaw = np.where(before, 0.0, yaw_rate[idx])
    return {
        "t_s": list(t),
        "north": list(_floats(rows, "north")),
        "east": list(_floats(rows, "east")),
        "target_north": list(_floats(rows, "target_north")),
        "target_east": list(_floats(rows, "target_east")),
        "distance": list(_floats(rows, "distance_m")),
        "e2": list(_floats(rows, "e2_rad")),
        "e3": list(_floats(rows, "e3_rad")),
        "cmd_speed": list(cmd_speed),
        "cmd_yaw_rate": list(cmd_yaw),
    }


def plot_dir(log_dir: Path, out_dir: Path | None, title: str, R_m: float, R_max_m: float) -> list[Path]:
    series = run_series(log_dir)
    return write_figures(series, out_dir or log_dir / "figures", title, R_m, R_max_m)


def write_summary(log_dir: Path, out_dir: Path, figures: list[Path]) -> Path:
    """summary.md into out_dir, naming the figures relative to it."""
    summary = flight_log.summarize(controller_columns(log_dir), _counters(log_dir))
    names = [p.relative_to(out_dir).as_posix() if p.is_relative_to(out_dir) else str(p) for p in figures]
    path = out_dir / SUMMARY_NAME
    path.write_text(flight_log.markdown(summary, log_dir.name, names), encoding="utf-8")
    return path


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.R) and args.R > 0 and math.isfinite(args.R_max) and args.R_max > 0):
        raise UsageError("--R and --R-max must be positive numbers")
    log_dir = flight_dir(Path(args.dir))
    out = Path(args.out) if args.out else None
    paths = plot_dir(log_dir, out, args.title or log_dir.name, args.R, args.R_max)
    # The summary beside the flight's files, or with the figures when they go elsewhere.
    paths.append(write_summary(log_dir, out or log_dir, paths))
    for p in paths:
        print(p)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("plot", help="draw the figures and a summary of a recorded flight")
    p.add_argument("dir", metavar="DIR", help="a flight folder, or their root (its newest), or a --log-dir")
    p.add_argument(
        "--out", metavar="DIR", help="where to write the PNGs and summary.md (default DIR/figures, DIR)"
    )
    p.add_argument("--title", help="figure title (default: the directory's name)")
    p.add_argument("--R", type=float, default=10.0, help="desired distance R, m (the band drawn)")
    p.add_argument("--R-max", dest="R_max", type=float, default=5.0, help="R_max, m")
    p.set_defaults(func=run)
