"""SEARCH: where a lost car can be by now, and the nose swept across it. Pure.

When the car has been out of sight past the coast time, the tracker flies to where it can be:
the reachable set of a car that drives on at up to its estimated speed v (it may brake, or
stop under cover) turning up to max(|estimated turn rate|, SEARCH_TURN_RAD_S). The law flies
against the car driven on (the last estimate rolled forward at v, eq. 4, the turn rate fading
as the predictive law predicts it, companion.control.car_prediction): the set's middle (half
the way) left the vehicle behind a car that kept going, and reacquired fewer of the loss
scenarios' losses. Neither beats HOLD on the suite, so SEARCH is off by default
(docs/modes-and-failsafes.md, "SEARCH measured"). The set's radius about that point

    radius(tau) = sigma_0 + sigma_v tau + v tau + v tau min(omega_max tau / 2, 1)

(sigma_0 the position 1-sigma when last seen, sigma_v the speed's; then the way back to where
it was seen, the car stopped at once, and the sideways reach of a turn held for tau, at most
v tau). The nose (a gimbal
with it) sweeps the bearing to the car driven on by the set's half-angle as seen from the
vehicle, less half the camera's field of view, all the way round from inside the set; a set
narrower than the frame is not swept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from companion.control.car_prediction import predict_car
from companion.control.law import wrap_pi
from companion.values import TargetState

__all__ = ["SEARCH_TURN_RAD_S", "SWEEP_MAX_RAD", "SearchGoal", "search_goal", "sweep_bearing"]

SEARCH_TURN_RAD_S = math.radians(30.0)  # a car can turn this hard whatever its last estimate said
SWEEP_MAX_RAD = math.pi  # inside the set, the nose swings all the way round
SWEEP_YAW_RATE_SHARE = 0.7  # the sweep uses this share of the yaw-rate limit
SWEEP_MIN_PERIOD_S = 2.0
TURN_DECAY_S = 1.5  # the car's last turn fades with this time constant (the predictive law's default)
CENTRE_SHARE = 1.0


@dataclass(frozen=True, slots=True)
class SearchGoal:
    """Where the car can be tau_s after it was last seen: the car driven on (m, rad, m/s), the
    point the search flies against and sweeps about, and the set's radius about it, m."""

    centre: TargetState
    radius_m: float
    tau_s: float


def search_goal(
    last: TargetState, cov: np.ndarray | None, tau_s: float, course_known: bool = True
) -> SearchGoal:
    """The reachable set tau_s after the car was last seen as ``last`` (cov: the estimator's 5x5
    over north, east, heading, speed, yaw rate at that time, or None). Without a known course
    (the estimator's heading not valid, as in a hard turn) the set grows about where it was
    seen at the car's speed, since the car still moves; it is not driven on."""
    tau = max(tau_s, 0.0)
    v = max(last.speed, 0.0)
    driven = last if course_known else replace(last, speed=0.0, yaw_rate=0.0)
    car = predict_car(driven, None, np.array([tau]), TURN_DECAY_S)  # the car driven on along its path
    omega_max = max(abs(last.yaw_rate), SEARCH_TURN_RAD_S)
    sigma_0 = sigma_v = 0.0
    if cov is not None:
        sigma_0 = math.sqrt(max(0.5 * (float(cov[0, 0]) + float(cov[1, 1])), 0.0))
        sigma_v = math.sqrt(max(float(cov[3, 3]), 0.0))
    radius = sigma_0 + sigma_v * tau + v * tau + v * tau * min(0.5 * omega_max * tau, 1.0)
    moving = course_known and v > 0.0
    heading = math.atan2(float(car.ve_m_s[0]), float(car.vn_m_s[0])) if moving else last.heading
    k = CENTRE_SHARE
    cn = last.north + k * (float(car.north_m[0]) - last.north)
    ce = last.east + k * (float(car.east_m[0]) - last.east)
    centre = TargetState(cn, ce, heading, k * v if moving else 0.0, 0.0)
    return SearchGoal(centre, radius, tau)


def sweep_bearing(
    goal: SearchGoal, north_m: float, east_m: float, hfov_rad: float, max_yaw_rate_rad_s: float, t_s: float
) -> float:
    """The bearing (NED, rad) the nose should point at t_s (s into the search) from (north_m,
    east_m): the centre's, swept sinusoidally across the set."""
    dn, de = goal.centre.north - north_m, goal.centre.east - east_m
    centre_bearing = math.atan2(de, dn)
    distance = max(math.hypot(dn, de), 1e-3)
    half_set = math.atan2(goal.radius_m, distance) if goal.radius_m < distance else math.pi
    amplitude = min(max(half_set - 0.5 * hfov_rad, 0.0), SWEEP_MAX_RAD)
    if amplitude == 0.0:
        return centre_bearing
    if half_set >= math.pi:  # inside the set: round and round, no dwell at a swing's ends
        return wrap_pi(centre_bearing + SWEEP_YAW_RATE_SHARE * max_yaw_rate_rad_s * t_s)
    # one swing's peak yaw rate, amplitude * 2 pi / period, within the share of the limit
    period = max(2.0 * math.pi * amplitude / (SWEEP_YAW_RATE_SHARE * max_yaw_rate_rad_s), SWEEP_MIN_PERIOD_S)
    return wrap_pi(centre_bearing + amplitude * math.sin(2.0 * math.pi * t_s / period))
