"""The common controller interface: estimator output in, body velocity and yaw rate out. Pure.

Every tracking law the app can fly (the paper's, the autopilot-style baselines in
``companion.control``, ``paper-plus``) is a ``Controller``:

    ctrl = companion.control.make_controller(name, law_params, limit_params)
    ctrl.reset()                                   # on (re)engage: forget shaping state
    ctrl.retune(law_params)                        # a setting changed in flight (R): state kept
    out = ctrl.step(own, target, dt_s, target_cov) # once per setpoint (target_cov optional)
    cmd = limits.apply(limits.Command(out.vx, out.vy, out.yaw_rate), prev, dt_s,
                       yaw_change_rad, out.bearing_body_rad, out.distance_m, limit_params)

- ``own`` is an ``OwnMotion``: the vehicle's NED position (m), yaw (rad) and NED horizontal
  velocity (m/s); the baselines need the velocity, the paper law does not.
- ``target`` is a ``companion.control.TargetState``: the estimator's output.
- ``dt_s`` is the time since the previous step (s, > 0); the baselines integrate their
  shaping state with it, the paper law ignores it.
- ``target_cov`` (optional) is the estimator's covariance (``Estimate.cov``); only the
  predictive law reads it.
- The result is a ``ControlOutput``: body FRD vx, vy (m/s) and yaw rate (rad/s), *not yet
  limited* (the limits layer comes after, for every law alike), with the true line-of-sight
  geometry the limits layer needs (distance_m, bearing_body_rad), per-law diagnostics and,
  for a law with a fall-back (the predictive law), whether this step is the fall-back's.

A controller is stateful (the baselines carry kinematic shaping state between steps), so
one instance serves one vehicle; ``reset()`` returns it to its just-built state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from companion.control import law, limits
from companion.values import OwnMotion, TargetState

# The estimator's 5x5 covariance over (north, east, heading, speed, yaw_rate) (Estimate.cov), or None.
Covariance = np.ndarray | None

__all__ = [
    "ControlOutput",
    "Controller",
    "Covariance",
    "PaperController",
    "body_to_ned",
    "check_finite",
    "line_of_sight",
    "ned_to_body",
]


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """Body FRD velocity (m/s) and yaw rate (rad/s) before limits, with the line of sight."""

    vx: float
    vy: float
    yaw_rate: float
    distance_m: float  # horizontal distance to the target (estimate), m
    bearing_body_rad: float  # the target's bearing from the nose (the law's e2), rad
    diagnostics: Mapping[str, float] = field(default_factory=dict)
    # None: the law has no fall-back. "": planned as designed. Else why this step is the fall-back's.
    fallback: str | None = None


# The car a law is handed while its course is not trusted:
# - "stopped": the law steers by the course (psi_t, omega_t), so a wrong one would steer it;
# - "straight": the car driving straight on at its velocity while that is known
#   (velocity_valid: pulling away from a stop), else stopped;
# - "as-estimated": the law only uses the velocity vector, meaningful while its course is not.
WithoutCourse = Literal["stopped", "straight", "as-estimated"]


class Controller(Protocol):
    """A tracking law with the law's interface (see the module docstring)."""

    name: str
    # What the law is handed while the estimator does not trust the car's course
    # (heading_valid False): see WithoutCourse.
    without_course: WithoutCourse

    def reset(self) -> None:
        """Forget all internal state (call on engage and after a target reacquisition)."""
        ...

    def retune(self, params: law.LawParams) -> None:
        """Fly with new law parameters from the next step on, keeping the internal state (a
        setting changed in flight, already slewed by the caller)."""
        ...

    def step(
        self, own: OwnMotion, target: TargetState, dt_s: float, target_cov: Covariance = None
    ) -> ControlOutput:
        """One control step; raises ValueError on non-finite input. target_cov: the estimate's
        uncertainty (only the predictive law reads it; the others take the estimate as certain)."""
        ...


def line_of_sight(own: OwnMotion, target: TargetState) -> tuple[float, float]:
    """Horizontal distance d (m, eq. 1) and body bearing e2 (rad, eq. 5) to the target."""
    dn = target.north - own.north
    de = target.east - own.east
    return math.hypot(dn, de), law.wrap_pi(math.atan2(de, dn) - own.yaw)


def ned_to_body(vn: float, ve: float, yaw_rad: float) -> tuple[float, float]:
    """A NED horizontal velocity in the body frame (FRD) of a vehicle at yaw_rad."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * vn + s * ve, -s * vn + c * ve


def body_to_ned(vx: float, vy: float, yaw_rad: float) -> tuple[float, float]:
    """A body-frame (FRD) horizontal velocity of a vehicle at yaw_rad in NED (ned_to_body's inverse)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * vx - s * vy, s * vx + c * vy


def check_finite(own: OwnMotion, target: TargetState, dt_s: float) -> None:
    """ValueError if any input is not finite or dt_s <= 0: bad data never reaches a law."""
    values = (own.north, own.east, own.yaw, own.vn, own.ve, dt_s)
    values += (target.north, target.east, target.heading, target.speed, target.yaw_rate)
    if not all(map(math.isfinite, values)) or dt_s <= 0.0:
        raise ValueError(f"non-finite controller input: own={own}, target={target}, dt_s={dt_s}")


class PaperController:
    """Xin & Fang 2011, eqs. (1)-(16) (companion.control.law.compute), stateless.

    A target slower than LimitParams.min_target_speed_m_s has no course: it is handed to the
    law as stopped (limits.stationary_target), so the law holds R facing it.
    """

    name = "paper"
    without_course: WithoutCourse = "stopped"  # e3 = psi_t - theta_d: a wrong course steers it

    def __init__(self, params: law.LawParams, limit_params: limits.LimitParams | None = None) -> None:
        self.params = params
        self.limit_params = limit_params or limits.LimitParams()

    def reset(self) -> None:
        """Nothing to forget: the law is memoryless."""

    def retune(self, params: law.LawParams) -> None:
        self.params = params

    def step(
        self, own: OwnMotion, target: TargetState, dt_s: float, target_cov: Covariance = None
    ) -> ControlOutput:
        check_finite(own, target, dt_s)
        out = law.compute(own.pose, limits.stationary_target(target, self.limit_params), self.params)
        return ControlOutput(
            vx=out.vx,
            vy=out.vy,
            yaw_rate=out.yaw_rate,
            distance_m=out.distance,
            bearing_body_rad=out.e2,
            diagnostics={"e1": out.e1, "e3": out.e3, "gamma": out.gamma, "f1": out.f1, "f2": out.f2},
        )
