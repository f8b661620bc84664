"""The tracking law of Xin & Fang 2011, eqs. (1)-(16), as restated in docs/law.md.

Frames: the paper's x, y are north, east of the local NED frame; headings are NED yaw
(0 = north, positive towards east); the output (vx, vy, yaw_rate) is body FRD, exactly the
fields of SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED. Pure: no I/O, no clock.

Scalars use ``math`` rather than numpy: one call is a few dozen flops, and numpy's per-call
overhead would be larger than the arithmetic (see bench/bench_core.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from companion.config_keys import angle, number
from companion.values import OwnState, TargetState

__all__ = [
    "LawOutput",
    "LawParams",
    "compute",
    "f1",
    "f2",
    "g_turn",
    "gamma_load",
    "wrap_pi",
]


@dataclass(frozen=True, slots=True)
class LawParams:
    """Gains and bounds of eqs. (12)-(15).

    The paper gives R, R_max and theta_max but no gains. The defaults (k1=1, k2=2,
    a1=a2=2, b1=b2=1) are docs/law.md's and keep the paper's claims on the lagged,
    acceleration-limited plant of sim_bridge (tests/test_paper_claims.py). Each field is a key
    of the config's [law] (companion.config_keys): its range there is what a user may set; the
    law itself needs only finite and > 0.
    """

    R: float = number(
        10.0, "m", 0.5, 1000.0, "desired horizontal distance to the target; a GCS sets it in flight: `TRK_R`"
    )
    R_max: float = number(
        5.0, "m", 1e-3, 1000.0,
        "bound of f1: in a turn the distance may grow to R + R_max; a GCS sets it in flight: `TRK_R_MAX`",
    )  # fmt: skip
    theta_max: float = angle(
        math.pi / 12, "deg", 1e-3, math.pi / 2, "bound of f2: allowed nose lag in a turn", "theta_max_rad"
    )
    k1: float = number(1.0, "1/s", 1e-3, 100.0, "distance gain")
    k2: float = number(2.0, "1/s", 1e-3, 100.0, "pointing gain")
    a1: float = number(2.0, "s^2/m", 1e-3, 1000.0, "slope of f1 in gamma")
    b1: float = number(1.0, "", 1e-3, 100.0, "offset of f1 (its dead zone is about b1/a1 wide in gamma)")
    a2: float = number(2.0, "s^2/m", 1e-3, 1000.0, "slope of f2 in gamma")
    b2: float = number(1.0, "", 1e-3, 100.0, "offset of f2 (its dead zone is about b2/a2 wide in gamma)")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"LawParams.{f.name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class LawOutput:
    """Body FRD velocity (m/s) and yaw rate (rad/s), unsaturated, with the law's internals."""

    vx: float
    vy: float
    yaw_rate: float
    e1: float  # R - d, m (5)
    e2: float  # theta_d - psi, rad (5)
    e3: float  # psi_t - theta_d, rad
    gamma: float  # (16), m/s^2
    f1: float  # (14), m
    f2: float  # (15), rad
    g: float  # (13), rad/s
    distance: float  # d, m (1)
    v_d: float  # (12), m/s
    omega_d: float  # (12), rad/s


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def gamma_load(v_t: float, e3: float, d: float) -> float:
    """Eq. (16): gamma = v_t^2 sin(e3) cos(e3) / d, the target's swing across the line of sight."""
    return v_t * v_t * math.sin(e3) * math.cos(e3) / d


def f1(gamma: float, R_max: float, a1: float, b1: float) -> float:
    """Eq. (14), scaled so that 0 <= f1 <= R_max: even, flat near gamma = 0."""
    tb = math.tanh(b1)
    value = R_max * (2.0 * tb - math.tanh(a1 * gamma + b1) + math.tanh(a1 * gamma - b1)) / (2.0 * tb)
    # Near gamma = 0 the bracket is a difference of nearly equal numbers: clamp the rounding.
    return min(max(value, 0.0), R_max)


def f2(gamma: float, theta_max: float, a2: float, b2: float) -> float:
    """Eq. (15), scaled so that |f2| < theta_max: odd, flat near gamma = 0."""
    return 0.5 * theta_max * (math.tanh(a2 * gamma + b2) + math.tanh(a2 * gamma - b2))


def g_turn(v_t: float, omega_t: float, d: float) -> float:
    """Eq. (13) in closed form: g = omega_t * max(0, 1 - |R_t| / d), R_t = v_t / omega_t.

    Written as omega_t * max(0, 1 - |v_t| / (|omega_t| d)) so that omega_t -> 0 gives g -> 0
    without ever forming R_t.
    """
    if omega_t == 0.0:
        return 0.0
    return omega_t * max(0.0, 1.0 - abs(v_t) / (abs(omega_t) * d))


def compute(own: OwnState, target: TargetState, p: LawParams) -> LawOutput:
    """Eqs. (1), (2), (5), (10), (12)-(16): body velocity and yaw rate that track the target.

    Raises ValueError on a non-finite input or d <= 0 (the law is singular at the target).
    """
    values = (
        own.north,
        own.east,
        own.yaw,
        target.north,
        target.east,
        target.heading,
        target.speed,
        target.yaw_rate,
    )
    if not all(map(math.isfinite, values)):
        raise ValueError(f"non-finite law input: own={own}, target={target}")
    dn = target.north - own.north
    de = target.east - own.east
    d = math.hypot(dn, de)  # (1)
    if d <= 0.0:
        raise ValueError("law undefined at d = 0: vehicle on top of the target")
    theta_d = math.atan2(de, dn)  # (2)
    e1 = p.R - d  # (5)
    e2 = wrap_pi(theta_d - own.yaw)  # (5)
    e3 = wrap_pi(target.heading - theta_d)
    v_t = target.speed

    gamma = gamma_load(v_t, e3, d)  # (16)
    f1_val = f1(gamma, p.R_max, p.a1, p.b1)  # (14)
    f2_val = f2(gamma, p.theta_max, p.a2, p.b2)  # (15)
    g = g_turn(v_t, target.yaw_rate, d)  # (13)

    v_d = -p.k1 * e1 - p.k1 * f1_val  # (12)
    omega_d = v_t * math.sin(e3) / d + g  # (12)
    yaw_rate = omega_d + p.k2 * e2 + p.k2 * f2_val  # (12)

    # (10): [vx; vy] = A^-1 ([v_d; omega_d] + B v_t), with u1 = v_d + v_t cos e3, u2 = g.
    u1 = v_d + v_t * math.cos(e3)
    c2, s2 = math.cos(e2), math.sin(e2)
    vx = c2 * u1 + d * s2 * g
    vy = s2 * u1 - d * c2 * g
    return LawOutput(
        vx=vx,
        vy=vy,
        yaw_rate=yaw_rate,
        e1=e1,
        e2=e2,
        e3=e3,
        gamma=gamma,
        f1=f1_val,
        f2=f2_val,
        g=g,
        distance=d,
        v_d=v_d,
        omega_d=omega_d,
    )
