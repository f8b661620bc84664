"""ArduCopter's FOLLOW mode, re-implemented with the law's interface. Pure.

What was read (ArduPilot/ardupilot, master):

- ``libraries/AP_Follow/AP_Follow.cpp`` @ 00f02a67266abf4a5ac287a22ea9a98fdb38561f:
  ``update_estimates()`` keeps a kinematic *estimate* of the lead (position, velocity,
  acceleration, heading, heading rate) that is pulled towards each report by
  ``shape_pos_vel_accel_xy`` with FOLL_ACCEL_NE = 2.5 m/s^2 and FOLL_JERK_NE = 5 m/s^3, and a
  heading estimate shaped by ``shape_angle_vel_accel`` with FOLL_ACCEL_H = 90 deg/s^2 and
  FOLL_JERK_H = 360 deg/s^3; ``estimate_error_too_large()`` resets it when it drifts beyond
  what those limits allow in 3 s. With FOLL_OFS_TYPE = 1 the offset is rotated by the
  estimated heading and the offset point gets the rigid-body velocity and acceleration
  terms. Those terms are written as in ArduPilot PR #33038 (merged 2026-05, "Follow mode
  offset rotation fix": v = w x r, a = alpha x r + w x (w x r)); the commit read above still
  had the sign and the extra |r| factor that PR removed.
- ``ArduCopter/mode_follow.cpp`` @ 9810503419f317c2385acfce9e4399b23aaa5f3d: ``run()``
  feeds the offset point's position, velocity and acceleration to
  ``pos_control->input_pos_vel_accel_NE_m`` (shaped again with WPNAV_ACCEL = 2.5 m/s^2,
  PSC_JERK_NE = 5 m/s^3, WPNAV_SPEED = 10 m/s) and, with FOLL_YAW_BEHAVE = 1 (face the
  lead), points the nose from the position target to the lead's estimate.
- ``libraries/AC_AttitudeControl/AC_PosControl.cpp`` (``NE_update_controller``): velocity
  target = shaped velocity + sqrt_controller(position error, PSC_NE_POS_P = 1).
- ``libraries/AP_Math/control.cpp`` @ 00b6cbbfa312a1e9416fb1abfb2471c54beb6142: the shaping
  functions below keep ArduPilot's names and steps.
- ``AC_AttitudeControl.cpp`` ``input_shaping_angle``: yaw rate = sqrt_controller(yaw error,
  1/ATC_INPUT_TC, ATC_ACCEL_Y_MAX), acceleration limited.

Adaptations, each because our output is a body velocity + yaw rate setpoint and not
ArduCopter's internal accelerations: the velocity target is the output (the vehicle's own
velocity loop takes the place of ArduCopter's velocity PID), the acceleration feed-forward
is passed as a velocity lead ``accel_ff_lead_s`` * a (a first-order velocity loop with time
constant tau turns a lead of tau * a into the acceleration a), and the yaw error is taken
against the measured yaw rather than ArduCopter's internal attitude target. The lead is
the target our estimator reports (no FOLLOW_TARGET message delay to project over).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion.control import law
from companion.control.controller import (
    ControlOutput,
    Covariance,
    WithoutCourse,
    check_finite,
    line_of_sight,
    ned_to_body,
)
from companion.values import OwnMotion, TargetState

Vec = tuple[float, float]

# AP_Follow::estimate_error_too_large() and have_target(): AP_FOLLOW_TIMEOUT_MS.
FOLLOW_TIMEOUT_S = 3.0


@dataclass(frozen=True, slots=True)
class ArduPilotFollowParams:
    """ArduCopter defaults (parameter names in the comments); the offset is -R behind the lead."""

    offset_behind_m: float = 10.0  # -FOLL_OFS_X with FOLL_OFS_TYPE = 1 (set from the law's R)
    foll_accel_ne_m_s2: float = 2.5  # FOLL_ACCEL_NE
    foll_jerk_ne_m_s3: float = 5.0  # FOLL_JERK_NE
    foll_accel_h_rad_s2: float = math.radians(90.0)  # FOLL_ACCEL_H
    foll_jerk_h_rad_s3: float = math.radians(360.0)  # FOLL_JERK_H
    wpnav_speed_m_s: float = 10.0  # WPNAV_SPEED: pos_control max and correction speed
    wpnav_accel_m_s2: float = 2.5  # WPNAV_ACCEL: pos_control max and correction acceleration
    psc_jerk_ne_m_s3: float = 5.0  # PSC_JERK_NE
    psc_ne_pos_p: float = 1.0  # PSC_NE_POS_P, 1/s
    atc_input_tc_s: float = 0.15  # ATC_INPUT_TC
    atc_accel_y_max_rad_s2: float = math.radians(270.0)  # ATC_ACCEL_Y_MAX (27000 cdeg/s^2)
    accel_ff_lead_s: float = 0.3  # acceleration feed-forward as a velocity lead (see above)


# --- libraries/AP_Math/control.cpp ------------------------------------------------------------


def _length(v: Vec) -> float:
    return math.hypot(v[0], v[1])


def _limit_length(v: Vec, max_length: float) -> Vec:
    n = _length(v)
    if n > max_length and n > 0.0:
        return v[0] * max_length / n, v[1] * max_length / n
    return v


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """Linear near zero, sqrt(2 a |e|) beyond second_ord_lim / p^2; never overshoots in one dt."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error)
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            rate = math.sqrt(2.0 * second_ord_lim * (error - linear_dist / 2.0))
        elif error < -linear_dist:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - linear_dist / 2.0))
        else:
            rate = error * p
    if dt > 0.0:
        return min(max(rate, -abs(error) / dt), abs(error) / dt)
    return rate


