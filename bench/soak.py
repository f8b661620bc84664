"""Soak: the app (its own process, `companion run`) flies the lockstep plant for a long
simulated time through a FaultRelay, with random target manoeuvres and injected faults.

Measured: the app's resident memory (psutil, sampled on plant time) and its least-squares
slope after a warm-up, the longest wall-clock gap between setpoints the app sent (from its
.tlog), the faults injected, and how the app and the plant ended. Pass/fail limits below.

Run: `make soak` (30 min simulated, a few minutes of wall time; writes bench/soak_results.json)
or `.venv/bin/python bench/soak.py --sim-s 1800 --out bench/soak_results.json`.
tests/test_soak.py runs a short version in `make test`.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import math
import os
import random
import socket
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
import numpy as np
import psutil
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.evaluation.bounds import PAPER_CONFIG
from companion.evaluation.flight import calibrated_camera
from companion.values import CameraConfig
from sim_bridge import Plant, PlantConfig, Scenario, load_scenario
from sim_bridge.faults import FaultRelay
from sim_bridge.models.target import Segment
from sim_bridge.scenario import Event

ROOT = Path(__file__).resolve().parents[1]
BASE_SCENARIO = ROOT / "sim_bridge" / "data" / "sudden-turn.toml"
# PX4 leaves OFFBOARD after COM_OF_LOSS_T = 1 s without a setpoint; the app's own stream
# must never come near it, faults or not.
MAX_SETPOINT_GAP_S = 0.25
MAX_RSS_SLOPE_MB_PER_H = 20.0  # of simulated time; a leak of one object per step is far more
RSS_SAMPLE_S = 5.0  # plant time between memory samples
WARMUP_FRACTION = 0.2  # allocator and caches settle first: the slope is fitted after this
FAULT_GAP_S = (20.0, 50.0)  # plant time between faults
FAULTS = ("stall", "cut", "shuffle", "storm", "junk", "false_hit", "stale_state", "plant_freeze")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def random_scenario(sim_s: float, seed: int) -> Scenario:
    """Legs of 4-20 s at 1-8 m/s turning up to 25 deg/s, with plant freezes sprinkled in."""
    rng = random.Random(seed)
    base = load_scenario(BASE_SCENARIO)
    legs, t = [], 0.0
    while t < sim_s:
        d = rng.uniform(4.0, 20.0)
        yaw = math.radians(rng.uniform(-25.0, 25.0)) if rng.random() < 0.6 else 0.0
        legs.append(Segment(d, rng.uniform(1.0, 8.0), yaw, accel=rng.uniform(0.5, 2.0)))
        t += d
    target = replace(base.target, segments=tuple(legs), speed=3.0)
    return replace(base, name="soak", duration_s=sim_s, settle_s=10.0, seed=seed, target=target)


def app_config_text(scenario: Scenario) -> str:
    """configs/paper.toml plus the simulated camera's calibration (see cmd_demo)."""
    cam = calibrated_camera(CameraConfig(), scenario)
    lines = ["", "[camera]"]
    for name in CameraConfig.__slots__:  # type: ignore[attr-defined]
        value = getattr(cam, name)
        lines.append(f"{name} = {list(value) if isinstance(value, tuple) else repr(value)}")
    return PAPER_CONFIG.read_text(encoding="utf-8") + "\n".join(lines) + "\n"


@dataclass(slots=True)
class Soak:
    plant: Plant
    relay: FaultRelay
    app: psutil.Process
    app_port: int
    rng: random.Random
    rss: list[tuple[float, float]] = field(default_factory=list)  # (plant s, MB)
    faults: dict[str, int] = field(default_factory=dict)


async def _at(plant: Plant, t_s: float) -> None:
    await plant.wait_until(lambda p: p.clock.t_s >= t_s or p.done.is_set(), timeout_s=600.0)


async def sample_memory(s: Soak) -> None:
    for k in itertools.count():
        await _at(s.plant, k * RSS_SAMPLE_S)
        if s.plant.done.is_set():
            return
        s.rss.append((s.plant.clock.t_s, s.app.memory_info().rss / 2**20))


async def inject_faults(s: Soak) -> None:
    """One random fault every FAULT_GAP_S of plant time."""
    plant, relay, rng = s.plant, s.relay, s.rng
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    camera = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    junk_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t = 15.0
    try:
        while True:
            t += rng.uniform(*FAULT_GAP_S)
            await _at(plant, t)
            if plant.done.is_set():
                return
            kind = rng.choice([k for k in FAULTS if k != "plant_freeze"])  # freezes are events
            s.faults[kind] = s.faults.get(kind, 0) + 1
            f = relay.faults
            if kind in ("stall", "cut"):
                setattr(f, "hold" if kind == "stall" else "cut", True)
                await asyncio.sleep(1.0)  # a 1 s wall-clock stall or outage (< link_timeout_s)
                relay.release() if kind == "stall" else setattr(f, "cut", False)
            elif kind in ("shuffle", "storm"):
                if kind == "shuffle":
                    f.duplicate_p, f.reorder_p = 0.2, 0.1
                else:
                    f.storm = {mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_IMAGE_STATUS: 66}  # ~1 kHz
                await _at(plant, plant.clock.t_s + 8.0)
                f.duplicate_p, f.reorder_p, f.storm = 0.0, 0.0, {}
            elif kind == "junk":
                for _ in range(2000):
                    junk_sock.sendto(rng.randbytes(rng.randrange(1, 280)), ("127.0.0.1", s.app_port))
            elif kind == "false_hit":
                msg = camera.camera_tracking_image_status_encode(1, 1, 1, 0.02, 0.03, 0, 0, 0, 0, 0)
                relay.inject(msg.pack(camera))
            else:
                ms = max(0, plant.clock.time_boot_ms - 5000)
                msg = vehicle.local_position_ned_encode(ms, 400.0, -300.0, -10.0, 0.0, 0.0, 0.0)
                relay.inject(msg.pack(vehicle))
    finally:
        junk_sock.close()


