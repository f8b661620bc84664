"""The app's speed budget (issue 6 item 4), and the summary table of `make bench`.

Measured here, each in one run on this machine:

- per backend (pymavlink, mavsdk): the app as its own process (`companion run --engage`, the
  demo's config and calibrated camera, no logs) against the plant in this process at real time
  (speed-up 1, 50 Hz states; the demo's scenario, its target waiting STILL_S for the app to
  start), for WINDOW_S once the app has engaged OFFBOARD and settled:
  * state-to-setpoint latency: the plant's clock stamps (time.perf_counter) each
    LOCAL_POSITION_NED it sends and each SET_POSITION_TARGET_LOCAL_NED it parses. pymavlink:
    by stamp (the setpoint's time_boot_ms is its state's, the lockstep contract). MAVSDK stamps
    setpoints with its own clock (and may repeat the last one by itself), so for it: by
    arrival order, the first setpoint with new content after each state (a repeat or a
    watchdog setpoint carries the previous content). Both methods are given for pymavlink, as
    a check of the second;
  * setpoint interval: between consecutive setpoints as the plant received them (repeats and
    the app's watchdog setpoints included: that is what the autopilot sees): p50, p99, max,
    and the count of gaps over 2 periods (GAP_LIMIT_S);
  * CPU: the app's user + system time (psutil, all its threads) over the window's wall time,
    in % of one core; RSS: the largest of the samples taken every RSS_SAMPLE_S;
  * plant lag: how late the plant sent each state against its own schedule, i.e. how much of
    the latency tail is this process not being scheduled (a busy machine), not the app.
- the machine's floor, in the same run: a UDP echo in another process, round trip at 50 Hz
  (echo_round_trip), and a busy loop in another process that only reads the clock: every gap
  between two reads is a stall of the machine, not of any program (stall_probe).
- lockstep speed-up: `companion demo`'s run (its scenario, config and logs, plant and app in
  one process, lockstep): simulated time / wall time. Also, for comparison, the app in its own
  process against the lockstep plant (the measurements above over WINDOW_S of plant time).
- law, limits, estimator: read from what bench_core.py and bench_estimator.py wrote before.

Run: `make bench` (all of it), or `.venv/bin/python bench/bench_app.py [--window-s 60]` after
bench_core.py and bench_estimator.py. Merges its keys into bench/results.json and prints one
table: goal, measured, pass/fail. The machine may be shared: the load is recorded next to the
numbers (``machine_load``).
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import contextlib
import gc
import json
import math
import os
import sys
import time
from collections.abc import Awaitable, Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
import numpy as np
import psutil

# bench/soak.py (a sibling script) writes the app's config for a plant scenario
from soak import app_config_text, free_udp_port

from companion.commands.demo import DEFAULT_SCENARIO
from companion.config import load_config
from companion.evaluation.bounds import PAPER_CONFIG
from companion.evaluation.flight import Flight, fly
from sim_bridge import Plant, PlantConfig, Scenario, load_scenario
from sim_bridge.autopilot import SetpointIn
from sim_bridge.clock import PlantClock
from sim_bridge.models.target import Segment
from sim_bridge.scenario import find_scenario

BENCH = Path(__file__).resolve().parent
RESULTS = BENCH / "results.json"
ESTIMATOR_RESULTS = BENCH / "estimator_results.json"
BACKENDS = ("pymavlink", "mavsdk")
WINDOW_S = 60.0
STILL_S = 10.0  # plant time the target waits for the app to start and engage
SETTLE_S = 3.0  # plant time after OFFBOARD before the window opens: bring-up transients out
ENGAGE_TIMEOUT_S = 60.0  # wall time for the app to start, find the plant and engage
RSS_SAMPLE_S = 5.0
# Goals: issue 2 (law, limits), issue 3 (estimator, default model), issue 6 item 4 (the rest).
LAW_US_MAX = 20.0
LIMITS_US_MAX = 20.0
ESTIMATOR_US_MAX = 300.0
LATENCY_P99_MS_MAX = 2.0
# Issue 13: a steady stream. No setpoint gap over 2 periods, no answer over 20 ms (quiet machine).
GAP_LIMIT_S = 0.040
ANSWER_MAX_MS_MAX = 20.0
CPU_PERCENT_MAX = 10.0
LOCKSTEP_SPEEDUP_MIN = 20.0
PI_SLOWDOWN = 4.0  # a Raspberry Pi has about a quarter of this machine's speed per core


class StampingClock(PlantClock):
    """The plant's clock, also keeping the wall time of each state sent and setpoint parsed.

    The plant calls state_sent just before it packs LOCAL_POSITION_NED and setpoint_stamp after
    it parsed and handled a setpoint, so both stamps are the plant's side of the wire.
    """

    def __init__(self, base: PlantClock) -> None:
        super().__init__(base.timing, base.speedup, base.answer_timeout_s, base.start_timeout_s)
        self.recording = False
        self.states: list[tuple[float, int]] = []  # (perf_counter s, time_boot_ms)
        self.setpoints: list[tuple[float, int, tuple[float, ...]]] = []  # (s, time_boot_ms, content)
        self.last_content: tuple[float, ...] = ()

    def state_sent(self, time_boot_ms: int) -> None:
        super().state_sent(time_boot_ms)
        if self.recording:
            self.states.append((time.perf_counter(), time_boot_ms))

    def setpoint_stamp(self, time_boot_ms: int) -> None:
        if self.recording:
            self.setpoints.append((time.perf_counter(), time_boot_ms, self.last_content))
        super().setpoint_stamp(time_boot_ms)


def watch_setpoint_content(plant: Plant, clock: StampingClock) -> None:
    """Let the clock see each setpoint's velocity and yaw rate (the plant hands the autopilot
    the setpoint just before it tells the clock its stamp)."""
    offer = plant.autopilot.offer_setpoint

    def offer_and_note(sp: SetpointIn, t_s: float) -> str | None:
        clock.last_content = (sp.vx, sp.vy, sp.vz, sp.yaw_rate)
        return offer(sp, t_s)

    plant.autopilot.offer_setpoint = offer_and_note  # type: ignore[method-assign]


def percentiles_ms(values_s: list[float]) -> dict[str, float | None]:
    if not values_s:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    a = 1000.0 * np.asarray(values_s)
    return {
        "p50": round(float(np.percentile(a, 50)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "max": round(float(a.max()), 3),
        "n": len(a),
    }


def latency_by_stamp_s(clock: StampingClock) -> list[float]:
    """Each state to the first setpoint stamped with its time_boot_ms."""
    sent = {ms: t for t, ms in clock.states}
    out = []
    for t, ms, _ in clock.setpoints:
        t_state = sent.pop(ms, None)
        if t_state is not None:
            out.append(t - t_state)
    return out


def latency_by_order_s(clock: StampingClock) -> list[float]:
    """Each state to the first setpoint after it whose content differs from the setpoint before
    (a re-send or a watchdog setpoint repeats it). A late answer is still found after the next
    state has gone out; that next state is then matched to the same setpoint."""
    sp = clock.setpoints
    fresh = [sp[i][0] for i in range(len(sp)) if i == 0 or sp[i][2] != sp[i - 1][2]]
    out = []
    for t_state, _ in clock.states:
        i = bisect.bisect_right(fresh, t_state)
        if i < len(fresh):
            out.append(fresh[i] - t_state)
    return out


async def copy_log(proc: asyncio.subprocess.Process, log: Any, listening: asyncio.Event) -> None:
    """The app's output to its log file; ``listening`` is set at its first line (it is up)."""
    assert proc.stdout is not None
    while line := await proc.stdout.readline():
        log.write(line)
        log.flush()  # readable while the run goes on
        listening.set()