def sqrt_controller_vec(error: Vec, p: float, second_ord_lim: float, dt: float) -> Vec:
    """sqrt_controller along the error vector's direction."""
    n = _length(error)
    if n <= 0.0:
        return 0.0, 0.0
    k = sqrt_controller(n, p, second_ord_lim, dt) / n
    return error[0] * k, error[1] * k


def sqrt_controller_accel(error: float, rate_cmd: float, rate_state: float, p: float, lim: float) -> float:
    """The rate of change of sqrt_controller's output implied by the closing rate (chain rule)."""
    if not rate_cmd * rate_state > 0.0:
        return 0.0
    if lim <= 0.0:
        return -p * rate_state
    if p <= 0.0:
        return 0.0 if rate_cmd == 0.0 else -(lim / abs(rate_cmd)) * rate_state
    if abs(error) <= lim / (p * p):
        return -p * rate_state
    return 0.0 if rate_cmd == 0.0 else -(lim / abs(rate_cmd)) * rate_state


def limit_accel_corner_xy(vel: Vec, accel: Vec, accel_max: float) -> Vec:
    """Limit |accel| to accel_max, braking first along vel, else cross-track first."""
    if accel_max <= 0.0:
        return accel
    speed = _length(vel)
    if speed == 0.0:
        return _limit_length(accel, accel_max)
    accel = _limit_length(accel, 2.0 * accel_max)
    un, ue = vel[0] / speed, vel[1] / speed
    along = accel[0] * un + accel[1] * ue
    cross = (accel[0] - along * un, accel[1] - along * ue)
    if along > 0.0:
        cross_mag = min(_length(cross), accel_max)
        cross = _limit_length(cross, accel_max)
        along = min(along, math.sqrt(max(accel_max * accel_max - cross_mag * cross_mag, 0.0)))
    else:
        along = max(along, -accel_max)
        cross = _limit_length(cross, math.sqrt(max(accel_max * accel_max - along * along, 0.0)))
    return cross[0] + along * un, cross[1] + along * ue


