"""The limits layer: what the vehicle may be asked to do, applied after the law. Pure.

The law (companion.control.law) is unsaturated by design; this module keeps its output inside the
airframe's envelope, in this order: horizontal speed (scaled as a vector so the direction is
kept), yaw rate, the approach (from beyond the band, never toward the target faster than the
vehicle can brake to the band's inner edge: ``Approach``), horizontal and yaw acceleration
against the previous command, then never toward a target closer than ``min_distance_m``. A
stopped target is handled before the law (``stationary_target``): it has no course, so the law
gets speed 0 and no turn, and then just holds the distance R facing the target.

Defaults are for a small multicopter, near PX4's MPC_XY_VEL_MAX (12 m/s), MPC_ACC_HOR
(3-5 m/s^2) and MPC_YAWRAUTO_MAX (45 deg/s, raised here so a 30 deg/s turn can be followed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from companion.config_keys import angle, number
from companion.control.law import LawParams
from companion.values import TargetState


@dataclass(frozen=True, slots=True)
class LimitParams:
    """The envelope every command passes through before it is sent (the config's [limits]:
    each field is a key, companion.config_keys)."""

    max_speed_m_s: float = number(
        12.0, "m/s", 0.1, 50.0, "horizontal speed bound; the vector is scaled, so its direction is kept"
    )
    max_yaw_rate_rad_s: float = angle(math.radians(90.0), "deg/s", 1e-3, 2 * math.pi, "yaw rate bound")
    max_accel_m_s2: float = number(
        4.0, "m/s^2", 0.1, 50.0, "change of the horizontal velocity command per second"
    )
    max_yaw_accel_rad_s2: float = angle(
        math.radians(360.0), "deg/s^2", 1e-3, 8 * math.pi, "change of the yaw rate command per second"
    )
    min_distance_m: float = number(3.0, "m", 0.1, 100.0, "never move toward a target closer than this")
    min_target_speed_m_s: float = number(
        0.5,
        "m/s",
        0.01,
        10.0,
        "below this estimated speed the target has no course: the law gets speed 0 and holds R facing"
        " the target",
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"LimitParams.{f.name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class Command:
    """A body FRD velocity (m/s) and yaw-rate (rad/s) setpoint."""

    vx: float
    vy: float
    yaw_rate: float


ZERO = Command(0.0, 0.0, 0.0)
# The approach brakes at this share of max_accel_m_s2: the autopilot's loop lags the command,
# and ArduCopter's GUIDED reaches about 2.8 m/s^2 whatever is asked.
APPROACH_DECEL_SHARE = 0.5
APPROACH_LAG_S = 0.8  # the velocity loop's lag (PX4 SIH's t63 0.82 s): the distance run before braking bites
# A track that starts beyond this long at full speed outside the band is approached within the
# envelope until the vehicle is in it (ApproachGate); near the band the law's own command brakes.
APPROACH_ENTER_S = 1.0


@dataclass(frozen=True, slots=True)
class Approach:
    """The approach envelope: farther than from_m, the closing speed toward the target (the
    command's component along the line of sight, less the target's own speed away from the
    vehicle, m/s) stays within what braking at APPROACH_DECEL_SHARE x max_accel_m_s2, after
    APPROACH_LAG_S at that speed, stops by stop_m. A far start is closed at full speed and
    braked into the band, not overshot toward the target."""

    stop_m: float  # brake to this distance, m (the band's inner edge R)
    from_m: float  # apply beyond this distance, m (the band's outer edge R + R_max)
    target_away_m_s: float  # the target's velocity along the line of sight, away from the vehicle


class ApproachGate:
    """When the approach envelope applies: for a track that starts (acquired, or reacquired:
    `restart`) beyond APPROACH_ENTER_S at full speed outside [R, R + R_max], until the vehicle
    is in the band. Not for a car that slips away while tracked: that one is chased (held to
    the envelope, the predictive law lost a 12 m/s swerve, in view 0.58 -> 0.12 on the suite's
    models). Nor for a track that starts nearer: the paper's sudden turn, its car 20 m off,
    braked so went past the paper's |e2| bound (0.256 -> 0.281 rad); the cost, a start 15-27 m
    off at speed on ArduCopter dips to 3.1 m before it is back in the band
    (bench/bench_far_starts.py)."""

    def __init__(self, law_params: LawParams, p: LimitParams) -> None:
        self.band_out_m = law_params.R + law_params.R_max
        self.stop_m = law_params.R
        self.enter_m = self.band_out_m + APPROACH_ENTER_S * p.max_speed_m_s
        self.active = False
        self._fresh = True  # a track (re)started: decided at the next call

    def retune(self, law_params: LawParams, p: LimitParams) -> None:
        """A new R or R_max in flight: the band moves, whether the envelope applies is kept."""
        self.band_out_m = law_params.R + law_params.R_max
        self.stop_m = law_params.R
        self.enter_m = self.band_out_m + APPROACH_ENTER_S * p.max_speed_m_s

    def restart(self) -> None:
        """A track starts again (reacquired after a loss)."""
        self._fresh = True

    def envelope(self, north_m: float, east_m: float, target: TargetState | None) -> Approach | None:
        """The envelope for this step from the vehicle at (north_m, east_m), or None."""
        if target is None:
            return None
        dn, de = target.north - north_m, target.east - east_m
        d = math.hypot(dn, de)
        if self._fresh:
            self.active, self._fresh = d > self.enter_m, False
        elif d <= self.band_out_m:
            self.active = False
        if not self.active:
            return None
        away = target.speed * math.cos(target.heading - math.atan2(de, dn))
        return Approach(self.stop_m, self.band_out_m, away)


def stationary_target(target: TargetState, p: LimitParams) -> TargetState:
    """A target slower than min_target_speed_m_s: speed and turn rate 0, so its course is unused."""
    if abs(target.speed) < p.min_target_speed_m_s:
        return replace(target, speed=0.0, yaw_rate=0.0)
    return target


def _clamp(x: float, lim: float) -> float:
    return min(max(x, -lim), lim)


def _approach(
    vx: float, vy: float, bearing_rad: float, distance_m: float, a: Approach, p: LimitParams
) -> tuple[float, float]:
    """(vx, vy) with its component toward the target cut to the approach envelope's."""
    if not (math.isfinite(bearing_rad) and math.isfinite(distance_m)) or distance_m <= a.from_m:
        return vx, vy
    ux, uy = math.cos(bearing_rad), math.sin(bearing_rad)
    toward = vx * ux + vy * uy
    # v^2 / (2 a) + v lag = room, solved for v
    brake_m_s2, lag_s = APPROACH_DECEL_SHARE * p.max_accel_m_s2, APPROACH_LAG_S
    room_m = max(distance_m - a.stop_m, 0.0)
    cap = a.target_away_m_s + brake_m_s2 * (math.sqrt(lag_s * lag_s + 2.0 * room_m / brake_m_s2) - lag_s)
    if toward > cap and math.isfinite(cap):
        vx, vy = vx - (toward - cap) * ux, vy - (toward - cap) * uy
    return vx, vy


