"""Median cost of one law call and one limits step (issue 2 goal: under 20 us each).

Run: `make bench` or `.venv/bin/python bench/bench_core.py`. Merges law_us and limits_us into
bench/results.json (microseconds, median over repeated batches).
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import time
from pathlib import Path

from companion.control.law import LawParams, compute
from companion.control.limits import Command, LimitParams, apply
from companion.values import OwnState, TargetState

RESULTS = Path(__file__).with_name("results.json")
BATCH = 2000
REPEATS = 50


def median_us(fn) -> float:
    """Median over REPEATS batches of BATCH calls, per call, in microseconds."""
    per_call = []
    for _ in range(REPEATS):
        t0 = time.perf_counter_ns()
        for _ in range(BATCH):
            fn()
        per_call.append((time.perf_counter_ns() - t0) / BATCH / 1000.0)
    return statistics.median(per_call)


def main() -> dict[str, float]:
    p = LawParams()
    lp = LimitParams()
    own = OwnState(1.0, 2.0, 0.3)
    tgt = TargetState(14.0, 9.0, 1.1, 5.0, math.pi / 6)
    prev = Command(4.0, 0.5, 0.2)
    cmd = Command(6.0, -1.0, 0.6)
    law_us = median_us(lambda: compute(own, tgt, p))
    limits_us = median_us(lambda: apply(cmd, prev, 0.02, 0.01, 0.2, 12.0, lp))
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    results.update({"law_us": round(law_us, 2), "limits_us": round(limits_us, 2)})
    results.setdefault(
        "machine", f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}"
    )
    RESULTS.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"{'what':<28}{'median us':>10}{'goal us':>9}")
    print(f"{'law.compute':<28}{law_us:>10.2f}{20:>9}")
    print(f"{'limits.apply':<28}{limits_us:>10.2f}{20:>9}")
    return results


if __name__ == "__main__":
    main()
