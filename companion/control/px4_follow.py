"""PX4's Follow Target flight task, re-implemented with the law's interface. Pure.

What was read (PX4/PX4-Autopilot, main; the v1.14 design by junwoo091400):

- ``src/modules/flight_mode_manager/tasks/AutoFollowTarget/FlightTaskAutoFollowTarget.cpp``
  (the version with ``update_orbit_angle_trajectory`` and the orbit acceleration
  feed-forward) and its ``.hpp`` constants: the estimate is smoothed by a second-order
  reference model (natural frequency 1 rad/s, damping 0.7071); the target's course is taken
  from the smoothed velocity when both it and the raw one exceed 1 m/s; the *orbit angle*
  (where around the target the drone sits) is driven towards course + FLW_TGT_FA by a
  jerk-limited trajectory (jerk 4/D, acceleration 2/D, rate FLW_TGT_MAX_VEL/D, with
  ``computeMaxSpeedFromDistance`` to arrive without overshoot); the setpoints are
  position = target + D (cos, sin)(orbit angle), velocity = target velocity + orbit
  tangential velocity, acceleration = orbit centripetal + tangential acceleration; the yaw
  setpoint points from the drone to the smoothed target.
- ``follow_target_params.yaml`` @ f781c2885af81a59073eef47a0479e567eee83eb: FLW_TGT_DST
  (default 8 m, here the law's R), FLW_TGT_FA = 180 deg (behind), FLW_TGT_MAX_VEL = 5 m/s.
- ``src/lib/mathlib/math/filter/second_order_reference_model.hpp`` @ 97b8edfe6f42: bilinear
  discretisation with rate feed-forward, reset when the step exceeds its Nyquist bound.
- ``src/lib/motion_planning/VelocitySmoothing.cpp`` @ b49488140956: T1/T2/T3 jerk-limited
  velocity profile (``updateDurations``, ``updateTraj``); ``TrajMath.hpp``
  ``computeMaxSpeedFromDistance``.
- ``mc_pos_control/PositionControl`` (MPC_XY_P = 0.95, MPC_XY_VEL_MAX = 12 m/s,
  ``ControlMath::constrainXY`` keeps the position correction before the feed-forward) and
  the attitude controller's yaw P (MC_YAW_P = 2.8, MC_YAWRATE_MAX = 200 deg/s).
- ``follow_target_estimator/TargetEstimator.cpp`` @ bdc3a3f6c14b (an alpha-beta-gamma filter
  on FOLLOW_TARGET GPS fixes) is *not* re-implemented: as in PX4, estimation is apart from
  the task, and here the app's own estimator takes its place for every law alike.

Adaptations: the acceleration setpoint becomes a velocity lead ``accel_ff_lead_s`` * a (our
output is a velocity setpoint; a first-order velocity loop with time constant tau turns a
lead tau * a into the acceleration a); the orbit angle and course start at the drone's
actual bearing and the target's course on the first step (PX4 starts the orbit trajectory
at angle 0, a start-up transient that is not what this comparison is about).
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

# FlightTaskAutoFollowTarget.hpp constants.
TARGET_POS_VEL_FILTER_NATURAL_FREQUENCY_RAD_S = 1.0
TARGET_POS_VEL_FILTER_DAMPING_RATIO = 0.7071
TARGET_SPEED_DEADZONE_FOR_ORIENTATION_TRACKING_M_S = 1.0
ORBIT_TRAJECTORY_MAX_JERK_M_S3 = 4.0
ORBIT_TRAJECTORY_MAX_ACCELERATION_M_S2 = 2.0
MINIMUM_DISTANCE_TO_TARGET_FOR_YAW_CONTROL_M = 1.0


@dataclass(frozen=True, slots=True)
class Px4FollowParams:
    """PX4 defaults (parameter names in the comments)."""

    flw_tgt_dst_m: float = 8.0  # FLW_TGT_DST (set from the law's R)
    flw_tgt_fa_rad: float = math.pi  # FLW_TGT_FA = 180 deg: behind the target's course
    flw_tgt_max_vel_m_s: float = 5.0  # FLW_TGT_MAX_VEL: orbit tangential speed bound
    mpc_xy_p: float = 0.95  # MPC_XY_P, 1/s
    mpc_xy_vel_max_m_s: float = 12.0  # MPC_XY_VEL_MAX
    mc_yaw_p: float = 2.8  # MC_YAW_P, 1/s
    mc_yawrate_max_rad_s: float = math.radians(200.0)  # MC_YAWRATE_MAX
    accel_ff_lead_s: float = 0.3  # acceleration feed-forward as a velocity lead (see above)


class SecondOrderReferenceModel2:
    """math::SecondOrderReferenceModel<Vector2f> with the default bilinear discretisation."""

    def __init__(self, natural_freq_rad_s: float, damping_ratio: float) -> None:
        self.k_x = natural_freq_rad_s**2  # spring constant
        self.k_v = 2.0 * damping_ratio * natural_freq_rad_s  # damping coefficient
        z2 = damping_ratio**2
        cutoff = natural_freq_rad_s * math.sqrt(1.0 - 2.0 * z2 + math.sqrt(4.0 * z2 * z2 - 4.0 * z2 + 2.0))
        self.max_time_step_s = 2.0 * math.pi / (cutoff * 4.0)  # kSampleRateMultiplier = 4
        self.state: Vec = (0.0, 0.0)
        self.rate: Vec = (0.0, 0.0)
        self._last_state: Vec = (0.0, 0.0)
        self._last_rate: Vec = (0.0, 0.0)

    def reset(self, state: Vec, rate: Vec) -> None:
        self.state, self.rate = state, rate
        self._last_state, self._last_rate = state, rate

    def update(self, dt: float, state_sample: Vec, rate_sample: Vec) -> None:
        if dt > self.max_time_step_s or dt < 0.0:
            self.reset(state_sample, rate_sample)
            return
        kx, kv = self.k_x, self.k_v
        dt2 = dt * dt
        inv = 1.0 / (0.25 * kx * dt2 + 0.5 * kv * dt + 1.0)
        a00 = (-0.25 * kx * dt2 + 0.5 * kv * dt + 1.0) * inv
        a01 = dt * inv
        a10 = -kx * dt * inv
        a11 = (-0.25 * kx * dt2 - 0.5 * kv * dt + 1.0) * inv
        b00, b01 = 0.5 * kx * dt2 * inv, 0.5 * kv * dt2 * inv
        b10, b11 = kx * dt * inv, kv * dt * inv
        (x0, x1), (v0, v1) = self.state, self.rate
        (u0, u1), (r0, r1) = self._last_state, self._last_rate
        self.state = (a00 * x0 + a01 * v0 + b00 * u0 + b01 * r0, a00 * x1 + a01 * v1 + b00 * u1 + b01 * r1)
        self.rate = (a10 * x0 + a11 * v0 + b10 * u0 + b11 * r0, a10 * x1 + a11 * v1 + b10 * u1 + b11 * r1)
        self._last_state, self._last_rate = state_sample, rate_sample


def compute_max_speed_from_distance(
    jerk: float, accel: float, braking_distance: float, final_speed: float
) -> float:
    """TrajMath.hpp: the largest speed that still stops within braking_distance."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * braking_distance - final_speed * final_speed
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final_speed)


