"""The asyncio shell around the pure core: backend events -> tracker -> actions -> backend.

One receive path per link (the backend's transports call back into the loop, nothing polls),
one timer at setpoint_rate_hz for the watchdog and the link timeout, the backend's 1 Hz
HEARTBEAT. The timer, the bring-up's waits and every time handed to the tracker are on the
clock ``[tracker] clock`` names (companion.clocks): the wall clock on a real flight, the
vehicle's time in a lockstep simulation. The control step itself runs inside the tracker on each new
LOCAL_POSITION_NED. Commands that wait for an ACK run as tasks so the stream never stalls.
SIGINT/SIGTERM: the tracker's shutdown actions (zero setpoint, hold mode if in control),
then exit 0. A vehicle link whose stream ends (serial device unplugged, TCP closed) stops the
app the same way and run() raises RuntimeFailure naming it (exit 1).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import signal
from dataclasses import dataclass
from typing import Any

from companion import actions as act
from companion import events as ev
from companion import tracker as tr
from companion.clocks import Clock, WallClock
from companion.errors import RuntimeFailure
from companion.mavlink.backend import Backend
from companion.mavlink.flavours import Flavour, flavour_named
from companion.telemetry import Telemetry

log = logging.getLogger("companion")

SHUTDOWN_TIMEOUT_S = 5.0  # the hold-mode request at shutdown gets this long, retries included
# Counted but not errors: messages for other components (a GCS, a camera on the vehicle link),
# from another address (a router and the SITL both sending), of ids outside the dialect.
IGNORED = (
    "rx_filtered_source",
    "rx_wrong_address",
    "vehicle_rx_unknown",
    "rx_detection_wrong_address",
    "rx_param_other_component",
)
NO_ACK = "no COMMAND_ACK"  # the backends' reason for a command nobody answered
SILENCE_HINT_S = 5.0  # no autopilot HEARTBEAT this long after the link opened: say what to check
# MAV_SEVERITY (0 EMERGENCY, 1 ALERT, 2 CRITICAL, 3 ERROR, 4 WARNING, 5 NOTICE, 6 INFO, 7 DEBUG)
# -> logging level: one table for the app's own notices (logged, and sent as STATUSTEXT with the
# same severity) and for the autopilot's STATUSTEXT. logging has no NOTICE: INFO.
LOG_LEVELS = (
    logging.CRITICAL,
    logging.CRITICAL,
    logging.CRITICAL,
    logging.ERROR,
    logging.WARNING,
    logging.INFO,
    logging.INFO,
    logging.DEBUG,
)
GCS_MAX_SEVERITY = 6  # DEBUG (the periodic summary) stays off the ground station, as off the console


def freeze_startup_heap() -> None:
    """Keep the collector's full passes out of the 50 Hz stream: what is alive before the links
    open (modules, configuration, codecs: about 1e5 objects) is collected once and frozen
    (gc.freeze: never scanned again). A full pass over that heap stops the process for 0.1 s
    or more (bench/bench_stream.py); frozen, nothing of it is left. The run itself keeps
    little, so the young passes stay rare and short."""
    gc.collect()
    gc.freeze()


def log_level(severity: int) -> int:
    """The logging level of a MAV_SEVERITY (out-of-range values clamp to EMERGENCY / DEBUG)."""
    return LOG_LEVELS[min(max(severity, 0), len(LOG_LEVELS) - 1)]


@dataclass(frozen=True, slots=True)
class Bringup:
    """--arm --takeoff ALT: arm and take off before tracking (SITL)."""

    height_m: float
    timeout_s: float = 120.0
    readiness_wait_s: float = 60.0  # ArduPilot's EKF takes 16-42 s after boot


class App:
    """Wires a backend, a tracker and telemetry together; run() until a stop signal."""

    def __init__(
        self,
        backend: Backend,
        tracker: tr.Tracker,
        telemetry: Telemetry,
        bringup: Bringup | None = None,
        freeze_gc: bool = False,
        clock: Clock | None = None,
    ) -> None:
        self.backend = backend
        self.clock = clock or WallClock()  # the backend's: it stamps the events it delivers
        self.tracker = tracker
        self.telemetry = telemetry
        self.bringup = bringup
        self.freeze_gc = freeze_gc  # the app owns its process (companion run): freeze_startup_heap()
        self.stop = asyncio.Event()
        self.started = asyncio.Event()  # the links are open (a test or demo may start its plant)
        self.readiness = ev.ArmReadiness()
        self.heartbeat_seen = asyncio.Event()
        self.state_changed = asyncio.Event()  # set on every vehicle event the bring-up waits on
        self.height_m: float | None = None
        self._tasks: set[asyncio.Task[Any]] = set()
        self._awaited: set[asyncio.Task[Any]] = set()  # commands the shutdown waits for (hold, camera)
        self.closing = False
        self.link_failure: str | None = None  # the vehicle link ended for good: run() raises it
        self.interrupted_by: str | None = None  # the signal that stopped the app (SIGINT, SIGTERM)
        self.hold_result: tuple[bool, str] | None = None  # the shutdown's hold request: (acked, why not)
        self.bringup_stage = ""  # where --arm --takeoff is (said if it is cut short)

    # ---- events --------------------------------------------------------------------

    def on_event(self, e: ev.Event, now_s: float) -> None:
        """A backend's event: the tracker's to answer; the shell keeps what its bring-up and
        the log need."""
        match e:
            case ev.LocalPosition():
                self.height_m = self.tracker.home_down_m() - e.down_m
            case ev.Heartbeat():
                self.heartbeat_seen.set()
            case ev.ArmReadiness():
                self.readiness = self.readiness.merged(e)
            case ev.StatusText():
                log.log(log_level(e.severity), "autopilot: %s", e.text)
            case ev.LinkClosed():
                log.error("%s", e.text)
                self.link_failure = e.text
                self.stop.set()
        actions = self.tracker.handle(e, now_s)
        self.state_changed.set()
        self.execute(actions, now_s)

    def execute(self, actions: list[act.Action], now_s: float) -> None:
        for a in actions:
            match a:
                case act.Setpoint():
                    self.backend.send_setpoint(a)
                    self.telemetry.rate.sent(now_s)
                case act.Record():
                    self.telemetry.record(a, now_s)
                case act.NamedValues():
                    self.backend.named_values(a)
                case act.GimbalPoint():
                    self.backend.gimbal_point(a)
                case act.Notice():
                    level = log_level(a.severity)
                    if log.isEnabledFor(level):
                        self.telemetry.clear_line()
                        log.log(level, "%s", a.text)
                    if a.severity <= GCS_MAX_SEVERITY:
                        self.backend.statustext(a.text, a.severity)
                case act.RequestMode():
                    self._spawn_awaited(self._request_mode(a.kind))
                case act.CameraTrackPoint() | act.CameraStopTracking():
                    self._spawn_awaited(self._camera_command(a))
                case act.GimbalTake():
                    self._spawn(self._gimbal_take())
                case act.RequestGimbalInformation():
                    self.backend.request_gimbal_information()
                case act.RequestTerrainReports():
                    self.backend.request_terrain_reports(a.rate_hz)
                case act.ReadParams():
                    self.backend.read_params(a.names)
                case act.SendParam():
                    self.backend.param_value(a)

    def _spawn(self, coro: Any) -> asyncio.Task[Any]:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    def _spawn_awaited(self, coro: Any) -> None:
        """A command the shutdown waits for (SHUTDOWN_TIMEOUT_S at most) before it closes the link."""
        task = self._spawn(coro)
        self._awaited.add(task)
        task.add_done_callback(self._awaited.discard)

    def _flavour(self) -> Flavour | None:
        """The autopilot's flavour, once the tracker knows which autopilot it is."""
        ap = self.tracker.modes.autopilot
        return flavour_named(ap.name) if ap is not None else None

    def _tell(self, e: ev.Event) -> None:
        """The shell's own happening, to the tracker as an event."""
        now = self.clock.now_s()
        self.execute(self.tracker.handle(e, now), now)

    async def _request_mode(self, kind: str) -> bool:
        flavour = self._flavour()
        if flavour is None:
            return False
        ok, reason = await self.backend.set_mode(flavour, kind)
        if self.closing and kind == "hold":
            self.hold_result = (ok, reason)
        if not ok and not self.closing:
            self._tell(ev.CommandFailed(kind, reason))
        return ok

    async def _camera_command(self, a: act.CameraTrackPoint | act.CameraStopTracking) -> None:
        ok, reason = await self.backend.camera_command(a)
        kind = "track_point" if isinstance(a, act.CameraTrackPoint) else "stop_tracking"
        self._tell(ev.CameraCommandDone(kind, ok, reason))

    async def _gimbal_take(self) -> None:
        ok, reason = await self.backend.gimbal_take()
        if not ok:
            log.warning("gimbal: could not take control: %s", reason)

    async def _hint_if_silent(self) -> None:
        """After SILENCE_HINT_S without the autopilot's HEARTBEAT, once: what was heard and
        what to check (issue 21: `waiting for the autopilot`, then silence for ever)."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(SILENCE_HINT_S):
                await self.heartbeat_seen.wait()
                return
        vc = self.tracker.cfg.vehicle
        c = self.backend.counters()
        heard = c.get("vehicle_rx_messages", 0) + c.get("vehicle_rx_mavlink1", 0)
        what = [f"heard {heard} message(s)" if heard else "heard nothing"]
        if c.get("vehicle_rx_mavlink1", 0):
            what.append(f"{c['vehicle_rx_mavlink1']} of them MAVLink 1 (dropped)")
        if c.get("rx_filtered_source", 0):
            what.append(f"{c['rx_filtered_source']} from other sysid/compid")
        if c.get("rx_wrong_address", 0):
            what.append(f"{c['rx_wrong_address']} from another address")
        log.warning(
            "no HEARTBEAT from the autopilot (sysid %d, compid %d) on %s after %.0f s (%s); check:"
            " the port (PX4 SITL sends to 14540, ArduPilot SITL and MAVProxy to 14550), the"
            " direction (udpin listens for the autopilot to send first, udpout sends to it, tcp"
            " connects to its server), vehicle.sysid / vehicle.compid, and that it sends MAVLink 2",
            vc.sysid, vc.compid, vc.connect, SILENCE_HINT_S, ", ".join(what),
        )  # fmt: skip

    async def _timer(self) -> None:
        period = self.tracker.period_s
        while True:
            await self.clock.sleep(period)  # the watchdog's own period, on the app's clock
            now = self.clock.now_s()
            self.execute(self.tracker.on_timer(now), now)

    # ---- bring-up (SITL: --arm --takeoff) ---------------------------------------------

    async def _wait_for(self, what: str, cond: Any, timeout_s: float) -> None:
        """Until cond() holds, re-checked on each vehicle event; TimeoutError(what) after timeout_s."""
        deadline = self.clock.now_s() + timeout_s
        while not cond():
            remaining = deadline - self.clock.now_s()
            if remaining <= 0.0:
                raise TimeoutError(what)
            self.state_changed.clear()
            with contextlib.suppress(TimeoutError):
                await self.clock.wait_for(self.state_changed.wait(), remaining)

    def _offboard(self) -> bool:
        """The vehicle is in OFFBOARD/GUIDED, as its last HEARTBEAT says."""
        vm = self.tracker.vehicle_mode
        return vm is not None and vm.is_offboard

    async def _bringup(self, b: Bringup) -> None:
        t = self.tracker
        self._tell(ev.BringupStarted())
        self.bringup_stage = "waiting for the autopilot"
        await self.clock.wait_for(self.heartbeat_seen.wait(), b.timeout_s)
        flavour = self._flavour()
        assert flavour is not None  # set by the first heartbeat
        log.info("bring-up: waiting until %s can arm", flavour.name)
        self.bringup_stage = "before arming"
        await self._wait_for("HOME_POSITION", lambda: t.home is not None, b.timeout_s)
        try:
            await self._wait_for(
                "ready to arm", lambda: flavour.arm_blocker(self.readiness) is None, b.readiness_wait_s
            )
        except TimeoutError:
            # Not every autopilot build reports it (PX4's SYS_STATUS pre-arm bit is recent):
            # ask anyway; a refusal comes back with its reason and is retried.
            log.warning("bring-up: %s; trying to arm anyway", flavour.arm_blocker(self.readiness))
        for attempt in range(t.cfg.tracker.command_retries + 1):
            if flavour.name == "ardupilot":
                # GUIDED first (ArduCopter takes off only in GUIDED), confirmed in HEARTBEAT:
                # a fresh ArduPilot can revert it to STABILIZE as it finishes booting.
                ok, reason = await self.backend.set_mode(flavour, "offboard")
                if ok:
                    with contextlib.suppress(TimeoutError):
                        await self._wait_for("GUIDED in HEARTBEAT", self._offboard, 3.0)
                if not self._offboard():
                    log.warning("bring-up: GUIDED not confirmed (%s), retrying", reason or "reverted")
                    continue
            self.bringup_stage = "arming"
            ok, reason = await self.backend.arm()
            if not ok:
                log.warning("bring-up: arming refused: %s (attempt %d)", reason, attempt + 1)
                await self.clock.sleep(1.0)  # let the autopilot's state settle before asking again
                continue
            assert t.home is not None
            self.bringup_stage = f"armed, taking off to {b.height_m:g} m"
            ok, reason = await self.backend.takeoff(flavour, b.height_m, t.home.alt_m)
            if ok:
                break
            log.warning("bring-up: takeoff refused: %s (attempt %d)", reason, attempt + 1)
        else:
            raise TimeoutError("arm and takeoff refused after retries")
        await self._wait_for(
            "takeoff height", lambda: (self.height_m or 0.0) >= 0.9 * b.height_m, b.timeout_s
        )
        log.info("bring-up: at %.1f m; tracking", self.height_m or 0.0)
        self.bringup_stage = ""
        self._tell(ev.BringupDone())

    # ---- run -----------------------------------------------------------------------

    def _on_signal(self, sig: signal.Signals) -> None:
        self.interrupted_by = sig.name
        self.stop.set()

    def _say_safe_stop(self, hold_requested: bool) -> None:
        """At shutdown, whether the vehicle was handed back: the hold mode asked and answered
        (PX4 Hold, ArduCopter BRAKE), refused, unanswered, or not needed."""
        ap = self.tracker.modes.autopilot
        hold = ap.hold_mode if ap is not None else "the hold mode"
        if not hold_requested:
            if self.tracker.engaged:
                log.warning("safe stop: %s not requested (the link is gone): take the vehicle back", hold)
            else:
                log.info("safe stop: the app was not in command; no mode change")
        elif self.hold_result is None or self.hold_result[1].startswith(NO_ACK):
            log.warning(
                "safe stop: %s requested, no answer within %.0f s: take the vehicle back (RC or GCS)",
                hold, SHUTDOWN_TIMEOUT_S,
            )  # fmt: skip
        elif self.hold_result[0]:
            log.info("safe stop: %s requested and acknowledged", hold)
        else:
            log.warning(
                "safe stop: %s refused (%s): take the vehicle back (RC or GCS)", hold, self.hold_result[1]
            )

    async def _start_backend(self) -> bool:
        """Open the links; False if a stop came first (the opening is then cancelled)."""
        start = asyncio.get_running_loop().create_task(self.backend.start(self.on_event))
        stop_wait = asyncio.get_running_loop().create_task(self.stop.wait())
        try:
            await asyncio.wait({start, stop_wait}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stop_wait.cancel()
        if not start.done():
            start.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await start
            return False
        start.result()  # its failure, if it failed
        return True

    @staticmethod
    def _remove_signal_handlers(loop: asyncio.AbstractEventLoop) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self._on_signal, sig)
        if self.freeze_gc:
            freeze_startup_heap()  # before the links open: the collection itself takes 0.1 s or more
        try:
            opened = await self._start_backend()
        except BaseException:
            self._remove_signal_handlers(loop)
            raise
        if not opened:  # stopped while the link was still opening (a TCP autopilot not up yet)
            log.info("stopped before the link to the autopilot opened")
            await self.backend.close()
            self.telemetry.close()
            self._remove_signal_handlers(loop)
            return 0
        self.started.set()
        timer = self._spawn(self._timer())
        self._spawn(self._hint_if_silent())
        rc = 0
        try:
            if self.bringup is not None:
                bring = self._spawn(self._bringup(self.bringup))
                stop_wait = self._spawn(self.stop.wait())
                await asyncio.wait({bring, stop_wait}, return_when=asyncio.FIRST_COMPLETED)
                if bring.done() and bring.exception() is not None:
                    log.error("bring-up failed: %s", bring.exception())
                    rc = 1
                    self.stop.set()
                elif not bring.done() and self.bringup_stage:
                    height = f", at {self.height_m:.1f} m" if self.height_m is not None else ""
                    log.warning(
                        "bring-up cut short by %s (%s%s)",
                        self.interrupted_by or "a stop", self.bringup_stage, height,
                    )  # fmt: skip
            await self.stop.wait()
        finally:
            self.closing = True
            timer.cancel()
            last = self.tracker.shutdown()
            self.execute(last, self.clock.now_s())
            hold_asked = any(isinstance(a, act.RequestMode) and a.kind == "hold" for a in last)
            pending = [t for t in self._awaited if not t.done()]
            if pending and self.link_failure is None:  # nobody can answer on a dead link
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(asyncio.gather(*pending), SHUTDOWN_TIMEOUT_S)
            self._say_safe_stop(hold_asked and self.link_failure is None)
            for task in list(self._tasks):
                task.cancel()
            for task in list(self._tasks):
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task
            log.info("%s", self.tracker.summary())
            counters = self.backend.counters() | self.tracker.counter_values()
            sent = self.tracker.counters
            self.telemetry.save_counters(
                {"setpoints": sent.setpoints, "watchdog_setpoints": sent.watchdog_setpoints} | counters
            )
            log.info(
                "counters: %s", ", ".join(f"{k}={v}" for k, v in counters.items() if v and k not in IGNORED)
            )
            ignored = ", ".join(f"{k}={counters[k]}" for k in IGNORED if counters.get(k))
            if ignored:
                log.info("ignored, as on any shared link (not errors; docs/troubleshooting.md): %s", ignored)
            await self.backend.close()  # first: a message still arriving would be written after close
            self.telemetry.close()
            self._remove_signal_handlers(loop)
        if self.link_failure is not None:
            raise RuntimeFailure(self.link_failure)
        return rc
