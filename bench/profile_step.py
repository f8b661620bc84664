"""Where a lockstep step's time goes: the demo's flight (plant and app in one process), with the
thread CPU time of the app's and the plant's parts summed per 50 Hz step (issue 22 item 1).

Each part is timed inclusively (a part inside another is counted in both), with
``time.thread_time_ns`` (CPU time: a loaded machine's waiting is not in it), by wrapping the
function in this process only; nothing in the app or the plant knows. The wall time is split
too, by who ran each event-loop callback: the plant (its task and its socket's reads), the app
(every other callback), the loop itself (select and its bookkeeping, on CPU) and waiting (wall
time off CPU). ``--cprofile FILE`` also writes a cProfile of the whole flight (CPU clock) for
pstats.

Run: `.venv/bin/python bench/profile_step.py [--law paper|predictive] [--split-only] [--cprofile out.prof]`.
"""

from __future__ import annotations

import argparse
import asyncio
import asyncio.events
import collections
import cProfile
import functools
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega

import companion.estimation.estimator as estimator
import companion.mavlink.decode as decode
import companion.mavlink.link as link
import companion.mavlink.tlog as tlog
import companion.tracker as tracker
import companion.tracking.control_step as control_step
import companion.tracking.intake as intake
import sim_bridge.autopilot.base as autopilot_base
import sim_bridge.models.camera as camera
import sim_bridge.models.gimbal as gimbal
import sim_bridge.models.target as target
import sim_bridge.report as plant_report
import sim_bridge.server as server
import sim_bridge.world as world
from companion.commands.demo import DEFAULT_SCENARIO
from companion.config import load_config
from companion.evaluation.bounds import PAPER_CONFIG
from companion.evaluation.flight import Flight, fly
from sim_bridge import load_scenario
from sim_bridge.scenario import find_scenario

# (owner, function, what it is): the app's receive path holds the whole app step
PARTS: tuple[tuple[Any, str, str], ...] = (
    (link.MavlinkLink, "_on_data", "app: a datagram received, all it leads to"),
    (link.MavlinkLink, "_frame_message", "app: checked frame to message"),
    (decode.Decoder, "decode", "app: MAVLink message to event"),
    (intake.DetectionIntake, "on_detection", "app: detection intake (estimate, update)"),
    (tracker.Tracker, "_step", "app: control step (estimate, law, limits)"),
    (estimator.TargetEstimator, "estimate", "app: estimator.estimate"),
    (estimator.TargetEstimator, "update", "app: estimator.update"),
    (control_step.ControlStep, "_law", "app: the law's step"),
    (link.MavlinkLink, "send", "app: pack and send (pymavlink)"),
    (link.MavlinkLink, "send_fields", "app: pack and send (frames.Encoder)"),
    (tlog.TlogWriter, "write", "app: tlog"),
    (server.Plant, "_emit", "plant: streams built, packed, sent"),
    (server.Plant, "_build", "plant: a stream's messages built"),
    (server.Plant, "_send_detection", "plant: a detection built and sent"),
    (server.Plant, "_send", "plant: a message packed and sent"),
    (server._UdpLink, "send", "plant: sendto"),
    (server.Plant, "_on_bytes", "plant: input parsed and handled"),
    (server.Plant, "_handle", "plant: a message handled"),
    (server.Plant, "_step", "plant: world step, observe, trace"),
    (world.World, "step", "plant: autopilot, airframe, gimbal, target"),
    (autopilot_base.Autopilot, "step", "plant: autopilot and airframe (sub-steps)"),
    (gimbal.Gimbal, "step", "plant: gimbal"),
    (target.TargetModel, "step", "plant: target"),
    (world.World, "observe", "plant: camera, ground truth"),
    (world, "in_view", "plant: in view (projection)"),
    (camera.CameraModel, "capture", "plant: camera capture"),
    (plant_report.GroundTruth, "record", "plant: ground truth sample"),
    (plant_report.TraceWriter, "write", "plant: trace row"),
    (ardupilotmega.MAVLink, "parse_buffer", "both: pymavlink parse_buffer"),
)