def shape_accel_xy(accel_desired: Vec, accel: Vec, jerk_max: float, dt: float) -> Vec:
    """Move accel towards accel_desired by at most jerk_max * dt."""
    d = _limit_length((accel_desired[0] - accel[0], accel_desired[1] - accel[1]), jerk_max * dt)
    return accel[0] + d[0], accel[1] + d[1]


def shape_pos_vel_accel_xy(
    pos_desired: Vec,
    vel_desired: Vec,
    accel_desired: Vec,
    pos: Vec,
    vel: Vec,
    accel: Vec,
    vel_max: float,
    accel_max: float,
    jerk_max: float,
    dt: float,
    limit_total: bool,
) -> Vec:
    """The jerk-limited acceleration that brings (pos, vel) onto (pos_desired, vel_desired)."""
    k_v = jerk_max / accel_max
    vel_corr: Vec = (0.0, 0.0)
    pe = (pos_desired[0] - pos[0], pos_desired[1] - pos[1])
    pe_len = _length(pe)
    if pe_len > 0.0:
        closing = ((vel[0] - vel_desired[0]) * pe[0] + (vel[1] - vel_desired[1]) * pe[1]) / pe_len
        corr = sqrt_controller(pe_len, k_v, accel_max, dt)
        corr += sqrt_controller_accel(pe_len, corr, closing, k_v, accel_max) / k_v
        if vel_max > 0.0:
            corr = min(max(corr, -vel_max), vel_max)
        vel_corr = (pe[0] * corr / pe_len, pe[1] * corr / pe_len)
    vel_target = (vel_desired[0] + vel_corr[0], vel_desired[1] + vel_corr[1])
    if limit_total and vel_max > 0.0:
        vel_target = _limit_length(vel_target, vel_max)
    accel_target = ((vel_target[0] - vel[0]) * k_v, (vel_target[1] - vel[1]) * k_v)
    accel_target = limit_accel_corner_xy(vel, accel_target, accel_max)
    accel_target = (accel_target[0] + accel_desired[0], accel_target[1] + accel_desired[1])
    if limit_total:
        accel_target = _limit_length(accel_target, accel_max)
    return shape_accel_xy(accel_target, accel, jerk_max, dt)


def shape_angle_vel_accel(
    angle_desired: float,
    rate_desired: float,
    angle: float,
    rate: float,
    accel: float,
    accel_max: float,
    jerk_max: float,
    dt: float,
) -> float:
    """shape_pos_vel_accel on an angle (desired wrapped next to the current), no rate limit."""
    pos_error = law.wrap_pi(angle_desired - angle)
    k_v = jerk_max / accel_max
    corr = sqrt_controller(pos_error, k_v, accel_max, dt)
    corr += sqrt_controller_accel(pos_error, corr, rate - rate_desired, k_v, accel_max) / k_v
    accel_target = min(max((rate_desired + corr - rate) * k_v, -accel_max), accel_max)
    return accel + min(max(accel_target - accel, -jerk_max * dt), jerk_max * dt)


def update_pos_vel_accel_xy(pos: Vec, vel: Vec, accel: Vec, dt: float) -> tuple[Vec, Vec]:
    """Integrate position and velocity over dt with a constant acceleration (no limit vector)."""
    h = 0.5 * dt * dt
    new_pos = (pos[0] + vel[0] * dt + accel[0] * h, pos[1] + vel[1] * dt + accel[1] * h)
    return new_pos, (vel[0] + accel[0] * dt, vel[1] + accel[1] * dt)


def calc_max_velocity_change(accel_max: float, jerk_max: float, timeout_s: float) -> float:
    """AP_Follow: the largest velocity change a jerk-limited profile makes in timeout_s."""
    t_jerk = accel_max / jerk_max
    if timeout_s >= 2.0 * t_jerk:
        return accel_max * t_jerk + accel_max * (timeout_s - 2.0 * t_jerk)
    return 0.5 * jerk_max * (0.5 * timeout_s) ** 2


