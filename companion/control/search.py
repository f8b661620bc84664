"""SEARCH: where a lost car can be by now, and the camera swept across it. Pure.

When the car has been out of sight past the coast time, the tracker flies to where it was last
seen and looks all round it. A car that drove on, stopped under cover or turned back is
somewhere in the disc about that point that its speed covers since:

    radius(tau) = sigma_0 + (v + sigma_v) tau

(sigma_0 the position 1-sigma when last seen, v the estimated speed and sigma_v its 1-sigma).
The vehicle flies against that point as against a stopped car, R off it, and the camera sweeps
the bearing to it by the disc's half-angle as seen from the vehicle, less half the field of
view: round and round at a share of the yaw-rate limit once the vehicle is inside the disc,
back and forth across it from outside, not at all when the disc fits the frame.

Why the last-seen point and not the car driven on: on the suite's four loss scenarios with the
pan-tilt camera (`companion eval --search on`), flying after the car driven on at its speed took
the vehicle away from a car that had stopped or turned back, and the camera, pointed at the far
set, saw nothing near (7 of 11 losses reacquired); from the last-seen point 11 of 11, median
1.6 s (docs/modes-and-failsafes.md, "SEARCH measured").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.control.law import wrap_pi
from companion.values import TargetState

__all__ = ["SWEEP_MAX_RAD", "SWEEP_YAW_RATE_SHARE", "SearchGoal", "search_goal", "sweep_bearing"]

SWEEP_MAX_RAD = math.pi  # inside the set, the camera turns all the way round
SWEEP_YAW_RATE_SHARE = 0.7  # the sweep uses this share of the yaw-rate limit
SWEEP_MIN_PERIOD_S = 2.0


@dataclass(frozen=True, slots=True)
class SearchGoal:
    """Where the car can be tau_s after it was last seen: the point the search flies against
    and sweeps about (a stopped car, m, rad) and the set's radius about it, m."""

    centre: TargetState
    radius_m: float
    tau_s: float


def search_goal(last: TargetState, cov: np.ndarray | None, tau_s: float) -> SearchGoal:
    """The reachable set tau_s after the car was last seen as ``last`` (cov: the estimator's 5x5
    over north, east, heading, speed, yaw rate at that time, or None)."""
    tau = max(tau_s, 0.0)
    sigma_0 = sigma_v = 0.0
    if cov is not None:
        sigma_0 = math.sqrt(max(0.5 * (float(cov[0, 0]) + float(cov[1, 1])), 0.0))
        sigma_v = math.sqrt(max(float(cov[3, 3]), 0.0))
    radius = sigma_0 + (max(last.speed, 0.0) + sigma_v) * tau
    centre = TargetState(last.north, last.east, last.heading, 0.0, 0.0)
    return SearchGoal(centre, radius, tau)


def sweep_bearing(
    goal: SearchGoal, north_m: float, east_m: float, hfov_rad: float, max_yaw_rate_rad_s: float, t_s: float
) -> float:
    """The bearing (NED, rad) the camera should look along at t_s (s into the search) from
    (north_m, east_m): the centre's, swept across the set."""
    dn, de = goal.centre.north - north_m, goal.centre.east - east_m
    centre_bearing = math.atan2(de, dn)
    distance = max(math.hypot(dn, de), 1e-3)
    half_set = math.asin(goal.radius_m / distance) if goal.radius_m < distance else math.pi
    amplitude = min(max(half_set - 0.5 * hfov_rad, 0.0), SWEEP_MAX_RAD)
    if amplitude == 0.0:
        return centre_bearing
    rate = SWEEP_YAW_RATE_SHARE * max_yaw_rate_rad_s
    if half_set >= math.pi:  # inside the set: round and round, no dwell at a swing's ends
        return wrap_pi(centre_bearing + rate * t_s)
    # one swing's peak rate, amplitude * 2 pi / period, within the share of the limit
    period = max(2.0 * math.pi * amplitude / rate, SWEEP_MIN_PERIOD_S)
    return wrap_pi(centre_bearing + amplitude * math.sin(2.0 * math.pi * t_s / period))
