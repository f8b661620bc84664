"""Where around the car the vehicle sits: PX4 Follow Target's follow angle (FLW_TGT_FA), for
the laws that leave it free. Pure: no I/O, no clock.

The paper's law (and paper-plus and the predictive law around it) holds the distance R and the
nose on the car, and moves only along the line of sight: the car's motion across it turns the
line instead, so the vehicle drifts behind a car that drives straight. With ``gain`` above 0
the command's component along the circle round the car (tangent t, the direction in which
beta grows) is replaced by the one that holds the bearing of the vehicle from the car,
measured from the car's course, at ``angle`` (PX4's convention: 0 = ahead of the car, 90 deg =
on its right, 180 deg = behind):

    v_t_along = v_car . t + d omega_t + clip(gain d wrap(angle - (beta - psi_t)), +-ALONG_SPEED_MAX_M_S)

(the car's own motion along t, the turn of its course, and the bearing error's decay), and the
yaw rate is moved by the change over d, which is how fast that change turns the line of sight.
beta is the NED bearing from the car to the vehicle, psi_t the car's course, omega_t its turn
rate, d the distance. The distance is still the law's; the limits layer bounds the sum. Only
while the car's course is known and it moves faster than the limits' min_target_speed_m_s (a
stopped car has no "behind"), and within the band's outer edge R + R_max (a far vehicle closes
first, as the law and the approach gate fly it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.config_keys import angle, number
from companion.control.law import wrap_pi
from companion.values import TargetState

# PX4's FLW_TGT_MAX_VEL default: how fast Follow Target moves its follow point round the car.
ALONG_SPEED_MAX_M_S = 5.0
# The laws that leave the bearing free; px4-follow and ardupilot-follow place the vehicle
# behind the car themselves, as the autopilots do.
FREE_BEARING_LAWS = ("paper", "paper-plus", "predictive")


@dataclass(frozen=True, slots=True)
class FollowAngleParams:
    """The follow angle and how fast it is held (0: the bearing left free, as the paper does)."""

    angle: float = angle(
        math.pi, "deg", -math.pi, math.pi,
        "where around the car to sit, from its course: 0 ahead, 90 deg on its right, 180 deg behind"
        " (PX4's FLW_TGT_FA); flown only while `gain` > 0; a GCS sets it in flight: `TRK_FA`",
        "angle_rad",
    )  # fmt: skip
    gain: float = number(
        0.0, "1/s", 0.0, 5.0,
        "how fast the follow angle is held (the bearing error's decay rate); 0: the bearing is left"
        " free, as the paper's law leaves it; a GCS sets it in flight: `TRK_FA_K`",
    )  # fmt: skip


def change(
    north_m: float, east_m: float, law_vn_m_s: float, law_ve_m_s: float, target: TargetState,
    p: FollowAngleParams, min_target_speed_m_s: float, within_m: float,
) -> tuple[float, float, float]:
    """What holding the follow angle adds to a command of NED velocity (law_vn, law_ve) from a
    vehicle at (north_m, east_m): (north m/s, east m/s, yaw rate rad/s); nothing with the gain 0,
    a target too slow to have a course, the vehicle on top of it, or farther than within_m (the
    band's outer edge: far off, the law closes first, and d omega_t would swamp its approach)."""
    if p.gain <= 0.0 or abs(target.speed) < min_target_speed_m_s:
        return 0.0, 0.0, 0.0
    dn, de = north_m - target.north, east_m - target.east
    d = math.hypot(dn, de)
    if d == 0.0 or d > within_m:
        return 0.0, 0.0, 0.0
    tn, te = -de / d, dn / d  # the direction in which beta grows: (-sin beta, cos beta)
    error_rad = wrap_pi(p.angle - wrap_pi(math.atan2(de, dn) - target.heading))
    hold = min(max(p.gain * d * error_rad, -ALONG_SPEED_MAX_M_S), ALONG_SPEED_MAX_M_S)
    car_along = target.speed * (math.cos(target.heading) * tn + math.sin(target.heading) * te)
    dv = car_along + d * target.yaw_rate + hold - (law_vn_m_s * tn + law_ve_m_s * te)
    return dv * tn, dv * te, dv / d
