"""`companion demo`: the plant (sim_bridge) and the tracker in one process, MAVLink over UDP.

What `make demo` runs. The plant starts airborne in its hold mode, the tracker streams,
engages (OFFBOARD / GUIDED) and tracks; at the scenario's end the plant's ground-truth report
is printed and checked against the paper's bounds (docs/law.md: d in [R, R + R_max] and
|e2| <= theta_max after settle_s, the target in view), figures go to --out. The exit code is 1
if the target was lost (out of view longer than the plant's loss rule); a bound exceeded
otherwise is a warning, and an error (exit 1) with --strict. The bounds are the paper's claims
on its ideal kinematics; on the calibrated autopilot models the paper's law can exceed them
(docs/plant.md), and `companion paper` checks them on the paper's own vehicle. SIGINT or
SIGTERM stops the flight at once: no report, no verdict, exit 130 (EXIT_INTERRUPTED).

By default the plant runs in lockstep with the tracker (each 20 ms step waits for the setpoint
that answers its state, up to LOCKSTEP_GUARD_S of wall time) and the app runs on the vehicle's
clock, so a run is deterministic, on a loaded machine too, and takes seconds; --speedup N runs
the plant and the app on the wall clock instead. Ports: the SITL defaults (app 14540, plant
14580) when free, else any free port; --port and --plant-port choose. The app takes the
autopilot only at its plant's address (pinned before it listens), so a PX4 SITL already sending
to 14540 is dropped (`rx_wrong_address`), whichever speaks first. The flight is companion.evaluation.flight's,
the bounds companion.evaluation.bounds'.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import socket
from dataclasses import replace
from pathlib import Path

from companion.commands import plot as cmd_plot
from companion.commands.run import add_common, setup_logging
from companion.config import load_config
from companion.errors import EXIT_INTERRUPTED, UsageError
from companion.evaluation.bounds import PAPER_CONFIG, paper_bounds, violations
from companion.evaluation.flight import LOCKSTEP_GUARD_S, Flight, fly
from sim_bridge.scenario import find_scenario, load_scenario

log = logging.getLogger("companion")

DEFAULT_SCENARIO = "sudden-turn"
PX4_PORTS = (14540, 14580)  # the app's udpin port, the plant's (PX4 SITL's offboard link)
ARDUPILOT_PORTS = (14550, 5760)  # ArduPilot's UDP out, its TCP SERIAL0 (the app uses UDP)
MAVSDK_SPEEDUP = 2.0  # the MAVSDK path is wall-clocked; PX4's 1 s offboard timeout = 0.5 s wall


def port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _demo_flight(args: argparse.Namespace, out: Path) -> Flight:
    """The flight the command line asks for: the scenario with its R, lockstep unless --speedup
    (or the mavsdk backend), the SITL ports where free, logs in out."""
    cfg = load_config(args.config or PAPER_CONFIG)
    scenario = load_scenario(find_scenario(args.scenario))
    if args.speedup is not None and not (math.isfinite(args.speedup) and 0.1 <= args.speedup <= 1000.0):
        raise UsageError(f"--speedup {args.speedup}: expected a number in [0.1, 1000]")
    speedup = args.speedup
    if speedup is None and args.backend == "mavsdk":
        speedup = MAVSDK_SPEEDUP  # MAVSDK stamps setpoints itself: no lockstep
    default_app, default_plant = PX4_PORTS if args.autopilot == "px4" else ARDUPILOT_PORTS
    app_port = args.port if args.port is not None else (default_app if port_free(default_app) else 0)
    plant_port = (
        args.plant_port if args.plant_port is not None else (default_plant if port_free(default_plant) else 0)
    )
    return Flight(
        scenario,
        replace(cfg, law=replace(cfg.law, R=scenario.R)),
        args.autopilot,
        lockstep=speedup is None,
        speedup=speedup or 1.0,
        answer_timeout_s=LOCKSTEP_GUARD_S,
        backend=args.backend,
        live=None,
        log_dir=out,
        app_port=app_port,
        plant_port=plant_port,
    )


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    flight = _demo_flight(args, out)
    scenario, cfg = flight.scenario, flight.config
    out.mkdir(parents=True, exist_ok=True)
    setup_logging(args.verbose)
    log.info(
        "demo: scenario %s (%.0f s), %s flavour, %s", scenario.name, scenario.duration_s,
        flight.autopilot, "lockstep" if flight.lockstep else f"speed-up {flight.speedup:g}x",
    )  # fmt: skip
    result = asyncio.run(fly(flight))
    if result.cut_short:
        log.warning(
            "demo interrupted (%s) at t = %.1f s of %.0f s: no report, no verdict",
            result.app.interrupted_by or "stopped", result.plant.clock.t_s, scenario.duration_s,
        )  # fmt: skip
        return EXIT_INTERRUPTED
    report = result.report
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
    timeouts = report["wall"]["lockstep_timeouts"]
    if timeouts:
        log.warning("lockstep: %d steps went on without the app's answer: not reproducible", timeouts)
    if report["lost_events"] > 0:
        log.error("the target was lost %d time(s)", report["lost_events"])
    return 1 if report["lost_events"] > 0 or (bad and args.strict) else 0


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="fly a scenario: plant and tracker in one process over UDP")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, metavar="NAME|FILE",
                   help=f"scenario name or file (default {DEFAULT_SCENARIO})")  # fmt: skip
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="the plant's flavour, and the app's (default px4)")  # fmt: skip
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
