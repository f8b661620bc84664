"""paper-plus: the paper's law with relief for the acceleration the airframe can deliver. Pure.

The law (eqs. 12-16) keeps d >= R and lets d grow by up to R_max in a turn. A car turning
at omega_t with speed v_t drives a circle of radius R_t = v_t / |omega_t|. When R_t >= R the
vehicle can trail the car on (nearly) its own circle. When the car turns tighter than R, it
cannot: holding R behind the car means circling the turn centre at rho = sqrt(R_t^2 + R^2),
at a centripetal acceleration omega_t^2 * rho. When that exceeds what the airframe delivers
(a margin times LimitParams.max_accel_m_s2), the vehicle falls outside the turn and behind,
and the law's f1 pushes it further out until the camera loses the car. paper-plus lowers the
distance demand instead, to the largest R_eff whose circle is flyable,
omega_t^2 sqrt(R_t^2 + R_eff^2) = margin * a_max, but not below R_t (from there the car's own
circle is the cheapest one to fly) nor R_min; R_max shrinks in proportion (R_max * R_eff / R).
R_eff moves at a bounded rate so that a noisy turn-rate estimate does not jerk the demand.

On a straight road, and in any turn wider than R, R_eff = R and the law is exactly the
paper's; the law module itself is untouched (companion.control.law.compute runs with R_eff for R).
The rule was chosen on the suite (docs/evaluation.md): relieving wide turns too (R_t > R)
lost the target in the figure-eight, where trailing on the car's path was flyable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion.control import law, limits
from companion.control.controller import ControlOutput, Covariance, WithoutCourse, check_finite
from companion.values import OwnMotion, TargetState


@dataclass(frozen=True, slots=True)
class PaperPlusParams:
    accel_margin: float = 0.7  # fraction of the airframe acceleration the orbit may use, -
    R_min_fraction: float = 0.4  # R_eff >= R_min_fraction * R, -
    R_rate_m_s: float = 3.0  # bound of |dR_eff/dt|, m/s

    def __post_init__(self) -> None:
        for name in ("accel_margin", "R_min_fraction", "R_rate_m_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"PaperPlusParams.{name} must be finite and > 0, got {value!r}")


def relieved_distance(v_t: float, omega_t: float, R: float, R_min: float, a_avail: float) -> float:
    """The distance demand R_eff, m: R unless the car turns tighter than R (R_t < R) and the
    circle R behind it needs more than a_avail; then the largest R_eff in [max(R_t, R_min), R]
    with omega_t^2 sqrt(R_t^2 + R_eff^2) <= a_avail."""
    if omega_t == 0.0:
        return R
    r_t = abs(v_t) / abs(omega_t)
    if r_t >= R:
        return R
    rho_max = a_avail / (omega_t * omega_t)  # the widest flyable circle around the turn centre
    floor = min(max(r_t, R_min), R)
    if rho_max <= r_t:
        return floor
    return min(max(math.sqrt(rho_max * rho_max - r_t * r_t), floor), R)


class PaperPlus:
    """The paper's law flown with R_eff (relieved_distance) instead of R."""

    name = "paper-plus"
    without_course: WithoutCourse = "stopped"  # e3 = psi_t - theta_d: a wrong course steers it

    def __init__(
        self,
        params: law.LawParams,
        limit_params: limits.LimitParams | None = None,
        plus: PaperPlusParams | None = None,
    ) -> None:
        self.params = params
        self.limit_params = limit_params or limits.LimitParams()
        self.plus = plus or PaperPlusParams()
        self.reset()

    def reset(self) -> None:
        self._R_eff = self.params.R

    def retune(self, params: law.LawParams) -> None:
        """A new R: R_eff follows it at R_rate_m_s, as it follows the relief."""
        self.params = params

    def step(
        self, own: OwnMotion, target: TargetState, dt_s: float, target_cov: Covariance = None
    ) -> ControlOutput:
        check_finite(own, target, dt_s)
        p, lp = self.params, self.limit_params
        tgt = limits.stationary_target(target, lp)
        wanted = relieved_distance(
            tgt.speed,
            tgt.yaw_rate,
            p.R,
            self.plus.R_min_fraction * p.R,
            self.plus.accel_margin * lp.max_accel_m_s2,
        )
        step = self.plus.R_rate_m_s * dt_s
        self._R_eff = min(max(wanted, self._R_eff - step), self._R_eff + step)
        scale = self._R_eff / p.R
        out = law.compute(own.pose, tgt, replace(p, R=self._R_eff, R_max=p.R_max * scale))
        return ControlOutput(
            vx=out.vx,
            vy=out.vy,
            yaw_rate=out.yaw_rate,
            distance_m=out.distance,
            bearing_body_rad=out.e2,
            diagnostics={"R_eff": self._R_eff, "e1": out.e1, "e3": out.e3, "gamma": out.gamma},
        )
