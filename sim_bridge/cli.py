"""`sim-bridge`: run the MAVLink loopback plant from the command line.

Bad input (scenario, options, a port in use) is one line on stderr and an exit code: 2 for
bad usage or a bad scenario, 1 when the plant cannot run; never a traceback.

SIGINT (Ctrl-C) or SIGTERM ends the run at the step it is in: the report and trace of what
was flown are written (the report's ``stopped_by`` names the signal), the summary printed,
exit 0. The handlers are installed whatever the plant inherited: a shell script's ``&`` starts
it with SIGINT ignored.

On TCP (ArduPilot's default, tcp:0.0.0.0:5760) the scenario's clock starts when the first
client connects, as ArduCopter SITL waits for its SERIAL0 client: the car does not drive off
before the app is there, whichever is started first.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import importlib.metadata
import json
import math
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sim_bridge.report import write_report
from sim_bridge.scenario import Scenario, ScenarioError, find_scenario, load_scenario
from sim_bridge.server import Plant, PlantConfig, parse_listen, parse_out
from sim_bridge.signing import load_key

EXIT_USAGE = 2
EXIT_RUNTIME = 1


def _version() -> str:
    try:
        return importlib.metadata.version("companion-tracker")  # the distribution that ships it
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-bridge",
        description="MAVLink 2 loopback plant: a PX4 or ArduPilot multicopter, camera, gimbal and target.",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    p.add_argument("--scenario", required=True, metavar="NAME|FILE", help="scenario TOML or its name")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="which autopilot the plant stands in for (default px4)")  # fmt: skip
    p.add_argument(
        "--listen",
        metavar="URL",
        help="udp:HOST:PORT or tcp:HOST:PORT, or as the app writes it, udpin://HOST:PORT, tcp://HOST:PORT "
        "(default: px4 udp:0.0.0.0:14580, ardupilot tcp:0.0.0.0:5760)",
    )
    p.add_argument(
        "--out",
        metavar="HOST:PORT",
        action="append",
        help="UDP destination for all output, repeatable "
        "(default: px4 127.0.0.1:14540, ardupilot 127.0.0.1:14550)",
    )
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speedup", type=float, default=1.0, metavar="N", help="plant time N x wall time")
    pace.add_argument("--lockstep", action="store_true", help="step only after the client's answer")
    p.add_argument("--answer-timeout", type=float, default=0.05, metavar="S", help="lockstep wait, wall s")
    p.add_argument("--airborne", action="store_true", help="start armed and hovering at [vehicle].alt")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration_s")
    p.add_argument("--report", metavar="FILE.json", help="write the ground-truth report")
    p.add_argument("--trace", metavar="FILE.csv", help="write the time series")
    p.add_argument("--signing-key", metavar="HEX|FILE", help="MAVLink 2 signing key: 64 hex digits or a file")
    return p


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


async def run_until_stopped(
    scenario: Scenario,
    config: PlantConfig,
    report_path: str | Path | None,
    trace_path: str | Path | None,
    on_started: Callable[[Plant], None],
) -> dict[str, Any]:
    """The scenario flown to its end or to a SIGINT / SIGTERM; its report (written if asked)."""
    loop = asyncio.get_running_loop()
    plant = Plant(scenario, config)
    stopped_by: list[str] = []
    flown: asyncio.Task[dict[str, Any]] | None = None

    def on_signal(sig: signal.Signals) -> None:
        if not stopped_by:
            stopped_by.append(sig.name)
            print(f"sim-bridge: {sig.name}: stopping at t = {plant.clock.t_s:.2f} s", file=sys.stderr)
        if flown is not None:
            flown.cancel()

    for sig in STOP_SIGNALS:  # replaces an inherited SIG_IGN as well
        loop.add_signal_handler(sig, on_signal, sig)
    try:
        await plant.start(trace_path)
        on_started(plant)
        flown = loop.create_task(plant.run_until_done())
        if stopped_by:  # a signal while the sockets opened
            flown.cancel()
        try:
            report = await flown
        except asyncio.CancelledError:
            if not stopped_by:
                raise
            report = plant.report() | {"stopped_by": stopped_by[0]}
    finally:
        for sig in STOP_SIGNALS:
            loop.remove_signal_handler(sig)
        await plant.stop()
    if report_path is not None:
        write_report(report, report_path)
    return report


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        scenario = load_scenario(find_scenario(args.scenario))
        if args.listen is not None:
            parse_listen(args.listen)
        for o in args.out or ():
            parse_out(o)
        for flag, value in (("--speedup", args.speedup), ("--answer-timeout", args.answer_timeout)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{flag} {value}: must be a finite number > 0")
        if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0.0):
            raise ValueError(f"--duration {args.duration}: must be a finite number > 0")
        config = PlantConfig(
            autopilot=args.autopilot,
            listen=args.listen,
            out=tuple(args.out) if args.out else None,
            speedup=args.speedup,
            lockstep=args.lockstep,
            answer_timeout_s=args.answer_timeout,
            start_airborne=args.airborne,
            duration_s=args.duration,
            signing_key=load_key(args.signing_key) if args.signing_key else None,
            wait_for_client=True,  # on TCP only, as ArduCopter SITL's SERIAL0
        )
    except (ScenarioError, ValueError) as exc:
        print(f"sim-bridge: error: {exc}", file=sys.stderr)
        return EXIT_USAGE

    def started(plant: Plant) -> None:
        waits = "; the scenario starts when a TCP client connects" if plant.tcp else ""
        print(f"sim-bridge: {args.autopilot} plant up, port {plant.bound_port}{waits}", file=sys.stderr)

    # A stand-in for SITL streams at 50 Hz: one full collection of this process's start-up heap
    # would hold a state back 0.1 s or more (bench/bench_stream.py), so that heap is frozen.
    gc.collect()
    gc.freeze()
    try:
        report = asyncio.run(run_until_stopped(scenario, config, args.report, args.trace, started))
    except OSError as exc:
        print(f"sim-bridge: error: cannot open the endpoint ({exc.strerror or exc})", file=sys.stderr)
        return EXIT_RUNTIME
    except KeyboardInterrupt:  # before the handlers were installed
        return 130
    summary = {
        k: report[k]
        for k in ("scenario", "autopilot", "duration_s", "distance_m", "offboard_fraction", "stopped_by")
        if k in report
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
