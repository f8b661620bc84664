"""What the autopilot will really fly, from its own parameters, and the envelope that fits
inside both it and the config's [limits]. Pure.

In offboard velocity control the autopilot, not the app, decides how hard the vehicle can
accelerate and how fast it may go:

- PX4 v1.14 (mc_pos_control): the velocity setpoint is bounded by MPC_XY_VEL_MAX; the velocity
  loop's acceleration by the tilt MPC_TILTMAX_AIR (a = g tan(tilt); MPC_ACC_HOR_MAX shapes only
  the position modes' setpoints); the yaw rate by MC_YAWRATE_MAX.
- ArduCopter 4.x GUIDED: the velocity target is shaped at WPNAV_ACCEL and PSC_JERK_XY
  (AC_PosControl::input_vel_accel_xy), the lean by ANGLE_MAX; ATC_RATE_Y_MAX bounds the yaw
  rate when set (0: no bound). GUIDED takes any commanded speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion.control.limits import LimitParams
from companion.values import GRAVITY_M_S2

LIMIT_PARAMS: dict[str, tuple[str, ...]] = {
    "px4": ("MPC_XY_VEL_MAX", "MPC_TILTMAX_AIR", "MC_YAWRATE_MAX"),
    "ardupilot": ("WPNAV_ACCEL", "ANGLE_MAX", "PSC_JERK_XY", "ATC_RATE_Y_MAX"),
}


@dataclass(frozen=True, slots=True)
class Bound:
    """One bound the autopilot sets, in the app's units, and which parameter says so."""

    value: float
    said_by: str  # e.g. "WPNAV_ACCEL 250 cm/s^2"


@dataclass(frozen=True, slots=True)
class AutopilotEnvelope:
    """The autopilot's bounds on what the app commands; None: it sets none (or did not say)."""

    max_speed_m_s: Bound | None = None
    max_accel_m_s2: Bound | None = None
    max_yaw_rate_rad_s: Bound | None = None
    jerk_xy_m_s3: Bound | None = None  # ArduPilot's velocity shaping (the predictive law's model)


def _tilt_accel(params: dict[str, float], name: str, deg_per_unit: float) -> Bound | None:
    """The level acceleration a lean limit allows, a = g tan(tilt)."""
    value = params.get(name)
    if value is None or not 0.0 < value * deg_per_unit < 90.0:
        return None
    unit = "deg" if deg_per_unit == 1.0 else "cdeg"
    return Bound(GRAVITY_M_S2 * math.tan(math.radians(value * deg_per_unit)), f"{name} {value:g} {unit}")


def _positive(params: dict[str, float], name: str, scale: float, unit: str) -> Bound | None:
    """A bound the parameter sets in its own unit, scaled to the app's; none at 0 or unset."""
    value = params.get(name)
    if value is None or value <= 0.0:
        return None
    return Bound(value * scale, f"{name} {value:g} {unit}")


def _lowest(*bounds: Bound | None) -> Bound | None:
    known = [b for b in bounds if b is not None]
    return min(known, key=lambda b: b.value) if known else None


def envelope(autopilot: str, params: dict[str, float]) -> AutopilotEnvelope:
    """The envelope the flavour's parameters (by name, in the autopilot's units) set."""
    deg_s = math.radians(1.0)
    if autopilot == "px4":
        return AutopilotEnvelope(
            max_speed_m_s=_positive(params, "MPC_XY_VEL_MAX", 1.0, "m/s"),
            max_accel_m_s2=_tilt_accel(params, "MPC_TILTMAX_AIR", 1.0),
            max_yaw_rate_rad_s=_positive(params, "MC_YAWRATE_MAX", deg_s, "deg/s"),
        )
    if autopilot == "ardupilot":
        return AutopilotEnvelope(
            max_accel_m_s2=_lowest(
                _positive(params, "WPNAV_ACCEL", 0.01, "cm/s^2"), _tilt_accel(params, "ANGLE_MAX", 0.01)
            ),
            max_yaw_rate_rad_s=_positive(params, "ATC_RATE_Y_MAX", deg_s, "deg/s"),
            jerk_xy_m_s3=_positive(params, "PSC_JERK_XY", 1.0, "m/s^3"),
        )
    return AutopilotEnvelope()


# The [limits] fields an autopilot bounds: the key a config writes, its unit, app unit -> it.
_BOUNDED = {
    "max_speed_m_s": ("max_speed_m_s", "m/s", 1.0),
    "max_accel_m_s2": ("max_accel_m_s2", "m/s^2", 1.0),
    "max_yaw_rate_rad_s": ("max_yaw_rate_deg_s", "deg/s", math.degrees(1.0)),
}


def fly_within(configured: LimitParams, ap: AutopilotEnvelope) -> tuple[LimitParams, LimitParams, list[str]]:
    """The config's limits against the autopilot's: (the limits each command is held to, what
    the vehicle will do, one warning for each configured value above the autopilot's, naming
    both). Speed and yaw rate are lowered in both. The acceleration only in the second: the
    autopilot shapes the commanded velocity at its own bound, and a command slewed at that
    bound as well only lags it (on the ArduCopter plant, WPNAV_ACCEL 250, the paper's law held
    a straight 92 % in view with commands slewed at 4 m/s^2, 69 % at 2.5)."""
    lowered: dict[str, float] = {}
    warnings: list[str] = []
    for field_name, (key, unit, scale) in _BOUNDED.items():
        bound: Bound | None = getattr(ap, field_name)
        mine = getattr(configured, field_name)
        if bound is None or mine <= bound.value * (1.0 + 1e-6):
            continue
        lowered[field_name] = bound.value
        warnings.append(
            f"limits.{key} = {mine * scale:.3g} is above what the autopilot flies ({bound.said_by}:"
            f" {bound.value * scale:.3g} {unit}); flying with {bound.value * scale:.3g} {unit}"
        )
    vehicle = replace(configured, **lowered)
    commanded = replace(vehicle, max_accel_m_s2=configured.max_accel_m_s2)
    return commanded, vehicle, warnings
