"""The tracker: events in, actions out, no I/O. It composes its parts (companion.tracking):

- the mode machine (modes.ModeMachine): modes, engagement, the link, bring-up;
- the detection intake (intake.DetectionIntake): detections to the estimator;
- the control step (control_step.ControlStep): estimate -> law -> limits -> altitude -> setpoint;
- the gimbal (gimbal.GimbalPointer) and the step's report (report.StepReport);
- the camera's own tracker, started when the app takes command (camera_track.CameraTrack);
- the settings a GCS may change in flight (ground_params.GroundParams: TRK_R, TRK_R_MAX, TRK_ALT).

The asyncio shell (companion.app) delivers every event to ``handle`` (vehicle state,
heartbeat, detections, its own bring-up and refused commands) and ``on_timer`` (its clock),
and carries out the actions returned (setpoints, mode requests, STATUSTEXT, gimbal,
telemetry). It does not know which backend runs.

Times: the control step runs on vehicle time (LOCAL_POSITION_NED.time_boot_ms), at most
setpoint_rate_hz, and stamps its setpoint with that time_boot_ms (the lockstep contract);
link and state timeouts run on the shell's clock (``now_s``: the wall clock on a real flight,
the vehicle's time in a lockstep simulation; companion.clocks).
"""

from __future__ import annotations

from dataclasses import replace

from companion import events as ev
from companion.actions import Action, Notice, Setpoint
from companion.config import Config, within_range
from companion.control.autopilot_limits import fly_within
from companion.estimation.confirmation import ConfirmationParams
from companion.estimation.estimator import EstimatorParams, TargetEstimator, TargetSource
from companion.tracking.camera_track import CameraTrack
from companion.tracking.control_step import ControlStep, Step
from companion.tracking.counters import TrackerCounters
from companion.tracking.gimbal import GimbalPointer
from companion.tracking.ground_params import GroundParams, with_values
from companion.tracking.intake import DetectionIntake
from companion.tracking.limit_reading import LimitReading
from companion.tracking.modes import STREAMING, Mode, ModeMachine
from companion.tracking.report import StepReport
from companion.values import VehiclePose

# A reboot shows as vehicle time more than 1 s back, then running on from there. One stale,
# replayed or forged state also goes back: it takes this many on the new timeline, in order,
# before the filter is reset; until then such states are dropped (counters.stale_states).
REBOOT_CONFIRM_STATES = 3
WATCHDOG_GAP_PERIODS = 2.0  # the watchdog resends once no setpoint went out for this many periods
TOO_FAST_FOR_S = 2.0  # a target estimated faster than max speed this long is said infeasible


def make_estimator(cfg: Config) -> TargetEstimator:
    """The app's estimator for cfg; it declares a track lost when COAST would end (tracker.coast_s),
    and a confirmed new track may replace it once it is in COAST (tracker.detection_timeout_s
    without a detection it accepted), never while it is tracked."""
    tc = cfg.tracker
    lost_after_s = max(tc.coast_s, tc.detection_timeout_s)
    confirmation = ConfirmationParams(
        quiet_s=tc.detection_timeout_s, max_speed_m_s=cfg.detections.max_target_speed_m_s
    )
    params = EstimatorParams(model=cfg.estimator.model, lost_after_s=lost_after_s)
    return TargetEstimator(params, confirmation)


