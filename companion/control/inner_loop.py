"""The autopilot's velocity loop as the predictive law sees it: one linear model per flavour. Pure.

A body-frame velocity setpoint is rotated into NED by the yaw at its arrival (PX4's
mavlink_receiver, ArduCopter's GCS_MAVLink_Copter), so the law plans NED setpoints u and
each NED axis is the same two-state linear system, d/dt (v, w) = F (v, w) + G u, with the
position p' = v on top. What w is, and which acceleration the autopilot limits:

- ``px4``: OFFBOARD velocity control is unshaped: the velocity PID (MPC_XY_VEL_P_ACC) asks for
  an acceleration, the attitude loop delivers it with a lag, the tilt limit caps it. w is the
  acceleration: a' = (K (u - v) - a) / tau. What the tilt limit caps is the demand with the
  drag its integrator holds off, |K (u - v) + D(v)| <= max_accel (_accelerationControl tilts
  the thrust into the whole demand), so at speed less is left to accelerate with: at 15 m/s,
  3 of a 5 m/s^2 airframe go to SIH's drag.
- ``ardupilot``: GUIDED shapes the setpoint (AC_PosControl::input_vel_accel_xy,
  AP_Math/control.cpp shape_vel_accel_xy): a shaped target velocity v_s moves toward u with
  acceleration sqrt_controller(u - v_s, K = PSC_JERK_XY / accel_max, PSC_JERK_XY), limited to
  accel_max (WPNAV_ACCEL) and jerk-limited by PSC_JERK_XY; the vehicle follows v_s with a lag.
  w is v_s: v_s' = K (u - v_s) (the sqrt controller's linear region, |u - v_s| <= accel_max / K,
  is exactly where the cap holds), v' = (v_s - v) / tau.

The law keeps its plan inside the caps (QP constraints), so the real loop stays in the region
where it is this linear model. ``simulate`` flies the model through the caps as the
autopilot does (saturating instead of constrained): that is what was fitted to, and is checked
against, the real SITL recordings (tests/data/*-body-steps.csv, docs/predictive.md):

| model | vx 8 step | vy 5 step | weave | turning flight | 12 m/s probe | whole profile |
|---|---|---|---|---|---|---|
| px4 (v1.14 SIH) | 0.17 | 0.14 | 0.31 | 0.27 | 0.34 | 0.27 m/s RMS |
| ardupilot (4.7 SITL) | 0.12 | 0.12 | 0.18 | 1.42 | 0.85 | 0.72 m/s RMS |

ArduCopter's turning flight (a body setpoint of 8 m/s held while yawing at 40 deg/s, so the
NED setpoint turns faster than 2.5 m/s^2 allows) and its 12 m/s probe (ANGLE_MAX 30 deg holds
it at 9.9 m/s, a speed limit the model does not have) are saturated regimes the law does not
plan into. Yaw: a first-order yaw-rate response (fitted: PX4 0.47 s, ArduCopter 0.26 s).

Drag: the airframe tilts into its acceleration plus the drag it holds off, a + D(v) with
D(v) = drag_linear v + drag_quadratic |v| v, so a fixed camera pitches down with speed as well
as with acceleration. Recorded at 8 m/s steady (the vx 8 step): PX4 SIH 9.1 deg nose down
(1.57 m/s^2; SIH_KDV / SIH_MASS = 0.2 1/s gives 1.60), ArduCopter SITL 23.2 deg (4.20 m/s^2;
0.30 v + 0.026 v^2, the lean against speed over the profile, gives 4.06).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

__all__ = [
    "FLAVOURS",
    "InnerLoop",
    "inner_loop_for",
    "simulate",
]

FLAVOURS = ("px4", "ardupilot")

# PX4 v1.14 SIH, MPC_XY_VEL_P_ACC 1.8 / I 0.4 / D 0.2, MPC_TILTMAX_AIR 45 deg: fitted on
# px4-sih-v1.14-body-steps.csv (least squares on the NED velocity, the whole profile).
PX4_VELOCITY_GAIN_1_S = 1.56  # the loop's K (below MPC_XY_VEL_P_ACC: its D term and the tilt lag)
PX4_ACCEL_LAG_S = 0.19  # attitude loop: how late the asked acceleration arrives
PX4_TILT_ACCEL_M_S2 = 8.3  # what the tilt limit delivered (g tan 45 deg = 9.8 in theory)
PX4_YAW_RATE_LAG_S = 0.47
PX4_DRAG_LINEAR_1_S = 0.2  # SIH_KDV / SIH_MASS as the recording read them back
# ArduCopter 4.7 SITL, stock copter.parm (WPNAV_ACCEL 250 cm/s^2, PSC_JERK_XY 5): fitted on
# arducopter-4.7dev-body-steps.csv with the shaping of shape_vel_accel_xy.
ARDUPILOT_FOLLOW_LAG_S = 0.10  # the vehicle behind its shaped target (PSC_VELXY PID, attitude)
ARDUPILOT_YAW_RATE_LAG_S = 0.26
ARDUPILOT_DRAG_LINEAR_1_S = 0.30  # SITL quad: lean angle against speed over the recording
ARDUPILOT_DRAG_QUADRATIC_1_M = 0.026
PSC_JERK_XY_DEFAULT_M_S3 = 5.0


@dataclass(frozen=True, slots=True)
class InnerLoop:
    """One NED axis of an autopilot's velocity loop (see the module docstring).

    flavour: "px4" or "ardupilot"; gain_1_s: K; lag_s: tau (PX4: the acceleration's lag,
    ArduPilot: the vehicle behind its shaped target); max_accel_m_s2 and max_jerk_m_s3 the
    caps on the acceleration the autopilot asks for (jerk: math.inf when not limited);
    yaw_rate_lag_s the first-order yaw-rate response; drag_linear_1_s and drag_quadratic_1_m
    the airframe's drag D(v) (module docstring), which it tilts into on top of a.
    """

    flavour: str
    gain_1_s: float
    lag_s: float
    max_accel_m_s2: float
    max_jerk_m_s3: float
    yaw_rate_lag_s: float
    drag_linear_1_s: float = 0.0
    drag_quadratic_1_m: float = 0.0

    def __post_init__(self) -> None:
        if self.flavour not in FLAVOURS:
            raise ValueError(f"InnerLoop.flavour {self.flavour!r}: expected one of {', '.join(FLAVOURS)}")
        for name in ("gain_1_s", "lag_s", "max_accel_m_s2", "max_jerk_m_s3", "yaw_rate_lag_s"):
            value = getattr(self, name)
            if math.isnan(value) or value <= 0.0:
                raise ValueError(f"InnerLoop.{name} must be > 0, got {value!r}")
        for name in ("drag_linear_1_s", "drag_quadratic_1_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"InnerLoop.{name} must be finite and >= 0, got {value!r}")

    def drag_slope_1_s(self, speed_m_s: np.ndarray) -> np.ndarray:
        """D(v) / |v| at these speeds: the drag, linear in v along its direction at that speed."""
        return self.drag_linear_1_s + self.drag_quadratic_1_m * np.abs(speed_m_s)

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """(F, G) of d/dt (p, v, w) = F (p, v, w) + G u: one axis with its position."""
        k, tau = self.gain_1_s, self.lag_s
        if self.flavour == "px4":  # w = a
            F = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -k / tau, -1.0 / tau]]
            G = [0.0, 0.0, k / tau]
        else:  # w = v_s, the shaped target velocity
            F = [[0.0, 1.0, 0.0], [0.0, -1.0 / tau, 1.0 / tau], [0.0, 0.0, -k]]
            G = [0.0, 0.0, k]
        return np.array(F), np.array(G)

    def discrete(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, Bd): (p, v, w) after dt_s with u held (zero-order hold), exact."""
        F, G = self.continuous()
        M = np.zeros((4, 4))
        M[:3, :3], M[:3, 3] = F, G
        E = expm(M * dt_s)
        return E[:3, :3], E[:3, 3]

    def yaw_discrete(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, Bd) of (psi, omega) with a yaw-rate setpoint r held for dt_s: omega' = (r - omega)/lag."""
        tau = self.yaw_rate_lag_s
        e = math.exp(-dt_s / tau)
        Ad = np.array([[1.0, tau * (1.0 - e)], [0.0, e]])
        Bd = np.array([dt_s - tau * (1.0 - e), 1.0 - e])
        return Ad, Bd

    def accel_row(self) -> tuple[np.ndarray, float]:
        """(c, d): the acceleration the autopilot caps, a = c . (p, v, w) + d u. PX4: its
        velocity loop's demand K (u - v) with the drag it holds off (linear: PX4's quadratic
        drag is 0), what the airframe tilts into a lag later; ArduPilot: its shaped target's
        K (u - v_s)."""
        k = self.gain_1_s
        if self.flavour == "px4":
            return np.array([0.0, self.drag_linear_1_s - k, 0.0]), k
        return np.array([0.0, 0.0, -k]), k