class VelocitySmoothing:
    """VelocitySmoothing.cpp: a jerk-limited (T1, T2, T3) profile towards a velocity setpoint."""

    def __init__(self) -> None:
        self.max_jerk = 1.0
        self.max_accel = 1.0
        self.max_vel = 1.0
        self.reset(0.0, 0.0, 0.0)

    def reset(self, accel: float, vel: float, pos: float) -> None:
        self.a, self.v, self.x = accel, vel, pos
        self._init = (accel, vel, pos)
        self._t1 = self._t2 = self._t3 = 0.0
        self._direction = 0
        self._local_time = 0.0

    def _vel_at_zero_acc(self) -> float:
        if abs(self.a) <= 1e-7:
            return self.v
        j = -math.copysign(self.max_jerk, self.a)
        t = -self.a / j
        return self.v + self.a * t + 0.5 * j * t * t

    def _t1_for(self, a0: float, v3: float, j_max: float) -> float:
        delta = 2.0 * a0 * a0 + 4.0 * j_max * v3
        if delta < 0.0:
            return 0.0
        sq = math.sqrt(delta)
        t1_plus, t1_minus = (-a0 + 0.5 * sq) / j_max, (-a0 - 0.5 * sq) / j_max
        t1 = 0.0
        if t1_plus >= 0.0 and a0 / j_max + t1_plus >= 0.0:
            t1 = t1_plus
        elif t1_minus >= 0.0 and a0 / j_max + t1_minus >= 0.0:
            t1 = t1_minus
        accel_t1 = a0 + j_max * t1  # saturateT1ForAccel
        if accel_t1 > self.max_accel:
            t1 = (self.max_accel - a0) / j_max
        elif accel_t1 < -self.max_accel:
            t1 = (-self.max_accel - a0) / j_max
        return max(t1, 0.0)

    def update_durations(self, vel_setpoint: float) -> None:
        vel_sp = min(max(vel_setpoint, -self.max_vel), self.max_vel)
        self._local_time = 0.0
        self._init = (self.a, self.v, self.x)
        diff = vel_sp - self._vel_at_zero_acc()
        direction = (diff > 0.0) - (diff < 0.0)
        if direction == 0:
            direction = (self.a > 0.0) - (self.a < 0.0)
        self._direction = direction
        if direction == 0:
            self._t1 = self._t2 = self._t3 = 0.0
            return
        j = direction * self.max_jerk
        a0, dv = self.a, vel_sp - self.v
        t1 = self._t1_for(a0, dv, j)
        t3 = max(a0 / j + t1, 0.0)
        den = a0 + j * t1
        t2 = 0.0
        if abs(den) > 1e-7:
            t2 = (-0.5 * t1 * t1 * j - t1 * t3 * j - t1 * a0 + 0.5 * t3 * t3 * j - t3 * a0 + dv) / den
        self._t1, self._t2, self._t3 = t1, max(t2, 0.0), t3

    @staticmethod
    def _poly(j: float, a0: float, v0: float, x0: float, t: float) -> tuple[float, float, float]:
        return a0 + j * t, v0 + a0 * t + 0.5 * j * t * t, x0 + v0 * t + 0.5 * a0 * t * t + j * t**3 / 6.0

    def update_traj(self, dt: float) -> None:
        self._local_time += dt
        rest = self._local_time
        a, v, x = self._init
        j = self._direction * self.max_jerk
        for jerk, span in ((j, self._t1), (0.0, self._t2), (-j, self._t3)):
            t = min(rest, span)
            a, v, x = self._poly(jerk, a, v, x, t)
            rest -= t
            if rest <= 0.0:
                break
        if rest > 0.0:
            a, v, x = self._poly(0.0, 0.0, v, x, rest)
        self.a, self.v, self.x = a, v, x


