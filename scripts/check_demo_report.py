"""Check the JSON report of `companion demo`, independently of the demo's own exit code.

Used by scripts/docker-test.sh on the report the container printed: the demo's exit code is
one check, these numbers are another (a demo that exits 0 but reports nonsense fails here).
It fails on what the demo's exit status stands for (the car never lost) and on a report that
is not a sound run (a number missing or not finite, the app mostly not in command, setpoints
too slow for PX4). The paper's bounds (d in [R, R + R_max], |e2| <= theta_max, the car in
view) are warnings, as the demo's are: they are the paper's claims on its ideal kinematics,
which the calibrated plant no longer keeps (README); --strict fails on them, as `companion
demo --strict` does. Standard library only: it runs on the host's python3, outside the venv.

    python3 scripts/check_demo_report.py REPORT.json [--R 10] [--R-max 5] [--theta-max 0.2618]
                                         [--d-slack 0.1] [--strict]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

MIN_IN_VIEW_FRACTION = 0.99  # the demo's own slack: one 20 ms sample at a frame edge
# The demo's documented distance slack (companion/evaluation/bounds.py D_SLACK_M): a camera-fed filter
# sees a turn begin a few frames late, and the vehicle closes a few cm more than the paper's d >= R.
D_SLACK_M = 0.1
MIN_OFFBOARD_FRACTION = 0.5  # the app must have been in command for most of the run
MIN_SETPOINT_RATE_HZ = 2.0  # below this PX4 leaves OFFBOARD


def problems(
    report: dict[str, Any],
    R_m: float,
    R_max_m: float,
    theta_max_rad: float,
    d_slack_m: float = D_SLACK_M,
    strict: bool = False,
) -> list[str]:
    """Every way the report fails the demo's check (strict: the paper's bounds too); empty when
    it is a good tracking run."""
    out: list[str] = []
    try:
        d_min = float(report["distance_m"]["min"])
        d_max = float(report["distance_m"]["max"])
        e2_max = float(report["pointing_error_rad"]["max_abs"])
        in_view = float(report["in_view_fraction"])
        lost = int(report["lost_events"])
        offboard = float(report["offboard_fraction"])
        rate_hz = float(report["setpoint_rate_hz"])
    except (KeyError, TypeError, ValueError) as exc:
        return [f"report lacks a number: {exc!r}"]
    if not all(math.isfinite(v) for v in (d_min, d_max, e2_max, in_view, offboard, rate_hz)):
        return ["report has a non-finite number"]
    if lost > 0:  # the demo's own exit status: 1 when the car was lost
        out.append(f"the target was lost {lost} time(s)")
    if offboard < MIN_OFFBOARD_FRACTION:
        out.append(f"in offboard control {offboard:.2f} of the time")
    if rate_hz < MIN_SETPOINT_RATE_HZ:
        out.append(f"setpoint rate {rate_hz:.1f} Hz < {MIN_SETPOINT_RATE_HZ:g}")
    if strict:
        out += paper_bounds_exceeded(report, R_m, R_max_m, theta_max_rad, d_slack_m)
    return out


def paper_bounds_exceeded(
    report: dict[str, Any], R_m: float, R_max_m: float, theta_max_rad: float, d_slack_m: float = D_SLACK_M
) -> list[str]:
    """The paper's bounds the report exceeds (a sound report: problems() found nothing else)."""
    out: list[str] = []
    d_min, d_max = float(report["distance_m"]["min"]), float(report["distance_m"]["max"])
    e2_max, in_view = float(report["pointing_error_rad"]["max_abs"]), float(report["in_view_fraction"])
    lo_m, hi_m = R_m - d_slack_m, R_m + R_max_m + d_slack_m
    if d_min < lo_m or d_max > hi_m:
        out.append(f"distance in [{d_min:.3f}, {d_max:.3f}] m, not within [{lo_m:g}, {hi_m:g}]")
    if e2_max > theta_max_rad:
        out.append(f"max |e2| {e2_max:.3f} rad > {theta_max_rad:.3f}")
    if in_view < MIN_IN_VIEW_FRACTION:
        out.append(f"target in view {in_view:.3f} of the time")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("report", type=Path)
    p.add_argument("--R", type=float, default=10.0, help="desired distance, m")
    p.add_argument("--R-max", type=float, default=5.0, help="allowed growth of d in a turn, m")
    p.add_argument("--theta-max", type=float, default=math.pi / 12, help="allowed |e2|, rad")
    p.add_argument("--d-slack", type=float, default=D_SLACK_M, help="slack on both distance bounds, m")
    p.add_argument("--strict", action="store_true", help="fail on the paper's bounds too (default: warn)")
    args = p.parse_args(argv)
    try:
        report = json.loads(args.report.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        print(f"check_demo_report: {args.report}: not a readable JSON report ({exc})", file=sys.stderr)
        return 1
    if not isinstance(report, dict):
        print(f"check_demo_report: {args.report}: not a JSON object", file=sys.stderr)
        return 1
    found = problems(report, args.R, args.R_max, args.theta_max, args.d_slack, args.strict)
    for line in found:
        print(f"check_demo_report: {line}", file=sys.stderr)
    if not found and not args.strict:
        for line in paper_bounds_exceeded(report, args.R, args.R_max, args.theta_max, args.d_slack):
            print(f"check_demo_report: warning: paper bound exceeded: {line}", file=sys.stderr)
    if not found:
        d = report["distance_m"]
        print(
            f"   report: d in [{d['min']:.3f}, {d['max']:.3f}] m, max |e2| "
            f"{report['pointing_error_rad']['max_abs']:.3f} rad, in view "
            f"{report['in_view_fraction']:.3f}, offboard {report['offboard_fraction']:.2f}, "
            f"{report['setpoint_rate_hz']:.1f} setpoints/s"
        )
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
