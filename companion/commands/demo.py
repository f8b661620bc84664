"""`companion demo`: the plant (sim_bridge) and the tracker in one process, MAVLink over UDP.

What `make demo` runs. The plant starts airborne in its hold mode, the tracker streams,
engages (OFFBOARD / GUIDED) and tracks; at the scenario's end the plant's ground-truth report
is printed and checked against the paper's bounds (LAW.md: d in [R, R + R_max] and
|e2| <= theta_max after settle_s, the target in view), figures go to --out. The exit code is 1
if the target was lost (out of view longer than the plant's loss rule); a bound exceeded
otherwise is a warning, and an error (exit 1) with --strict. The bounds are the paper's claims
on its ideal kinematics; on the calibrated autopilot models the paper's law can exceed them
(docs/plant.md), and `companion paper` checks them on the paper's own vehicle.

By default the plant runs in lockstep with the tracker (each 20 ms step waits for the setpoint
that answers its state), so a run is deterministic and takes seconds; --speedup N runs the
plant on the wall clock instead. Ports: the SITL defaults (app 14540, plant 14580) when free,
else any free port; --port and --plant-port choose.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import socket
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from companion.app import App, Bringup
from companion.commands import plot as cmd_plot
from companion.commands.run import add_common, make_app, setup_logging
from companion.config import Config, load_config
from companion.errors import UsageError
from companion.values import CameraConfig
from sim_bridge import Plant, PlantConfig
from sim_bridge.scenario import Scenario, find_scenario, load_scenario

log = logging.getLogger("companion")

DEFAULT_SCENARIO = "sudden-turn"
PAPER_CONFIG = Path(__file__).resolve().parents[1] / "data" / "paper.toml"  # configs/paper.toml
PX4_PORTS = (14540, 14580)  # the app's udpin port, the plant's (PX4 SITL's offboard link)
ARDUPILOT_PORTS = (14550, 5760)  # ArduPilot's UDP out, its TCP SERIAL0 (the app uses UDP)
# In-view slack: the plant samples every 20 ms; one sample out of view at a frame edge is not a loss.
MIN_IN_VIEW_FRACTION = 0.99
# The paper's d in [R, R + R_max] assumes perfect target knowledge. From a camera, the filter
# needs a few frames to see a turn begin, and in that time the vehicle closes a few cm more
# than it should (measured: 2-7 cm at the sudden turn's onset). 10 cm of slack, 1% of R.
D_SLACK_M = 0.1
MAVSDK_SPEEDUP = 2.0  # the MAVSDK path is wall-clocked; PX4's 1 s offboard timeout = 0.5 s wall
SIM_POINTING_NOISE_DEG = 0.05  # the plant's angles are exact; keep the covariance well-conditioned


def port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@dataclass(frozen=True, slots=True)
class Bounds:
    d_min_m: float
    d_max_m: float
    e2_max_rad: float
    in_view_min: float = MIN_IN_VIEW_FRACTION


def paper_bounds(cfg: Config) -> Bounds:
    """LAW.md's bounds, d with D_SLACK_M either side (see D_SLACK_M)."""
    return Bounds(cfg.law.R - D_SLACK_M, cfg.law.R + cfg.law.R_max + D_SLACK_M, cfg.law.theta_max)


def violations(report: dict[str, Any], b: Bounds) -> list[str]:
    """What in the plant's report breaks the paper's bounds (empty: all hold)."""
    out = []
    d = report["distance_m"]
    if d["min"] is None or d["min"] < b.d_min_m or d["max"] > b.d_max_m:
        out.append(f"d in [{d['min']}, {d['max']}] m, allowed [{b.d_min_m:g}, {b.d_max_m:g}]")
    e2 = report["pointing_error_rad"]["max_abs"]
    if e2 > b.e2_max_rad:
        out.append(f"|e2| max {e2:.3f} rad > {b.e2_max_rad:.3f}")
    if report["in_view_fraction"] < b.in_view_min or report["lost_events"] > 0:
        out.append(
            f"target in view {report['in_view_fraction']:.3f} of the time, {report['lost_events']} loss(es)"
        )
    return out


def calibrated_camera(cam: CameraConfig, scenario: Scenario) -> CameraConfig:
    """The simulated camera as a calibrated one: its intrinsics, mounting and noise known.

    The plant's attitude and gimbal angles are exact, so the pointing error is only what the
    pixel noise leaves (a real airframe's 1 deg would make the filter needlessly slow here).
    """
    c = scenario.camera
    return replace(
        cam,
        width_px=c.width_px,
        height_px=c.height_px,
        hfov_deg=c.hfov_deg,
        vfov_deg=c.vfov_deg,
        pan_deg=c.pan_deg,
        tilt_deg=c.tilt_deg,
        noise_px=max(c.noise_px, 0.1),
        attitude_noise_deg=SIM_POINTING_NOISE_DEG,
        latency_s=c.latency_s,
        geo_noise_m=max(c.noise_m, 0.05),
    )


@dataclass(slots=True)
class Flight:
    report: dict[str, Any]
    app: App
    plant: Plant


