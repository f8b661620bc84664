"""ArduCopter 4.x in GUIDED velocity control, on ArduPilot SITL's quad airframe. Pure, no I/O.

Read off ArduPilot master of the 4.7 development cycle:

- ``ArduCopter/mode_guided.cpp`` velaccel_control_run: the velocity command goes through
  AC_PosControl's input_vel_accel_NE (GUID_OPTIONS 0: position and velocity stabilised), then
  update_NE_controller and the attitude controller's input_thrust_vector_heading (yaw: RATE).
- ``libraries/AC_AttitudeControl/AC_PosControl.cpp`` and ``libraries/AP_Math/control.cpp``:
  the command is shaped into a kinematic path (desired position, velocity, acceleration) by
  shape_vel_accel_xy: a square-root controller on the velocity error with gain
  PSC_JERK_XY / WPNAV_ACCEL, the acceleration bounded by WPNAV_ACCEL and slewed at PSC_JERK_XY
  (hence the 2.8 m/s^2 ramps of the recording and a weave whose sideways speed never changes
  sign); update_pos_vel_accel_xy integrates the path and holds it back along a saturated axis.
  update_NE_controller: P on the path's position (PSC_POSXY_P, a square-root controller bounded
  by WPNAV_SPEED / WPNAV_ACCEL), PID on velocity (PSC_VELXY_P/I/D with its 5 Hz filters and
  PSC_VELXY_IMAX), plus the path's acceleration; limited by the lean angle ANGLE_MAX
  (limit_accel_xy keeps the cross-track part first), then accel_NE_to_lean_angles.
- ``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp``: input shaping of the roll and pitch
  targets (input_shaping_angle: square root with 1/ATC_INPUT_TC, ATC_ACCEL_R_MAX / _P_MAX), of
  the yaw rate (input_shaping_ang_vel at ATC_ACCEL_Y_MAX); the target attitude integrates the
  shaped rates and attitude_controller_run_quat adds ATC_ANG_*_P times the error to the
  target's rate: the yaw catches up the angle it fell behind, so a yaw-rate step overshoots
  (recorded 54.5 deg/s for 45).
- The vertical axis holds its path's altitude (PSC_POSZ_P, PSC_VELZ_P), and the throttle is
  boosted by the actual tilt: the recording holds altitude within 3 cm.

The SITL airframe's lumped rate response and its drag were fitted to the recording (steady
lean angle against speed: linear plus quadratic drag, as SIM_Frame's momentum and profile drag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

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
    euler_rates,
    tilt_error,
)

LOOP_PERIOD_S = (
    0.01  # control and physics substep: ArduCopter runs at 400 Hz; 100 Hz gives the same fit (docs/plant.md)
)
# AC_AttitudeControl.h: bounds of the angle controllers' square-root acceleration, rad/s^2.
ACCEL_RP_CONTROLLER_MIN = math.radians(40.0)
ACCEL_RP_CONTROLLER_MAX = math.radians(720.0)
ACCEL_Y_CONTROLLER_MIN = math.radians(10.0)
ACCEL_Y_CONTROLLER_MAX = math.radians(120.0)


@dataclass(frozen=True, slots=True)
class ArduCopterParams:
    """ArduCopter parameters in ArduPilot's units (cm, cm/s, cdeg) as the SITL recording read them
    back (stock copter.parm); those not read back are the 4.x defaults."""

    WPNAV_SPEED: float = 1000.0  # cm/s: the position correction's speed bound
    WPNAV_ACCEL: float = 250.0  # cm/s^2: the kinematic path's acceleration bound
    PSC_JERK_XY: float = 5.0  # m/s^3
    PSC_POSXY_P: float = 1.0
    PSC_VELXY_P: float = 2.0
    PSC_VELXY_I: float = 1.0
    PSC_VELXY_D: float = 0.25
    PSC_VELXY_IMAX: float = 1000.0  # cm/s^2
    PSC_VELXY_FLTE: float = 5.0  # Hz
    PSC_VELXY_FLTD: float = 5.0  # Hz
    ANGLE_MAX: float = 3000.0  # cdeg
    PSC_POSZ_P: float = 1.0
    PSC_VELZ_P: float = 5.0
    WPNAV_SPEED_UP: float = 250.0  # cm/s
    WPNAV_SPEED_DN: float = 150.0  # cm/s
    WPNAV_ACCEL_Z: float = 100.0  # cm/s^2
    PSC_JERK_Z: float = 5.0  # m/s^3
    ATC_INPUT_TC: float = 0.15  # s
    ATC_ACCEL_R_MAX: float = 110000.0  # cdeg/s^2
    ATC_ACCEL_P_MAX: float = 110000.0
    ATC_ACCEL_Y_MAX: float = 27000.0
    ATC_ANG_RLL_P: float = 4.5
    ATC_ANG_PIT_P: float = 4.5
    ATC_ANG_YAW_P: float = 4.5
    ATC_RATE_Y_MAX: float = 0.0  # deg/s; 0: no bound
    max_speed_m_s: float | None = None  # the scenario's max_speed (GUIDED itself has no bound)

    def for_limits(self, limits: AirframeLimits) -> ArduCopterParams:
        """The scenario's airframe knob: max_accel sets WPNAV_ACCEL (the path's acceleration) and
        raises ANGLE_MAX to atan(a / g) if that needs more lean; max_speed bounds the commanded
        velocity (GUIDED takes any) and sets WPNAV_SPEED; max_yaw_rate ATC_RATE_Y_MAX;
        max_climb_rate WPNAV_SPEED_UP and _DN. None keeps the recorded value."""
        p = self
        if limits.max_accel is not None:
            lean_cdeg = math.degrees(math.atan2(limits.max_accel, GRAVITY_M_S2)) * 100.0
            p = replace(p, WPNAV_ACCEL=limits.max_accel * 100.0, ANGLE_MAX=max(p.ANGLE_MAX, lean_cdeg))
        if limits.max_speed is not None:
            p = replace(p, WPNAV_SPEED=limits.max_speed * 100.0, max_speed_m_s=limits.max_speed)
        if limits.max_yaw_rate is not None:
            p = replace(p, ATC_RATE_Y_MAX=math.degrees(limits.max_yaw_rate))
        if limits.max_climb_rate is not None:
            cms = limits.max_climb_rate * 100.0
            p = replace(p, WPNAV_SPEED_UP=cms, WPNAV_SPEED_DN=cms)
        return p


# ArduPilot SITL's quad (SIM_Frame), as recorded: fitted.
SITL_QUAD = Airframe(
    rate_tau_s=0.064,
    yaw_rate_p_1_s=3.43,
    yaw_rate_i_1_s2=0.22,
    yaw_damping_1_s=1.15,
    drag_linear_1_s=0.30,
    drag_quadratic_1_m=0.026,
    thrust_max_m_s2=2.5 * GRAVITY_M_S2,
)


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """AP_Math sqrt_controller: linear near zero, sqrt(2 a e) beyond, never past the error in dt."""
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
    if dt_s > 0.0:
        bound = abs(error) / dt_s
        return min(max(rate, -bound), bound)
    return rate


def sqrt_controller_2d(
    ex: float, ey: float, p: float, second_ord_lim: float, dt_s: float
) -> tuple[float, float]:
    """The vector form: sqrt_controller on the error's length, along its direction."""
    length = math.hypot(ex, ey)
    if length <= 0.0:
        return 0.0, 0.0
    k = sqrt_controller(length, p, second_ord_lim, dt_s) / length
    return ex * k, ey * k


