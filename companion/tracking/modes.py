"""The tracker's mode machine: which mode it is in and whether it has the vehicle. Pure.

Driven only by events: the autopilot's mode (HEARTBEAT), the vehicle's state arriving, the
target's estimate on each control step, the link's silence (on the shell's clock), and the
shell's own happenings (bring-up started and done, a mode request refused). It returns notices
and mode requests; it never flies (companion.tracking.control_step does).

    WAIT_VEHICLE -> WAIT_TARGET -> TRACK <-> COAST -> SEARCH -> HOLD -> TRACK (reacquired)
    any -> PILOT      the autopilot left OFFBOARD/GUIDED for a mode we did not ask for
    any -> LINK_LOST  nothing from the autopilot for link_timeout_s (the shell's clock): for good
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from companion import events as ev
from companion.actions import Action, Notice, RequestMode
from companion.autopilot import AUTOPILOTS, Autopilot
from companion.config import TrackerConfig
from companion.estimation.estimator import Estimate


class Mode(StrEnum):
    WAIT_VEHICLE = "WAIT_VEHICLE"
    WAIT_TARGET = "WAIT_TARGET"
    TRACK = "TRACK"
    COAST = "COAST"
    SEARCH = "SEARCH"
    HOLD = "HOLD"
    PILOT = "PILOT"
    LINK_LOST = "LINK_LOST"


STREAMING = (Mode.WAIT_TARGET, Mode.TRACK, Mode.COAST, Mode.SEARCH, Mode.HOLD)
WARNING, INFO = 4, 6  # MAV_SEVERITY of the transitions' notices


@dataclass(frozen=True, slots=True)
class Search:
    """A search under way: the last estimate while tracked, and when the search began (s)."""

    seen: Estimate
    start_t_s: float


class ModeMachine:
    """Modes, engagement, the link and bring-up; see the module docstring."""

    def __init__(self, tc: TrackerConfig, autopilot: str, engage: bool) -> None:
        self.tc = tc
        self.mode = Mode.WAIT_VEHICLE
        self.autopilot: Autopilot | None = AUTOPILOTS.get(autopilot)  # "auto": from the first HEARTBEAT
        self.vehicle_mode: ev.VehicleMode | None = None
        self.engage_auto = engage or tc.engage == "auto"
        self.engaged = False  # the autopilot is in OFFBOARD/GUIDED with us in command
        self.standby = False  # bring-up in progress: no setpoints, no engagement
        self.requested: str | None = None  # the mode we last asked for ("offboard"/"hold")
        self.offboard_refused = False
        self.last_heartbeat_s: float | None = None
        self.last_state_s: float | None = None
        self.stream_start_t_s: float | None = None  # vehicle time the first setpoint went out
        self.last_seen: Estimate | None = None  # the last estimate while tracked: SEARCH starts there
        self.search_start_t_s: float | None = None  # vehicle time SEARCH began (None: not searching)
        self.search_done = False  # searched for search_s without finding the car: HOLD until seen
        self.camera_moves = False  # a gimbal is taken: SEARCH sweeps it (a fixed camera only if asked)
        self.transitions: list[tuple[str, str]] = []

    def to(self, mode: Mode, why: str) -> list[Action]:
        if mode == self.mode:
            return []
        old, self.mode = self.mode, mode
        self.transitions.append((old.value, mode.value))
        severity = WARNING if mode in (Mode.PILOT, Mode.LINK_LOST) else INFO
        return [Notice(f"{old.value} -> {mode.value}: {why}", severity)]

    # ---- the autopilot ---------------------------------------------------------------

    def on_heartbeat(self, hb: ev.Heartbeat, now_s: float, have_state: bool) -> list[Action]:
        """The autopilot's mode: engaged when it is OFFBOARD/GUIDED with us, PILOT when the
        pilot took it elsewhere."""
        out: list[Action] = []
        vm = hb.mode
        if self.autopilot is None:
            self.autopilot = AUTOPILOTS[vm.flavour]
            out.append(Notice(f"autopilot is {vm.flavour}"))
        self.last_heartbeat_s = now_s
        if self.mode == Mode.LINK_LOST:
            return out  # the link is back, but we do not re-engage by ourselves
        changed = self.vehicle_mode is None or vm.name != self.vehicle_mode.name
        self.vehicle_mode = vm
        if changed:
            out.append(Notice(f"vehicle mode {vm.name}{' (armed)' if vm.armed else ''}"))
        handed_back = self.mode == Mode.PILOT and self.tc.retake_control
        if (
            vm.is_offboard
            and not self.engaged
            and not self.standby
            and (self.mode in STREAMING or handed_back)
        ):
            # Our own request or the pilot selecting it: either way we are now in command.
            self.engaged, self.requested = True, None
            out.append(Notice(f"engaged: vehicle in {vm.name}"))
            if handed_back:
                out += self.to(Mode.WAIT_TARGET, "the pilot handed control back (retake_control)")
        elif not vm.is_offboard and self.engaged:
            self.engaged = False
            if self.requested == "hold":
                out.append(Notice(f"released: vehicle in {vm.name}"))
            else:
                out += self.to(Mode.PILOT, f"pilot selected {vm.name}; not commanding")
        if self.mode == Mode.WAIT_VEHICLE and have_state:
            out += self.to(Mode.WAIT_TARGET, "vehicle state and heartbeat received")
        return out

    def on_state(self, now_s: float, has_attitude: bool) -> list[Action]:
        """A vehicle state arrived; with its attitude known the law can run. A state after more
        than link_timeout_s of silence is the link lost all the same: on the vehicle's clock no
        time passes while the autopilot is silent, so its next state is the first to show it."""
        lost = self.on_silence(now_s)
        self.last_state_s = now_s
        if lost:
            return lost
        if has_attitude and self.mode == Mode.WAIT_VEHICLE and self.last_heartbeat_s is not None:
            return self.to(Mode.WAIT_TARGET, "vehicle state and heartbeat received")
        return []

    def streams(self) -> bool:
        """Whether the control step runs: in a streaming mode (in PILOT with retake_control
        too, so that the pilot can hand control back), not during bring-up."""
        retaking = self.mode == Mode.PILOT and self.tc.retake_control
        return not self.standby and (self.mode in STREAMING or retaking)

    def on_silence(self, now_s: float) -> list[Action]:
        """The shell's clock: LINK_LOST once the autopilot has said nothing for link_timeout_s.
        Any message counts (as MAVProxy's): a lockstep plant on a loaded machine sends its 1 Hz
        HEARTBEAT (plant time) seconds of wall time apart, but its state every step."""
        heard = [t for t in (self.last_heartbeat_s, self.last_state_s) if t is not None]
        if self.last_heartbeat_s is None or self.mode == Mode.LINK_LOST:
            return []
        if now_s - max(heard) <= self.tc.link_timeout_s:
            return []
        self.engaged = False
        return self.to(
            Mode.LINK_LOST, f"nothing from the autopilot for {self.tc.link_timeout_s:g} s; stopped"
        )

    # ---- the shell -------------------------------------------------------------------

    def on_bringup_started(self) -> list[Action]:
        self.standby = True
        return []

    def on_bringup_done(self) -> list[Action]:
        self.engage_auto, self.standby = True, False
        if self.vehicle_mode is not None and self.vehicle_mode.is_offboard:
            self.requested = "offboard"  # ArduPilot took off in GUIDED: engaged from the next heartbeat
        return []

    def on_command_failed(self, failed: ev.CommandFailed) -> list[Action]:
        if failed.kind == "offboard":
            self.offboard_refused = True
        self.requested = None
        return [Notice(f"request {failed.kind} failed: {failed.reason}", 3)]

    def engage(self, t_s: float) -> list[Action]:
        """engage = auto: ask for OFFBOARD/GUIDED once the target is tracked and setpoints flow."""
        ap = self.autopilot
        if (
            not self.engage_auto
            or self.engaged
            or self.requested is not None
            or self.offboard_refused
            or self.mode != Mode.TRACK
            or ap is None
            or self.stream_start_t_s is None
            or t_s - self.stream_start_t_s < ap.stream_before_engage_s
        ):
            return []
        self.requested = "offboard"
        return [RequestMode("offboard"), Notice(f"requesting {ap.offboard_mode}")]

    def release(self) -> list[Action]:
        """At shutdown: the hold mode, if we had control or asked for it (the ACK may be in
        before the HEARTBEAT that shows it)."""
        if not (self.engaged or self.requested == "offboard"):
            return []
        self.requested = "hold"
        return [RequestMode("hold")]

    # ---- the target ------------------------------------------------------------------

    def target_mode(self, est: Estimate | None, t_s: float) -> tuple[Mode, Estimate | None]:
        """The mode the target's estimate calls for at vehicle time t_s, and the estimate
        to fly on in it (None once the track is lost)."""
        if est is None:
            return (Mode.WAIT_TARGET if self.mode == Mode.WAIT_TARGET else self._lost_mode(t_s)), None
        age = t_s - est.last_update_s
        if est.is_lost or age > max(self.tc.coast_s, self.tc.detection_timeout_s):
            return self._lost_mode(t_s), None
        if age > self.tc.detection_timeout_s:
            return Mode.COAST, est
        return Mode.TRACK, est

    def _lost_mode(self, t_s: float) -> Mode:
        """Out of sight past the coast time: SEARCH for up to search_s (once per loss, with a
        camera that can be swept), then HOLD."""
        searches = self.tc.search_s > 0.0 and (self.camera_moves or self.tc.search_fixed_camera)
        if self.search_done or self.last_seen is None or not searches:
            return Mode.HOLD
        if self.search_start_t_s is not None and t_s - self.search_start_t_s > self.tc.search_s:
            return Mode.HOLD
        return Mode.SEARCH

    def on_target(self, mode: Mode, est: Estimate | None, t_s: float) -> list[Action]:
        """The transition to mode (from target_mode), said, with the search's bookkeeping.
        In PILOT (retake_control streams on) the mode stays."""
        out = [] if self.mode == Mode.PILOT or mode == self.mode else self._enter(mode, t_s)
        if mode == Mode.TRACK:
            self.last_seen = est
        return out

    def _enter(self, mode: Mode, t_s: float) -> list[Action]:
        searched_s = t_s - self.search_start_t_s if self.search_start_t_s is not None else 0.0
        if mode == Mode.TRACK:
            self.search_start_t_s, self.search_done = None, False
        elif mode == Mode.SEARCH:
            self.search_start_t_s = t_s
        elif mode == Mode.HOLD and self.mode == Mode.SEARCH:
            self.search_done = True
        return self.to(mode, self._why(mode, t_s, searched_s))

    def _why(self, mode: Mode, t_s: float, searched_s: float) -> str:
        lost_s = t_s - self.last_seen.last_update_s if self.last_seen is not None else 0.0
        search_s = self.tc.search_s
        return {
            Mode.TRACK: "target acquired" if self.mode == Mode.WAIT_TARGET else "reacquired",
            Mode.COAST: "no detection; following the prediction",
            Mode.SEARCH: f"not seen for {lost_s:.1f} s; searching where it can be (up to {search_s:g} s)",
            Mode.HOLD: (
                f"searched {searched_s:.0f} s, not found; holding position"
                if self.mode == Mode.SEARCH
                else "target lost; holding position"
            ),
            Mode.WAIT_TARGET: "",
        }[mode]

    def search(self) -> Search | None:
        """The search under way, if SEARCH is the mode the target called for."""
        if self.search_start_t_s is None or self.last_seen is None:
            return None
        return Search(self.last_seen, self.search_start_t_s)
