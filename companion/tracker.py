"""The tracker: mode machine and control step. Pure-ish: events in, actions out, no I/O.

The asyncio shell (companion.app) feeds it events from a backend (vehicle state, heartbeat,
detections, a wall-clock timer) and carries out the actions it returns (setpoints, mode
requests, STATUSTEXT, gimbal, telemetry). It does not know which backend runs.

Modes (every transition is logged and sent as STATUSTEXT):

    WAIT_VEHICLE -> WAIT_TARGET -> TRACK <-> COAST -> SEARCH -> HOLD -> TRACK (reacquired)
    SEARCH            out of sight past coast_s: fly to where the car can be by now and sweep
                      the nose across it (companion.control.search), for up to search_s; a
                      detection there is confirmed as any new track is, then TRACK
    any -> PILOT      the autopilot left OFFBOARD/GUIDED for a mode we did not ask for:
                      stop commanding and never ask for the mode again; with
                      tracker.retake_control the stream goes on (ignored by the autopilot)
                      so that the pilot can hand control back by selecting the mode
    any -> LINK_LOST  no HEARTBEAT and no state from the autopilot for link_timeout_s (wall clock):
                      stop, for good

Times: the control step runs on vehicle time (LOCAL_POSITION_NED.time_boot_ms), at most
setpoint_rate_hz, and stamps its setpoint with that time_boot_ms (the lockstep contract);
link and state timeouts are wall clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from enum import StrEnum

from companion import events as ev
from companion.actions import (
    Action,
    GimbalPoint,
    GimbalTake,
    NamedValues,
    Notice,
    Record,
    RequestMode,
    Setpoint,
)
from companion.config import Config
from companion.control import CameraView, law, limits, make_controller, search
from companion.control.controller import Controller, ControlOutput, line_of_sight
from companion.estimation import detections, plausibility
from companion.estimation.confirmation import ConfirmationParams
from companion.estimation.estimator import Estimate, EstimatorParams, TargetEstimator, TargetSource
from companion.mavlink.flavours import Flavour, flavour_for, flavour_named
from companion.values import Measurement, OwnMotion, TargetState, VehiclePose

POSE_HISTORY_S = 2.0  # vehicle poses kept to look up the pose at a detection's capture time
# A reboot shows as vehicle time more than 1 s back, then running on from there. One stale,
# replayed or forged state also goes back: it takes this many on the new timeline, in order,
# before the filter is reset; until then such states are dropped (counters.stale_states).
REBOOT_CONFIRM_STATES = 3
WATCHDOG_GAP_PERIODS = 2.0  # the watchdog resends once no setpoint went out for this many periods
GIMBAL_TIME_MAX_AGE_S = 0.5  # a gimbal attitude older than this does not date a detection
GIMBAL_TIME_AHEAD_S = 0.1  # a frame may be stamped a step before the state that follows it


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
SEARCH_YAW_GAIN_1_S = 2.0  # the swept nose is steered at this gain (the paper's k2)


@dataclass(frozen=True, slots=True)
class Geometry:
    """The paper's errors for the record, whatever law flies: d (m), e1, e2, e3 (5), gamma (16)."""

    distance: float
    e1: float
    e2: float
    e3: float
    gamma: float


_NO_GEOMETRY = Geometry(math.nan, math.nan, math.nan, math.nan, math.nan)


def _geometry(own: OwnMotion, target: TargetState, R: float) -> Geometry:
    d, e2 = line_of_sight(own, target)
    if d <= 0.0:
        return _NO_GEOMETRY
    theta_d = law.wrap_pi(own.yaw + e2)
    e3 = law.wrap_pi(target.heading - theta_d)
    return Geometry(d, R - d, e2, e3, law.gamma_load(target.speed, e3, d))


# ---- the tracker ---------------------------------------------------------------------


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


@dataclass(slots=True)
class _Pose:
    t_s: float
    pose: VehiclePose