def _limit_length(x: float, y: float, limit: float) -> tuple[float, float, bool]:
    length = math.hypot(x, y)
    if length > limit > 0.0:
        return x * limit / length, y * limit / length, True
    return x, y, False


def limit_accel_xy(vn: float, ve: float, an: float, ae: float, accel_max: float) -> tuple[float, float, bool]:
    """AP_Math limit_accel_xy: bound the acceleration, keeping its cross-track part first."""
    if an * an + ae * ae <= accel_max * accel_max:
        return an, ae, False
    speed = math.hypot(vn, ve)
    if speed <= 0.0:
        return (*_limit_length(an, ae, accel_max)[:2], True)
    un, ue = vn / speed, ve / speed
    along = un * an + ue * ae
    cn, ce = an - un * along, ae - ue * along
    cn, ce, cut = _limit_length(cn, ce, accel_max)
    if cut:
        along = 0.0
    else:
        along_max = math.sqrt(max(accel_max * accel_max - cn * cn - ce * ce, 0.0))
        along = min(max(along, -along_max), along_max)
    return cn + un * along, ce + ue * along, True


def limit_accel_corner(vn: float, ve: float, an: float, ae: float, accel_max: float) -> tuple[float, float]:
    """shape_vel_accel_xy's bound on the path's acceleration, decomposed along the commanded
    velocity: a plain length bound while the cross part is the larger, else the cross part at
    most accel_max / sqrt(2) (CORNER_ACCELERATION_RATIO) and the along part what is left."""
    speed = math.hypot(vn, ve)
    if speed <= 0.0:
        return _limit_length(an, ae, accel_max)[:2]
    un, ue = vn / speed, ve / speed
    along = un * an + ue * ae
    cn, ce = an - un * along, ae - ue * along
    if along * along <= cn * cn + ce * ce:
        return _limit_length(an, ae, accel_max)[:2]
    cn, ce, _ = _limit_length(cn, ce, accel_max / math.sqrt(2.0))
    along_max = math.sqrt(max(accel_max * accel_max - cn * cn - ce * ce, 0.0))
    along = min(max(along, -along_max), along_max)
    return cn + un * along, ce + ue * along