def _scale_to(vx: float, vy: float, v_max: float) -> tuple[float, float]:
    speed = math.hypot(vx, vy)
    if speed > v_max:
        k = v_max / speed
        return vx * k, vy * k
    return vx, vy


def apply(
    cmd: Command,
    prev: Command | None,
    dt_s: float,
    yaw_change_rad: float,
    bearing_body_rad: float,
    distance_m: float,
    p: LimitParams,
    approach: Approach | None = None,
) -> Command:
    """Limit a law command; the result is always finite and inside every limit.

    prev is the last command sent (None: no previous, no rate limit), dt_s the time since,
    yaw_change_rad how far the vehicle yawed since (so the previous body velocity is compared
    in today's body frame, i.e. the NED velocity change is what is limited),
    bearing_body_rad the target's bearing in the body frame (the law's e2) and distance_m
    its horizontal distance; approach (None: none) the approach envelope.
    """
    values = (cmd.vx, cmd.vy, cmd.yaw_rate)
    if not all(map(math.isfinite, values)):
        cmd = prev if prev is not None else ZERO
    vx, vy = _scale_to(cmd.vx, cmd.vy, p.max_speed_m_s)
    r = _clamp(cmd.yaw_rate, p.max_yaw_rate_rad_s)
    if approach is not None:
        vx, vy = _scale_to(*_approach(vx, vy, bearing_body_rad, distance_m, approach, p), p.max_speed_m_s)

    if not math.isfinite(yaw_change_rad):
        yaw_change_rad = 0.0  # unknown attitude change: compare in the body frame
    if prev is not None and math.isfinite(dt_s) and dt_s > 0.0:
        # The previous command in the current body frame: rotate by -yaw_change.
        c, s = math.cos(yaw_change_rad), math.sin(yaw_change_rad)
        px = c * prev.vx + s * prev.vy
        py = -s * prev.vx + c * prev.vy
        dvx, dvy = _scale_to(vx - px, vy - py, p.max_accel_m_s2 * dt_s)
        vx, vy = _scale_to(px + dvx, py + dvy, p.max_speed_m_s)
        r = prev.yaw_rate + _clamp(r - prev.yaw_rate, p.max_yaw_accel_rad_s2 * dt_s)
        r = _clamp(r, p.max_yaw_rate_rad_s)

    if not math.isfinite(bearing_body_rad):
        return ZERO  # no idea where the target is: do not move
    if math.isfinite(distance_m) and distance_m < p.min_distance_m:
        # Remove any velocity component toward the target (safety before smoothness).
        ux, uy = math.cos(bearing_body_rad), math.sin(bearing_body_rad)
        toward = vx * ux + vy * uy
        if toward > 0.0:
            vx, vy = vx - toward * ux, vy - toward * uy

    if not all(map(math.isfinite, (vx, vy, r))):
        return ZERO
    return Command(vx, vy, r)