def waiting_target(scenario: Scenario) -> Scenario:
    """The scenario with the target standing still for STILL_S first: at real time the plant
    does not wait for the app to start, and a moving target would leave the camera's view."""
    target = replace(scenario.target, speed=0.0, segments=(Segment(STILL_S, 0.0), *scenario.target.segments))
    return replace(scenario, target=target)


def plant_lag_s(clock: StampingClock) -> list[float]:
    """How late each state left against the plant's own schedule (real time): a plant that
    was not scheduled in time (a busy machine) shows here, not in the app's latency."""
    if not clock.states:
        return []
    t_first, ms_first = clock.states[0]
    behind = [t - t_first - 1e-3 * (ms - ms_first) for t, ms in clock.states]
    early = min(behind)
    return [b - early for b in behind]


async def fly_app_process(
    backend: str,
    window_s: float,
    work: Path,
    lockstep: bool = False,
    law: str = "paper",
    limiter: Callable[[int], Awaitable[dict[str, Any]]] | None = None,
) -> dict[str, Any]:
    """The app in its own process against the plant at real time (or in lockstep); the
    measurements over window_s of plant time. ``limiter`` runs beside the app (given its pid)
    from its start to its end; what it returns is the result's ``limiter``."""
    scenario = waiting_target(load_scenario(find_scenario(DEFAULT_SCENARIO)))
    work.mkdir(parents=True, exist_ok=True)
    cfg = work / "app.toml"
    text = app_config_text(scenario)
    if law != "paper":
        assert 'law = "paper"' in text, "the paper config names its law"
        text = text.replace('law = "paper"', f'law = "{law}"', 1)
    cfg.write_text(text, encoding="utf-8")
    port = free_udp_port()
    cmd = [sys.executable, "-m", "companion.commands.cli", "run", "--config", str(cfg), "--autopilot", "px4",
           "--connect", f"udpin://127.0.0.1:{port}", "--engage", "--backend", backend]  # fmt: skip
    log = (work / f"app-{backend}.log").open("wb")
    proc = await asyncio.create_subprocess_exec(
        *cmd, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT
    )
    app = psutil.Process(proc.pid)
    limiting = asyncio.get_running_loop().create_task(limiter(proc.pid)) if limiter is not None else None
    # The plant starts when the app has (its first log line): a loaded machine can take tens of
    # seconds to import the app, and the plant's timeline does not wait at real time.
    listening = asyncio.Event()
    copier = asyncio.get_running_loop().create_task(copy_log(proc, log, listening))
    await asyncio.wait({copier, asyncio.ensure_future(listening.wait())}, return_when=asyncio.FIRST_COMPLETED)
    plant = Plant(
        scenario,
        PlantConfig(
            autopilot="px4",
            listen="udp:127.0.0.1:0",
            out=(f"127.0.0.1:{port}",),
            speedup=1.0,
            lockstep=lockstep,
            start_airborne=True,
            duration_s=ENGAGE_TIMEOUT_S + SETTLE_S + window_s + 10.0,  # ended by us after the window
        ),
    )
    clock = StampingClock(plant.clock)
    plant.clock = clock
    watch_setpoint_content(plant, clock)
    # This process stands in for the autopilot: a full collection of its heap (imports, earlier
    # windows) holds every state of its pause back (bench_stream.py measures one); frozen, the
    # collector scans only this window's data.
    gc.collect()
    gc.freeze()
    await plant.start()
    flight = asyncio.get_running_loop().create_task(plant.run_until_done())
    try:
        try:
            await plant.wait_until(lambda p: p.autopilot.in_offboard, ENGAGE_TIMEOUT_S)
        except TimeoutError:
            raise SystemExit(
                f"bench_app: the {backend} app did not engage OFFBOARD within {ENGAGE_TIMEOUT_S:g} s "
                f"(see {work / f'app-{backend}.log'})"
            ) from None
        t0 = plant.clock.t_s + SETTLE_S
        await plant.wait_until(lambda p: p.clock.t_s >= t0, 2.0 * SETTLE_S)
        clock.recording = True
        cpu0, wall0 = app.cpu_times(), time.perf_counter()
        psutil.cpu_percent()  # the machine's load is measured from here
        rss_mb = []
        left_offboard = False
        for k in range(1, math.ceil(window_s / RSS_SAMPLE_S) + 1):
            t_k = t0 + min(k * RSS_SAMPLE_S, window_s)
            await plant.wait_until(lambda p, t_k=t_k: p.clock.t_s >= t_k, 2.0 * RSS_SAMPLE_S)
            rss_mb.append(app.memory_info().rss / 2**20)
            left_offboard |= not plant.autopilot.in_offboard
        cpu1, wall1 = app.cpu_times(), time.perf_counter()
        clock.recording = False
        sim_s = plant.clock.t_s - t0
        machine_percent = psutil.cpu_percent()
    finally:
        flight.cancel()
        if proc.returncode is None:
            proc.terminate()  # SIGTERM: the app's orderly shutdown
        if limiting is not None:
            limiting.cancel()  # it lets the app run on (SIGCONT) as it ends
            limits = await limiting
        rc = await asyncio.wait_for(proc.wait(), 30.0)
        await copier
        await plant.stop()
        log.close()
    busy_s = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
    wall_s = wall1 - wall0
    stamps = [t for t, _, _ in clock.setpoints]
    by_stamp = latency_by_stamp_s(clock)
    by_order = latency_by_order_s(clock)
    gaps = np.diff(stamps).tolist()
    return {
        "lockstep": lockstep,
        "window_s": round(wall_s, 2),
        "window_sim_s": round(sim_s, 2),
        "speedup": round(sim_s / wall_s, 2),
        "states": len(clock.states),
        "setpoints": len(clock.setpoints),
        "answered_by_stamp": len(by_stamp),
        "answered_by_order": len(by_order),
        "latency_by_stamp_ms": percentiles_ms(by_stamp),
        "latency_by_order_ms": percentiles_ms(by_order),
        "setpoint_interval_ms": percentiles_ms(gaps),
        "setpoint_gaps_over_2_periods": sum(g > GAP_LIMIT_S for g in gaps),
        "plant_lag_ms": None if lockstep else percentiles_ms(plant_lag_s(clock)),
        "cpu_percent": round(100.0 * busy_s / wall_s, 2),
        "rss_mb": round(max(rss_mb), 1),
        "offboard_throughout": not left_offboard,
        "refused_setpoints": dict(plant.refused),
        "app_exit_code": rc,
        "machine_busy_percent_of_2_cores": machine_percent,  # everything running, this bench too
        **({"law": law} if law != "paper" else {}),
        **({"limiter": limits} if limiting is not None else {}),
    }


