"""The airframe: a multicopter's rigid-body and kinematic core, shared by every autopilot. Pure, no I/O.

State: NED position and velocity (eq. 3 at its core), Euler attitude (roll, pitch, yaw, ZYX) and
the body rates. Input, per step, from an autopilot's inner loop (sim_bridge.models.px4_multirotor,
sim_bridge.models.ardupilot_multirotor): the body rates its attitude controller demands and a collective
specific thrust along the body's -z axis. Here is only what the simulator does with them: the
rate response of the airframe (its rate controller, motors and inertia lumped into a first-order
lag; the yaw a PI loop on a damped inertia), thrust along the tilted body axis, gravity and drag.
What differs between PX4 SIH and ArduPilot's SITL airframe comes in as an ``Airframe``.

``AirframeLimits`` is the scenario's [vehicle] knob (max speed, acceleration, yaw rate, climb);
each autopilot model maps it onto its own parameters and takes its recorded SITL airframe where a
limit is None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True, slots=True)
class AirframeLimits:
    """The scenario's [vehicle] limits. None: the autopilot's stock parameters as recorded on its SITL.

    How each maps onto an autopilot's parameters: sim_bridge.models.px4_multirotor.Px4Params.for_limits and
    sim_bridge.models.ardupilot_multirotor.ArduCopterParams.for_limits (docs/plant.md has the table).
    """

    max_speed: float | None = None  # horizontal, m/s
    max_accel: float | None = None  # horizontal, m/s^2
    max_yaw_rate: float | None = None  # rad/s
    max_climb_rate: float | None = None  # m/s, both directions


@dataclass(slots=True)
class VehicleState:
    """NED position m, NED velocity m/s, Euler attitude rad (ZYX: yaw, then pitch, then roll).

    ``roll_rate``, ``pitch_rate``, ``yaw_rate`` are the body rates p, q, r (rad/s, the gyro's,
    what ATTITUDE's rollspeed, pitchspeed and yawspeed carry); d(yaw)/dt differs from r by the
    tilt (``euler_rates``). ``an``, ``ae`` are the last step's horizontal acceleration, m/s^2.
    """

    north: float = 0.0
    east: float = 0.0
    down: float = -10.0
    vn: float = 0.0
    ve: float = 0.0
    vd: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    an: float = 0.0
    ae: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0

    def copy(self) -> VehicleState:
        """A snapshot (dataclasses.replace's generic path costs 2-5 us, the plant takes one a step)."""
        return VehicleState(
            self.north, self.east, self.down, self.vn, self.ve, self.vd, self.roll, self.pitch, self.yaw,
            self.yaw_rate, self.an, self.ae, self.roll_rate, self.pitch_rate,
        )  # fmt: skip


class Rotation:
    """The ZYX body-to-NED rotation of one attitude, its trigonometry worked out once."""

    __slots__ = ("cp", "cr", "r", "sp", "sr")

    def __init__(self, roll: float, pitch: float, yaw: float) -> None:
        sr, cr = math.sin(roll), math.cos(roll)
        sp, cp = math.sin(pitch), math.cos(pitch)
        sy, cy = math.sin(yaw), math.cos(yaw)
        self.sr, self.cr, self.sp, self.cp = sr, cr, sp, cp
        self.r = (
            (cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy),
            (cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy),
            (-sp, sr * cp, cr * cp),
        )

    def z_axis(self) -> tuple[float, float, float]:
        """The body z axis in NED (thrust acts along its negative)."""
        r = self.r
        return r[0][2], r[1][2], r[2][2]

    def to_body(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """A NED vector in the body frame (R^T v)."""
        r0, r1, r2 = self.r
        return (
            r0[0] * x + r1[0] * y + r2[0] * z,
            r0[1] * x + r1[1] * y + r2[1] * z,
            r0[2] * x + r1[2] * y + r2[2] * z,
        )

    def euler_rates(self, p: float, q: float, r: float) -> tuple[float, float, float]:
        """d(roll)/dt, d(pitch)/dt, d(yaw)/dt from the body rates (ZYX kinematics; pitch away
        from 90 deg)."""
        a = q * self.sr + r * self.cr
        return p + a * self.sp / self.cp, q * self.cr - r * self.sr, a / self.cp


def euler_rates(roll: float, pitch: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """Rotation(roll, pitch, any yaw).euler_rates(p, q, r), without the rest of the rotation (the
    airframe needs only this and the z axis per sub-step)."""
    sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
    a = q * sr + r * cr
    return p + a * sp / cp, q * cr - r * sr, a / cp


def z_axis(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Rotation(roll, pitch, yaw).z_axis(), the same arithmetic."""
    sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
    sy, cy = math.sin(yaw), math.cos(yaw)
    return cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * cp


def tilt_error(
    z_from: tuple[float, float, float], z_to: tuple[float, float, float]
) -> tuple[float, float, float]:
    """The rotation (NED axis times 2 sin(angle / 2), PX4's quaternion error) that turns the
    unit vector z_from onto z_to by the shortest arc."""
    ax = z_from[1] * z_to[2] - z_from[2] * z_to[1]
    ay = z_from[2] * z_to[0] - z_from[0] * z_to[2]
    az = z_from[0] * z_to[1] - z_from[1] * z_to[0]
    s = math.sqrt(ax * ax + ay * ay + az * az)
    if s < 1e-9:
        return 0.0, 0.0, 0.0
    c = z_from[0] * z_to[0] + z_from[1] * z_to[1] + z_from[2] * z_to[2]
    k = 2.0 * math.sin(0.5 * math.atan2(s, c)) / s
    return ax * k, ay * k, az * k


@dataclass(frozen=True, slots=True)
class Airframe:
    """What a simulator's airframe does with its autopilot's demands (fitted or from its parameters).

    Roll and pitch: the body rates follow the demand as a first-order lag (the rate controller,
    the motors' spin-up and the inertia lumped together). Yaw, a multicopter's weakest axis
    (motor torque differences against the air's damping): a PI rate loop on a damped inertia,
    dr/dt = yaw_rate_p * e + i - yaw_damping * r, di/dt = yaw_rate_i * e with e the rate
    error, so a step rises fast to part of the demand and creeps to the rest. Drag per unit
    mass: ``drag_linear_1_s`` * v + ``drag_quadratic_1_m`` * |v| v against the velocity.
    """

    rate_tau_s: float
    yaw_rate_p_1_s: float
    yaw_rate_i_1_s2: float
    yaw_damping_1_s: float
    drag_linear_1_s: float
    drag_quadratic_1_m: float
    thrust_max_m_s2: float

    def level_speed_max_m_s(self, tilt_max_rad: float) -> float:
        """The fastest level flight at a lean of tilt_max_rad: where the drag per unit mass
        meets what the lean holds off, g tan(tilt)."""
        a = GRAVITY_M_S2 * math.tan(tilt_max_rad)
        k1, k2 = self.drag_linear_1_s, self.drag_quadratic_1_m
        if k2 > 0.0:
            return (math.sqrt(k1 * k1 + 4.0 * k2 * a) - k1) / (2.0 * k2)
        return a / k1 if k1 > 0.0 else math.inf


@dataclass(slots=True)
class RateCommand:
    """An inner loop's output for one step: demanded body rates p, q, r (rad/s) and collective
    specific thrust (m/s^2 along the body's -z axis)."""

    roll_rate: float
    pitch_rate: float
    yaw_rate: float
    thrust_m_s2: float


def _lag(value: float, target: float, dt_s: float, tau_s: float) -> float:
    return target + (value - target) * math.exp(-dt_s / tau_s) if tau_s > 0.0 else target


class Vehicle:
    """The airframe's state, limits and seed; ``step`` applies one inner-loop command."""

    def __init__(self, state: VehicleState, limits: AirframeLimits | None = None, seed: int = 0) -> None:
        self.state = state
        self.limits = limits or AirframeLimits()
        self.seed = seed  # for an autopilot model's own noise (PX4's height-estimate drift)
        self.yaw_rate_integral = 0.0  # the airframe's yaw rate loop, rad/s^2

    def step(self, cmd: RateCommand, airframe: Airframe, dt_s: float) -> VehicleState:
        """Advance by dt_s (s) under cmd and return the new state."""
        st = self.state
        # Rates: the airframe's response to the demand.
        p0, q0, r0 = st.roll_rate, st.pitch_rate, st.yaw_rate
        p1 = _lag(p0, cmd.roll_rate, dt_s, airframe.rate_tau_s)
        q1 = _lag(q0, cmd.pitch_rate, dt_s, airframe.rate_tau_s)
        e = cmd.yaw_rate - r0
        self.yaw_rate_integral += airframe.yaw_rate_i_1_s2 * e * dt_s
        r1 = (
            r0 + (airframe.yaw_rate_p_1_s * e + self.yaw_rate_integral - airframe.yaw_damping_1_s * r0) * dt_s
        )
        dr, dp, dy = euler_rates(st.roll, st.pitch, 0.5 * (p0 + p1), 0.5 * (q0 + q1), 0.5 * (r0 + r1))
        st.roll += dr * dt_s
        st.pitch += dp * dt_s
        st.yaw = math.remainder(st.yaw + dy * dt_s, 2.0 * math.pi)
        st.roll_rate, st.pitch_rate, st.yaw_rate = p1, q1, r1
        # Translation: thrust along the tilted body axis, gravity, drag against the air (no wind).
        thrust = min(max(cmd.thrust_m_s2, 0.0), airframe.thrust_max_m_s2)
        zx, zy, zz = z_axis(st.roll, st.pitch, st.yaw)
        speed = math.sqrt(st.vn * st.vn + st.ve * st.ve + st.vd * st.vd)
        k = airframe.drag_linear_1_s + airframe.drag_quadratic_1_m * speed
        an = -thrust * zx - k * st.vn
        ae = -thrust * zy - k * st.ve
        ad = -thrust * zz + GRAVITY_M_S2 - k * st.vd
        vn, ve, vd = st.vn + an * dt_s, st.ve + ae * dt_s, st.vd + ad * dt_s
        st.north += 0.5 * (st.vn + vn) * dt_s
        st.east += 0.5 * (st.ve + ve) * dt_s
        st.down += 0.5 * (st.vd + vd) * dt_s
        st.vn, st.ve, st.vd = vn, ve, vd
        st.an, st.ae = an, ae
        return st

    def stop(self) -> None:
        """At rest on the ground: no motion, level."""
        st = self.state
        st.vn = st.ve = st.vd = st.an = st.ae = 0.0
        st.roll = st.pitch = st.roll_rate = st.pitch_rate = st.yaw_rate = 0.0
        self.yaw_rate_integral = 0.0


@dataclass(slots=True)
class VelocityDemand:
    """What a mode asks of an autopilot's velocity loop: NED velocity (m/s) and yaw rate (rad/s)."""

    vn: float = 0.0
    ve: float = 0.0
    vd: float = 0.0
    yaw_rate: float = 0.0


class InnerLoop:
    """An autopilot's velocity, attitude and rate loops around one Vehicle (one module per autopilot).

    ``vd_error_m_s``: the autopilot's vertical-speed estimate minus the truth (down, m/s): what its
    velocity loop regulates and what it reports is ``state.vd + vd_error_m_s``.
    """

    vehicle: Vehicle
    vd_error_m_s: float = 0.0

    def step(self, demand: VelocityDemand, dt_s: float) -> VehicleState:
        """Fly the demand for dt_s (s); return the vehicle's new state."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget the loops' memory (integrators, filters, targets): a fresh start from the state."""
        raise NotImplementedError

    def speed_max_m_s(self) -> float:
        """The fastest steady level flight the loops allow: their speed bound, or where the
        airframe's drag takes all the lean the autopilot allows."""
        raise NotImplementedError