@dataclass(slots=True)
class TrackerCounters:
    control_steps: int = 0
    setpoints: int = 0
    watchdog_setpoints: int = 0
    detections: int = 0
    detections_dropped: int = 0
    detections_out_of_range: int = 0  # farther than the camera can see (plausibility.OUT_OF_RANGE)
    detections_too_fast: int = 0  # faster than any target, relative to the track (plausibility.TOO_FAST)
    law_errors: int = 0
    law_fallbacks: int = 0  # steps the law flew its fall-back (the predictive law's solver failed)
    stale_states: int = 0
    estimator: dict[str, int] = field(default_factory=dict)


class Tracker:
    """Mode machine and control step; see the module docstring."""

    def __init__(self, cfg: Config, estimator: TargetSource, engage: bool = False) -> None:
        self.cfg = cfg
        self.est = estimator
        self.engage_auto = engage or cfg.tracker.engage == "auto"
        self.mode = Mode.WAIT_VEHICLE
        self.flavour: Flavour | None = (
            None if cfg.vehicle.autopilot == "auto" else flavour_named(cfg.vehicle.autopilot)
        )
        self.custom_mode: int | None = None
        self.armed = False
        self.engaged = False  # the autopilot is in OFFBOARD/GUIDED with us in command
        self.standby = False  # SITL bring-up in progress: no setpoints, no engagement
        self.requested: str | None = None  # the mode we last asked for ("offboard"/"hold")
        self.offboard_refused = False
        self.last_heartbeat_wall_s: float | None = None
        self.last_state_wall_s: float | None = None
        self.last_send_wall_s: float | None = None
        self.last_setpoint: Setpoint | None = None
        self.vehicle_t_s: float | None = None
        self.earlier_t_s: list[float] = []  # states on an earlier timeline since the last normal one
        self.attitude: ev.Attitude | None = None
        self.gimbal: ev.GimbalAttitude | None = None
        self.home: ev.HomePosition | None = None
        self.geo_home: detections.Home | None = None  # the same home, as geo detections take it
        self.poses: deque[_Pose] = deque()
        self.prev_cmd: limits.Command | None = None
        self.approach = limits.ApproachGate(cfg.law, cfg.limits)
        self.controller = self._new_controller()
        self.law_can_fall_back = False  # the law reported a fall-back state (ControlOutput.fallback)
        self.mode_before_step = Mode.WAIT_TARGET
        self.prev_yaw: float = 0.0
        self.last_step_t_s: float | None = None
        self.next_step_t_s: float | None = None  # the rate grid's next slot, vehicle time
        self.stream_start_t_s: float | None = None
        self.last_named_t_s = -math.inf
        self.last_gimbal_t_s = -math.inf
        self.last_summary_t_s: float | None = None
        self.gimbal_taken = False
        self.last_record: Record | None = None
        self.last_seen: Estimate | None = None  # the last estimate while tracked: SEARCH starts there
        self.search_start_t_s: float | None = None  # vehicle time SEARCH began (None: not searching)
        self.search_done = False  # searched for search_s without finding the car: HOLD until it is seen
        self.counters = TrackerCounters()
        self.transitions: list[tuple[str, str]] = []

    # ---- helpers ------------------------------------------------------------------

    def _new_controller(self) -> Controller:
        """The configured law, for the autopilot flavour as far as it is known (and the fixed
        camera's view, which the predictive law keeps the car in)."""
        cfg = self.cfg
        autopilot = self.flavour.name if self.flavour is not None else None
        cam = cfg.camera
        view = None
        if cfg.tracker.gimbal == "fixed":
            view = CameraView(math.radians(cam.tilt_deg), math.radians(cam.vfov_deg), cfg.vehicle.altitude_m)
        return make_controller(cfg.law_name, cfg.law, cfg.limits, autopilot, cfg.predictive, view)

    def _to(self, mode: Mode, why: str) -> list[Action]:
        if mode == self.mode:
            return []
        old, self.mode = self.mode, mode
        self.transitions.append((old.value, mode.value))
        severity = 4 if mode in (Mode.PILOT, Mode.LINK_LOST) else 6  # WARNING / INFO
        return [Notice(f"{old.value} -> {mode.value}: {why}", severity)]

    @property
    def period_s(self) -> float:
        return 1.0 / self.cfg.tracker.setpoint_rate_hz

    def home_down_m(self) -> float:
        return self.home.down_m if self.home is not None else 0.0

    # ---- events -------------------------------------------------------------------

    def on_heartbeat(self, hb: ev.Heartbeat, wall_s: float) -> list[Action]:
        """An autopilot HEARTBEAT (the backend filtered it by sysid/compid)."""
        out: list[Action] = []
        if self.flavour is None:
            self.flavour = flavour_for(hb.autopilot)
            if self.flavour is None:
                return out
            self.controller = self._new_controller()  # the predictive law models this autopilot
            out.append(Notice(f"autopilot is {self.flavour.name}"))
        self.last_heartbeat_wall_s = wall_s
        if self.mode == Mode.LINK_LOST:
            return out  # the link is back, but we do not re-engage by ourselves
        changed = hb.custom_mode != self.custom_mode
        self.custom_mode, self.armed = hb.custom_mode, hb.armed
        name = self.flavour.mode_name(hb.custom_mode)
        if changed:
            out.append(Notice(f"vehicle mode {name}{' (armed)' if hb.armed else ''}"))
        offboard = self.flavour.is_offboard(hb.custom_mode)
        handed_back = self.mode == Mode.PILOT and self.cfg.tracker.retake_control
        if offboard and not self.engaged and not self.standby and (self.mode in STREAMING or handed_back):
            # Our own request or the pilot selecting it: either way we are now in command.
            self.engaged = True
            self.requested = None
            out.append(Notice(f"engaged: vehicle in {name}"))
            if handed_back:
                out += self._to(Mode.WAIT_TARGET, "the pilot handed control back (retake_control)")
        elif not offboard and self.engaged:
            self.engaged = False
            if self.requested == "hold":
                out.append(Notice(f"released: vehicle in {name}"))
            else:
                out += self._to(Mode.PILOT, f"pilot selected {name}; not commanding")
        if self.mode == Mode.WAIT_VEHICLE and self.vehicle_t_s is not None:
            out += self._to(Mode.WAIT_TARGET, "vehicle state and heartbeat received")
        return out

    def on_attitude(self, a: ev.Attitude) -> list[Action]:
        self.attitude = a
        return []

    def on_home(self, h: ev.HomePosition) -> list[Action]:
        first = self.home is None
        self.home = h
        self.geo_home = detections.Home(h.lat_deg, h.lon_deg, h.alt_m, h.north_m, h.east_m, h.down_m)
        return [Notice(f"home {h.lat_deg:.7f} {h.lon_deg:.7f} {h.alt_m:.1f} m")] if first else []

    def on_gimbal(self, g: ev.GimbalAttitude) -> list[Action]:
        self.gimbal = g
        return []

    def _pose_at(self, t_s: float) -> VehiclePose | None:
        if not self.poses:
            return None
        return min(self.poses, key=lambda p: abs(p.t_s - t_s)).pose

    def _capture_time(self) -> float:
        """CAMERA_TRACKING_* have no time field: the gimbal attitude sent with the frame has
        (GIMBAL_DEVICE_ATTITUDE_STATUS.time_boot_ms); without a recent one, vehicle time
        minus the configured latency."""
        assert self.vehicle_t_s is not None
        g = self.gimbal
        if g is not None and -GIMBAL_TIME_AHEAD_S <= self.vehicle_t_s - g.t_s <= GIMBAL_TIME_MAX_AGE_S:
            return g.t_s
        return self.vehicle_t_s - self.cfg.camera.latency_s

    def on_detection(self, det: ev.ImageDetection | ev.GeoDetection | ev.FollowTarget) -> list[Action]:
        """A detection from an allowed camera/vision component: to a measurement, to the filter."""
        if self.vehicle_t_s is None:
            self.counters.detections_dropped += 1
            return []
        cam = self.cfg.camera
        m: Measurement | None = None
        pose: VehiclePose | None = None
        if isinstance(det, ev.ImageDetection):
            t_s = self._capture_time()
            pose = self._pose_at(t_s)
            if pose is not None:
                if self.gimbal is not None:
                    r = detections.camera_to_ned_gimbal(self.gimbal.q, self.gimbal.flags, pose.yaw_rad)
                else:
                    r = detections.camera_to_ned_fixed(pose, cam)
                m = detections.image_point_to_measurement(
                    t_s, det.point_x, det.point_y, r, pose, cam, self.home_down_m()
                )
        elif self.geo_home is not None:
            home = self.geo_home
            if isinstance(det, ev.GeoDetection):
                m = detections.geo_to_measurement(
                    self._capture_time(),
                    det.lat_e7,
                    det.lon_e7,
                    det.alt_m,
                    det.h_acc_m,
                    det.vel_ned_m_s,
                    det.vel_acc_m_s,
                    home,
                    cam,
                )
            else:
                t_s = detections.follow_target_time(det.timestamp_ms, self.vehicle_t_s, cam.latency_s)
                m = detections.follow_target_to_measurement(
                    t_s,
                    det.est_capabilities,
                    det.lat_e7,
                    det.lon_e7,
                    det.alt_m,
                    det.vel_ned_m_s,
                    det.position_cov,
                    home,
                    cam,
                )
        if m is None:
            self.counters.detections_dropped += 1
            return []
        if pose is None:  # a geodetic detection: the vehicle where it was at its capture time
            pose = self._pose_at(m.t_s)
        if pose is None:
            self.counters.detections_dropped += 1  # no vehicle position to check its range against
            return []
        # A copy or an older detection is the estimator's to drop (out_of_order): no prediction
        # for it (a storm of copies would cost one each).
        track_s = self.est.track_time_s
        track = self.est.estimate(m.t_s) if track_s is not None and m.t_s > track_s else None
        vehicle_ne = (pose.north_m, pose.east_m)
        max_speed = self.cfg.detections.max_target_speed_m_s
        max_range_m = self._max_range_m(pose, image=isinstance(det, ev.ImageDetection))
        why = plausibility.implausible(m, vehicle_ne, max_range_m, track, max_speed)
        if why == plausibility.OUT_OF_RANGE:
            self.counters.detections_out_of_range += 1
            return []
        if why == plausibility.TOO_FAST:
            self.counters.detections_too_fast += 1
            return []
        self.counters.detections += 1
        result = self.est.update(m)
        self.counters.estimator[result] = self.counters.estimator.get(result, 0) + 1
        return []

    def _max_range_m(self, pose: VehiclePose, image: bool) -> float:
        """detections.max_range_m, or for an image detection from the camera model at the height
        flown (at least the configured altitude; a gimbal that moves, ours or one that reports
        its attitude, can look up to plausibility.MIN_DEPRESSION_DEG below the horizon). A geo
        or FOLLOW_TARGET fix has no camera range: its own accuracy and the target's possible
        speed check it (plausibility.TOO_FAST), so a far vehicle can find the car again."""
        cfg = self.cfg
        if cfg.detections.max_range_m > 0.0:
            return cfg.detections.max_range_m
        if not image:
            return math.inf
        height_m = max(cfg.vehicle.altitude_m, self.home_down_m() - pose.down_m)
        gimbal_moves = cfg.tracker.gimbal == "track" or self.gimbal is not None
        return plausibility.default_max_range_m(cfg.camera, height_m, gimbal_moves, cfg.limits.max_accel_m_s2)

    def on_local_position(self, lp: ev.LocalPosition, wall_s: float) -> list[Action]:
        """New vehicle state: the control step (at most setpoint_rate_hz of vehicle time)."""
        out: list[Action] = []
        if self.vehicle_t_s is not None and lp.t_s < self.vehicle_t_s - 1.0:
            in_order = not self.earlier_t_s or lp.t_s > self.earlier_t_s[-1]
            self.earlier_t_s = [*self.earlier_t_s, lp.t_s] if in_order else [lp.t_s]
            if len(self.earlier_t_s) < REBOOT_CONFIRM_STATES:
                self.counters.stale_states += 1
                return out
            out.append(Notice("vehicle time went back (autopilot reboot?): filter reset", 4))
            self.est.reset()
            self.poses.clear()
            self.last_step_t_s = self.next_step_t_s = None
        self.earlier_t_s = []
        self.vehicle_t_s = lp.t_s
        self.last_state_wall_s = wall_s
        att = self.attitude
        if att is None:
            return out  # no heading yet: the law cannot run
        pose = VehiclePose(
            lp.north_m, lp.east_m, lp.down_m, att.roll_rad, att.pitch_rad, att.yaw_rad
        )
        self.poses.append(_Pose(lp.t_s, pose))
        while self.poses and self.poses[0].t_s < lp.t_s - POSE_HISTORY_S:
            self.poses.popleft()
        if self.mode == Mode.WAIT_VEHICLE:
            if self.last_heartbeat_wall_s is None:
                return out
            out += self._to(Mode.WAIT_TARGET, "vehicle state and heartbeat received")
        retaking = self.mode == Mode.PILOT and self.cfg.tracker.retake_control
        if self.standby or (self.mode not in STREAMING and not retaking):
            return out
        # Rate: one step per period of vehicle time, on a grid of slots; a state more than half
        # a period short of the next slot waits for the next state. PX4 stamps its state 16 and
        # 24 ms apart (EKF2's 8 ms grid): "a whole period since the last step" took every other
        # state only (27 Hz). The slot never falls behind the stream by more than half a period.
        if self.next_step_t_s is not None and lp.t_s <= self.next_step_t_s - 0.5 * self.period_s:
            return out
        dt_s = lp.t_s - self.last_step_t_s if self.last_step_t_s is not None else 0.0
        self.last_step_t_s = lp.t_s
        slot = lp.t_s if self.next_step_t_s is None else self.next_step_t_s
        self.next_step_t_s = max(slot + self.period_s, lp.t_s + 0.5 * self.period_s)
        out += self._step(lp, pose, dt_s, wall_s)
        return out

    def _target_mode(self, t_s: float) -> tuple[Mode, Estimate | None]:
        est = self.est.estimate(t_s + self.cfg.tracker.prediction_lead_s)
        if est is None:
            return (Mode.WAIT_TARGET if self.mode == Mode.WAIT_TARGET else self._lost_mode(t_s)), None
        age = t_s - est.last_update_s
        tc = self.cfg.tracker
        if est.is_lost or age > max(tc.coast_s, tc.detection_timeout_s):
            return self._lost_mode(t_s), None
        if age > tc.detection_timeout_s:
            return Mode.COAST, est
        return Mode.TRACK, est

    def _lost_mode(self, t_s: float) -> Mode:
        """Out of sight past the coast time: SEARCH for up to search_s (once per loss), then HOLD."""
        if self.search_done or self.last_seen is None or self.cfg.tracker.search_s <= 0.0:
            return Mode.HOLD
        if self.search_start_t_s is not None and t_s - self.search_start_t_s > self.cfg.tracker.search_s:
            return Mode.HOLD
        return Mode.SEARCH

    def _search_target(self, t_s: float) -> tuple[TargetState, search.SearchGoal]:
        """SEARCH: the car driven on, flown against as the car (companion.control.search)."""
        seen = self.last_seen
        assert seen is not None and self.search_start_t_s is not None
        last = seen.target if seen.heading_valid else replace(seen.target, speed=0.0, yaw_rate=0.0)
        goal = search.search_goal(last, seen.cov, t_s - seen.t_s)
        return goal.centre, goal

    def _search_bearing(self, goal: search.SearchGoal, pose: VehiclePose, t_s: float) -> float:
        """Where the search's sweep points now (NED bearing, rad)."""
        assert self.search_start_t_s is not None
        cam, lp = self.cfg.camera, self.cfg.limits
        return search.sweep_bearing(
            goal, pose.north_m, pose.east_m, math.radians(cam.hfov_deg), lp.max_yaw_rate_rad_s,
            t_s - self.search_start_t_s,
        )  # fmt: skip

    def _search_yaw_rate(self, goal: search.SearchGoal, pose: VehiclePose, t_s: float) -> float:
        """The yaw rate that steers the nose along the search's sweep (the limits layer follows)."""
        return SEARCH_YAW_GAIN_1_S * law.wrap_pi(self._search_bearing(goal, pose, t_s) - pose.yaw_rad)

    def _search_look(
        self, goal: search.SearchGoal, pose: VehiclePose, t_s: float
    ) -> TargetState:
        """Where a taken gimbal looks in SEARCH: along the nose's sweep, at the goal's range."""
        centre = goal.centre
        d = math.hypot(centre.north - pose.north_m, centre.east - pose.east_m)
        b = self._search_bearing(goal, pose, t_s)
        return replace(centre, north=pose.north_m + d * math.cos(b), east=pose.east_m + d * math.sin(b))

    def _on_mode(self, mode: Mode, t_s: float) -> list[Action]:
        """The transition to mode (from _target_mode), said, with the search's bookkeeping."""
        tc = self.cfg.tracker
        searched_s = t_s - self.search_start_t_s if self.search_start_t_s is not None else 0.0
        if mode == Mode.TRACK:
            self.search_start_t_s, self.search_done = None, False
            if self.mode != Mode.COAST:
                self.approach.restart()
        elif mode == Mode.SEARCH:
            self.search_start_t_s = t_s
        elif mode == Mode.HOLD and self.mode == Mode.SEARCH:
            self.search_done = True
        lost_s = t_s - self.last_seen.last_update_s if self.last_seen is not None else 0.0
        why = {
            Mode.TRACK: "target acquired" if self.mode == Mode.WAIT_TARGET else "reacquired",
            Mode.COAST: "no detection; following the prediction",
            Mode.SEARCH: f"not seen for {lost_s:.1f} s; searching where it can be (up to {tc.search_s:g} s)",
            Mode.HOLD: (
                f"searched {searched_s:.0f} s, not found; holding position"
                if self.mode == Mode.SEARCH
                else "target lost; holding position"
            ),
            Mode.WAIT_TARGET: "",
        }[mode]
        return self._to(mode, why)

    def _step(
        self, lp: ev.LocalPosition, pose: VehiclePose, dt_s: float, wall_s: float
    ) -> list[Action]:
        out: list[Action] = []
        self.counters.control_steps += 1
        mode, est = self._target_mode(lp.t_s)
        # PILOT with retake_control: stream, keep the mode. The reason only on a change.
        if self.mode != Mode.PILOT and mode != self.mode:
            out += self._on_mode(mode, lp.t_s)
        lp_ = self.cfg.limits
        if mode == Mode.TRACK and self.mode_before_step != Mode.TRACK:
            self.controller.reset()  # (re)acquired: no shaping state from before the gap
        self.mode_before_step = mode
        # Both sides at the time the setpoint acts: the target is predicted there, so the vehicle too.
        lead = self.cfg.tracker.prediction_lead_s
        own = OwnMotion(
            pose.north_m + lp.vn_m_s * lead,
            pose.east_m + lp.ve_m_s * lead,
            pose.yaw_rad,
            lp.vn_m_s,
            lp.ve_m_s,
        )
        target = est.target if est is not None else None
        if target is not None and est is not None and not est.heading_valid and self.controller.needs_course:
            target = replace(target, speed=0.0, yaw_rate=0.0)  # no course to follow yet
        if mode == Mode.TRACK:
            self.last_seen = est
        goal: search.SearchGoal | None = None
        if mode == Mode.SEARCH:
            target, goal = self._search_target(lp.t_s)
        ctl: ControlOutput | None = None
        cmd = limits.ZERO
        if target is not None:
            try:
                cov = est.cov if est is not None else None
                ctl = self.controller.step(own, target, dt_s if dt_s > 0.0 else self.period_s, cov)
                cmd = limits.Command(ctl.vx, ctl.vy, ctl.yaw_rate)
                if goal is not None:
                    cmd = replace(cmd, yaw_rate=self._search_yaw_rate(goal, pose, lp.t_s))
            except ValueError:
                self.counters.law_errors += 1
                ctl = None
        if ctl is not None and ctl.fallback is not None:
            self.law_can_fall_back = True
            if ctl.fallback:
                self.counters.law_fallbacks += 1
                if self.counters.law_fallbacks == 1:
                    out.append(Notice(f"{self.controller.name}: {ctl.fallback}; paper's law for that step "
                                      "(counted as NAMED_VALUE_FLOAT fallbacks)", 4))  # fmt: skip
        cmd = limits.apply(
            cmd,
            self.prev_cmd,
            dt_s,
            law.wrap_pi(pose.yaw_rad - self.prev_yaw),
            ctl.bearing_body_rad if ctl else 0.0,
            ctl.distance_m if ctl else math.inf,
            lp_,
            self.approach.envelope(own.north, own.east, target),
        )
        self.prev_cmd, self.prev_yaw = cmd, pose.yaw_rad
        vc = self.cfg.vehicle
        height_m = self.home_down_m() - pose.down_m
        climb_m = self.cfg.tracker.search_climb_m if mode == Mode.SEARCH else 0.0
        vz = -vc.altitude_gain_1_s * (vc.altitude_m + climb_m - height_m)
        vz = min(max(vz, -vc.max_climb_m_s), vc.max_climb_m_s)
        sp = Setpoint(cmd.vx, cmd.vy, vz, cmd.yaw_rate, lp.time_boot_ms)
        out.append(sp)
        self.last_setpoint, self.last_send_wall_s = sp, wall_s
        self.counters.setpoints += 1
        if self.stream_start_t_s is None:
            self.stream_start_t_s = lp.t_s
        out += self._engage(lp.t_s)
        geo = _geometry(own, target, self.cfg.law.R) if target is not None else _NO_GEOMETRY
        rec = Record(
            lp.t_s,
            self.mode.value,
            pose.north_m,
            pose.east_m,
            pose.down_m,
            pose.yaw_rad,
            target.north if target else math.nan,
            target.east if target else math.nan,
            target.heading if target else math.nan,
            target.speed if target else math.nan,
            target.yaw_rate if target else math.nan,
            geo.distance,
            geo.e1,
            geo.e2,
            geo.e3,
            geo.gamma,
            cmd.vx,
            cmd.vy,
            vz,
            cmd.yaw_rate,
            self.engaged,
        )
        self.last_record = rec
        out.append(rec)
        tm = self.cfg.telemetry
        named_due = lp.t_s - self.last_named_t_s >= 1.0 / tm.named_value_rate_hz - 1e-3
        if target is not None and tm.named_value_float and named_due:
            self.last_named_t_s = lp.t_s
            values = tuple(
                (k, v) for k, v in (("d", geo.distance), ("e1", geo.e1), ("e2", geo.e2)) if math.isfinite(v)
            )
            if self.law_can_fall_back:
                values += (("fallbacks", float(self.counters.law_fallbacks)),)
            out.append(NamedValues(lp.time_boot_ms, values))
        if self.cfg.tracker.gimbal == "track" and target is not None:
            look = target if goal is None else self._search_look(goal, pose, lp.t_s)
            out += self._point_gimbal(lp.t_s, pose, look)
        if self.last_summary_t_s is None:
            self.last_summary_t_s = lp.t_s
        elif lp.t_s - self.last_summary_t_s >= tm.summary_period_s:
            self.last_summary_t_s = lp.t_s
            out.append(Notice(self.summary(), 7))  # DEBUG: on the console with -v, never on the GCS
        return out

    def _engage(self, t_s: float) -> list[Action]:
        """engage = auto: ask for OFFBOARD/GUIDED once the target is tracked and setpoints flow."""
        if (
            not self.engage_auto
            or self.engaged
            or self.requested is not None
            or self.offboard_refused
            or self.mode != Mode.TRACK
            or self.flavour is None
            or self.stream_start_t_s is None
            or t_s - self.stream_start_t_s < self.flavour.stream_before_engage_s
        ):
            return []
        self.requested = "offboard"
        return [RequestMode("offboard"), Notice(f"requesting {self.flavour.offboard_name}")]

    def _point_gimbal(
        self, t_s: float, pose: VehiclePose, target: TargetState
    ) -> list[Action]:
        out: list[Action] = []
        if not self.gimbal_taken:
            self.gimbal_taken = True
            out.append(GimbalTake())
        if t_s - self.last_gimbal_t_s < 0.1:  # 10 Hz is plenty for a gimbal's own loop
            return out
        self.last_gimbal_t_s = t_s
        dn, de = target.north - pose.north_m, target.east - pose.east_m
        height = self.home_down_m() - pose.down_m
        pitch = -math.atan2(height, max(math.hypot(dn, de), 1e-3))
        yaw = law.wrap_pi(math.atan2(de, dn) - pose.yaw_rad)
        out.append(GimbalPoint(pitch, yaw))
        return out

    def on_timer(self, wall_s: float) -> list[Action]:
        """Wall clock, at setpoint_rate_hz: link timeout, and the setpoint stream's watchdog."""
        out: list[Action] = []
        tc = self.cfg.tracker
        # The link is alive while the autopilot sends anything: a lockstep plant on a loaded
        # machine sends its 1 Hz HEARTBEAT (plant time) seconds of wall time apart, but its
        # state every step. MAVProxy declares a link down the same way, on any message.
        heard = [t for t in (self.last_heartbeat_wall_s, self.last_state_wall_s) if t is not None]
        if (
            self.last_heartbeat_wall_s is not None
            and self.mode != Mode.LINK_LOST
            and wall_s - max(heard) > tc.link_timeout_s
        ):
            self.engaged = False
            silent = f"nothing from the autopilot for {tc.link_timeout_s:g} s"
            return self._to(Mode.LINK_LOST, f"{silent}; stopped")
        if self.standby or self.mode not in STREAMING or self.last_setpoint is None:
            return out
        # Only a stream that has stalled for two periods: states arrive up to 24 ms apart on PX4
        # (its 16/24 ms stamps at 0.981 of the wall clock) and jitter on the host; a watchdog at
        # one period slipped duplicates of the last setpoint between them.
        gap_s = WATCHDOG_GAP_PERIODS * self.period_s
        if self.last_send_wall_s is not None and wall_s - self.last_send_wall_s < gap_s:
            return out
        sp = self.last_setpoint
        stale = self.last_state_wall_s is None or wall_s - self.last_state_wall_s > tc.state_timeout_s
        if stale:
            # Vehicle state stopped: do not keep flying the last command blind.
            sp = replace(sp, vx=0.0, vy=0.0, vz=0.0, yaw_rate=0.0)
        self.last_setpoint = sp
        self.last_send_wall_s = wall_s
        self.counters.watchdog_setpoints += 1
        out.append(sp)
        return out

    def on_command_failed(self, kind: str, reason: str) -> list[Action]:
        """A mode request refused or unanswered after its retries."""
        if kind == "offboard":
            self.offboard_refused = True
        self.requested = None
        return [Notice(f"request {kind} failed: {reason}", 3)]

    def shutdown(self) -> list[Action]:
        """SIGINT/SIGTERM: a zero-velocity setpoint and, if we had control, the hold mode."""
        out: list[Action] = [Notice("shutting down")]
        stamp = self.last_setpoint.time_boot_ms if self.last_setpoint else 0
        if self.mode not in (Mode.PILOT, Mode.LINK_LOST):
            out.append(Setpoint(0.0, 0.0, 0.0, 0.0, stamp))
        # In command, or asked to be (the ACK may be in before the HEARTBEAT that shows it).
        if self.engaged or self.requested == "offboard":
            self.requested = "hold"
            out.append(RequestMode("hold"))
        return out

    def counter_values(self) -> dict[str, int]:
        """The detection counters by stable name, for the shutdown "counters:" line: what reached
        the tracker, what was dropped and why, and what the estimator did with the rest."""
        c = self.counters
        out = {
            "detections": c.detections,
            "detections_dropped": c.detections_dropped,
            "detections_out_of_range": c.detections_out_of_range,
            "detections_too_fast": c.detections_too_fast,
        }
        out |= {f"estimator_{k}": v for k, v in sorted(c.estimator.items())}
        return out

    def summary(self) -> str:
        r = self.last_record
        est = ", ".join(f"{k} {v}" for k, v in sorted(self.counters.estimator.items()))
        if r is None:
            return f"{self.mode.value}: no control step yet"
        return (
            f"{self.mode.value} t={r.t_s:.1f}s d={r.distance:.1f}m e1={r.e1:+.2f}m "
            f"e2={math.degrees(r.e2):+.1f}deg v_t={r.target_speed:.1f}m/s "
            f"engaged={r.engaged} setpoints={self.counters.setpoints} "
            f"detections={self.counters.detections} dropped={self.counters.detections_dropped}"
            f" [{est}]"
        )
