"""The README's means from a `companion eval` results.csv: per flavour, airframe and law, the
mean over the manoeuvres (every feasible scenario but the four built to lose the car) of in
view, lost events, d-R RMS and max |e2|, and on how many of them the law met issue 20's goal
(in view >= 98 %, no loss, max |e2| <= 15 deg).

    python3 scripts/eval_means.py out/eval-default/results.csv
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

LOSS_SCENARIOS = frozenset(
    {"occlusion-hard-turn", "swerve-out-of-frame", "stop-under-cover", "tunnel-at-speed"}
)
GOAL_IN_VIEW, GOAL_E2_DEG = 0.98, 15.0


def met_goal(row: dict[str, str]) -> bool:
    return (
        float(row["in_view_fraction"]) >= GOAL_IN_VIEW
        and float(row["lost_events"]) == 0.0
        and float(row["e2_max_abs_deg"]) <= GOAL_E2_DEG
    )


def main(path: str) -> int:
    groups: dict[tuple[str, str, str], list[dict[str, str]]] = defaultdict(list)
    with Path(path).open(newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            if row["scenario"] not in LOSS_SCENARIOS and row["feasible"] == "True":
                groups[(row["autopilot"], row["max_accel_m_s2"], row["law"])].append(row)
    header = ("autopilot", "airframe", "law", "scenarios", "in view (%)", "lost", "d-R RMS (m)",
              "max \\|e2\\| (deg)", "goal met")  # fmt: skip
    print("| " + " | ".join(header) + " |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (autopilot, accel, law), rows in sorted(groups.items()):

        def mean(key: str, rows: list[dict[str, str]] = rows) -> float:
            return sum(float(r[key]) for r in rows) / len(rows)

        print(
            f"| {autopilot} | {accel} | {law} | {len(rows)} | {100 * mean('in_view_fraction'):.1f} |"
            f" {mean('lost_events'):.2f} | {mean('distance_error_rms_m'):.2f} |"
            f" {mean('e2_max_abs_deg'):.1f} |"
            f" {sum(met_goal(r) for r in rows)} of {len(rows)} |"
        )
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: python3 scripts/eval_means.py RESULTS_CSV", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
