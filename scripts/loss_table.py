"""The losses table (docs/modes-and-failsafes.md, "SEARCH measured") from a `companion eval`
results.json: per flavour, law, scenario group (the manoeuvres; the four built to lose the car)
and search, pooled over the group's runs: mean in view, losses, how many were reacquired, the
median and worst time to reacquire, the farthest d in a loss and the runs that end lost.

    python3 scripts/loss_table.py out/eval-search/results.json
"""

from __future__ import annotations

import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path

from eval_means import LOSS_SCENARIOS


def _group(run: dict) -> tuple[str, str, str, str]:
    spec = run["spec"]
    scenarios = "loss 4" if run["scenario"] in LOSS_SCENARIOS else "manoeuvres"
    return spec["autopilot"], spec["law"], scenarios, "on" if spec["search"] else "off"


def _row(key: tuple[str, str, str, str], runs: list[dict]) -> str:
    losses = sum(r["losses"] for r in runs)
    reacquired = sum(r["losses_reacquired"] for r in runs)
    times = [t for r in runs for t in r["reacquire_s"]]
    timing = f"{statistics.median(times):.1f} / {max(times):.1f}" if times else "- / -"
    d_loss = [r["loss_d_max_m"] for r in runs if r["loss_d_max_m"] is not None]
    share = f"{reacquired} ({100 * reacquired / losses:.0f} %)" if losses else "0"
    cells = (
        *key[:3],
        key[3],
        f"{100 * statistics.fmean(r['in_view_fraction'] for r in runs):.1f} %",
        str(losses),
        share,
        timing,
        f"{max(d_loss):.0f}" if d_loss else "-",
        f"{sum(r['ends_lost'] for r in runs)} of {len(runs)}",
    )
    return "| " + " | ".join(cells) + " |"


def main(path: str) -> int:
    groups: dict[tuple[str, str, str, str], list[dict]] = defaultdict(list)
    for run in json.loads(Path(path).read_text(encoding="utf-8"))["runs"]:
        if run["feasibility"]["target_speed_max_m_s"] <= run["feasibility"]["airframe_speed_max_m_s"]:
            groups[_group(run)].append(run)
    print(
        "| autopilot | law | scenarios | search | in view | losses | reacquired |"
        " reacquire median / worst (s) | d max in a loss (m) | runs ending lost |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for key in sorted(groups):
        print(_row(key, groups[key]))
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: python3 scripts/loss_table.py RESULTS_JSON", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
