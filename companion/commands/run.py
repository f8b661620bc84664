"""`companion run`: track a target over MAVLink against a real or simulated autopilot."""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

from companion import recordings
from companion.app import Bringup
from companion.assembly import BACKENDS, check_links, make_app
from companion.config import Config, TelemetryConfig, load_config
from companion.errors import UsageError

log = logging.getLogger("companion")


def setup_logging(verbose: bool) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(message)s",
    )


def config_from_args(args: argparse.Namespace) -> Config:
    cfg = load_config(args.config)
    if args.connect:
        cfg = replace(cfg, vehicle=replace(cfg.vehicle, connect=args.connect))
    if getattr(args, "autopilot", None):
        cfg = replace(cfg, vehicle=replace(cfg.vehicle, autopilot=args.autopilot))
    return cfg


def recording_dir(
    tm: TelemetryConfig, log_dir: str | None, no_record: bool, now_utc: datetime
) -> Path | None:
    """Where this run records, said in the log: `--log-dir` or `telemetry.log_dir` exactly, else
    a new dated folder under `telemetry.flights_dir` after the oldest are pruned to the cap; None
    for no recording. A default root that cannot be written is a warning, not a grounded vehicle."""
    if no_record:
        log.info("recording: off (--no-record)")
        return None
    if log_dir or tm.log_dir:
        path = Path(log_dir or tm.log_dir)
        log.info("recording: into %s (overwriting what a run left there)", path)
        return path
    if not tm.flights_dir:
        log.info('recording: off (telemetry.flights_dir = "")')
        return None
    root = Path(tm.flights_dir)
    try:
        for f in recordings.prune(root, tm.keep_mb):
            log.info("recording: deleted %s (%.1f MB) to keep %s under %g MB",
                     f.path, f.size_bytes / recordings.MB, root, tm.keep_mb)  # fmt: skip
        path = recordings.new_flight(root, now_utc)
    except OSError as exc:
        log.warning("recording: off, %s cannot be written (%s); set telemetry.flights_dir or --log-dir",
                    root, exc)  # fmt: skip
        return None
    log.info("recording: into %s", path)
    return path


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    if args.takeoff is not None and not args.arm:
        raise UsageError("--takeoff ALT needs --arm (the app never arms by itself)")
    if args.takeoff is not None and not (math.isfinite(args.takeoff) and 1.0 <= args.takeoff <= 500.0):
        raise UsageError(f"--takeoff {args.takeoff}: expected a height in [1, 500] m")
    if args.arm and args.takeoff is None:
        raise UsageError("--arm needs --takeoff ALT")
    check_links(cfg, args.backend, cfg.vehicle.connect, args.detections)
    setup_logging(args.verbose)
    log_dir = recording_dir(cfg.telemetry, args.log_dir, args.no_record, datetime.now(UTC))
    bringup = Bringup(args.takeoff) if args.arm else None
    # Its own process: the app may tune the collector for the stream (App.freeze_gc).
    app = make_app(cfg, args.backend, args.detections, args.engage, log_dir, bringup, freeze_gc=True)
    # Until a HEARTBEAT arrives nothing else is logged: say what is awaited, and where.
    log.info(
        "waiting for the autopilot (sysid %d, compid %d) on %s",
        cfg.vehicle.sysid,
        cfg.vehicle.compid,
        cfg.vehicle.connect,
    )
    try:
        return asyncio.run(app.run())
    finally:
        dated = log_dir is not None and not (args.log_dir or cfg.telemetry.log_dir)
        if dated and app.tracker.vehicle_t_s is None and recordings.discard(log_dir):
            # nothing was flown: `companion plot` must not pick an empty flight as the newest
            log.info("recording: no vehicle state came; %s removed", log_dir)


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="TOML configuration (see configs/default.toml)")
    p.add_argument("--backend", choices=BACKENDS, default="pymavlink", help="MAVLink backend")
    p.add_argument("-v", "--verbose", action="store_true", help="debug log")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("run", help="track a target over MAVLink (offboard body velocity)")
    p.add_argument("--connect", metavar="URL", help="vehicle link, e.g. udpin://0.0.0.0:14540")
    p.add_argument("--detections", metavar="URL", help="a second MAVLink endpoint for detections")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"),
                   help="the flavour (default: vehicle.autopilot, auto: by HEARTBEAT)")  # fmt: skip
    p.add_argument("--engage", action="store_true", help="switch to OFFBOARD/GUIDED when tracking")
    p.add_argument("--arm", action="store_true", help="SITL: arm (with --takeoff)")
    p.add_argument("--takeoff", type=float, metavar="ALT", help="SITL: take off to ALT m, then track")
    record = p.add_mutually_exclusive_group()
    record.add_argument(
        "--log-dir",
        metavar="DIR",
        help="record into DIR exactly (not a dated folder in telemetry.flights_dir)",
    )
    record.add_argument("--no-record", action="store_true", help="write no tlog or controller.csv")
    add_common(p)
    p.set_defaults(func=run)