def _timed(
    f: Callable[..., Any], key: str, acc: collections.Counter[str], calls: collections.Counter[str]
) -> Any:
    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.thread_time_ns()
        try:
            return f(*args, **kwargs)
        finally:
            acc[key] += time.thread_time_ns() - t0
            calls[key] += 1

    return wrapper


def _owner(handle: asyncio.events.Handle) -> str:
    """Who an event-loop callback works for: the plant's task or socket, else the app."""
    owner = getattr(handle._callback, "__self__", None)
    if isinstance(owner, asyncio.Task):
        return "plant" if owner.get_coro().__qualname__.startswith("Plant.") else "app"
    protocol = getattr(owner, "_protocol", None)
    return "plant" if isinstance(protocol, server._UdpLink) else "app"


def _attribute_callbacks(acc: collections.Counter[str]) -> None:
    """Sum each event-loop callback's CPU time under its owner (``_owner``)."""
    run = asyncio.events.Handle._run

    def timed_run(handle: asyncio.events.Handle) -> None:
        t0 = time.thread_time_ns()
        try:
            run(handle)
        finally:
            acc[_owner(handle)] += time.thread_time_ns() - t0

    asyncio.events.Handle._run = timed_run  # type: ignore[method-assign]


def flight(law: str, log_dir: Path) -> Flight:
    """The lockstep demo's flight (bench_app.lockstep_speedup's) with the given law."""
    cfg = load_config(PAPER_CONFIG)
    scenario = load_scenario(find_scenario(DEFAULT_SCENARIO))
    cfg = replace(cfg, law_name=law, law=replace(cfg.law, R=scenario.R))
    return Flight(scenario, cfg, "px4", lockstep=True, log_dir=log_dir)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--law", default="paper", help="paper (default), predictive, ...")
    p.add_argument("--cprofile", metavar="FILE", help="also write a cProfile of the flight (CPU clock)")
    p.add_argument(
        "--split-only",
        action="store_true",
        help="time no parts, only the split (the parts' timers cost ~1 us a call)",
    )
    args = p.parse_args(argv)
    acc: collections.Counter[str] = collections.Counter()
    calls: collections.Counter[str] = collections.Counter()
    for owner, name, key in () if args.split_only else PARTS:
        setattr(owner, name, _timed(getattr(owner, name), key, acc, calls))
    owners: collections.Counter[str] = collections.Counter()
    _attribute_callbacks(owners)
    prof = cProfile.Profile(time.process_time) if args.cprofile else None
    with tempfile.TemporaryDirectory() as work:
        cpu0, wall0 = time.thread_time_ns(), time.perf_counter()
        if prof is not None:
            prof.enable()
        result = asyncio.run(fly(flight(args.law, Path(work))))
        if prof is not None:
            prof.disable()
            prof.dump_stats(args.cprofile)
        cpu_s, wall_s = (time.thread_time_ns() - cpu0) / 1e9, time.perf_counter() - wall0
    r = result.report
    steps = r["setpoints_received"]
    print(
        f"law {args.law}: {r['duration_s']:g} s simulated, {steps} setpoints; load average "
        f"{os.getloadavg()[0]:.1f}\n  CPU {cpu_s:.2f} s ({1e6 * cpu_s / steps:.0f} us per step): "
        f"{r['duration_s'] / cpu_s:.1f}x on CPU time; wall {wall_s:.2f} s, lockstep speed-up "
        f"{r['wall']['speedup_achieved']}x, lockstep timeouts {r['wall']['lockstep_timeouts']}"
    )
    loop_s = cpu_s - (owners["plant"] + owners["app"]) / 1e9
    split = {**{k: owners[k] / 1e9 for k in ("app", "plant")}, "loop": loop_s, "waiting": wall_s - cpu_s}
    print("  wall time per simulated second: " + ", ".join(
        f"{k} {1e3 * v / r['duration_s']:.1f} ms" for k, v in split.items()
    ))  # fmt: skip
    print(f"  {'part (inclusive)':46s} {'us/step':>8s} {'calls':>7s} {'us/call':>8s}")
    for _, _, key in () if args.split_only else PARTS:
        n = calls[key]
        per_call = acc[key] / 1e3 / n if n else 0.0
        print(f"  {key:46s} {acc[key] / 1e3 / steps:8.0f} {n:7d} {per_call:8.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
