"""Is a detection physically possible? Its range from the vehicle and the speed it implies. Pure.

Checked by the tracker on every measurement before the estimator sees it; a detection that
fails is counted by reason and dropped, so it can neither move the track nor feed a new one
(companion.estimation.confirmation):

- ``out_of_range``: its ground position is farther from the vehicle than ``max_range_m``: for
  an image detection what the camera can see (``default_max_range_m`` derives it from the
  camera model); a geo or FOLLOW_TARGET fix has no such range unless one is configured;
- ``too_fast``: it is farther from the track's prediction than ``max_target_speed_m_s`` explains
  in the time since the track's last accepted detection, beyond 3 sigma of noise (the track's
  and the detection's). While a track is fed at 15 Hz, that leaves about 4 m; a target that
  really jumps D metres is believed again D / max_target_speed_m_s seconds later.
"""

from __future__ import annotations

import math

from companion.estimation.confirmation import major_sigma_m
from companion.estimation.estimator import Estimate
from companion.values import GRAVITY_M_S2, CameraConfig, Measurement

# A ray flatter than this meets flat ground more than 11.4 heights away, where one degree of
# pointing error moves the ground point by more than 2.3 heights: nothing to steer by.
MIN_DEPRESSION_DEG = 5.0
N_SIGMA = 3.0  # noise allowance of the speed check, in 1-sigma of the combined position error
OUT_OF_RANGE = "out_of_range"
TOO_FAST = "too_fast"


def default_max_range_m(
    cam: CameraConfig, height_m: float, gimbal_moves: bool, max_accel_m_s2: float
) -> float:
    """Ground range of the highest ray the camera can see from height_m, m.

    A gimbal that moves can raise the view to the horizon: the cap (MIN_DEPRESSION_DEG below
    it). A fixed camera's top image edge is tilt - vfov/2 below the horizon, raised by the
    airframe's tilt when it brakes at max_accel_m_s2 (a multicopter tilts atan(a / g))."""
    cap = height_m / math.tan(math.radians(MIN_DEPRESSION_DEG))
    if gimbal_moves:
        return cap
    top_deg = cam.tilt_deg - 0.5 * cam.vfov_deg - math.degrees(math.atan2(max_accel_m_s2, GRAVITY_M_S2))
    if top_deg <= MIN_DEPRESSION_DEG:
        return cap
    return height_m / math.tan(math.radians(top_deg))


def implied_speed_m_s(m: Measurement, track: Estimate) -> float:
    """The speed, beyond the track's own motion, that takes the target from the track to m
    since the track's last accepted detection (0 when the detection is within N_SIGMA of the
    prediction; 0 for a detection not newer than the track: the estimator drops those)."""
    age_s = m.t_s - track.last_update_s
    if age_s <= 0.0:
        return 0.0
    sigma = math.hypot(major_sigma_m(track.cov[:2, :2]), major_sigma_m(m.cov_pos))
    miss = math.hypot(m.north - track.target.north, m.east - track.target.east)
    return max(0.0, miss - N_SIGMA * sigma) / age_s


def implausible(
    m: Measurement,
    vehicle_ne_m: tuple[float, float],
    max_range_m: float,
    track: Estimate | None,
    max_target_speed_m_s: float,
) -> str | None:
    """Why the detection cannot be the target (OUT_OF_RANGE, TOO_FAST), or None if it can.

    ``track`` is the estimator's track predicted to m.t_s (None: no track yet)."""
    if math.hypot(m.north - vehicle_ne_m[0], m.east - vehicle_ne_m[1]) > max_range_m:
        return OUT_OF_RANGE
    if track is not None and implied_speed_m_s(m, track) > max_target_speed_m_s:
        return TOO_FAST
    return None
