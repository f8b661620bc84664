"""`companion plot DIR`: the paper-style figures (companion.evaluation.figures) from a run's logs.

DIR holds controller.csv (written by `companion run --log-dir DIR` or `companion demo`). If the
plant's ground-truth trace (trace.csv, sim_bridge's format) is there too, positions and errors
are the truth and the commands are the controller's, matched by time; otherwise everything is
the controller's own view (estimated target).
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from companion.errors import UsageError
from companion.evaluation.figures import write_figures
from companion.evaluation.flight import TRACE_NAME
from companion.telemetry import CSV_NAME, read_csv


def _floats(rows: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows])


def run_series(log_dir: Path) -> dict[str, list[float]]:
    """The figures' series from DIR (see the module docstring); UsageError if DIR has no run."""
    path = log_dir / CSV_NAME
    if not path.is_file():
        raise UsageError(f"{log_dir}: no {CSV_NAME} (write one with `companion run --log-dir DIR`)")
    c = read_csv(path)
    if not c["t_s"]:
        raise UsageError(f"{path}: no control steps recorded")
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


def run(args: argparse.Namespace) -> int:
    log_dir = Path(args.dir)
    if not (math.isfinite(args.R) and args.R > 0 and math.isfinite(args.R_max) and args.R_max > 0):
        raise UsageError("--R and --R-max must be positive numbers")
    paths = plot_dir(log_dir, Path(args.out) if args.out else None, args.title or log_dir.name,
                     args.R, args.R_max)  # fmt: skip
    for p in paths:
        print(p)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("plot", help="draw the paper-style figures from a run's log directory")
    p.add_argument("dir", metavar="DIR", help="a --log-dir of `companion run` or `companion demo`")
    p.add_argument("--out", metavar="DIR", help="where to write the PNGs (default DIR/figures)")
    p.add_argument("--title", help="figure title (default: the directory's name)")
    p.add_argument("--R", type=float, default=10.0, help="desired distance R, m (the band drawn)")
    p.add_argument("--R-max", dest="R_max", type=float, default=5.0, help="R_max, m")
    p.set_defaults(func=run)