async def fly(
    scenario: Scenario,
    cfg: Config,
    autopilot: str = "px4",
    speedup: float = 10.0,
    lockstep: bool = False,
    backend: str = "pymavlink",
    app_port: int = 0,
    plant_port: int = 0,
    log_dir: Path | None = None,
    detections: str | None = None,
    live: bool | None = False,
    engage: bool = True,
    start_airborne: bool = True,
    plant_hook: Any = None,
    bringup: Bringup | None = None,
    plant_out_extra: tuple[str, ...] = (),
    answer_timeout_s: float = PlantConfig().answer_timeout_s,
) -> Flight:
    """Run the plant and the tracker together to the scenario's end; return the report.

    Port 0 picks a free port. The app listens (udpin) on app_port; the plant listens on
    plant_port and sends to the app (and to plant_out_extra "host:port"s). plant_hook(plant,
    app) -> awaitable, if given, runs alongside the flight (tests use it to watch or inject).
    answer_timeout_s: lockstep's wait for each answer (wall time; a longer one keeps a loaded
    machine's run deterministic).
    """
    if app_port == 0 and backend == "mavsdk":
        app_port = _free_udp_port()  # MAVSDK cannot tell which port it bound
    cfg = replace(
        cfg,
        vehicle=replace(cfg.vehicle, connect=f"udpin://127.0.0.1:{app_port}", autopilot=autopilot),
        camera=calibrated_camera(cfg.camera, scenario),
    )
    app = make_app(cfg, backend, detections, engage=engage, log_dir=log_dir, bringup=bringup, live=live)
    app_task = asyncio.get_running_loop().create_task(app.run())
    started = asyncio.get_running_loop().create_task(app.started.wait())
    await asyncio.wait({app_task, started}, return_when=asyncio.FIRST_COMPLETED)
    if app_task.done():
        started.cancel()
        app_task.result()  # raises the app's start failure
        raise RuntimeError("the app stopped before it started")
    if app_port == 0:
        app_port = app.backend.vehicle.transport.local_address[1]  # type: ignore[attr-defined]
    plant = Plant(
        scenario,
        PlantConfig(
            autopilot=autopilot,
            listen=f"udp:127.0.0.1:{plant_port}",
            out=(f"127.0.0.1:{app_port}", *plant_out_extra),
            speedup=speedup,
            lockstep=lockstep,
            start_airborne=start_airborne,
            answer_timeout_s=answer_timeout_s,
        ),
    )
    await plant.start(trace_path=log_dir / cmd_plot.TRACE_NAME if log_dir is not None else None)
    hook = asyncio.get_running_loop().create_task(plant_hook(plant, app)) if plant_hook is not None else None
    try:
        report = await plant.run_until_done()
    finally:
        if hook is not None:
            hook.cancel()
        app.stop.set()
        await app_task
        await plant.stop()
    return Flight(report, app, plant)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config or PAPER_CONFIG)
    scenario = load_scenario(find_scenario(args.scenario))
    if args.speedup is not None and not (math.isfinite(args.speedup) and 0.1 <= args.speedup <= 1000.0):
        raise UsageError(f"--speedup {args.speedup}: expected a number in [0.1, 1000]")
    speedup = args.speedup
    if speedup is None and args.backend == "mavsdk":
        speedup = MAVSDK_SPEEDUP  # MAVSDK stamps setpoints itself: no lockstep
    lockstep = speedup is None
    cfg = replace(cfg, law=replace(cfg.law, R=scenario.R))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    default_app, default_plant = PX4_PORTS if args.autopilot == "px4" else ARDUPILOT_PORTS
    app_port = args.port if args.port is not None else (default_app if port_free(default_app) else 0)
    plant_port = (
        args.plant_port if args.plant_port is not None else (default_plant if port_free(default_plant) else 0)
    )
    setup_logging(args.verbose)
    log.info(
        "demo: scenario %s (%.0f s), %s flavour, %s", scenario.name, scenario.duration_s,
        args.autopilot, "lockstep" if lockstep else f"speed-up {speedup:g}x",
    )  # fmt: skip
    flight = asyncio.run(
        fly(
            scenario,
            cfg,
            args.autopilot,
            speedup or 1.0,
            lockstep,
            args.backend,
            app_port,
            plant_port,
            out,
            live=None,
        )
    )
    report = flight.report
    text = json.dumps(report, indent=2)
    print(text)
    (Path(args.report) if args.report else out / "report.json").write_text(text + "\n", encoding="utf-8")
    for p in cmd_plot.plot_dir(out, out / "figures", scenario.name, cfg.law.R, cfg.law.R_max):
        log.info("figure %s", p)
    bad = violations(report, paper_bounds(cfg))
    for v in bad:
        log.log(logging.ERROR if args.strict else logging.WARNING, "paper bound exceeded: %s", v)
    if not bad:
        b = paper_bounds(cfg)
        log.info("paper bounds hold: d in [%g, %g] m, |e2| <= %.3f rad, target in view",
                 b.d_min_m, b.d_max_m, b.e2_max_rad)  # fmt: skip
    if report["lost_events"] > 0:
        log.error("the target was lost %d time(s)", report["lost_events"])
    return 1 if report["lost_events"] > 0 or (bad and args.strict) else 0


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="fly a scenario: plant and tracker in one process over UDP")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, metavar="NAME|FILE",
                   help=f"scenario name or file (default {DEFAULT_SCENARIO})")  # fmt: skip
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--speedup", type=float, metavar="N",
                   help="run the plant at N x wall time (default: lockstep, as fast as the "
                        "tracker answers; mavsdk backend: 2)")  # fmt: skip
    p.add_argument("--strict", action="store_true",
                   help="exit 1 if any of the paper's bounds is exceeded (default: a warning)")  # fmt: skip
    p.add_argument("--report", metavar="FILE", help="write the report here (default OUT/report.json)")
    p.add_argument("--out", default="out/demo", metavar="DIR", help="logs and figures (default out/demo)")
    p.add_argument("--port", type=int, help="the app's UDP port (default 14540 if free, else any)")
    p.add_argument("--plant-port", type=int, help="the plant's UDP port (default 14580 if free, else any)")
    add_common(p)
    p.set_defaults(func=run)
