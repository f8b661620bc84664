"""An idealised multicopter: a first-order, acceleration-limited NED velocity loop. Pure, no I/O.

Not an autopilot: the loop the paper's section 4 assumes (kinematics plus a lag), kept for
`companion paper` and the paper-claims tests, whose numbers (docs/law.md) stand on it. The plant's
flavours fly the calibrated models instead (px4_multirotor, ardupilot_multirotor).

A body-frame velocity setpoint is rotated into NED by the yaw at the moment it arrives, as both
autopilots do. The NED velocity then follows that setpoint as a first-order response, with its
acceleration and speed limited. The lag is not in the body frame: there the velocity vector
would turn with the nose at no acceleration cost, which no airframe does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_bridge.models.vehicle import GRAVITY_M_S2, AirframeLimits, Vehicle, VehicleState


@dataclass(frozen=True, slots=True)
class IdealLoopParams:
    """The idealised loop's constants; the scenario's [vehicle] limits override the bounds."""

    tau_velocity_s: float = 0.3  # first-order time constant of the velocity loop, s
    tau_yaw_rate_s: float = 0.2  # of the yaw-rate loop, s
    max_speed: float = 15.0  # horizontal, m/s
    max_accel: float = 5.0  # horizontal, m/s^2
    max_yaw_rate: float = math.radians(90.0)  # rad/s
    max_climb_rate: float = 3.0  # m/s
    max_vert_accel: float = 3.0  # m/s^2

    def for_limits(self, limits: AirframeLimits) -> IdealLoopParams:
        def pick(value: float | None, default: float) -> float:
            return default if value is None else value

        return IdealLoopParams(
            self.tau_velocity_s,
            self.tau_yaw_rate_s,
            pick(limits.max_speed, self.max_speed),
            pick(limits.max_accel, self.max_accel),
            pick(limits.max_yaw_rate, self.max_yaw_rate),
            pick(limits.max_climb_rate, self.max_climb_rate),
            self.max_vert_accel,
        )


class FirstOrderVelocityLoop:
    """A Vehicle that tracks NED velocity and yaw-rate setpoints as first-order lags (eq. 3 at its core)."""

    def __init__(self, vehicle: Vehicle, params: IdealLoopParams | None = None) -> None:
        self.vehicle = vehicle
        self.params = (params or IdealLoopParams()).for_limits(vehicle.limits)
        self.sp_vn = 0.0
        self.sp_ve = 0.0
        self.sp_vd = 0.0
        self.sp_yaw_rate = 0.0

    @property
    def state(self) -> VehicleState:
        return self.vehicle.state

    def set_velocity_ned(self, vn: float, ve: float, vd: float, yaw_rate: float) -> None:
        """A NED velocity (m/s) and yaw-rate (rad/s) setpoint."""
        self.sp_vn, self.sp_ve, self.sp_vd, self.sp_yaw_rate = vn, ve, vd, yaw_rate

    def set_velocity_body(self, vx: float, vy: float, vz: float, yaw_rate: float) -> None:
        """A body FRD velocity setpoint, rotated into NED by the current yaw only (vz is not)."""
        c, s = math.cos(self.state.yaw), math.sin(self.state.yaw)
        self.set_velocity_ned(c * vx - s * vy, s * vx + c * vy, vz, yaw_rate)

    def step(self, dt_s: float) -> VehicleState:
        """Advance by dt_s (s) and return the new state."""
        p = self.params
        st = self.state
        # Horizontal: first-order demand, acceleration limited as a vector.
        sp_n, sp_e = self.sp_vn, self.sp_ve
        sp_speed = math.hypot(sp_n, sp_e)
        if sp_speed > p.max_speed:
            sp_n, sp_e = sp_n * p.max_speed / sp_speed, sp_e * p.max_speed / sp_speed
        tau = max(p.tau_velocity_s, dt_s)
        an = (sp_n - st.vn) / tau
        ae = (sp_e - st.ve) / tau
        a = math.hypot(an, ae)
        if a > p.max_accel:
            an, ae = an * p.max_accel / a, ae * p.max_accel / a
        vn, ve = st.vn + an * dt_s, st.ve + ae * dt_s
        # Vertical.
        sp_vd = min(max(self.sp_vd, -p.max_climb_rate), p.max_climb_rate)
        ad = min(max((sp_vd - st.vd) / tau, -p.max_vert_accel), p.max_vert_accel)
        vd = st.vd + ad * dt_s
        # Yaw rate.
        sp_r = min(max(self.sp_yaw_rate, -p.max_yaw_rate), p.max_yaw_rate)
        tau_r = max(p.tau_yaw_rate_s, dt_s)
        r = st.yaw_rate + (sp_r - st.yaw_rate) / tau_r * dt_s
        # Eq. (3), integrated with the mean velocity over the step.
        st.north += 0.5 * (st.vn + vn) * dt_s
        st.east += 0.5 * (st.ve + ve) * dt_s
        st.down += 0.5 * (st.vd + vd) * dt_s
        st.yaw = math.remainder(st.yaw + 0.5 * (st.yaw_rate + r) * dt_s, 2.0 * math.pi)
        st.vn, st.ve, st.vd, st.yaw_rate = vn, ve, vd, r
        st.an, st.ae = an, ae
        # A multicopter tilts into its acceleration: pitch forward (negative) to speed up.
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        a_fwd = c * an + s * ae
        a_right = -s * an + c * ae
        st.pitch = -math.atan2(a_fwd, GRAVITY_M_S2 - ad)
        st.roll = math.atan2(a_right * math.cos(st.pitch), GRAVITY_M_S2 - ad)
        return st
