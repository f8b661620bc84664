"""The car over the next seconds, as the predictive law plans against it: eq. (4) rolled forward. Pure.

The estimator's state (north, east, course psi_t, speed v_t, turn rate omega_t) is held
constant (a constant turn-rate and velocity car, the model the estimator's turning modes
use) and integrated in closed form. Its uncertainty is carried as one number per time,
sigma(t), an isotropic bound on the position spread the covariance implies, to first order:

    sigma^2(t) = (var_n + var_e) / 2 + var_v t^2 + v_t^2 var_psi t^2 + v_t^2 var_omega t^4 / 4

(speed error along the track, course and turn-rate errors across it; cross-covariances
dropped, so this is the sum of the parts, not their correlated total).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from companion.values import TargetState

__all__ = ["CarPrediction", "predict_car"]

# Below this |omega_t * t| the turn is integrated as a straight line (the closed form divides by omega_t).
_STRAIGHT_RAD = 1e-6


@dataclass(frozen=True, slots=True)
class CarPrediction:
    """The car at the times asked: NED position (m), NED velocity (m/s), position sigma (m)."""

    north_m: np.ndarray
    east_m: np.ndarray
    vn_m_s: np.ndarray
    ve_m_s: np.ndarray
    sigma_m: np.ndarray


@functools.lru_cache(maxsize=8)
def _fine_grid(t_max_s: float, nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """The times a fading turn is integrated at (8 per node) and their steps, read-only: the
    law asks for the same horizon every step."""
    fine = np.linspace(0.0, t_max_s, 8 * nodes + 1)
    step = np.diff(fine)
    fine.setflags(write=False)
    step.setflags(write=False)
    return fine, step


def predict_car(
    target: TargetState, cov: np.ndarray | None, t_s: np.ndarray, turn_decay_s: float = math.inf
) -> CarPrediction:
    """Eq. (4) from target at times t_s (s from now, array); cov the 5x5 over (north, east,
    heading, speed, yaw_rate) or None (sigma 0); the turn rate fades as exp(-t / turn_decay_s)."""
    t = np.asarray(t_s, dtype=float)
    v, psi, omega = target.speed, target.heading, target.yaw_rate
    if math.isfinite(turn_decay_s):
        fine, step = _fine_grid(float(t.max(initial=0.0)), len(t))
        course_fine = psi + omega * turn_decay_s * (1.0 - np.exp(-fine / turn_decay_s))
        cn, ce = np.cos(course_fine), np.sin(course_fine)
        north_fine = np.concatenate(([0.0], np.cumsum(0.5 * (cn[1:] + cn[:-1]) * step))) * v
        east_fine = np.concatenate(([0.0], np.cumsum(0.5 * (ce[1:] + ce[:-1]) * step))) * v
        north = target.north + np.interp(t, fine, north_fine)
        east = target.east + np.interp(t, fine, east_fine)
        course = psi + omega * turn_decay_s * (1.0 - np.exp(-t / turn_decay_s))
    else:
        course = psi + omega * t
        if abs(omega) * float(t.max(initial=0.0)) < _STRAIGHT_RAD:
            north = target.north + v * t * np.cos(psi)
            east = target.east + v * t * np.sin(psi)
        else:
            radius = v / omega
            north = target.north + radius * (np.sin(course) - np.sin(psi))
            east = target.east + radius * (np.cos(psi) - np.cos(course))
    if cov is None:
        sigma = np.zeros_like(t)
    else:
        c = np.asarray(cov, dtype=float)
        var = (
            0.5 * (c[0, 0] + c[1, 1]) + c[3, 3] * t**2 + v * v * c[2, 2] * t**2 + v * v * c[4, 4] * t**4 / 4.0
        )
        sigma = np.sqrt(np.maximum(var, 0.0))
    return CarPrediction(north, east, v * np.cos(course), v * np.sin(course), sigma)