# The least any answering process can do: a blocking UDP echo (its port on the first line).
ECHO_SERVER = """
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    data, addr = s.recvfrom(2048)
    s.sendto(data, addr)
"""
ECHO_BYTES = 63  # a MAVLink 2 LOCAL_POSITION_NED packet


class _EchoClient(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.reply: asyncio.Future[float] | None = None

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.reply is not None and not self.reply.done():
            self.reply.set_result(time.perf_counter())


async def echo_round_trip(duration_s: float) -> dict[str, float | None]:
    """The machine's floor for the state-to-setpoint latency: a datagram every 20 ms (the
    plant's pacing, asyncio) to an echo in another process, round trip. Lost replies count
    as not answered (timeout 0.5 s)."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-c", ECHO_SERVER, stdout=asyncio.subprocess.PIPE
    )
    assert proc.stdout is not None
    port = int(await asyncio.wait_for(proc.stdout.readline(), 30.0))
    loop = asyncio.get_running_loop()
    transport, client = await loop.create_datagram_endpoint(_EchoClient, remote_addr=("127.0.0.1", port))
    rtt = []
    try:
        start = time.perf_counter()
        for k in range(round(duration_s / 0.02)):
            await asyncio.sleep(max(0.0, start + 0.02 * k - time.perf_counter()))
            client.reply = loop.create_future()
            t_sent = time.perf_counter()
            transport.sendto(bytes(ECHO_BYTES))
            with contextlib.suppress(TimeoutError):
                rtt.append(await asyncio.wait_for(client.reply, 0.5) - t_sent)
    finally:
        transport.close()
        proc.kill()
        await proc.wait()
    return percentiles_ms(rtt)


# The other floor: a Python process that only reads the clock, in a loop; every gap between two
# reads is time it was not running (the VM or the kernel took the core). JSON on one line.
STALL_PROBE = """
import json, sys, time
duration = float(sys.argv[1])
gaps = []
t_end = time.perf_counter() + duration
last = time.perf_counter()
while last < t_end:
    now = time.perf_counter()
    if now - last > 1e-3:
        gaps.append(now - last)
    last = now
print(json.dumps(gaps))
"""


async def stall_probe(duration_s: float) -> dict[str, Any]:
    """A busy loop in its own process for duration_s: its stalls over 1 ms (max, p99 of those,
    how many over 2 setpoint periods). What no process on this machine can do better than."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-c", STALL_PROBE, str(duration_s), stdout=asyncio.subprocess.PIPE
    )
    out, _ = await proc.communicate()
    gaps = json.loads(out)
    return {
        **percentiles_ms(gaps),
        "over_2_periods": sum(g > GAP_LIMIT_S for g in gaps),
        "stalled_fraction": round(sum(gaps) / duration_s, 5),
        "seconds": duration_s,
    }