def _alpha(dt_s: float, cutoff_hz: float) -> float:
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz)) if cutoff_hz > 0.0 else 1.0


class ArduCopterMultirotor(InnerLoop):
    """AC_PosControl in GUIDED, AC_AttitudeControl and the SITL quad around one Vehicle."""

    def __init__(
        self, vehicle: Vehicle, params: ArduCopterParams | None = None, airframe: Airframe = SITL_QUAD
    ) -> None:
        self.vehicle = vehicle
        self.params = (params or ArduCopterParams()).for_limits(vehicle.limits)
        self.airframe = airframe
        self._cmd = RateCommand(0.0, 0.0, 0.0, GRAVITY_M_S2)
        self.reset()

    def speed_max_m_s(self) -> float:
        """Where the quad's drag takes all of ANGLE_MAX (the stock 30 deg: 10.1 m/s; the recorded
        probe reached 9.9), or the scenario's max_speed if lower (GUIDED itself has no bound)."""
        p = self.params
        top = self.airframe.level_speed_max_m_s(math.radians(p.ANGLE_MAX / 100.0))
        return min(top, p.max_speed_m_s) if p.max_speed_m_s is not None else top

    def reset(self) -> None:
        st = self.vehicle.state
        # The kinematic path (desired position, velocity, acceleration), NE and down.
        self._pos_des = [st.north, st.east]
        self._vel_des = [st.vn, st.ve]
        self._acc_des = [0.0, 0.0]
        self._limit = [0.0, 0.0]
        self._down_des, self._vd_des, self._ad_des = st.down, st.vd, 0.0
        # PSC_VELXY PID state.
        self._err = [0.0, 0.0]
        self._deriv = [0.0, 0.0]
        self._integ = [0.0, 0.0]
        self._pid_fresh = True
        # The attitude target and its shaped rates.
        self._att_target = [st.roll, st.pitch, st.yaw]
        self._ang_vel = [0.0, 0.0, 0.0]

    def step(self, demand: VelocityDemand, dt_s: float) -> VehicleState:
        n = max(1, math.ceil(dt_s / LOOP_PERIOD_S - 1e-9))
        h = dt_s / n
        for _ in range(n):
            self._control(demand, h)
            self.vehicle.step(self._cmd, self.airframe, h)
        return self.vehicle.state

    def _control(self, demand: VelocityDemand, dt_s: float) -> None:
        """One control period: the NE path and its controller, the vertical axis, the attitude."""
        cmd_n, cmd_e = demand.vn, demand.ve
        if self.params.max_speed_m_s is not None:
            cmd_n, cmd_e, _ = _limit_length(cmd_n, cmd_e, self.params.max_speed_m_s)
        self._input_vel_accel_ne(cmd_n, cmd_e, dt_s)
        acc_n, acc_e = self._update_ne_controller(dt_s)
        self._cmd.thrust_m_s2 = self._vertical_thrust(demand.vd, dt_s)
        z_tgt = self._shape_attitude_target(acc_n, acc_e, demand.yaw_rate, dt_s)
        self._run_attitude_controller(z_tgt, dt_s)

    def _input_vel_accel_ne(self, cmd_n: float, cmd_e: float, dt_s: float) -> None:
        """input_vel_accel_NE: advance the path (held back along a saturated axis), then shape its
        acceleration toward the commanded velocity (cmd_n, cmd_e), m/s."""
        p, st = self.params, self.vehicle.state
        accel_max = p.WPNAV_ACCEL / 100.0
        jerk_max = p.PSC_JERK_XY
        pd, vd, ad, lim = self._pos_des, self._vel_des, self._acc_des, self._limit
        limited = lim[0] != 0.0 or lim[1] != 0.0
        dpn = vd[0] * dt_s + 0.5 * ad[0] * dt_s * dt_s
        dpe = vd[1] * dt_s + 0.5 * ad[1] * dt_s * dt_s
        pos_err = (pd[0] - st.north, pd[1] - st.east)
        if not (
            limited and dpn * lim[0] + dpe * lim[1] > 0.0 and pos_err[0] * lim[0] + pos_err[1] * lim[1] > 0.0
        ):
            pd[0] += dpn
            pd[1] += dpe
        dvn, dve = ad[0] * dt_s, ad[1] * dt_s
        vel_err = (self._err[0], self._err[1])
        if not (
            limited
            and dvn * lim[0] + dve * lim[1] > 0.0
            and vel_err[0] * lim[0] + vel_err[1] * lim[1] > 0.0
            and vd[0] * lim[0] + vd[1] * lim[1] >= 0.0
        ):
            vd[0] += dvn
            vd[1] += dve
        kpa = jerk_max / accel_max
        an, ae = sqrt_controller_2d(cmd_n - vd[0], cmd_e - vd[1], kpa, jerk_max, dt_s)
        an, ae = limit_accel_corner(cmd_n, cmd_e, an, ae, accel_max)
        dan, dae, _ = _limit_length(an - ad[0], ae - ad[1], jerk_max * dt_s)
        ad[0] += dan
        ad[1] += dae

    def _update_ne_controller(self, dt_s: float) -> tuple[float, float]:
        """update_NE_controller: position P (bounded error), velocity PID, plus the path's
        acceleration, limited by the lean angle; the NE acceleration demand, m/s^2."""
        p, st = self.params, self.vehicle.state
        accel_max = p.WPNAV_ACCEL / 100.0
        pd, vd, ad, lim = self._pos_des, self._vel_des, self._acc_des, self._limit
        corr_speed = p.WPNAV_SPEED / 100.0
        err_max = _inv_sqrt_controller(corr_speed, p.PSC_POSXY_P, accel_max)
        en, ee, cut = _limit_length(pd[0] - st.north, pd[1] - st.east, err_max)
        if cut:
            pd[0], pd[1] = st.north + en, st.east + ee
        vcn, vce = sqrt_controller_2d(en, ee, p.PSC_POSXY_P, accel_max, dt_s)
        vt_n, vt_e = vcn + vd[0], vce + vd[1]
        acc_n, acc_e = self._pid_vel((vt_n - st.vn, vt_e - st.ve), dt_s)
        acc_n += ad[0]
        acc_e += ad[1]
        lean_max = math.radians(p.ANGLE_MAX / 100.0)
        lean_accel_max = GRAVITY_M_S2 * math.tan(lean_max)
        acc_n, acc_e, saturated = limit_accel_xy(vd[0], vd[1], acc_n, acc_e, lean_accel_max)
        lim[0], lim[1] = (acc_n, acc_e) if saturated else (0.0, 0.0)
        return acc_n, acc_e

    def _vertical_thrust(self, vd_demand_m_s: float, dt_s: float) -> float:
        """Shape the climb command, hold the path's altitude, boost by the actual tilt; the
        thrust, m/s^2."""
        p, st = self.params, self.vehicle.state
        up_max, dn_max = p.WPNAV_SPEED_UP / 100.0, p.WPNAV_SPEED_DN / 100.0
        vd_cmd = min(max(vd_demand_m_s, -up_max), dn_max)
        az_max = p.WPNAV_ACCEL_Z / 100.0
        self._down_des += self._vd_des * dt_s + 0.5 * self._ad_des * dt_s * dt_s
        self._vd_des += self._ad_des * dt_s
        az = sqrt_controller(vd_cmd - self._vd_des, p.PSC_JERK_Z / az_max, p.PSC_JERK_Z, dt_s)
        az = min(max(az, -az_max), az_max)
        self._ad_des += min(max(az - self._ad_des, -p.PSC_JERK_Z * dt_s), p.PSC_JERK_Z * dt_s)
        vz_target = sqrt_controller(self._down_des - st.down, p.PSC_POSZ_P, az_max, dt_s) + self._vd_des
        a_down = p.PSC_VELZ_P * (vz_target - st.vd) + self._ad_des
        return (GRAVITY_M_S2 - a_down) / max(math.cos(st.roll) * math.cos(st.pitch), 0.5)

    def _shape_attitude_target(
        self, acc_n: float, acc_e: float, yaw_rate_rad_s: float, dt_s: float
    ) -> tuple[float, float, float]:
        """AC_AttitudeControl's input shaping: advance the target attitude by its shaped rates,
        shape them anew toward the thrust vector of (acc_n, acc_e) (input_shaping_angle) and the
        heading rate (slewed at ATC_ACCEL_Y_MAX). Returns the advanced target's z axis, NED."""
        p = self.params
        g = GRAVITY_M_S2
        tgt, w = self._att_target, self._ang_vel
        dr, dp, dy = euler_rates(tgt[0], tgt[1], w[0], w[1], w[2])
        tgt[0] += dr * dt_s
        tgt[1] += dp * dt_s
        tgt[2] = math.remainder(tgt[2] + dy * dt_s, 2.0 * math.pi)
        nrm = math.sqrt(acc_n * acc_n + acc_e * acc_e + g * g)
        z_des = (-acc_n / nrm, -acc_e / nrm, g / nrm)
        target = Rotation(tgt[0], tgt[1], tgt[2])
        z_tgt = target.z_axis()
        ex, ey, ez = tilt_error(z_tgt, z_des)
        ex, ey, _ = target.to_body(ex, ey, ez)
        tc = 1.0 / max(p.ATC_INPUT_TC, 0.01)
        acc_r, acc_p = math.radians(p.ATC_ACCEL_R_MAX / 100.0), math.radians(p.ATC_ACCEL_P_MAX / 100.0)
        acc_y = math.radians(p.ATC_ACCEL_Y_MAX / 100.0)
        w[0] = _slew(w[0], sqrt_controller(ex, tc, acc_r, dt_s), acc_r * dt_s)
        w[1] = _slew(w[1], sqrt_controller(ey, tc, acc_p, dt_s), acc_p * dt_s)
        w[2] = _slew(w[2], yaw_rate_rad_s, acc_y * dt_s)
        if p.ATC_RATE_Y_MAX > 0.0:
            y_max = math.radians(p.ATC_RATE_Y_MAX)
            w[2] = min(max(w[2], -y_max), y_max)
        return z_tgt

    def _run_attitude_controller(self, z_tgt: tuple[float, float, float], dt_s: float) -> None:
        """attitude_controller_run_quat: the target's shaped rates plus a square-root controller
        (ATC_ANG_*_P) on the error from the airframe to the target (z axis z_tgt), into the rate
        command."""
        p, st = self.params, self.vehicle.state
        tgt, w = self._att_target, self._ang_vel
        att = Rotation(st.roll, st.pitch, st.yaw)
        ex, ey, ez = tilt_error(att.z_axis(), z_tgt)
        ex, ey, _ = att.to_body(ex, ey, ez)
        yaw_err = math.remainder(tgt[2] - st.yaw, 2.0 * math.pi)
        acc_r, acc_y = math.radians(p.ATC_ACCEL_R_MAX / 100.0), math.radians(p.ATC_ACCEL_Y_MAX / 100.0)
        rp_lim = min(max(acc_r / 2.0, ACCEL_RP_CONTROLLER_MIN), ACCEL_RP_CONTROLLER_MAX)
        y_lim = min(max(acc_y / 2.0, ACCEL_Y_CONTROLLER_MIN), ACCEL_Y_CONTROLLER_MAX)
        cmd = self._cmd
        cmd.roll_rate = w[0] + sqrt_controller(ex, p.ATC_ANG_RLL_P, rp_lim, dt_s)
        cmd.pitch_rate = w[1] + sqrt_controller(ey, p.ATC_ANG_PIT_P, rp_lim, dt_s)
        cmd.yaw_rate = w[2] + sqrt_controller(yaw_err, p.ATC_ANG_YAW_P, y_lim, dt_s)

    def _pid_vel(self, error: tuple[float, float], dt_s: float) -> tuple[float, float]:
        """AC_PID_2D update_all on the velocity error (filtered error and derivative, I held along
        a saturated axis, bounded by PSC_VELXY_IMAX), m/s^2."""
        p = self.params
        err, deriv, integ, lim = self._err, self._deriv, self._integ, self._limit
        if self._pid_fresh:
            err[0], err[1] = error
            deriv[0] = deriv[1] = 0.0
            self._pid_fresh = False
        else:
            a_e, a_d = _alpha(dt_s, p.PSC_VELXY_FLTE), _alpha(dt_s, p.PSC_VELXY_FLTD)
            for i in range(2):
                prev = err[i]
                err[i] += a_e * (error[i] - err[i])
                deriv[i] += a_d * ((err[i] - prev) / dt_s - deriv[i])
        di = (err[0] * p.PSC_VELXY_I * dt_s, err[1] * p.PSC_VELXY_I * dt_s)
        if not (lim[0] != 0.0 or lim[1] != 0.0) or di[0] * lim[0] + di[1] * lim[1] <= 0.0:
            integ[0] += di[0]
            integ[1] += di[1]
        integ[0], integ[1], _ = _limit_length(integ[0], integ[1], p.PSC_VELXY_IMAX / 100.0)
        return (
            err[0] * p.PSC_VELXY_P + integ[0] + deriv[0] * p.PSC_VELXY_D,
            err[1] * p.PSC_VELXY_P + integ[1] + deriv[1] * p.PSC_VELXY_D,
        )


def _slew(value: float, target: float, step: float) -> float:
    return min(max(target, value - step), value + step)


def _inv_sqrt_controller(output: float, p: float, d_max: float) -> float:
    """AP_Math inv_sqrt_controller: the error that sqrt_controller turns into ``output``."""
    linear_velocity = d_max / p
    if abs(output) < linear_velocity:
        return output / p
    return d_max / (p * p) * 0.5 + output * output / (2.0 * d_max)