# --- AP_Follow + ModeFollow ---------------------------------------------------------------------


class ArduPilotFollow:
    """FOLLOW mode with FOLL_OFS_TYPE = 1, offset R behind the lead, FOLL_YAW_BEHAVE = 1."""

    name = "ardupilot-follow"
    without_course: WithoutCourse = "as-estimated"  # feeds forward the velocity, course or not

    def __init__(self, params: ArduPilotFollowParams) -> None:
        self.p = params
        self.reset()

    def retune(self, params: law.LawParams) -> None:
        """A new R: the offset behind the lead (FOLL_OFS_X, read each step by AP_Follow too)."""
        self.p = replace(self.p, offset_behind_m=params.R)

    def reset(self) -> None:
        # AP_Follow's estimate of the lead.
        self._valid = False
        self._est_pos: Vec = (0.0, 0.0)
        self._est_vel: Vec = (0.0, 0.0)
        self._est_acc: Vec = (0.0, 0.0)
        self._est_heading = 0.0
        self._est_heading_rate = 0.0
        self._est_heading_accel = 0.0
        # AC_PosControl's desired (shaped) NE path; initialised from the vehicle on first step.
        self._pc_started = False
        self._pc_pos: Vec = (0.0, 0.0)
        self._pc_vel: Vec = (0.0, 0.0)
        self._pc_acc: Vec = (0.0, 0.0)
        self._yaw_sp: float | None = None
        self._yaw_rate = 0.0

    def _estimate_error_too_large(self, pos: Vec, vel: Vec) -> bool:
        p = self.p
        pos_thresh = p.foll_accel_ne_m_s2 * (0.5 * FOLLOW_TIMEOUT_S) ** 2
        vel_thresh = calc_max_velocity_change(p.foll_accel_ne_m_s2, p.foll_jerk_ne_m_s3, FOLLOW_TIMEOUT_S)
        pe = _length((self._est_pos[0] - pos[0], self._est_pos[1] - pos[1]))
        ve = _length((self._est_vel[0] - vel[0], self._est_vel[1] - vel[1]))
        return pe > pos_thresh or ve > vel_thresh

    def _update_estimate(self, target: TargetState, dt: float) -> None:
        """AP_Follow::update_estimates(): shape the estimate towards the lead's report."""
        p = self.p
        c, s = math.cos(target.heading), math.sin(target.heading)
        pos = (target.north, target.east)
        vel = (target.speed * c, target.speed * s)
        # FOLLOW_TARGET with the ACCEL bit: a turning car's acceleration is centripetal.
        acc = (-target.speed * target.yaw_rate * s, target.speed * target.yaw_rate * c)
        if self._valid and self._estimate_error_too_large(pos, vel):
            self._valid = False
        if not self._valid:
            self._est_pos, self._est_vel, self._est_acc = pos, vel, acc
            self._est_heading, self._est_heading_rate = target.heading, target.yaw_rate
            self._est_heading_accel = 0.0
            self._valid = True
            return
        self._est_pos, self._est_vel = update_pos_vel_accel_xy(
            self._est_pos, self._est_vel, self._est_acc, dt
        )
        self._est_acc = shape_pos_vel_accel_xy(
            pos, vel, acc, self._est_pos, self._est_vel, self._est_acc,
            0.0, p.foll_accel_ne_m_s2, p.foll_jerk_ne_m_s3, dt, False,
        )  # fmt: skip
        self._est_heading_accel = shape_angle_vel_accel(
            target.heading, target.yaw_rate, self._est_heading, self._est_heading_rate,
            self._est_heading_accel, p.foll_accel_h_rad_s2, p.foll_jerk_h_rad_s3, dt,
        )  # fmt: skip
        a = self._est_heading_accel
        self._est_heading = law.wrap_pi(self._est_heading + self._est_heading_rate * dt + 0.5 * a * dt * dt)
        self._est_heading_rate += a * dt

    def _offset_point(self) -> tuple[Vec, Vec, Vec]:
        """The offset point R behind the lead and its rigid-body velocity and acceleration."""
        h = self._est_heading
        r = (-self.p.offset_behind_m * math.cos(h), -self.p.offset_behind_m * math.sin(h))
        w, alpha = self._est_heading_rate, self._est_heading_accel
        # About the NED down axis: w x r = w (-r_e, r_n); w x (w x r) = -w^2 r.
        vel = (self._est_vel[0] - w * r[1], self._est_vel[1] + w * r[0])
        acc = (
            self._est_acc[0] - alpha * r[1] - w * w * r[0],
            self._est_acc[1] + alpha * r[0] - w * w * r[1],
        )
        return (self._est_pos[0] + r[0], self._est_pos[1] + r[1]), vel, acc

    def step(
        self, own: OwnMotion, target: TargetState, dt_s: float, target_cov: Covariance = None
    ) -> ControlOutput:
        check_finite(own, target, dt_s)
        p = self.p
        self._update_estimate(target, dt_s)
        ofs_pos, ofs_vel, ofs_acc = self._offset_point()

        if not self._pc_started:  # NE_init_controller(): start the path at the vehicle
            self._pc_pos, self._pc_vel, self._pc_acc = (own.north, own.east), (own.vn, own.ve), (0.0, 0.0)
            self._pc_started = True
        # input_pos_vel_accel_NE_m()
        self._pc_pos, self._pc_vel = update_pos_vel_accel_xy(self._pc_pos, self._pc_vel, self._pc_acc, dt_s)
        self._pc_acc = shape_pos_vel_accel_xy(
            ofs_pos, ofs_vel, ofs_acc, self._pc_pos, self._pc_vel, self._pc_acc,
            p.wpnav_speed_m_s, p.wpnav_accel_m_s2, p.psc_jerk_ne_m_s3, dt_s, False,
        )  # fmt: skip
        # NE_update_controller(): velocity target = P(position error) + shaped velocity.
        corr = sqrt_controller_vec(
            (self._pc_pos[0] - own.north, self._pc_pos[1] - own.east),
            p.psc_ne_pos_p,
            p.wpnav_accel_m_s2,
            dt_s,
        )
        corr = _limit_length(corr, p.wpnav_speed_m_s)
        vn = self._pc_vel[0] + corr[0] + p.accel_ff_lead_s * self._pc_acc[0]
        ve = self._pc_vel[1] + corr[1] + p.accel_ff_lead_s * self._pc_acc[1]

        # FOLL_YAW_BEHAVE = 1: face the lead from the position target.
        to_lead = (self._est_pos[0] - self._pc_pos[0], self._est_pos[1] - self._pc_pos[1])
        if _length(to_lead) > 1.0:
            self._yaw_sp = math.atan2(to_lead[1], to_lead[0])
        yaw_sp = own.yaw if self._yaw_sp is None else self._yaw_sp
        desired = sqrt_controller(
            law.wrap_pi(yaw_sp - own.yaw), 1.0 / max(p.atc_input_tc_s, 0.01), p.atc_accel_y_max_rad_s2, dt_s
        )
        step = p.atc_accel_y_max_rad_s2 * dt_s
        self._yaw_rate = min(max(desired, self._yaw_rate - step), self._yaw_rate + step)

        vx, vy = ned_to_body(vn, ve, own.yaw)
        distance, bearing = line_of_sight(own, target)
        return ControlOutput(
            vx=vx,
            vy=vy,
            yaw_rate=self._yaw_rate,
            distance_m=distance,
            bearing_body_rad=bearing,
            diagnostics={
                "offset_error_m": _length((ofs_pos[0] - own.north, ofs_pos[1] - own.east)),
                "estimate_lag_m": _length((self._est_pos[0] - target.north, self._est_pos[1] - target.east)),
            },
        )