async def lockstep_speedup(work: Path) -> dict[str, Any]:
    """`companion demo` without its figures: sim time / wall time in lockstep."""
    cfg = load_config(PAPER_CONFIG)
    scenario = load_scenario(find_scenario(DEFAULT_SCENARIO))
    cfg = replace(cfg, law=replace(cfg.law, R=scenario.R))
    work.mkdir(parents=True, exist_ok=True)
    flight = await fly(Flight(scenario, cfg, "px4", lockstep=True, log_dir=work))
    wall = flight.report["wall"]
    return {
        "scenario": scenario.name,
        "sim_s": flight.report["duration_s"],
        "wall_s": wall["elapsed_s"],
        "speedup": wall["speedup_achieved"],
        "lockstep_timeouts": wall["lockstep_timeouts"],
    }


def estimator_us() -> dict[str, float]:
    """Median update cost per model from bench_estimator.py's results (run it first)."""
    if not ESTIMATOR_RESULTS.exists():
        raise SystemExit(f"{ESTIMATOR_RESULTS} missing: run bench/bench_estimator.py first")
    r = json.loads(ESTIMATOR_RESULTS.read_text())
    return {m: round(r[m]["cost"]["update_median_us"], 1) for m in ("ctrv", "imm")}


def table(r: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """(what, goal, measured, pass/fail) rows; the machine's floor of the same run beside the app."""

    def row(what: str, value: float | None, unit: str, goal: float | None = None, op: str = "<"):
        shown = "n/a" if value is None else f"{value:g} {unit}".strip()
        if goal is None:
            return (what, "-", shown, "-")
        ok = value is not None and {"<": value < goal, "<=": value <= goal, ">=": value >= goal}[op]
        return (what, f"{op} {goal:g} {unit}".strip(), shown, "pass" if ok else "FAIL")

    rows = [
        row("law.compute per call", r.get("law_us"), "us", LAW_US_MAX),
        row("limits.apply per call", r.get("limits_us"), "us", LIMITS_US_MAX),
        row("estimator update, imm (default)", r["estimator_us"]["imm"], "us", ESTIMATOR_US_MAX),
        row("estimator update, ctrv", r["estimator_us"]["ctrv"], "us"),
    ]
    echo, stalls = r["echo_round_trip_ms"], r["stall_probe_ms"]
    limit_ms = 1000.0 * GAP_LIMIT_S
    rows += [
        ("floor: UDP echo round trip p50 / p99 / max", "-",
         f"{echo['p50']} / {echo['p99']} / {echo['max']} ms", "-"),
        (f"floor: busy-loop stall max / p99 / over {limit_ms:g} ms", "-",
         f"{stalls['max']} / {stalls['p99']} ms / {stalls['over_2_periods']}", "-"),
    ]  # fmt: skip
    gc_ms, call_us = r.get("gc_full_collection_ms"), r.get("mavsdk_set_velocity_body_us")
    if gc_ms is not None:  # bench_stream.py: what a full collection costs, and what freezing leaves
        rows.append((f"full GC pass, {gc_ms['objects']} objects: unfrozen / frozen", "-",
                     f"{gc_ms['unfrozen']} / {gc_ms['frozen']} ms", "-"))  # fmt: skip
    if call_us is not None:
        rows.append(("MAVSDK setpoint call CPU: asyncio wrapper / direct", "-",
                     f"{call_us['wrapper']} / {call_us['direct']} us", "-"))  # fmt: skip
    for b in BACKENDS:
        run = r["app_runs"][b]
        gaps = run["setpoint_interval_ms"]
        answer = run["latency_by_stamp_ms" if b == "pymavlink" else "latency_by_order_ms"]
        rows += [
            row(f"setpoint gap max, {b}", gaps["max"], "ms", limit_ms, "<="),
            (f"setpoint gap p99 / gaps over {limit_ms:g} ms, {b}", "-",
             f"{gaps['p99']} ms / {run['setpoint_gaps_over_2_periods']}", "-"),
            row(f"state->setpoint p50, {b}", answer["p50"], "ms"),
            row(f"state->setpoint p99, {b}", answer["p99"], "ms", LATENCY_P99_MS_MAX),
            row(f"state->setpoint max, {b}", answer["max"], "ms", ANSWER_MAX_MS_MAX, "<="),
        ]  # fmt: skip
    for b in BACKENDS:
        cpu = r["app_runs"][b]["cpu_percent"]
        rows.append(row(f"app CPU at 50 Hz, {b}", cpu, "% core", CPU_PERCENT_MAX))
        rows.append(row(f"  x{PI_SLOWDOWN:g}: Raspberry Pi estimate", round(PI_SLOWDOWN * cpu, 1), "% core"))
        rows.append(row(f"app RSS, {b}", r["app_runs"][b]["rss_mb"], "MB"))
    rows.append(row("lockstep speed-up (demo)", r["lockstep_speedup"], "x", LOCKSTEP_SPEEDUP_MIN, ">="))
    rows.append(row("  app in its own process", r["lockstep"]["app_process"]["speedup"], "x"))
    return rows


def print_table(r: dict[str, Any]) -> None:
    rows = [("what", "goal", "measured", "result"), *table(r)]
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)))
    load = r["machine_load"]
    print(f"\nmachine: {r.get('machine', '?')}; load average before/after {load['loadavg_before']} / "
          f"{load['loadavg_after']} (other processes were running: numbers under load)")  # fmt: skip


