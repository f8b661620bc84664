"""A Pi-class check (issue 22 item 4): does the app hold 50 Hz on a quarter of a core?

The app runs in its own process (`companion run`, pymavlink, the demo's config) against the
plant at real time, as in bench_app.py, once per law, under a CPU quota: in each PERIOD_S the
app may run for QUOTA * PERIOD_S of CPU time (all its threads, /proc/<pid>/task/*/schedstat,
nanoseconds), and once it has, it is stopped (SIGSTOP) until the period ends (SIGCONT). That is
what a cgroup's cpu.max "25000 100000" does, without a cgroup: this machine has none to give
and no container engine. A quarter of one of this VM's cores is not a Pi 4 (whose core is
slower), but it is the budget the issue sets.

Reported per law: the app's CPU share in the window, how often the limiter stopped it (from
the app's start: its imports are stopped too), the states it answered, the gaps as the plant
received the setpoints, the state-to-setpoint answer times, the plant's own lag (a busy
machine's), and whether 50 Hz held: every state answered (99 %), the p99 answer within
ANSWER_MAX_MS and no setpoint gap over 2 periods.

Run: `.venv/bin/python bench/bench_quota.py [--quota 0.25] [--window-s 30] [--laws paper,predictive]`.
Writes bench/quota_results.json.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from bench_app import fly_app_process

RESULTS = Path(__file__).with_name("quota_results.json")
PERIOD_S = 0.1  # the CFS default period
POLL_S = 0.002  # how often the app's CPU time is read within a period
ANSWER_MAX_MS = 20.0  # the slowest answer the issue allows


def cpu_ns(pid: int) -> int:
    """The process's CPU time so far, all threads, ns (schedstat's first field)."""
    total = 0
    for task in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{task}/schedstat") as f:
                total += int(f.read().split()[0])
        except (FileNotFoundError, ProcessLookupError):
            continue  # a thread that just ended
    return total


def quota_limiter(quota: float) -> Any:
    """The limiter for fly_app_process: QUOTA * PERIOD_S of CPU per period, then stopped."""

    async def limit(pid: int) -> dict[str, Any]:
        budget_ns = quota * PERIOD_S * 1e9
        periods = stopped = 0
        stopped_s = 0.0
        try:
            while True:
                start = time.perf_counter()
                used0 = cpu_ns(pid)
                periods += 1
                while (elapsed := time.perf_counter() - start) < PERIOD_S:
                    if cpu_ns(pid) - used0 >= budget_ns:
                        os.kill(pid, signal.SIGSTOP)
                        stopped += 1
                        try:
                            await asyncio.sleep(PERIOD_S - elapsed)
                        finally:
                            os.kill(pid, signal.SIGCONT)
                        stopped_s += PERIOD_S - elapsed
                        break
                    await asyncio.sleep(POLL_S)
        except (asyncio.CancelledError, FileNotFoundError, ProcessLookupError):
            pass
        return {
            "quota": quota,
            "period_s": PERIOD_S,
            "periods": periods,
            "periods_stopped": stopped,
            "stopped_s": round(stopped_s, 2),
        }

    return limit


def verdict(run: dict[str, Any]) -> dict[str, Any]:
    """50 Hz holds when the app answered every state (99 %), within ANSWER_MAX_MS at p99, and
    the plant saw no setpoint gap over 2 periods (issue 22's goals)."""
    answered = run["answered_by_stamp"] / run["states"] if run["states"] else 0.0
    p99 = run["latency_by_stamp_ms"]["p99"]
    holds = answered >= 0.99 and p99 is not None and p99 <= ANSWER_MAX_MS
    holds = holds and run["setpoint_gaps_over_2_periods"] == 0
    return {"answered_fraction": round(answered, 4), "holds_50_hz": holds}


async def measure(laws: list[str], quota: float, window_s: float, work: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for law in laws:
        run = await fly_app_process("pymavlink", window_s, work / law, law=law, limiter=quota_limiter(quota))
        out[law] = run | verdict(run)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quota", type=float, default=0.25, help="share of one core (default 0.25)")
    p.add_argument("--window-s", type=float, default=30.0, help="measured wall time per law")
    p.add_argument("--laws", default="paper,predictive", help="comma-separated (default paper,predictive)")
    p.add_argument("--work", default="out/bench-quota", help="the app's config and logs")
    args = p.parse_args(argv)
    load_before = [round(x, 2) for x in os.getloadavg()]
    runs = asyncio.run(measure(args.laws.split(","), args.quota, args.window_s, Path(args.work)))
    results = {
        "machine_load": {
            "loadavg_before": load_before,
            "loadavg_after": [round(x, 2) for x in os.getloadavg()],
        }
    }
    results |= runs
    RESULTS.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(
        f"app under a {args.quota:g}-core quota, pymavlink, {args.window_s:g} s per law; load {load_before}"
    )
    head = ("law", "CPU %", "stopped", "answered", "gaps>40ms", "p50/p99 ms", "plant lag p50")
    print("  {:12s} {:>6s} {:>9s} {:>8s} {:>9s} {:>13s} {:>13s}  50 Hz".format(*head))
    for law, r in runs.items():
        lat = r["latency_by_stamp_ms"]
        lim = r["limiter"]
        print(
            f"  {law:12s} {r['cpu_percent']:6.1f} {lim['periods_stopped']:4d}/{lim['periods']:<4d}"
            f"{100 * r['answered_fraction']:7.1f}% {r['setpoint_gaps_over_2_periods']:9d} "
            f"{lat['p50'] or math.nan:6.2f}/{lat['p99'] or math.nan:<6.2f} "
            f"{r['plant_lag_ms']['p50'] or math.nan:10.1f} ms  "
            f"{'holds' if r['holds_50_hz'] else 'does not hold'}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
