"""The app assembled from its configuration: the backend named, the tracker, telemetry.

`companion run`, the demo's and the evaluation's flights and the tests build it here, the same
way: a bad link URL or a detections peer without its link is a UsageError before anything opens.
"""

from __future__ import annotations

from pathlib import Path

from companion.app import App, Bringup
from companion.clocks import Clock, make_clock
from companion.config import Config
from companion.errors import UsageError
from companion.mavlink.backend import Backend
from companion.mavlink.url import parse_url
from companion.telemetry import Telemetry
from companion.tracker import Tracker, make_estimator

BACKENDS = ("pymavlink", "mavsdk")


def check_links(cfg: Config, name: str, connect: str, detections: str | None) -> None:
    """A bad URL, a detections peer without its link, a signing key on mavsdk: UsageError,
    before anything opens (or a flight folder is made for a run that cannot start)."""
    parse_url(connect)
    if detections is not None:
        if cfg.detections.peer and parse_url(detections).kind != "udpin":
            raise UsageError(
                f"detections.peer = {cfg.detections.peer!r}: only for a udpin --detections link "
                f"(a {parse_url(detections).kind} link has one peer already)"
            )
    elif cfg.detections.peer:
        raise UsageError(
            f"detections.peer = {cfg.detections.peer!r}: it pins the --detections link's sender, "
            "and there is no --detections link"
        )
    if name == "mavsdk" and cfg.vehicle.signing_key is not None:
        raise UsageError("vehicle.signing_key: the mavsdk backend does not sign; use --backend pymavlink")


def make_backend(
    cfg: Config,
    name: str,
    connect: str,
    detections: str | None,
    log_dir: Path | None,
    clock: Clock | None = None,
) -> Backend:
    check_links(cfg, name, connect, detections)
    if name == "mavsdk":
        from companion.mavlink.mavsdk_backend import MavsdkBackend  # the C++ library loads lazily

        return MavsdkBackend(cfg, connect, detections, log_dir, clock)
    from companion.mavlink.pymavlink_backend import PymavlinkBackend

    return PymavlinkBackend(cfg, connect, detections, log_dir, clock)


def make_app(
    cfg: Config,
    backend_name: str = "pymavlink",
    detections: str | None = None,
    engage: bool = False,
    log_dir: Path | None = None,
    bringup: Bringup | None = None,
    live: bool | None = None,
    freeze_gc: bool = False,
) -> App:
    clock = make_clock(cfg.tracker.clock)  # one for the backend's stamps and the app's waits
    backend = make_backend(cfg, backend_name, cfg.vehicle.connect, detections, log_dir, clock)
    tracker = Tracker(cfg, make_estimator(cfg), engage=engage)
    return App(backend, tracker, Telemetry(log_dir, live), bringup, freeze_gc, clock)
