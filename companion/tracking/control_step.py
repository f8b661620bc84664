"""One control step: the target's estimate -> the law -> the limits -> altitude hold -> the
setpoint. Pure: the mode comes from the mode machine, the state from the caller.

Both sides are taken at the time the setpoint acts: the estimate is predicted there
(tracker.prediction_lead_s), so the vehicle's position is led by its velocity too. In SEARCH
the law flies against where the car was last seen (companion.control.search), and the camera
sweeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion import events as ev
from companion.actions import Action, Notice, Setpoint
from companion.config import Config
from companion.control import CameraView, follow_angle, law, limits, make_controller, search
from companion.control.controller import Controller, ControlOutput, WithoutCourse, body_to_ned, ned_to_body
from companion.estimation.estimator import Estimate
from companion.tracking.counters import TrackerCounters
from companion.tracking.modes import Mode, Search
from companion.values import OwnMotion, TargetState, VehiclePose

SEARCH_YAW_GAIN_1_S = 2.0  # the swept nose is steered at this gain (the paper's k2)
SEARCH_LOOK_R_SHARE = 2.0  # inside the set a gimbal looks 2 R out: 45-ish deg down sees 5 m to far


@dataclass(frozen=True, slots=True)
class Step:
    """What one step flew: the setpoint, the vehicle as the law saw it, the target it flew
    against (None: none, zero velocity) and where a taken gimbal looks."""

    setpoint: Setpoint
    own: OwnMotion
    target: TargetState | None
    look: TargetState | None
    course_known: bool = True  # False: the estimator's course not yet valid (see car_for_law)


def car_for_law(est: Estimate, without_course: WithoutCourse) -> TargetState:
    """The car a law is handed: the estimate's, or while its course is not trusted, what the
    law's WithoutCourse says (a stopped car, or one driving straight on)."""
    target = est.target
    if est.heading_valid or without_course == "as-estimated":
        return target
    if without_course == "straight" and est.velocity_valid:
        return replace(target, yaw_rate=0.0)
    return replace(target, speed=0.0, yaw_rate=0.0)