class Tracker:
    """The tracker's parts, fed with events; see the module docstring."""

    def __init__(self, cfg: Config, estimator: TargetSource, engage: bool = False) -> None:
        self.cfg = cfg
        self.est = estimator
        self.counters = TrackerCounters()
        self.modes = ModeMachine(cfg.tracker, cfg.vehicle.autopilot, engage)
        self.intake = DetectionIntake(cfg, estimator, self.counters)
        self.gimbal = GimbalPointer(cfg.tracker.gimbal, cfg.camera)
        self.camera_track = CameraTrack(cfg.camera)
        ap = self.modes.autopilot
        self.control = ControlStep(cfg, ap.name if ap is not None else None, self.counters, self.gimbal.moves)
        self.modes.camera_moves = self.gimbal.moves
        self.limit_reading = LimitReading(cfg.tracker.read_limits)
        self.vehicle_limits = cfg.limits  # what the vehicle will do: the autopilot's, once read
        self.too_fast_said = False
        self.too_fast_since_t_s: float | None = None
        self.report = StepReport(cfg, self.counters)
        self.ground_params = GroundParams(cfg)  # what the GCS may set in flight (TRK_R, ...)
        self.attitude: ev.Attitude | None = None
        self.vehicle_t_s: float | None = None
        self.earlier_t_s: list[float] = []  # states on an earlier timeline since the last normal one
        self.last_step_t_s: float | None = None
        self.next_step_t_s: float | None = None  # the rate grid's next slot, vehicle time
        self.last_setpoint: Setpoint | None = None
        self.last_send_s: float | None = None

    # ---- what the shell reads --------------------------------------------------------

    @property
    def mode(self) -> Mode:
        return self.modes.mode

    @property
    def engaged(self) -> bool:
        return self.modes.engaged

    @property
    def transitions(self) -> list[tuple[str, str]]:
        return self.modes.transitions

    @property
    def vehicle_mode(self) -> ev.VehicleMode | None:
        return self.modes.vehicle_mode

    @property
    def home(self) -> ev.HomePosition | None:
        return self.intake.home

    @property
    def period_s(self) -> float:
        return 1.0 / self.cfg.tracker.setpoint_rate_hz

    def home_down_m(self) -> float:
        return self.intake.home_down_m()

    # ---- events ----------------------------------------------------------------------

    def handle(self, e: ev.Event, now_s: float) -> list[Action]:
        """Any event for the tracker; the others (STATUSTEXT, ACKs, readiness) are the shell's."""
        match e:
            case ev.LocalPosition():
                return self.on_local_position(e, now_s)
            case ev.Attitude():
                return self.on_attitude(e)
            case ev.Heartbeat():
                return self.on_heartbeat(e, now_s)
            case ev.HomePosition():
                return self.on_home(e)
            case ev.TerrainHeight():
                return self.on_terrain(e)
            case ev.GimbalAttitude():
                return self.on_gimbal(e)
            case ev.GimbalManager():
                return self.on_gimbal_manager(e)
            case ev.ParamValue():
                return self.on_param(e)
            case ev.ParamRequestList():
                return self.ground_params.on_list()
            case ev.ParamRequestRead():
                return self.ground_params.on_read(e)
            case ev.ParamSet():
                return self.ground_params.on_set(e)
            case ev.ImageDetection() | ev.GeoDetection() | ev.FollowTarget():
                return self.on_detection(e)
            case ev.BringupStarted():
                return self.modes.on_bringup_started()
            case ev.BringupDone():
                return self.modes.on_bringup_done()
            case ev.CommandFailed():
                return self.modes.on_command_failed(e)
            case ev.CameraCommandDone():
                return self.camera_track.on_answer(e)
        return []

    def on_heartbeat(self, hb: ev.Heartbeat, now_s: float) -> list[Action]:
        """An autopilot HEARTBEAT (the backend filtered it by sysid/compid and decoded its mode)."""
        known, engaged = self.modes.autopilot is not None, self.modes.engaged
        out = self.modes.on_heartbeat(hb, now_s, have_state=self.vehicle_t_s is not None)
        if not known:
            self.control.for_autopilot(hb.mode.flavour)
        if self.modes.engaged and not engaged:
            out += self.camera_track.on_engaged()
        return out

    def on_attitude(self, a: ev.Attitude) -> list[Action]:
        self.attitude = a
        return []

    def on_home(self, h: ev.HomePosition) -> list[Action]:
        first = self.intake.home is None
        self.intake.set_home(h)
        return [Notice(f"home {h.lat_deg:.7f} {h.lon_deg:.7f} {h.alt_m:.1f} m")] if first else []

    def on_terrain(self, t: ev.TerrainHeight) -> list[Action]:
        first = self.intake.terrain is None
        if not self.intake.set_terrain(t) or not first:
            return []
        return [Notice(f"image detections: on the terrain TERRAIN_REPORT gives ({t.height_m:.1f} m below"
                       " the vehicle), not detections.ground_height_m")]  # fmt: skip

    def on_gimbal(self, g: ev.GimbalAttitude) -> list[Action]:
        self.intake.gimbal = g
        return []

    def on_gimbal_manager(self, m: ev.GimbalManager) -> list[Action]:
        out = self.gimbal.on_manager(m)
        if out:
            self._reconfigure(self.cfg)
        return out

    def on_param(self, p: ev.ParamValue) -> list[Action]:
        return self._fly_within_autopilot() if self.limit_reading.on_param(p) else []

    def _discover(self, t_s: float) -> list[Action]:
        """At start, on vehicle time: the gimbal looked for, the autopilot's limits read and its
        terrain reports asked for."""
        ap = self.modes.autopilot
        out = self.gimbal.on_state(t_s)
        if ap is not None and ap.terrain_reports:
            out += self.intake.ask_terrain(t_s)
        reading = self.limit_reading
        if not reading.done:
            out += reading.on_state(t_s, ap.name if ap is not None else None)
            if reading.done and reading.values:
                out += self._fly_within_autopilot()
        return out

    def _fly_within_autopilot(self) -> list[Action]:
        """The autopilot's limit parameters are in: the limits, the law and its loop model
        within them (companion.control.autopilot_limits)."""
        env = self.limit_reading.envelope()
        commanded, lim, warnings = fly_within(self.cfg.limits, env)
        pred = self.cfg.predictive
        if env.jerk_xy_m_s3 is not None:
            jerk = within_range("predictive", "psc_jerk_xy_m_s3", env.jerk_xy_m_s3.value)
            pred = replace(pred, psc_jerk_xy_m_s3=jerk)
        cfg = replace(self.cfg, limits=commanded, predictive=pred)
        if cfg != self.cfg or lim != self.vehicle_limits:  # else the law keeps its state (and plan)
            self.vehicle_limits = lim
            self._reconfigure(cfg)
        said = ", ".join(f"{n} {v:g}" for n, v in sorted(self.limit_reading.values.items()))
        return [Notice(w, 4) for w in warnings] + [
            Notice(
                f"limits: {said}: flying at most {lim.max_speed_m_s:.3g} m/s, {lim.max_accel_m_s2:.3g} m/s^2"
            )
        ]

    def _fly_ground_params(self, t_s: float) -> None:
        """The GCS's settings (companion.tracking.ground_params), flown toward at their slew
        rates: the law, the approach, the altitude hold and the report take the flown value."""
        values = self.ground_params.advance(t_s)
        if values is None:
            return
        self.cfg = with_values(self.cfg, values)
        self.intake.cfg = self.cfg
        self.report.R = self.cfg.law.R
        self.control.retune(self.cfg)

    def _reconfigure(self, cfg: Config) -> None:
        self.cfg = cfg
        self.report.R = cfg.law.R
        self.intake.cfg = cfg
        self.intake.gimbal_moves = self.modes.camera_moves = self.gimbal.moves
        self.control.reconfigure(cfg, self.gimbal.moves, self.vehicle_limits)

    def on_detection(self, det: ev.ImageDetection | ev.GeoDetection | ev.FollowTarget) -> list[Action]:
        """A detection from an allowed camera/vision component."""
        self.intake.on_detection(det, self.vehicle_t_s)
        return []

    def on_command_failed(self, kind: str, reason: str) -> list[Action]:
        """A mode request refused or unanswered after its retries."""
        return self.modes.on_command_failed(ev.CommandFailed(kind, reason))

    def on_local_position(self, lp: ev.LocalPosition, now_s: float) -> list[Action]:
        """New vehicle state: the control step (at most setpoint_rate_hz of vehicle time)."""
        out: list[Action] = []
        if self.vehicle_t_s is not None and lp.t_s < self.vehicle_t_s - 1.0:
            if not self._reboot_confirmed(lp.t_s):
                self.counters.stale_states += 1
                return out
            out.append(Notice("vehicle time went back (autopilot reboot?): filter reset", 4))
            self.est.reset()
            self.intake.poses.clear()
            self.last_step_t_s = self.next_step_t_s = None
        self.earlier_t_s = []
        self.vehicle_t_s = lp.t_s
        att = self.attitude
        out += self._discover(lp.t_s)
        self._fly_ground_params(lp.t_s)
        out += self.modes.on_state(now_s, has_attitude=att is not None)
        if att is None:
            return out  # no heading yet: the law cannot run
        pose = VehiclePose(lp.north_m, lp.east_m, lp.down_m, att.roll_rad, att.pitch_rad, att.yaw_rad)
        self.intake.add_pose(lp.t_s, pose)
        if not self.modes.streams() or not self._slot_due(lp.t_s):
            return out
        dt_s = lp.t_s - self.last_step_t_s if self.last_step_t_s is not None else 0.0
        self.last_step_t_s = lp.t_s
        return out + self._step(lp, pose, dt_s, now_s)

    def _reboot_confirmed(self, t_s: float) -> bool:
        """A state on an earlier timeline: a reboot once REBOOT_CONFIRM_STATES came in order."""
        in_order = not self.earlier_t_s or t_s > self.earlier_t_s[-1]
        self.earlier_t_s = [*self.earlier_t_s, t_s] if in_order else [t_s]
        return len(self.earlier_t_s) >= REBOOT_CONFIRM_STATES

    def _slot_due(self, t_s: float) -> bool:
        """One step per period of vehicle time, on a grid of slots; a state more than half a
        period short of the next slot waits for the next state. PX4 stamps its state 16 and
        24 ms apart (EKF2's 8 ms grid): "a whole period since the last step" took every other
        state only (27 Hz). The slot never falls behind the stream by more than half a period."""
        if self.next_step_t_s is not None and t_s <= self.next_step_t_s - 0.5 * self.period_s:
            return False
        slot = t_s if self.next_step_t_s is None else self.next_step_t_s
        self.next_step_t_s = max(slot + self.period_s, t_s + 0.5 * self.period_s)
        return True

    def _step(self, lp: ev.LocalPosition, pose: VehiclePose, dt_s: float, now_s: float) -> list[Action]:
        self.counters.control_steps += 1
        mm = self.modes
        est = self.est.estimate(lp.t_s + self.cfg.tracker.prediction_lead_s)
        mode, est = mm.target_mode(est, lp.t_s)
        before = mm.mode
        out = mm.on_target(mode, est, lp.t_s)
        if mm.mode == Mode.TRACK and before not in (Mode.TRACK, Mode.COAST):
            self.control.approach.restart()  # a track that starts (again): the approach envelope may apply
        height_m = self.home_down_m() - pose.down_m
        step, said = self.control.step(mode, est, mm.search(), lp, pose, dt_s, height_m)
        out += said + self._too_fast(lp.t_s, step)
        self.last_setpoint, self.last_send_s = step.setpoint, now_s
        self.counters.setpoints += 1
        if mm.stream_start_t_s is None:
            mm.stream_start_t_s = lp.t_s
        out += mm.engage(lp.t_s)
        out += self.report.report(
            lp.t_s, lp.time_boot_ms, mm.mode.value, pose, step, mm.engaged, self.control.law_can_fall_back
        )
        out += self._point_gimbal(lp.t_s, pose, step, height_m)
        # The setpoint last: a lockstep plant steps once it has it, so the step's other
        # messages (the gimbal's point) must be on the wire before it.
        return [*out, *self.report.summary_notice(lp.t_s, mm.mode.value), step.setpoint]

    def _too_fast(self, t_s: float, step: Step) -> list[Action]:
        """A car faster than the vehicle may fly, for TOO_FAST_FOR_S on end (not one noisy
        estimate), cannot be held: said once."""
        max_speed = self.cfg.limits.max_speed_m_s
        if step.target is None or step.target.speed <= max_speed:
            self.too_fast_since_t_s = None
            return []
        if self.too_fast_since_t_s is None:
            self.too_fast_since_t_s = t_s
        if self.too_fast_said or t_s - self.too_fast_since_t_s < TOO_FAST_FOR_S:
            return []
        self.too_fast_said = True
        return [
            Notice(
                f"target at {step.target.speed:.1f} m/s for {TOO_FAST_FOR_S:g} s, faster than the vehicle"
                f" may fly ({max_speed:.3g} m/s): infeasible, it will open the distance",
                4,
            )
        ]

    def _point_gimbal(self, t_s: float, pose: VehiclePose, step: Step, height_m: float) -> list[Action]:
        if step.target is None or step.look is None:
            return []
        return self.gimbal.point(t_s, pose, step.look, height_m)

    def on_timer(self, now_s: float) -> list[Action]:
        """The shell's clock, at setpoint_rate_hz: link timeout, and the setpoint stream's watchdog."""
        lost = self.modes.on_silence(now_s)
        if lost:
            return lost
        if self.modes.standby or self.mode not in STREAMING or self.last_setpoint is None:
            return []
        # Only a stream that has stalled for two periods: states arrive up to 24 ms apart on PX4
        # (its 16/24 ms stamps at 0.981 of the wall clock) and jitter on the host; a watchdog at
        # one period slipped duplicates of the last setpoint between them.
        gap_s = WATCHDOG_GAP_PERIODS * self.period_s
        if self.last_send_s is not None and now_s - self.last_send_s < gap_s:
            return []
        sp = self.last_setpoint
        heard_s = self.modes.last_state_s
        if heard_s is None or now_s - heard_s > self.cfg.tracker.state_timeout_s:
            sp = replace(sp, vx=0.0, vy=0.0, vz=0.0, yaw_rate=0.0)  # state stopped: do not fly blind
        self.last_setpoint, self.last_send_s = sp, now_s
        self.counters.watchdog_setpoints += 1
        return [sp]

    def shutdown(self) -> list[Action]:
        """SIGINT/SIGTERM: a zero-velocity setpoint and, if we had control, the hold mode; the
        camera's track stopped if the app started it."""
        out: list[Action] = [Notice("shutting down")]
        stamp = self.last_setpoint.time_boot_ms if self.last_setpoint else 0
        if self.mode not in (Mode.PILOT, Mode.LINK_LOST):
            out.append(Setpoint(0.0, 0.0, 0.0, 0.0, stamp))
        return out + self.modes.release() + self.camera_track.on_release()

    def counter_values(self) -> dict[str, int]:
        return self.counters.shutdown_values()

    def summary(self) -> str:
        return self.report.summary(self.mode.value)
