"""PX4 v1.14 multicopter in OFFBOARD velocity control, on the SIH quadx airframe. Pure, no I/O.

Read off PX4-Autopilot release/1.14:

- ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``: offboard velocity setpoints
  reach the velocity loop unshaped (no jerk limit, MPC_ACC_HOR_MAX does not apply: the recording
  pulls 8.6 m/s^2). ``_velocityControl``: acc_sp = MPC_XY_VEL_P_ACC * e_v + integral -
  MPC_XY_VEL_D_ACC * dv/dt (the derivative of the measured velocity, low-passed at MPC_VELD_LP);
  ``_accelerationControl``: body z from (-a_x, -a_y, g), tilt limited to MPC_TILTMAX_AIR, the
  collective thrust (g - a_z) / cos(planned tilt) (the planned tilt, not the actual one: the
  recording climbs 0.4 m/s while the airframe pitches into a step); tracking anti-windup with
  gain 2 / MPC_XY_VEL_P_ACC while the tilt limit saturates. The horizontal velocity setpoint is
  bounded by MPC_XY_VEL_MAX (the 12 m/s probe reached 11.85 m/s).
- ``PositionControl::update``: a setpoint without yaw gets the current heading as yaw setpoint
  and its yawspeed as feed-forward; ``mc_att_control/AttitudeControl.cpp`` adds MC_YAW_P times
  the yaw error, which is the heading mc_pos_control saw minus the newer one the attitude
  controller sees: a turn reads as a lag and slows it (recorded: 42.4 of 45 deg/s).
  Rates are bounded by MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX.
- ``src/modules/simulation/simulator_sih/sih.cpp``: drag -SIH_KDV * v (a linear drag on the
  mass SIH_MASS), thrust up to 4 * SIH_T_MAX.

The vertical channel is a velocity loop only: OFFBOARD velocity setpoints hold no altitude. The
recorded altitude wandered 9.6 -> 14.6 m with vz = 0, and GPS_RAW_INT's altitude and the
barometer's pressure went with it while the reported vz stayed near 0: the vertical-speed
estimate was off and the loop held the estimate, so the airframe climbed. Here that error is a
seeded first-order Gauss-Markov process (``vd_error_m_s``, std and correlation time from the
recording): the loop regulates, and LOCAL_POSITION_NED reports, vz plus that error.

The lumped rate response of SIH (rate controller, motors, inertia) and that heading lag were
fitted to the recording (scripts/plant_conformance.py shows the fit; docs/plant.md the numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sim_bridge.models.vehicle import (
    GRAVITY_M_S2,
    Airframe,
    AirframeLimits,
    InnerLoop,
    RateCommand,
    Rotation,
    Vehicle,
    VehicleState,
    VelocityDemand,
    tilt_error,
)

EKF_PERIOD_S = 0.008  # mc_pos_control runs on each EKF2 output; the recording's stamps sit on this grid


@dataclass(frozen=True, slots=True)
class Px4Params:
    """PX4 parameters as the SIH recording read them back (MC_ROLL/PITCH_* and MPC_Z_VEL_MAX_*,
    MPC_VELD_LP: v1.14 defaults). Angles in deg, rates in deg/s, as PX4 stores them."""

    MPC_XY_VEL_P_ACC: float = 1.8
    MPC_XY_VEL_I_ACC: float = 0.4
    MPC_XY_VEL_D_ACC: float = 0.2
    MPC_XY_VEL_MAX: float = 12.0
    MPC_TILTMAX_AIR: float = 45.0
    MPC_VELD_LP: float = 5.0  # Hz
    MPC_Z_VEL_P_ACC: float = 4.0
    MPC_Z_VEL_I_ACC: float = 2.0
    MPC_Z_VEL_MAX_UP: float = 3.0
    MPC_Z_VEL_MAX_DN: float = 1.5
    MC_ROLL_P: float = 6.5
    MC_PITCH_P: float = 6.5
    MC_YAW_P: float = 2.8
    MC_ROLLRATE_MAX: float = 220.0
    MC_PITCHRATE_MAX: float = 220.0
    MC_YAWRATE_MAX: float = 200.0

    def for_limits(self, limits: AirframeLimits) -> Px4Params:
        """The scenario's airframe knob: max_accel sets MPC_TILTMAX_AIR = atan(a / g) (the tilt
        that holds that acceleration level), max_speed MPC_XY_VEL_MAX, max_yaw_rate
        MC_YAWRATE_MAX, max_climb_rate MPC_Z_VEL_MAX_UP and _DN. None keeps the recorded value."""
        p = self
        if limits.max_accel is not None:
            p = replace(p, MPC_TILTMAX_AIR=math.degrees(math.atan2(limits.max_accel, GRAVITY_M_S2)))
        if limits.max_speed is not None:
            p = replace(p, MPC_XY_VEL_MAX=limits.max_speed)
        if limits.max_yaw_rate is not None:
            p = replace(p, MC_YAWRATE_MAX=math.degrees(limits.max_yaw_rate))
        if limits.max_climb_rate is not None:
            p = replace(p, MPC_Z_VEL_MAX_UP=limits.max_climb_rate, MPC_Z_VEL_MAX_DN=limits.max_climb_rate)
        return p


SIH_KDV = 0.2  # N/(m/s): the recording's value (the default 1.0 caps the speed near 2.5 m/s)
SIH_MASS = 1.0  # kg
SIH_T_MAX = 5.0  # N per rotor
# SIH quadx as recorded: drag and thrust from its parameters, the rate response fitted.
SIH_QUADX = Airframe(
    rate_tau_s=0.058,
    yaw_rate_p_1_s=2.63,
    yaw_rate_i_1_s2=0.90,
    yaw_damping_1_s=0.60,
    drag_linear_1_s=SIH_KDV / SIH_MASS,
    drag_quadratic_1_m=0.0,
    thrust_max_m_s2=4.0 * SIH_T_MAX / SIH_MASS,
)
HEADING_DELAY_S = 0.0063  # how much older the yaw setpoint's heading is than the attitude's (fitted)
# The vertical-speed estimate's error: std and correlation time of the recorded altitude's drift
# rate (altitude minus the integral of the reported vz).
VD_ERROR_SIGMA_M_S = 0.15
VD_ERROR_TAU_S = 5.0


def _alpha(dt_s: float, cutoff_hz: float) -> float:
    """First-order low-pass coefficient (PX4's AlphaFilter)."""
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


@dataclass(frozen=True, slots=True)
class _Px4Limits:
    """The parameters' angles and rates in rad and rad/s, converted once (they are read per
    control period)."""

    tilt_max: float
    sin_tilt_max: float
    cos_tilt_max: float
    roll_rate: float
    pitch_rate: float
    yaw_rate: float

    @staticmethod
    def of(p: Px4Params) -> _Px4Limits:
        tilt_max = math.radians(p.MPC_TILTMAX_AIR)
        return _Px4Limits(
            tilt_max,
            math.sin(tilt_max),
            math.cos(tilt_max),
            math.radians(p.MC_ROLLRATE_MAX),
            math.radians(p.MC_PITCHRATE_MAX),
            math.radians(p.MC_YAWRATE_MAX),
        )


class Px4Multirotor(InnerLoop):
    """mc_pos_control's velocity loop, mc_att_control and SIH around one Vehicle."""

    def __init__(
        self, vehicle: Vehicle, params: Px4Params | None = None, airframe: Airframe = SIH_QUADX
    ) -> None:
        self.vehicle = vehicle
        self.params = (params or Px4Params()).for_limits(vehicle.limits)
        self.airframe = airframe
        self._rng = np.random.default_rng([vehicle.seed, 14])
        self._cmd = RateCommand(0.0, 0.0, 0.0, GRAVITY_M_S2)
        self._limits = _Px4Limits.of(self.params)
        self._period_coeffs: dict[float, tuple[float, float, float]] = {}
        self.reset()

    def speed_max_m_s(self) -> float:
        """MPC_XY_VEL_MAX, or less where SIH's drag takes all of MPC_TILTMAX_AIR."""
        p = self.params
        return min(p.MPC_XY_VEL_MAX, self.airframe.level_speed_max_m_s(math.radians(p.MPC_TILTMAX_AIR)))

    def reset(self) -> None:
        st = self.vehicle.state
        self._vel_int = [0.0, 0.0, 0.0]
        self._vel_prev = (st.vn, st.ve, st.vd)
        self._vel_dot = [0.0, 0.0, 0.0]
        self.vd_error_m_s = 0.0  # the vertical-speed estimate minus the truth, m/s

    def step(self, demand: VelocityDemand, dt_s: float) -> VehicleState:
        n = max(1, math.ceil(dt_s / EKF_PERIOD_S - 1e-9))
        h = dt_s / n
        for _ in range(n):
            self._control(demand, h)
            self.vehicle.step(self._cmd, self.airframe, h)
        return self.vehicle.state

    def _period(self, dt_s: float) -> tuple[float, float, float]:
        """The filters' coefficients for one control period dt_s: the vz error's decay and its
        noise's scale, the dv/dt low-pass's alpha (worked out once: the period is the EKF's)."""
        k = self._period_coeffs.get(dt_s)
        if k is None:
            decay = math.exp(-dt_s / VD_ERROR_TAU_S)
            scale = VD_ERROR_SIGMA_M_S * math.sqrt(1.0 - decay * decay)
            k = self._period_coeffs[dt_s] = (decay, scale, _alpha(dt_s, self.params.MPC_VELD_LP))
        return k

    def _control(self, demand: VelocityDemand, dt_s: float) -> None:
        p, lim = self.params, self._limits
        st = self.vehicle.state
        g = GRAVITY_M_S2
        # The vertical-speed estimate's error (EKF2 on SIH): the vz the loop holds is off by it.
        decay, noise_scale, a = self._period(dt_s)
        noise = float(self._rng.standard_normal())
        self.vd_error_m_s = decay * self.vd_error_m_s + noise_scale * noise
        vn, ve, vd = st.vn, st.ve, st.vd + self.vd_error_m_s
        # MulticopterPositionControl::set_vehicle_states: dv/dt, low-passed.
        prev, vel_dot = self._vel_prev, self._vel_dot
        vel_dot[0] += a * ((vn - prev[0]) / dt_s - vel_dot[0])
        vel_dot[1] += a * ((ve - prev[1]) / dt_s - vel_dot[1])
        vel_dot[2] += a * ((vd - prev[2]) / dt_s - vel_dot[2])
        self._vel_prev = (vn, ve, vd)
        # _positionControl: velocity setpoint limits.
        sp_n, sp_e = demand.vn, demand.ve
        sp_speed = math.hypot(sp_n, sp_e)
        if sp_speed > p.MPC_XY_VEL_MAX:
            sp_n, sp_e = sp_n * p.MPC_XY_VEL_MAX / sp_speed, sp_e * p.MPC_XY_VEL_MAX / sp_speed
        sp_d = min(max(demand.vd, -p.MPC_Z_VEL_MAX_UP), p.MPC_Z_VEL_MAX_DN)
        # _velocityControl: PID on the velocity error, D on the measured acceleration (none on z).
        kp_xy, kp_z, kd_xy = p.MPC_XY_VEL_P_ACC, p.MPC_Z_VEL_P_ACC, p.MPC_XY_VEL_D_ACC
        vel_int = self._vel_int
        err_n, err_e, err_d = sp_n - vn, sp_e - ve, sp_d - vd
        acc_n = kp_xy * err_n + vel_int[0] - kd_xy * vel_dot[0]
        acc_e = kp_xy * err_e + vel_int[1] - kd_xy * vel_dot[1]
        acc_d = kp_z * err_d + vel_int[2]
        # _accelerationControl: tilt-limited body z, thrust for the vertical demand at that tilt.
        bx, by, bz = -acc_n, -acc_e, g
        norm = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / norm, by / norm, bz / norm
        tilt = math.acos(min(1.0, bz))
        if tilt > lim.tilt_max:
            horiz = math.hypot(bx, by)
            bx, by, bz = bx / horiz * lim.sin_tilt_max, by / horiz * lim.sin_tilt_max, lim.cos_tilt_max
        thrust = (g - acc_d) / bz
        thrust_max = self.airframe.thrust_max_m_s2
        saturated_z = thrust >= thrust_max
        thrust = min(max(thrust, 0.0), thrust_max)
        # Anti-windup: vertical by clamping, horizontal by tracking (Rundqwist) while saturated.
        if saturated_z and err_d <= 0.0:
            err_d = 0.0
        prod_n, prod_e = -thrust * bx, -thrust * by
        if acc_n * acc_n + acc_e * acc_e > prod_n * prod_n + prod_e * prod_e:
            arw = 2.0 / kp_xy
            err_n -= arw * (acc_n - prod_n)
            err_e -= arw * (acc_e - prod_e)
        vel_int[0] += err_n * p.MPC_XY_VEL_I_ACC * dt_s
        vel_int[1] += err_e * p.MPC_XY_VEL_I_ACC * dt_s
        vel_int[2] = min(max(vel_int[2] + err_d * p.MPC_Z_VEL_I_ACC * dt_s, -g), g)
        # mc_att_control: the thrust axis by the shortest arc (reduced attitude), then the yaw
        # error to the heading mc_pos_control saw, P in the body frame, plus the yawspeed
        # feed-forward about the earth's z axis.
        att = Rotation(st.roll, st.pitch, st.yaw)
        ex, ey, ez = tilt_error(att.z_axis(), (bx, by, bz))
        exb, eyb, _ = att.to_body(ex, ey, ez)
        yaw_dot = att.euler_rates(st.roll_rate, st.pitch_rate, st.yaw_rate)[2]
        yaw_err = -yaw_dot * HEADING_DELAY_S
        fx, fy, fz = att.to_body(0.0, 0.0, 1.0)
        ff = demand.yaw_rate
        cmd = self._cmd
        cmd.roll_rate = min(max(p.MC_ROLL_P * exb + ff * fx, -lim.roll_rate), lim.roll_rate)
        cmd.pitch_rate = min(max(p.MC_PITCH_P * eyb + ff * fy, -lim.pitch_rate), lim.pitch_rate)
        cmd.yaw_rate = min(max(p.MC_YAW_P * yaw_err + ff * fz, -lim.yaw_rate), lim.yaw_rate)
        cmd.thrust_m_s2 = thrust