def setpoint_gaps_s(tlog: Path) -> list[float]:
    conn = mavutil.mavlink_connection(str(tlog))
    stamps = []
    while (m := conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        stamps.append(m._timestamp)
    return [b - a for a, b in itertools.pairwise(stamps)]


def rss_slope_mb_per_h(samples: list[tuple[float, float]]) -> float:
    kept = samples[int(WARMUP_FRACTION * len(samples)) :]
    if len(kept) < 3:
        return math.nan
    t, mb = np.array(kept).T
    return float(np.polyfit(t / 3600.0, mb, 1)[0])


async def soak(sim_s: float, out_dir: Path, seed: int = 1) -> dict[str, Any]:
    """Run one soak; returns the measurements (see the module docstring)."""
    rng = random.Random(seed)
    scenario = random_scenario(sim_s, seed)
    freezes = [
        Event(rng.uniform(20.0, sim_s - 5.0), "plant_freeze", 1.0) for _ in range(max(1, int(sim_s // 300)))
    ]
    scenario = replace(scenario, events=tuple(sorted(freezes, key=lambda e: e.at_s)))
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = out_dir / "soak.toml"
    cfg.write_text(app_config_text(scenario), encoding="utf-8")
    port = free_udp_port()
    cmd = [sys.executable, "-m", "companion.commands.cli", "run", "--config", str(cfg), "--autopilot", "px4",
           "--connect", f"udpin://127.0.0.1:{port}", "--engage", "--log-dir", str(out_dir)]  # fmt: skip
    log = (out_dir / "app.log").open("wb")
    proc = await asyncio.create_subprocess_exec(*cmd, stdout=log, stderr=log)
    relay = FaultRelay(("127.0.0.1", 0), ("127.0.0.1", port), seed)
    await relay.start()
    plant = Plant(
        scenario,
        PlantConfig(
            autopilot="px4",
            listen="udp:127.0.0.1:0",
            out=(f"127.0.0.1:{relay.plant_side_port}",),
            lockstep=True,
            start_airborne=True,
        ),
    )
    await plant.start()
    relay.plant_addr = ("127.0.0.1", plant.bound_port or 0)
    s = Soak(plant, relay, psutil.Process(proc.pid), port, rng)
    loop = asyncio.get_running_loop()
    tasks = [loop.create_task(sample_memory(s)), loop.create_task(inject_faults(s))]
    wall0 = loop.time()
    try:
        report = await plant.run_until_done()
    finally:
        for task in tasks:
            task.cancel()
        proc.terminate()  # SIGTERM: the app's orderly shutdown
        rc = await asyncio.wait_for(proc.wait(), 30.0)
        await plant.stop()
        relay.close()
        log.close()
    wall_s = loop.time() - wall0
    gaps = setpoint_gaps_s(out_dir / "mavlink.tlog")
    text = (out_dir / "app.log").read_text(encoding="utf-8", errors="replace")
    result = {
        "sim_s": sim_s,
        "wall_s": round(wall_s, 1),
        "seed": seed,
        "app_exit_code": rc,
        "app_tracebacks": text.count("Traceback"),
        "app_link_lost": text.count("-> LINK_LOST"),
        "setpoints_sent": len(gaps) + 1,
        "max_setpoint_gap_s": round(max(gaps), 4) if gaps else None,
        "rss_mb_first_last": [round(s.rss[0][1], 1), round(s.rss[-1][1], 1)] if s.rss else None,
        "rss_slope_mb_per_sim_h": round(rss_slope_mb_per_h(s.rss), 2),
        "rss_samples": len(s.rss),
        "faults_injected": dict(sorted(s.faults.items())) | {"plant_freeze": len(freezes)},
        "relay": dict(sorted(relay.counters.items())),
        "plant": {
            "setpoints_received": report["setpoints_received"],
            "offboard_fraction": report["offboard_fraction"],
            "in_view_fraction": report["in_view_fraction"],
            "distance_m": report["distance_m"],
            "lockstep_timeouts": report["wall"]["lockstep_timeouts"],
        },
    }
    return result


def failures(r: dict[str, Any]) -> list[str]:
    """The soak's pass/fail limits."""
    out = []
    if r["app_exit_code"] != 0 or r["app_tracebacks"] or r["app_link_lost"]:
        app = (r["app_exit_code"], r["app_tracebacks"], r["app_link_lost"])
        out.append("app: exit {}, {} tracebacks, {} link losses".format(*app))
    if r["max_setpoint_gap_s"] is None or r["max_setpoint_gap_s"] > MAX_SETPOINT_GAP_S:
        out.append(f"setpoint gap {r['max_setpoint_gap_s']} s > {MAX_SETPOINT_GAP_S} s")
    if not abs(r["rss_slope_mb_per_sim_h"]) <= MAX_RSS_SLOPE_MB_PER_H:
        out.append(f"RSS slope {r['rss_slope_mb_per_sim_h']} MB/h > {MAX_RSS_SLOPE_MB_PER_H}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sim-s", type=float, default=1800.0, help="simulated seconds (default 1800)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--work", default="out/soak", help="the app's logs (default out/soak)")
    p.add_argument("--out", help="write the results JSON here")
    args = p.parse_args(argv)
    r = asyncio.run(soak(args.sim_s, Path(args.work), args.seed))
    r["failures"] = failures(r)
    text = json.dumps(r, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    return 1 if r["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
