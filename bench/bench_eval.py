"""Cost of each law per control step, and of one evaluation run (the sweep's unit of work).

Run: `.venv/bin/python bench/bench_eval.py`. Merges ``controller_us`` (median microseconds
per ``Controller.step``, per law) and ``eval_run`` (seconds per run of the suite's zig-zag
scenario at 3 m/s^2, tracked throughout, per target source, and the simulated-to-wall ratio)
into bench/results.json, and prints a table.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from pathlib import Path

from companion.control import NAMES, law, make_controller
from companion.evaluation.runs import RunSpec, fly
from companion.values import OwnMotion, TargetState
from sim_bridge.scenario import load_scenario

RESULTS = Path(__file__).with_name("results.json")
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "suite" / "zigzag.toml"
BATCH = 1000
REPEATS = 30


def step_us(name: str) -> float:
    """Median over REPEATS batches of BATCH steps on a turning target, per step, in microseconds."""
    ctrl = make_controller(name, law.LawParams())
    per_call = []
    for r in range(REPEATS):
        t0 = time.perf_counter_ns()
        for k in range(BATCH):
            t = (r * BATCH + k) * 0.02
            own = OwnMotion(5.0 * t, 0.1, 0.05, 5.0, 0.0)
            tgt = TargetState(5.0 * t + 10.0 * math.cos(t), 10.0 * math.sin(t), 0.3, 5.0, 0.5)
            ctrl.step(own, tgt, 0.02)
        per_call.append((time.perf_counter_ns() - t0) / BATCH / 1000.0)
    return statistics.median(per_call)


def run_s(source: str) -> float:
    """Median wall time of one run (3 repeats), s."""
    spec = RunSpec(str(SCENARIO), "paper", 3.0, 0, source)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        fly(spec)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> dict[str, object]:
    controller_us = {name: round(step_us(name), 2) for name in NAMES}
    duration_s = load_scenario(SCENARIO).duration_s
    runs = {source: run_s(source) for source in ("oracle", "estimator")}
    eval_run = {f"{source}_s": round(t, 3) for source, t in runs.items()} | {
        f"{source}_sim_to_wall": round(duration_s / t, 1) for source, t in runs.items()
    }
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    results.update({"controller_us": controller_us, "eval_run": eval_run})
    RESULTS.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"{'law':<20}{'step us (median)':>18}")
    for name, us in controller_us.items():
        print(f"{name:<20}{us:>18.2f}")
    print(f"\none run of {SCENARIO.name} ({duration_s:g} s simulated, 50 Hz):")
    for source, t in runs.items():
        print(f"  {source:<10} {t:6.3f} s wall, {duration_s / t:6.1f}x faster than real time")
    return results


if __name__ == "__main__":
    main()