async def measure(window_s: float, work: Path) -> dict[str, Any]:
    floor = await echo_round_trip(window_s / 2.0)
    stalls = await stall_probe(window_s / 4.0)
    runs = {b: await fly_app_process(b, window_s, work / b) for b in BACKENDS}
    lockstep = await lockstep_speedup(work / "lockstep")
    lockstep["app_process"] = await fly_app_process("pymavlink", window_s, work / "lockstep-process", True)
    return {"app_runs": runs, "lockstep": lockstep, "echo_round_trip_ms": floor, "stall_probe_ms": stalls}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--window-s", type=float, default=WINDOW_S, help="measured wall time per backend")
    p.add_argument("--work", default="out/bench", help="the app's config and logs (default out/bench)")
    args = p.parse_args(argv)
    est = estimator_us()
    loadavg_before = [round(x, 2) for x in os.getloadavg()]
    m = asyncio.run(measure(args.window_s, Path(args.work)))
    runs = m["app_runs"]
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    results.update(
        {
            "estimator_us": est,
            "latency_ms": {
                "pymavlink": _p50_p99_max(runs["pymavlink"]["latency_by_stamp_ms"]),
                "mavsdk": _p50_p99_max(runs["mavsdk"]["latency_by_order_ms"]),
            },
            "setpoint_interval_ms": _p50_p99_max(runs["pymavlink"]["setpoint_interval_ms"]),
            "cpu_percent_at_50hz": runs["pymavlink"]["cpu_percent"],
            "rss_mb": runs["pymavlink"]["rss_mb"],
            "lockstep_speedup": m["lockstep"]["speedup"],
            "app_runs": runs,
            "lockstep": m["lockstep"],
            "echo_round_trip_ms": m["echo_round_trip_ms"],
            "stall_probe_ms": m["stall_probe_ms"],
            "machine_load": {
                "loadavg_before": loadavg_before,
                "loadavg_after": [round(x, 2) for x in os.getloadavg()],
                "cores": psutil.cpu_count(),
            },
        }
    )
    RESULTS.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print_table(results)
    return 0 if all(row[3] != "FAIL" for row in table(results)) else 1


def _p50_p99_max(d: dict[str, Any]) -> dict[str, float | None]:
    return {"p50": d["p50"], "p99": d["p99"], "max": d["max"]}


if __name__ == "__main__":
    sys.exit(main())