class ControlStep:
    """The configured law with its limits and altitude hold, for one vehicle."""

    def __init__(
        self, cfg: Config, autopilot: str | None, counters: TrackerCounters, gimbal_moves: bool = False
    ) -> None:
        self.cfg = cfg
        self.counters = counters
        self.autopilot = autopilot
        self.gimbal_moves = gimbal_moves
        self.vehicle_limits = cfg.limits  # what the vehicle can do: the law's and the approach's model
        self.controller = self._controller(autopilot)
        self.approach = limits.ApproachGate(cfg.law, cfg.limits)
        self.prev_cmd: limits.Command | None = None
        self.prev_yaw = 0.0
        self.mode_before_step = Mode.WAIT_TARGET
        self.law_can_fall_back = False  # the law reported a fall-back state (ControlOutput.fallback)

    def _controller(self, autopilot: str | None) -> Controller:
        """The configured law, for the autopilot as far as it is known (and a fixed camera's
        view, which the predictive law keeps the car in; a gimbal that moves has none). On the
        vehicle's clock the predictive law's wall-clock guard is off: a loaded host must not
        decide which steps fall back."""
        cfg, cam = self.cfg, self.cfg.camera
        view = None
        if not self.gimbal_moves:
            view = CameraView(math.radians(cam.tilt_deg), math.radians(cam.vfov_deg), cfg.vehicle.altitude_m)
        predictive = cfg.predictive
        if cfg.tracker.clock == "vehicle":  # lockstep: no wall-clock guard, the iterations decide
            predictive = replace(predictive, solver_budget_ms=0.0)
        return make_controller(cfg.law_name, cfg.law, self.vehicle_limits, autopilot, predictive, view)

    def for_autopilot(self, autopilot: str) -> None:
        """The autopilot is known: the predictive law models its loop."""
        self.autopilot = autopilot
        self.controller = self._controller(autopilot)

    def reconfigure(self, cfg: Config, gimbal_moves: bool, vehicle_limits: limits.LimitParams) -> None:
        """New limits (the autopilot's) or a camera found to move: the law and the approach
        envelope made again for them. cfg.limits bound each command; vehicle_limits are what
        the vehicle will do (the autopilot's acceleration), which the law and the approach's
        braking model."""
        self.cfg, self.gimbal_moves, self.vehicle_limits = cfg, gimbal_moves, vehicle_limits
        self.controller = self._controller(self.autopilot)
        self.approach = limits.ApproachGate(cfg.law, vehicle_limits)

    def retune(self, cfg: Config) -> None:
        """A setting changed in flight (companion.tracking.ground_params), already slewed: the
        law and the approach band take the new R and R_max with their state kept, the altitude
        hold its new height; a new height also moves a fixed camera's view, for which the law is
        built again."""
        altitude_changed = cfg.vehicle.altitude_m != self.cfg.vehicle.altitude_m
        self.cfg = cfg
        if altitude_changed and not self.gimbal_moves:
            self.controller = self._controller(self.autopilot)
        else:
            self.controller.retune(cfg.law)
        self.approach.retune(cfg.law, self.vehicle_limits)

    def step(
        self,
        mode: Mode,
        est: Estimate | None,
        search_: Search | None,
        lp: ev.LocalPosition,
        pose: VehiclePose,
        dt_s: float,
        height_m: float,
    ) -> tuple[Step, list[Action]]:
        """The setpoint for this state, in mode, with what the law reported."""
        lead_s = self.cfg.tracker.prediction_lead_s
        own = OwnMotion(
            pose.north_m + lp.vn_m_s * lead_s,
            pose.east_m + lp.ve_m_s * lead_s,
            pose.yaw_rad,
            lp.vn_m_s,
            lp.ve_m_s,
        )
        if mode == Mode.TRACK and self.mode_before_step != Mode.TRACK:
            self.controller.reset()  # (re)acquired: no shaping state from before the gap
        self.mode_before_step = mode
        target = car_for_law(est, self.controller.without_course) if est is not None else None
        course_known = est is None or est.heading_valid
        goal = None
        if mode == Mode.SEARCH and search_ is not None:
            goal = _search_goal(search_, lp.t_s)
            target = goal.centre
        ctl, cmd, out = self._law(own, target, est, dt_s)
        if ctl is not None and target is not None and goal is None and course_known:
            cmd = self._follow_angle(cmd, own, target)
        if goal is not None and ctl is not None:
            cmd = replace(
                cmd,
                yaw_rate=SEARCH_YAW_GAIN_1_S
                * law.wrap_pi(self._sweep(goal, pose, search_, lp.t_s) - pose.yaw_rad),
            )
        cmd = limits.apply(
            cmd,
            self.prev_cmd,
            dt_s,
            law.wrap_pi(pose.yaw_rad - self.prev_yaw),
            ctl.bearing_body_rad if ctl else 0.0,
            ctl.distance_m if ctl else math.inf,
            self.cfg.limits,
            self.approach.envelope(own.north, own.east, target),
        )
        self.prev_cmd, self.prev_yaw = cmd, pose.yaw_rad
        vz = self._altitude_hold(height_m, mode)
        look = target if goal is None else self._search_look(goal, pose, search_, lp.t_s)
        sp = Setpoint(cmd.vx, cmd.vy, vz, cmd.yaw_rate, lp.time_boot_ms)
        return Step(sp, own, target, look, course_known or goal is not None), out

    def _law(
        self, own: OwnMotion, target: TargetState | None, est: Estimate | None, dt_s: float
    ) -> tuple[ControlOutput | None, limits.Command, list[Action]]:
        """The law's command (zero without a target or when the law refuses the input), and
        its fall-back said once."""
        if target is None:
            return None, limits.ZERO, []
        period_s = 1.0 / self.cfg.tracker.setpoint_rate_hz
        try:
            cov = est.cov if est is not None else None
            ctl = self.controller.step(own, target, dt_s if dt_s > 0.0 else period_s, cov)
        except ValueError:
            self.counters.law_errors += 1
            return None, limits.ZERO, []
        out: list[Action] = []
        if ctl.fallback is not None:
            self.law_can_fall_back = True
            if ctl.fallback:
                self.counters.law_fallbacks += 1
                self.counters.law_solver_late += int(ctl.diagnostics.get("solver_late", 0.0))
                if self.counters.law_fallbacks == 1:
                    out.append(Notice(f"{self.controller.name}: {ctl.fallback}; paper's law for that step "
                                      "(counted as NAMED_VALUE_FLOAT fallbacks)", 4))  # fmt: skip
        return ctl, limits.Command(ctl.vx, ctl.vy, ctl.yaw_rate), out

    def _follow_angle(self, cmd: limits.Command, own: OwnMotion, target: TargetState) -> limits.Command:
        """The law's command holding the follow angle round the car (companion.control.
        follow_angle; unchanged with its gain 0 or a law that places the vehicle itself)."""
        if self.cfg.law_name not in follow_angle.FREE_BEARING_LAWS or self.cfg.follow.gain <= 0.0:
            return cmd
        vn, ve = body_to_ned(cmd.vx, cmd.vy, own.yaw)
        min_speed, band_out_m = self.cfg.limits.min_target_speed_m_s, self.cfg.law.R + self.cfg.law.R_max
        dn, de, dyaw = follow_angle.change(
            own.north, own.east, vn, ve, target, self.cfg.follow, min_speed, band_out_m
        )
        dx, dy = ned_to_body(dn, de, own.yaw)
        return replace(cmd, vx=cmd.vx + dx, vy=cmd.vy + dy, yaw_rate=cmd.yaw_rate + dyaw)

    def _altitude_hold(self, height_m: float, mode: Mode) -> float:
        """vz toward the configured height (and the search's climb), bounded."""
        vc = self.cfg.vehicle
        climb_m = self.cfg.tracker.search_climb_m if mode == Mode.SEARCH else 0.0
        vz = -vc.altitude_gain_1_s * (vc.altitude_m + climb_m - height_m)
        return min(max(vz, -vc.max_climb_m_s), vc.max_climb_m_s)

    def _sweep(self, goal: search.SearchGoal, pose: VehiclePose, s: Search | None, t_s: float) -> float:
        """Where the search's sweep points now (NED bearing, rad)."""
        assert s is not None
        cam, lp = self.cfg.camera, self.cfg.limits
        return search.sweep_bearing(
            goal, pose.north_m, pose.east_m, math.radians(cam.hfov_deg), lp.max_yaw_rate_rad_s,
            t_s - s.start_t_s,
        )  # fmt: skip

    def _search_look(
        self, goal: search.SearchGoal, pose: VehiclePose, s: Search | None, t_s: float
    ) -> TargetState:
        """Where a taken gimbal looks in SEARCH: along the nose's sweep, at the goal's range."""
        centre = goal.centre
        d = math.hypot(centre.north - pose.north_m, centre.east - pose.east_m)
        if goal.radius_m >= d:  # inside the set: tilted for the near ground and the far
            d = max(d, SEARCH_LOOK_R_SHARE * self.cfg.law.R)
        b = self._sweep(goal, pose, s, t_s)
        return replace(centre, north=pose.north_m + d * math.cos(b), east=pose.east_m + d * math.sin(b))


def _search_goal(s: Search, t_s: float) -> search.SearchGoal:
    """SEARCH: the set about where the car was last seen (companion.control.search)."""
    seen = s.seen
    return search.search_goal(seen.target, seen.cov, t_s - seen.t_s)
