"""Target sources of the evaluation: the app's estimator, or a substitute behind its interface.

The tracker calls ``update(Measurement) -> result``, ``estimate(t_s) -> Estimate | None``,
``reset()`` and reads ``counters``; every source here offers exactly that, so the tracker's
mode, loss and control rules stay the app's whatever the source:

- ``estimator``: companion.estimation's TargetEstimator as the app builds it (tracker.make_estimator);
- ``estimator-ungated``: the same, with every estimate's course flagged valid, so the laws that
  read the course get it while the filter is still unsure (a diagnostic of the tracker's gate);
- ``oracle``: at each detection the target's true course, speed and turn rate with the
  detection's own (noisy) position, predicted by the estimator's constant-turn (CTRV) motion;
  lost by the estimator's loss rule. It separates the law from the filter.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from companion.config import Config
from companion.control.law import wrap_pi
from companion.estimation.estimator import (
    RESULTS,
    Estimate,
    EstimatorParams,
    TargetEstimator,
    TargetSource,
    position_sigma_m,
    track_lost,
    track_quality,
)
from companion.estimation.motion_models import ctrv_transition
from companion.tracker import make_estimator
from companion.values import Measurement, TargetState
from sim_bridge.models.target import TargetTruth

SOURCES = ("estimator", "estimator-ungated", "oracle")
TruthAt = Callable[[float], TargetTruth]  # the target's true state at a plant time, s


class UngatedEstimator(TargetEstimator):
    """The app's estimator, its estimates' course and velocity always flagged valid."""

    def estimate(self, t_s: float) -> Estimate | None:
        e = super().estimate(t_s)
        return None if e is None else replace(e, heading_valid=True, velocity_valid=True)


class OracleEstimator:
    """Truth's course, speed and turn rate at each detection; see the module docstring."""

    def __init__(self, params: EstimatorParams, truth_at: TruthAt) -> None:
        self.params = params
        self.truth_at = truth_at
        self.counters: dict[str, int] = dict.fromkeys((*RESULTS, "resets"), 0)
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None  # t_s, polar state, position cov

    @property
    def track_time_s(self) -> float | None:
        return self._last[0] if self._last is not None else None

    def reset(self) -> None:
        self._last = None

    def update(self, m: Measurement) -> str:
        if self._last is not None and m.t_s <= self._last[0]:
            result = "out_of_order"
        else:
            truth = self.truth_at(m.t_s)
            x = np.array([m.north, m.east, truth.heading, truth.speed, truth.yaw_rate])
            result = "initialised" if self._last is None else "accepted"
            self._last = m.t_s, x, np.asarray(m.cov_pos, dtype=float)
        self.counters[result] += 1
        return result

    def estimate(self, t_s: float) -> Estimate | None:
        if self._last is None or not math.isfinite(t_s):
            return None
        t0, x, cov_pos = self._last
        t_s = max(float(t_s), t0)
        n, e, psi, v, w = (float(s) for s in ctrv_transition(x, t_s - t0))
        cov = np.zeros((5, 5))
        cov[:2, :2] = cov_pos
        sigma = position_sigma_m(cov)
        lost = track_lost(self.params, t_s - t0, sigma)
        return Estimate(
            t_s=t_s,
            target=TargetState(n, e, wrap_pi(psi), v, w),
            cov=cov,
            quality=track_quality(self.params, t_s - t0, sigma),
            is_lost=lost,
            heading_valid=not lost,
            last_update_s=t0,
            velocity_valid=not lost,
        )


def make_source(name: str, cfg: Config, truth_at: TruthAt) -> TargetSource:
    """The target source ``name`` (one of SOURCES), with the app's estimator settings for cfg."""
    app_estimator = make_estimator(cfg)
    if name == "estimator":
        return app_estimator
    if name == "estimator-ungated":
        return UngatedEstimator(app_estimator.params, app_estimator.confirmation)
    if name == "oracle":
        return OracleEstimator(app_estimator.params, truth_at)
    raise ValueError(f"source: {name!r} is not one of {', '.join(SOURCES)}")
