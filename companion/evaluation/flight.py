"""A flight: the app and sim_bridge's Plant in one process over UDP, flown to the scenario's end.

`Flight` describes one (the scenario, the plant's flavour, the app's configuration, how the
plant and the app run and are wired); `fly` flies it and gives back a `FlightResult`: the
plant's ground-truth report, the app and the plant as they ended. `companion demo`, the
evaluation harness's ``--plant mavlink`` and the tests that need a whole flight all fly one.

In lockstep each 20 ms plant step waits for the setpoint that answers its state, and the app
runs on the vehicle's clock (``tracker.clock = "vehicle"``: its timeouts, watchdog, command
waits and the predictive law's solver), so a flight is deterministic, loaded host or not, and
takes seconds; otherwise the plant runs at ``speedup`` times the wall clock, and so does the app.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from companion.app import App, Bringup
from companion.assembly import make_app
from companion.config import Config
from companion.values import CameraConfig
from sim_bridge import Plant, PlantConfig
from sim_bridge.scenario import Scenario

SIM_POINTING_NOISE_DEG = 0.05  # the plant's angles are exact; keep the covariance well-conditioned
TRACE_NAME = "trace.csv"  # the plant's ground-truth trace in a flight's log_dir (`companion plot` reads it)
# A lockstep plant's wait for each answer (wall s) where the flight must repeat exactly: a guard
# against an app that died, not a pace; a step it ends is counted (report: wall.lockstep_timeouts).
LOCKSTEP_GUARD_S = 2.0

PlantHook = Callable[[Plant, App], Awaitable[None]]


@dataclass(frozen=True, slots=True)
class Flight:
    """One flight: what is flown, by which app configuration, on which plant, wired how.

    The app's configuration is taken as it is but for its link (udpin on app_port) and its
    flavour (autopilot); its camera is the scenario's, calibrated (calibrated_camera).
    """

    scenario: Scenario
    config: Config
    autopilot: str = "px4"  # the plant's flavour, and the app's
    # The plant.
    lockstep: bool = False  # each step waits for the app's answer (answer_timeout_s at most)
    speedup: float = 10.0  # plant time per wall time; in lockstep it only scales a plant_freeze's stall
    start_airborne: bool = True  # at the scenario's altitude, armed, in the hold mode
    answer_timeout_s: float = PlantConfig().answer_timeout_s  # wall time; longer on a loaded machine
    # The app.
    backend: str = "pymavlink"  # or "mavsdk" (wall-clocked: no lockstep)
    engage: bool = True  # switch to OFFBOARD / GUIDED when tracking
    bringup: Bringup | None = None  # arm and take off first (with start_airborne false)
    detections: str | None = None  # a second MAVLink endpoint for detections, as `companion run`'s
    live: bool | None = False  # the telemetry's live line (None: when stderr is a terminal)
    log_dir: Path | None = None  # the app's mavlink.tlog and controller.csv, the plant's TRACE_NAME
    # The wiring: port 0 picks a free one.
    app_port: int = 0  # the app listens (udpin) here
    plant_port: int = 0  # the plant listens here and sends to the app
    plant_out_extra: tuple[str, ...] = ()  # "host:port"s that get the plant's output too


@dataclass(slots=True)
class FlightResult:
    report: dict[str, Any]  # the plant's ground-truth report (sim_bridge.report), to its end or the cut
    app: App
    plant: Plant
    cut_short: bool = False  # the app stopped before the scenario's end (a signal): the report so far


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


async def fly(flight: Flight, plant_hook: PlantHook | None = None) -> FlightResult:
    """Fly the plant and the app together to the scenario's end.

    plant_hook(plant, app), if given, runs alongside the flight (tests use it to watch or inject)
    and is cancelled at its end.
    """
    app_port = flight.app_port
    if app_port == 0 and flight.backend == "mavsdk":
        app_port = _free_udp_port()  # MAVSDK cannot tell which port it bound
    # The plant's address is known before the app listens: pinned, a vehicle already sending to
    # the app's port (a PX4 SITL on 14540) is never taken for it, whichever speaks first.
    plant_port = flight.plant_port or _free_udp_port()
    app = _make_app(flight, app_port)
    app.backend.pin_vehicle_peer(("127.0.0.1", plant_port))
    loop = asyncio.get_running_loop()
    app_task = loop.create_task(app.run())
    started = loop.create_task(app.started.wait())
    await asyncio.wait({app_task, started}, return_when=asyncio.FIRST_COMPLETED)
    if app_task.done():
        started.cancel()
        app_task.result()  # raises the app's start failure
        raise RuntimeError("the app stopped before it started")
    if app_port == 0:
        app_port = app.backend.vehicle.transport.local_address[1]  # type: ignore[attr-defined]
    plant = Plant(flight.scenario, _plant_config(replace(flight, plant_port=plant_port), app_port))
    log_dir = flight.log_dir
    await plant.start(trace_path=log_dir / TRACE_NAME if log_dir is not None else None)
    hook = loop.create_task(plant_hook(plant, app)) if plant_hook is not None else None
    flown = loop.create_task(plant.run_until_done())
    try:
        await asyncio.wait({flown, app_task}, return_when=asyncio.FIRST_COMPLETED)
        cut_short = not flown.done()
        if cut_short:
            # Stopped by a signal: a lockstep plant would wait out the rest of the scenario for
            # answers that no longer come (2 minutes of a 60 s turn), and call the car lost.
            flown.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await flown
        report = plant.report() if cut_short else flown.result()
    finally:
        if hook is not None:
            hook.cancel()
        flown.cancel()
        app.stop.set()
        await app_task
        await plant.stop()
    return FlightResult(report, app, plant, cut_short)


def _make_app(flight: Flight, app_port: int) -> App:
    """The app as `companion run` assembles it, on udpin app_port, with the flight's flavour
    and the scenario's calibrated camera; in lockstep on the vehicle's clock."""
    cfg = flight.config
    cfg = replace(
        cfg,
        vehicle=replace(cfg.vehicle, connect=f"udpin://127.0.0.1:{app_port}", autopilot=flight.autopilot),
        camera=calibrated_camera(cfg.camera, flight.scenario),
        tracker=replace(cfg.tracker, clock="vehicle") if flight.lockstep else cfg.tracker,
    )
    f = flight
    return make_app(cfg, f.backend, f.detections, f.engage, f.log_dir, f.bringup, f.live)


def _plant_config(flight: Flight, app_port: int) -> PlantConfig:
    return PlantConfig(
        autopilot=flight.autopilot,
        listen=f"udp:127.0.0.1:{flight.plant_port}",
        out=(f"127.0.0.1:{app_port}", *flight.plant_out_extra),
        speedup=flight.speedup,
        lockstep=flight.lockstep,
        start_airborne=flight.start_airborne,
        answer_timeout_s=flight.answer_timeout_s,
    )


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