def constrain_xy(v0: Vec, v1: Vec, v_max: float) -> Vec:
    """ControlMath::constrainXY: v0 + v1 within v_max, v0 (the position correction) first."""
    total = (v0[0] + v1[0], v0[1] + v1[1])
    if math.hypot(*total) <= v_max:
        return total
    n0 = math.hypot(*v0)
    if n0 >= v_max:
        return v0[0] * v_max / n0, v0[1] * v_max / n0
    n1 = math.hypot(*v1)
    u1 = (v1[0] / n1, v1[1] / n1)
    m = u1[0] * v0[0] + u1[1] * v0[1]
    c = v0[0] * v0[0] + v0[1] * v0[1] - v_max * v_max
    s = -m + math.sqrt(m * m - c)
    return v0[0] + u1[0] * s, v0[1] + u1[1] * s


class Px4Follow:
    """Follow Target from FLW_TGT_FA = 180 deg at FLW_TGT_DST, yaw to the target."""

    name = "px4-follow"
    without_course: WithoutCourse = "as-estimated"  # feeds forward the velocity, course or not

    def __init__(self, params: Px4FollowParams) -> None:
        self.p = params
        self.reset()

    def retune(self, params: law.LawParams) -> None:
        """A new R: the follow distance FLW_TGT_DST (PX4 reads it each step too)."""
        self.p = replace(self.p, flw_tgt_dst_m=params.R)

    def reset(self) -> None:
        self._filter = SecondOrderReferenceModel2(
            TARGET_POS_VEL_FILTER_NATURAL_FREQUENCY_RAD_S, TARGET_POS_VEL_FILTER_DAMPING_RATIO
        )
        self._orbit = VelocitySmoothing()
        self._started = False
        self._course = 0.0
        self._orbit_angle = 0.0
        self._yaw_sp: float | None = None

    def _update_orbit_angle(self, dt_s: float) -> float:
        """update_orbit_angle_trajectory(): the rate-, accel- and jerk-limited orbit angle."""
        dist = self.p.flw_tgt_dst_m
        raw = self._orbit_angle + law.wrap_pi(self._course + self.p.flw_tgt_fa_rad - self._orbit_angle)
        traj = self._orbit
        traj.max_jerk = ORBIT_TRAJECTORY_MAX_JERK_M_S3 / dist
        traj.max_accel = ORBIT_TRAJECTORY_MAX_ACCELERATION_M_S2 / dist
        traj.max_vel = self.p.flw_tgt_max_vel_m_s / dist
        remaining = raw - self._orbit_angle
        max_rate = compute_max_speed_from_distance(traj.max_jerk, traj.max_accel, abs(remaining), 0.0)
        traj.update_durations(math.copysign(max_rate, remaining) if remaining != 0.0 else 0.0)
        traj.update_traj(dt_s)
        return traj.x

    def step(
        self, own: OwnMotion, target: TargetState, dt_s: float, target_cov: Covariance = None
    ) -> ControlOutput:
        check_finite(own, target, dt_s)
        p = self.p
        dist = p.flw_tgt_dst_m
        pos = (target.north, target.east)
        vel = (target.speed * math.cos(target.heading), target.speed * math.sin(target.heading))
        if not self._started:
            self._filter.reset(pos, vel)
            self._course = target.heading
            self._orbit_angle = math.atan2(own.east - target.east, own.north - target.north)
            self._orbit.reset(0.0, 0.0, self._orbit_angle)
            self._started = True
        else:
            self._filter.update(dt_s, pos, vel)
        pos_f, vel_f = self._filter.state, self._filter.rate

        dead = TARGET_SPEED_DEADZONE_FOR_ORIENTATION_TRACKING_M_S
        if math.hypot(*vel_f) >= dead and math.hypot(*vel) >= dead:
            self._course = math.atan2(vel_f[1], vel_f[0])
        theta = self._orbit_angle = self._update_orbit_angle(dt_s)
        c, s = math.cos(theta), math.sin(theta)
        rate, ang_acc = self._orbit.v, self._orbit.a
        v_tan = (-s * rate * dist, c * rate * dist)
        a_rad = (rate * rate * dist) * -c, (rate * rate * dist) * -s  # |v_tan|^2 / D inward
        a_tan = (-s * ang_acc * dist, c * ang_acc * dist)
        pos_sp = (pos_f[0] + dist * c, pos_f[1] + dist * s)
        vel_ff = (vel_f[0] + v_tan[0] + p.accel_ff_lead_s * (a_rad[0] + a_tan[0]),
                  vel_f[1] + v_tan[1] + p.accel_ff_lead_s * (a_rad[1] + a_tan[1]))  # fmt: skip

        # PositionControl::_positionControl()
        vel_p = ((pos_sp[0] - own.north) * p.mpc_xy_p, (pos_sp[1] - own.east) * p.mpc_xy_p)
        vn, ve = constrain_xy(vel_p, vel_ff, p.mpc_xy_vel_max_m_s)

        to_target = (pos_f[0] - own.north, pos_f[1] - own.east)
        if math.hypot(*to_target) > MINIMUM_DISTANCE_TO_TARGET_FOR_YAW_CONTROL_M:
            self._yaw_sp = math.atan2(to_target[1], to_target[0])
        yaw_err = 0.0 if self._yaw_sp is None else law.wrap_pi(self._yaw_sp - own.yaw)
        yaw_rate = min(max(p.mc_yaw_p * yaw_err, -p.mc_yawrate_max_rad_s), p.mc_yawrate_max_rad_s)

        vx, vy = ned_to_body(vn, ve, own.yaw)
        distance, bearing = line_of_sight(own, target)
        return ControlOutput(
            vx=vx,
            vy=vy,
            yaw_rate=yaw_rate,
            distance_m=distance,
            bearing_body_rad=bearing,
            diagnostics={
                "orbit_angle_rad": law.wrap_pi(theta),
                "orbit_rate_rad_s": rate,
                "setpoint_error_m": math.hypot(pos_sp[0] - own.north, pos_sp[1] - own.east),
            },
        )