def inner_loop_for(
    autopilot: str | None, max_accel_m_s2: float, psc_jerk_xy_m_s3: float = PSC_JERK_XY_DEFAULT_M_S3
) -> InnerLoop:
    """The model of autopilot ("px4", "ardupilot"; None: not known yet, PX4's, the unshaped loop)
    for an airframe limited to max_accel_m_s2 (ArduPilot: WPNAV_ACCEL / 100)."""
    if autopilot == "ardupilot":
        return InnerLoop(
            "ardupilot",
            gain_1_s=psc_jerk_xy_m_s3 / max_accel_m_s2,
            lag_s=ARDUPILOT_FOLLOW_LAG_S,
            max_accel_m_s2=max_accel_m_s2,
            max_jerk_m_s3=psc_jerk_xy_m_s3,
            yaw_rate_lag_s=ARDUPILOT_YAW_RATE_LAG_S,
            drag_linear_1_s=ARDUPILOT_DRAG_LINEAR_1_S,
            drag_quadratic_1_m=ARDUPILOT_DRAG_QUADRATIC_1_M,
        )
    if autopilot not in (None, "px4"):
        raise ValueError(
            f"no inner-loop model for autopilot {autopilot!r}: expected one of {', '.join(FLAVOURS)}"
        )
    return InnerLoop(
        "px4",
        gain_1_s=PX4_VELOCITY_GAIN_1_S,
        lag_s=PX4_ACCEL_LAG_S,
        max_accel_m_s2=min(max_accel_m_s2, PX4_TILT_ACCEL_M_S2),
        max_jerk_m_s3=math.inf,
        yaw_rate_lag_s=PX4_YAW_RATE_LAG_S,
        drag_linear_1_s=PX4_DRAG_LINEAR_1_S,
    )


def _limit(vec: np.ndarray, length: float) -> np.ndarray:
    n = float(np.hypot(vec[0], vec[1]))
    return vec * (length / n) if n > length else vec


def _sqrt_controller(error: np.ndarray, p: float, second_ord_lim: float, dt_s: float) -> np.ndarray:
    """AP_Math sqrt_controller (vector form): linear near 0, sqrt(2 lim e) beyond lim / p^2."""
    length = float(np.hypot(error[0], error[1]))
    if length <= 0.0:
        return np.zeros(2)
    linear_dist = second_ord_lim / (p * p)
    if length > linear_dist:
        rate = math.sqrt(2.0 * second_ord_lim * (length - 0.5 * linear_dist))
    else:
        rate = length * p
    return error * (min(rate, length / dt_s) / length)


def _limit_accel_corner(vel: np.ndarray, accel: np.ndarray, accel_max: float) -> np.ndarray:
    """AP_Math limit_accel_corner_xy: within accel_max, cross-track first unless braking."""
    speed = float(np.hypot(vel[0], vel[1]))
    if speed <= 0.0:
        return _limit(accel, accel_max)
    accel = _limit(accel, 2.0 * accel_max)
    unit = vel / speed
    along = float(accel @ unit)
    cross = accel - unit * along
    if along > 0.0:
        cross = _limit(cross, accel_max)
        along_max = math.sqrt(max(accel_max**2 - float(cross @ cross), 0.0))
        return cross + unit * min(along, along_max)
    along = max(along, -accel_max)
    return _limit(cross, math.sqrt(max(accel_max**2 - along * along, 0.0))) + unit * along


def simulate(
    loop: InnerLoop,
    u_ned: np.ndarray,
    v0_ned: tuple[float, float],
    dt_s: float,
    substeps: int = 8,
) -> np.ndarray:
    """The NED velocity (n, 2) answering the NED setpoints u_ned (n, 2), one per dt_s, flown
    through the caps as the autopilot does (saturation, not constraints); starts at rest in
    the loop at v0_ned. For the fit against recordings and for design studies, not the law."""
    h = dt_s / substeps
    v = np.array(v0_ned, dtype=float)
    w = np.zeros(2) if loop.flavour == "px4" else v.copy()
    accel = np.zeros(2)  # ArduPilot: the shaped target's acceleration
    out = np.empty((len(u_ned), 2))
    out[0] = v
    k, tau = loop.gain_1_s, loop.lag_s
    for i in range(len(u_ned) - 1):
        u = np.asarray(u_ned[i], dtype=float)
        for _ in range(substeps):
            if loop.flavour == "px4":
                drag = loop.drag_linear_1_s * v
                w = w + (_limit(k * (u - v) + drag, loop.max_accel_m_s2) - drag - w) * (h / tau)
                v = v + w * h
            else:
                target = _sqrt_controller(u - w, k, loop.max_jerk_m_s3, h)
                target = _limit_accel_corner(w, target, loop.max_accel_m_s2)
                accel = accel + _limit(target - accel, loop.max_jerk_m_s3 * h)
                w = w + accel * h
                v = v + (w - v) * (h / tau)
        out[i + 1] = v
    return out
