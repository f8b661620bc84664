"""The predictive law's quadratic program: one sparse QP per step, solved by OSQP. Pure.

Decision variables, per node k of the plan (N nodes of dt = horizon_s / N):
inputs u_k (NED velocity setpoint, m/s) and r_k (yaw-rate setpoint, rad/s) for k = 0..N-1;
states x_k = (p, v, w) north, (p, v, w) east, psi, omega for k = 1..N (the inner-loop model,
companion.control.inner_loop; positions relative to the vehicle now, yaw relative to its yaw
now); the distance d_k and the pointing error e2_k (eqs. 1, 5); and seven slacks per node
(the band's Huber pair, the minimum distance, e2's Huber pair, the caps, the view).

The geometry is linearised about a reference (the last plan, shifted by one step):
d_k = d_ref + n_k . (p_k - p_ref) with n_k = d(d)/d(p), and e2_k = e2_ref + j_k . (p_k - p_ref)
- (psi_k - psi_ref) with j_k = d(theta_d)/d(p). Cost, each node weighted by dt (so the
weights are per second of plan, whatever N):

    distance_weight (d_k - R - band_target_m)^2          inside the band
    band_weight huber(d_k outside [R, R + R_max], band_huber_m)
    pointing_weight e2_k^2 + pointing_bound_weight huber(|e2_k| - theta_max, 0.1 rad)
    min_distance_weight (d_min,k - d_k)+                 exact L1: the hard minimum distance
    caps_weight (accel or jerk over the autopilot's caps)+
    view_weight (tilt toward the car outside a fixed camera's range)+
    accel_weight |u_k - u_k-1|^2 / dt^2 + yaw_accel_weight (r_k - r_k-1)^2 / dt^2
    terminal_velocity_weight |v_N - v_car,N|^2            (not per second)

huber(s, h) = s^2 for s <= h, h^2 + 2 h (s - h) beyond: slack pairs (s_q in [0, h], s_l >= 0).
Constraints: the model; |u_k| <= max_speed, |u_k - u_k-1| <= max_accel dt, |r_k| <=
max_yaw_rate, |r_k - r_k-1| <= max_yaw_accel dt (k = 0 against the last command and the real
control period), as inscribed octagons (POLYGON_SIDES); the speed octagon of node k turns
each step so that a vertex (the full speed) lies along the reference setpoint.

The matrices are assembled once from blocks, one per term (``sp.kron`` over the nodes, as in
OSQP's MPC example), with named column and row slices (``_Layout``); their sparsity is fixed
for the solver's life (a row that does not apply on a step gets infinite bounds). P is
constant; per step only q, the bounds and the entries of n_k, j_k, the speed octagons and the
view rows change: those are written into A.data in place (positions mapped once) and passed
with ``update(q=, l=, u=, Ax=)``, so OSQP refactors once per step and warm-starts from the last
solution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from companion.config_keys import integer, number
from companion.control import law, limits
from companion.control.car_prediction import CarPrediction
from companion.control.inner_loop import PSC_JERK_XY_DEFAULT_M_S3, InnerLoop
from companion.values import GRAVITY_M_S2

__all__ = [
    "POLYGON_SIDES",
    "SOLVER_LATE",
    "CameraView",
    "Plan",
    "PredictiveParams",
    "Reference",
    "TrackingQp",
]

POLYGON_SIDES = 8  # vector limits as inscribed octagons: at least cos(22.5 deg) = 92.4 % of a limit
E2_HUBER_RAD = 0.1
STATES = 8  # per node: (p, v, w) north, (p, v, w) east, psi, omega
INPUTS = 3  # per node: u north, u east, r
SLACKS = 7  # per node: band (quadratic, linear), minimum distance, e2 (quadratic, linear), caps, view
STATES_PER_AXIS = 3  # (p, v, w)
PN, VN, WN, PE, VE, WE, PSI, OMEGA = range(STATES)  # a state's entries
UN, UE, UR = range(INPUTS)  # an input's entries
S_BAND_Q, S_BAND_L, S_MIN_DISTANCE, S_E2_Q, S_E2_L, S_CAPS, S_VIEW = range(SLACKS)  # a node's slacks
_ACCEPTED = {
    osqp.SolverStatus.OSQP_SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED,  # the budget: the warm-started iterate is the plan
}
VIEW_MARGIN_RAD = math.radians(6.0)  # keep the car this far inside the frame's top and bottom edges
# Beyond the band by this long at full speed, the view no longer caps the acceleration toward the car.
VIEW_UNCAPPED_S = 0.5
_RHO = 0.1
_PROX = 0.01
OSQP_NO_TIME_LIMIT_S = 1e10  # OSQP's own default: no guard (it rejects 0)
SOLVER_LATE = "solver late"  # the fall-back reason of a solve the wall-clock guard stopped
_MIN_LOS_M = 0.1  # below this the line of sight has no direction to linearise along

_WEIGHT = (1e-6, 1e6)  # the cost weights' range, per second of plan


@dataclass(frozen=True, slots=True)
class PredictiveParams:
    """The predictive law's horizon, cost weights and solver budget: the [predictive] keys."""

    horizon_s: float = number(2.0, "s", 0.5, 5.0, "how far ahead the plan looks")
    nodes: int = integer(10, 4, 40, "plan steps over the horizon")
    turn_decay_s: float = number(
        1.5, "s", 0.1, 1000.0,
        "the car's estimated turn rate is predicted to fade with this time constant (1000: held)",
    )  # fmt: skip
    band_target_m: float = number(
        0.35, "m", 0.0, 1000.0,
        "the plan aims at d = R + band_target_m inside the band [R, R + R_max] (capped at R_max)",
    )  # fmt: skip
    distance_weight: float = number(3.0, "1/(m^2 s)", *_WEIGHT, "cost of (d - R - band_target_m)^2")
    band_weight: float = number(
        20.0, "1/(m^2 s)", *_WEIGHT,
        "cost of leaving the band: quadratic for `band_huber_m`, then linear",
    )  # fmt: skip
    band_huber_m: float = number(1.0, "m", 0.01, 100.0, "where the band cost turns from quadratic to linear")
    pointing_weight: float = number(10.0, "1/(rad^2 s)", *_WEIGHT, "cost of e2^2")
    pointing_bound_weight: float = number(
        200.0, "1/(rad^2 s)", *_WEIGHT,
        "cost of |e2| beyond theta_max (quadratic for 0.1 rad, then linear)",
    )  # fmt: skip
    accel_weight: float = number(
        0.05, "1/((m/s^2)^2 s)", *_WEIGHT,
        "cost of the velocity setpoint's acceleration squared",
    )  # fmt: skip
    yaw_accel_weight: float = number(
        0.01, "1/((rad/s^2)^2 s)", *_WEIGHT,
        "cost of the yaw-rate setpoint's rate of change squared",
    )  # fmt: skip
    terminal_velocity_weight: float = number(
        1.0, "1/(m/s)^2", *_WEIGHT,
        "cost of the vehicle's velocity against the car's at the horizon's end, squared (not per "
        "second)",
    )  # fmt: skip
    min_distance_weight: float = number(
        300.0, "1/(m s)", *_WEIGHT,
        "exact penalty per m below the minimum distance (`limits.min_distance_m` plus the car's "
        "predicted position sigma, at most halfway to R)",
    )  # fmt: skip
    caps_weight: float = number(
        100.0, "s/m", *_WEIGHT,
        "exact penalty per m/s^2 over the autopilot's acceleration (ArduPilot: and jerk) caps",
    )  # fmt: skip
    view_weight: float = number(
        100.0, "s/m", *_WEIGHT,
        "a fixed camera (`tracker.gimbal = \"fixed\"`): exact penalty per m/s^2 of acceleration that "
        "would pitch the camera off the car",
    )  # fmt: skip
    view_accel_room_m_s2: float = number(
        1.0, "m/s^2", 0.01, 20.0,
        "a fixed camera: the acceleration toward the car its view still leaves the plan",
    )  # fmt: skip
    view_band_floor_m: float = number(
        2.5, "m", 0.01, 100.0,
        "a fixed camera: how far below R the band may slide so that the car stays in the frame (never"
        " closer than `limits.min_distance_m` + 1 m)",
    )  # fmt: skip
    psc_jerk_xy_m_s3: float = number(
        PSC_JERK_XY_DEFAULT_M_S3, "m/s^3", 0.5, 50.0,
        "ArduPilot's `PSC_JERK_XY`: the jerk limit of GUIDED's velocity shaping (its acceleration "
        "limit is `limits.max_accel_m_s2`: set that to `WPNAV_ACCEL`/100)",
    )  # fmt: skip
    max_iter: int = integer(100, 1, 10000, "OSQP iterations per step: the budget that decides the plan")
    solver_budget_ms: float = number(
        5.0, "ms", 0.0, 1000.0,
        "a guard on the wall clock, not the budget (`max_iter` decides the plan): a solve that runs "
        "this long is stopped and the paper's law flies that step (counted as `law_solver_late` and "
        "NAMED_VALUE_FLOAT `fallbacks`, one STATUSTEXT); 0: no guard (`tracker.clock = \"vehicle\"` "
        "sets it)",
    )  # fmt: skip

    def __post_init__(self) -> None:
        for name in (
            "horizon_s",
            "turn_decay_s",
            "distance_weight",
            "band_weight",
            "band_huber_m",
            "pointing_weight",
            "pointing_bound_weight",
            "accel_weight",
            "yaw_accel_weight",
            "terminal_velocity_weight",
            "min_distance_weight",
            "caps_weight",
            "view_weight",
            "view_accel_room_m_s2",
            "view_band_floor_m",
            "psc_jerk_xy_m_s3",
        ):
            value = getattr(self, name)
            if math.isnan(value) or value <= 0.0 or (math.isinf(value) and name != "turn_decay_s"):
                raise ValueError(f"PredictiveParams.{name} must be finite and > 0, got {value!r}")
        for name in ("band_target_m", "solver_budget_ms"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"PredictiveParams.{name} must be finite and >= 0, got {value!r}")
        if self.nodes < 2 or self.max_iter < 1:
            raise ValueError(
                f"PredictiveParams: nodes >= 2 and max_iter >= 1, got {self.nodes}, {self.max_iter}"
            )


@dataclass(frozen=True, slots=True)
class CameraView:
    """A camera fixed to the airframe: tilt below the nose (rad), vertical field of view (rad),
    height above the car (m). A multicopter pitches into its acceleration, and the camera with
    it: nose down by atan(a_forward / g) when it speeds up toward the car. The plan keeps that
    pitch inside what leaves the car in the frame at the planned distance."""

    tilt_rad: float
    vfov_rad: float
    height_m: float

    def forward_accel_range(self, distance_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) acceleration toward the car (m/s^2) that keeps a car distance_m away
        inside the frame (VIEW_MARGIN_RAD inside its edges); 0 always inside the range."""
        depression = np.arctan2(self.height_m, distance_m)
        half = max(0.5 * self.vfov_rad - VIEW_MARGIN_RAD, 0.0)
        nose_down_lo = np.minimum(depression - self.tilt_rad - half, 0.0)
        nose_down_hi = np.maximum(depression - self.tilt_rad + half, 0.0)
        return GRAVITY_M_S2 * np.tan(np.maximum(nose_down_lo, -1.2)), GRAVITY_M_S2 * np.tan(
            np.minimum(nose_down_hi, 1.2)
        )


@dataclass(frozen=True, slots=True)
class Reference:
    """Where the plan is linearised: setpoints (N, 3) and states (N, 8) as in a Plan, relative to
    the vehicle now (the speed octagons turn along these setpoints)."""

    inputs: np.ndarray
    states: np.ndarray


@dataclass(frozen=True, slots=True)
class Plan:
    """A solved plan: setpoints (N, 3: u north, u east m/s, r rad/s), states (N, 8) at nodes
    1..N, distance d (N, m) and pointing error e2 (N, rad), and the OSQP iterations it took."""

    inputs: np.ndarray
    states: np.ndarray
    distance_m: np.ndarray
    e2_rad: np.ndarray
    iterations: int


_WIDTHS = {"inputs": INPUTS, "states": STATES, "distance": 1, "e2": 1, "slacks": SLACKS}  # per node


def _octagon_angles(sides: int) -> np.ndarray:
    """Face-normal angles of a regular polygon with a vertex at angle 0."""
    return math.pi / sides + 2.0 * math.pi * np.arange(sides) / sides


def _entries(width: int, *entries: int, value: float = 1.0) -> np.ndarray:
    """A vector of width with value at the entries, zero elsewhere."""
    out = np.zeros(width)
    out[list(entries)] = value
    return out


def _pick(width: int, *entries: int, value: float = 1.0) -> sp.csr_matrix:
    """A 1 x width row with value at the entries: a node's block of one term."""
    return sp.csr_matrix(_entries(width, *entries, value=value)[None, :])


def _difference(nodes: int) -> sp.dia_matrix:
    """Node k minus node k - 1 (node 0 alone: its predecessor, the last command, is data)."""
    return sp.eye(nodes) - sp.eye(nodes, k=-1)


# The solver takes the rows by kind, then node by node with the groups of a kind interleaved
# (for each node: its dynamics; its geometry; its soft bounds; its setpoint limits, face by face;
# its caps). The plan does not depend on the order, but OSQP's iterate within its iteration
# budget does (its scaling and factorisation round off differently): this order is the one the
# law's measured tables were flown with.
_ROW_KINDS = (
    ("dynamics",),
    ("distance", "e2"),
    ("band_lo", "band_hi", "min_distance", "e2_lo", "e2_hi", "slack_bounds"),
    ("yaw_rate", "yaw_step", "speed", "speed_step"),
    ("accel", "jerk"),
    ("view",),
)


def _solver_row_order(groups: dict[str, _Group]) -> np.ndarray:
    """The assembled rows (the groups one after another) in the solver's order."""
    keys = []
    for g_name, g in groups.items():
        kind = next(i for i, names in enumerate(_ROW_KINDS) if g_name in names)
        k = np.arange(len(g.lo))
        within = _ROW_KINDS[kind].index(g_name)
        keys.append(np.column_stack((np.full_like(k, kind), k // g.per_node, k % g.per_node, 0 * k + within)))
    kind, node, item, within = np.vstack(keys).T
    return np.lexsort((within, item, node, kind))  # the last key sorts first


class _Layout:
    """Where the QP's variables (columns) and its constraint groups (rows) lie: each column
    block a contiguous slice, node-major inside it; each group's rows, node-major, at their
    places in the solver's row order (``order``: the assembled rows as the solver takes them)."""

    def __init__(self, nodes: int, groups: dict[str, _Group]) -> None:
        self.nodes = nodes
        self.col = self._slices({name: w * nodes for name, w in _WIDTHS.items()})
        self.n = self.col["slacks"].stop
        self.order = _solver_row_order(groups)
        place = np.empty_like(self.order)
        place[self.order] = np.arange(len(self.order))
        assembled = self._slices({name: len(g.lo) for name, g in groups.items()})
        self.row = {name: place[s] for name, s in assembled.items()}

    @staticmethod
    def _slices(sizes: dict[str, int]) -> dict[str, slice]:
        ends = np.cumsum([0, *sizes.values()])
        return {name: slice(int(a), int(b)) for name, a, b in zip(sizes, ends[:-1], ends[1:], strict=True)}

    def u_col(self, k: int | np.ndarray, i: int) -> int | np.ndarray:
        """Column of entry i of u_k (k = 0..N-1)."""
        return self.col["inputs"].start + INPUTS * k + i

    def x_col(self, k: int | np.ndarray, i: int) -> int | np.ndarray:
        """Column of entry i of x_k (k = 1..N)."""
        return self.col["states"].start + STATES * (k - 1) + i

    def s_cols(self, i: int) -> np.ndarray:
        """Columns of slack i at every node."""
        return self.col["slacks"].start + SLACKS * np.arange(self.nodes) + i

    def first_rows(self, group: str, count: int) -> np.ndarray:
        """The rows of node 0 in a group of count rows per node."""
        return self.row[group][:count]


@dataclass(frozen=True, slots=True)
class _Group:
    """One constraint group: its blocks (by column block, the others zero), bounds, and how
    many rows each node has (node-major)."""

    blocks: dict[str, sp.spmatrix]
    lo: np.ndarray
    hi: np.ndarray
    per_node: int = 1


@dataclass(frozen=True, slots=True)
class _Linearisation:
    """The geometry at the reference, per node: d_ref (m), n = d(d)/d(p) (away from the car),
    j = d(theta_d)/d(p) (rad/m), e2_ref (rad), the constants of the linearised rows
    d_ref - n . p_ref (m) and e2_ref - j . p_ref + psi_ref (rad), and the speed octagon's face
    angles (N, POLYGON_SIDES; rad)."""

    d_ref_m: np.ndarray
    n: np.ndarray
    j: np.ndarray
    e2_ref_rad: np.ndarray
    d_offset_m: np.ndarray
    e2_offset_rad: np.ndarray
    face_rad: np.ndarray


class TrackingQp:
    """The QP for one vehicle: assembled once, its changing values written in place and solved
    once per step (``solve``)."""

    def __init__(
        self,
        loop: InnerLoop,
        law_params: law.LawParams,
        limit_params: limits.LimitParams,
        pp: PredictiveParams,
        view: CameraView | None = None,
    ) -> None:
        self.loop, self.law_params, self.limit_params, self.pp = loop, law_params, limit_params, pp
        # Half a second at full speed beyond the band: a car that slips out of it in a swerve stays
        # in the frame (uncapped from the band's edge, a 12 m/s swerve was in view 0.54 -> 0.11).
        band_out_m = law_params.R + law_params.R_max
        self._view_uncapped_from_m = band_out_m + VIEW_UNCAPPED_S * limit_params.max_speed_m_s
        self.view = view
        self.N = pp.nodes
        self.dt_s = pp.horizon_s / pp.nodes
        self.t_nodes_s = self.dt_s * np.arange(1, self.N + 1)
        self.Ad, self.Bd = loop.discrete(self.dt_s)
        self.Ady, self.Bdy = loop.yaw_discrete(self.dt_s)
        angles = _octagon_angles(POLYGON_SIDES)
        self.inradius = math.cos(math.pi / POLYGON_SIDES)
        self._face_angles = angles
        self._normals = np.column_stack((np.cos(angles), np.sin(angles)))  # fixed octagons
        self.c_acc, self.d_acc = loop.accel_row()
        self._jerk_capped = math.isfinite(loop.max_jerk_m_s3)
        self._w_u, self._w_r = pp.accel_weight / self.dt_s, pp.yaw_accel_weight / self.dt_s
        self._assemble()
        self._setup_solver()

    def retune(self, law_params: law.LawParams) -> None:
        """A new R or R_max: the band's rows in the constant bounds (_soft_rows) and the aim in
        the constant cost (_cost_vector) written again, as a fixed camera's band is per step;
        the view cap's start moves with the band's outer edge. The matrices do not change."""
        self.law_params = law_params
        row = self.lay.row
        self._lo0[row["band_lo"]] = law_params.R
        self._hi0[row["band_hi"]] = law_params.R + law_params.R_max
        self._q0 = self._cost_vector()
        band_out_m = law_params.R + law_params.R_max
        self._view_uncapped_from_m = band_out_m + VIEW_UNCAPPED_S * self.limit_params.max_speed_m_s
        self._fresh = False  # set up with the old constant cost and bounds: reset() sets up again

    # ---- the constraint groups, one block per term -------------------------------------------

    def _model_rows(self) -> dict[str, _Group]:
        """x_k+1 - Ad x_k - Bd u_k = 0; for k = 0, Ad x_0 is data (the bounds)."""
        N = self.N
        Ad = sp.block_diag((self.Ad, self.Ad, self.Ady))
        Bd = sp.block_diag((self.Bd[:, None], self.Bd[:, None], self.Bdy[:, None]))
        zero = np.zeros(STATES * N)
        blocks = {
            "states": sp.eye(STATES * N) - sp.kron(sp.eye(N, k=-1), Ad),
            "inputs": -sp.kron(sp.eye(N), Bd),
        }
        return {"dynamics": _Group(blocks, zero, zero, STATES)}

    def _geometry_rows(self) -> dict[str, _Group]:
        """d_k - n_k . p_k and e2_k - j_k . p_k + psi_k, equal to the linearisation's constants.
        n_k and j_k change per step: 1.0 holds their place in the pattern."""
        eye, zero = sp.eye(self.N), np.zeros(self.N)
        distance = {"distance": eye, "states": sp.kron(eye, _pick(STATES, PN, PE))}
        e2 = {"e2": eye, "states": sp.kron(eye, _pick(STATES, PN, PE, PSI))}
        return {"distance": _Group(distance, zero, zero), "e2": _Group(e2, zero, zero)}

    def _soft_rows(self) -> dict[str, _Group]:
        """The band, the minimum distance and the e2 bound, softened by the node's slacks; the
        slacks' own bounds (the Huber pairs' quadratic parts end at their widths)."""
        N, p, inf = self.N, self.law_params, math.inf
        eye, one = sp.eye(N), np.ones(N)

        def soft(column: str, slacks: tuple[int, ...], sign: float, lo: float, hi: float) -> _Group:
            blocks = {column: eye, "slacks": sp.kron(eye, _pick(SLACKS, *slacks, value=sign))}
            return _Group(blocks, lo * one, hi * one)

        tops = (self.pp.band_huber_m, inf, inf, E2_HUBER_RAD, inf, inf, inf)  # in slack order
        return {
            "band_lo": soft("distance", (S_BAND_Q, S_BAND_L), 1.0, p.R, inf),
            "band_hi": soft("distance", (S_BAND_Q, S_BAND_L), -1.0, -inf, p.R + p.R_max),
            "min_distance": soft("distance", (S_MIN_DISTANCE,), 1.0, self.limit_params.min_distance_m, inf),
            "e2_lo": soft("e2", (S_E2_Q, S_E2_L), 1.0, -p.theta_max, inf),
            "e2_hi": soft("e2", (S_E2_Q, S_E2_L), -1.0, -inf, p.theta_max),
            "slack_bounds": _Group(
                {"slacks": sp.eye(SLACKS * N)}, np.zeros(SLACKS * N), np.tile(tops, N), SLACKS
            ),
        }

    def _setpoint_rows(self) -> dict[str, _Group]:
        """Speed, yaw rate and their rates over the plan's dt (node 0 against the last command
        over the real control period: its bounds per step). The speed octagon of each node turns
        per step: 1.0 holds its place in the pattern."""
        N, lp, dt, inf = self.N, self.limit_params, self.dt_s, math.inf
        eye, D, sides = sp.eye(N), _difference(N), POLYGON_SIDES
        one, faces = np.ones(N), np.ones(sides * N)
        yaw = _pick(INPUTS, UR)
        octagon = sp.csr_matrix(np.column_stack((self._normals, np.zeros(sides))))
        rate_m_s = lp.max_accel_m_s2 * dt * self.inradius
        yaw_step = lp.max_yaw_accel_rad_s2 * dt
        return {
            "yaw_rate": _Group(
                {"inputs": sp.kron(eye, yaw)}, -lp.max_yaw_rate_rad_s * one, lp.max_yaw_rate_rad_s * one
            ),
            "yaw_step": _Group({"inputs": sp.kron(D, yaw)}, -yaw_step * one, yaw_step * one),
            "speed": _Group(
                {"inputs": sp.kron(eye, sp.vstack([_pick(INPUTS, UN, UE)] * sides))},
                -inf * faces,
                lp.max_speed_m_s * self.inradius * faces,
                sides,
            ),
            "speed_step": _Group({"inputs": sp.kron(D, octagon)}, -inf * faces, rate_m_s * faces, sides),
        }

    def _accel_blocks(self) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
        """Per node, each octagon face's share of the autopilot's acceleration a_k = c . x_k +
        d u_k, on (u_k, x_k), and the caps' slack of node k + 1 beside it."""
        cn, ce = self._normals[:, 0:1], self._normals[:, 1:2]
        on_u = sp.csr_matrix(np.column_stack((self.d_acc * self._normals, np.zeros(POLYGON_SIDES))))
        on_x = sp.csr_matrix(np.hstack((cn * self.c_acc, ce * self.c_acc, np.zeros((POLYGON_SIDES, 2)))))
        slack = sp.vstack([_pick(SLACKS, S_CAPS, value=-1.0)] * POLYGON_SIDES)
        return on_u, on_x, slack

    def _cap_rows(self) -> dict[str, _Group]:
        """The autopilot's acceleration within its cap (and ArduPilot's jerk, the change of a
        over dt), soft: PX4's acceleration follows the setpoint's (its loop is well damped), and
        there the setpoint rate limit holds it when the tilt cap is above it. For k = 0, c . x_0
        is data (the bounds)."""
        N, inf, faces = self.N, math.inf, POLYGON_SIDES * self.N
        on_u, on_x, slack = self._accel_blocks()
        acc_cap = self.loop.max_accel_m_s2 * self.inradius
        blocks = {
            "inputs": sp.kron(sp.eye(N), on_u),
            "states": sp.kron(sp.eye(N, k=-1), on_x),
            "slacks": sp.kron(sp.eye(N), slack),
        }
        groups = {"accel": _Group(blocks, -inf * np.ones(faces), acc_cap * np.ones(faces), POLYGON_SIDES)}
        if self._jerk_capped:  # a_k+1 - a_k for k = 0..N-2
            jerk_cap = self.loop.max_jerk_m_s3 * self.dt_s * self.inradius
            later, now = sp.eye(N - 1, N, k=1), sp.eye(N - 1, N)
            blocks = {
                "inputs": sp.kron(later - now, on_u),
                "states": sp.kron(now - sp.eye(N - 1, N, k=-1), on_x),
                "slacks": sp.kron(now, slack),
            }
            rows = faces - POLYGON_SIDES
            groups["jerk"] = _Group(blocks, -inf * np.ones(rows), jerk_cap * np.ones(rows), POLYGON_SIDES)
        return groups

    def _view_rows(self) -> dict[str, _Group]:
        """The camera (k = 1..N-1, a pair of rows: +a then -a): what the airframe tilts into
        toward the car, los . (c x_k + d u_k + drag slope v_k), in a range, soft (the view
        slack of node k + 1). Its gains change per step: 1.0 holds their place."""
        if self.view is None:
            return {}
        N, pair = self.N, np.ones((2, 1))
        on_x = _pick(
            STATES, *(STATES_PER_AXIS * axis + i for axis in (0, 1) for i in self._view_state_entries())
        )
        blocks = {
            "states": sp.kron(sp.eye(N - 1, N), pair @ on_x),
            "inputs": sp.kron(sp.eye(N - 1, N, k=1), pair @ _pick(INPUTS, UN, UE)),
            "slacks": sp.kron(sp.eye(N - 1, N, k=1), pair @ _pick(SLACKS, S_VIEW, value=-1.0)),
        }
        free = np.full(2 * (N - 1), math.inf)
        return {"view": _Group(blocks, -free, free, 2)}

    def _view_state_entries(self) -> list[int]:
        """The (p, v, w) entries the view rows weigh: the acceleration's, and v for the drag."""
        return [i for i in range(STATES_PER_AXIS) if self.c_acc[i] != 0.0 or i == 1]

    # ---- assembly ------------------------------------------------------------------------------

    def _assemble(self) -> None:
        """A from the groups' blocks, its layout, the map of per-step coefficients into A.data,
        and the cost."""
        groups = {
            **self._model_rows(),
            **self._geometry_rows(),
            **self._soft_rows(),
            **self._setpoint_rows(),
            **self._cap_rows(),
            **self._view_rows(),
        }
        self.lay = lay = _Layout(self.N, groups)
        grid = [[g.blocks.get(column) for column in _WIDTHS] for g in groups.values()]
        A = sp.csc_matrix(sp.bmat(grid, format="csr")[lay.order])
        A.eliminate_zeros()  # kron keeps the zeros of a dense-looking block: no work for OSQP
        A.sort_indices()
        self._A_setup = A  # the placeholders: OSQP's scaling comes from the matrix it is set up with
        self.A = A.copy()  # the per-step values, written in place
        self._lo0 = np.concatenate([g.lo for g in groups.values()])[lay.order]
        self._hi0 = np.concatenate([g.hi for g in groups.values()])[lay.order]
        self._changing = self._map_changing_coefficients()
        self.P = self._cost_matrix()  # the full symmetric matrix, for P @ z_ref
        self._P_upper = sp.triu(self.P, format="csc")
        self._q0 = self._cost_vector()

    def _map_changing_coefficients(self) -> np.ndarray:
        """Positions in A.data of the per-step coefficients, in _write_coefficients' order:
        n_k, j_k (on p north, p east of node k), the speed octagons' faces (on u north, u east),
        the view rows' cells."""
        lay, N, nodes = self.lay, self.N, np.arange(1, self.N + 1)
        p_cols = np.column_stack((lay.x_col(nodes, PN), lay.x_col(nodes, PE))).ravel()
        u_faces = np.repeat(np.arange(N), POLYGON_SIDES)
        cells = [
            (np.repeat(lay.row["distance"], 2), p_cols),
            (np.repeat(lay.row["e2"], 2), p_cols),
            (
                np.repeat(lay.row["speed"], 2),
                np.column_stack((lay.u_col(u_faces, UN), lay.u_col(u_faces, UE))).ravel(),
            ),
            self._map_view_cells(),
        ]
        return np.concatenate([self._data_index(self.A, rows, cols) for rows, cols in cells])

    def _map_view_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """The view rows' (row, column) cells; keeps each cell's signed gain, its drag sign (v
        cells), its node and axis for _view_gains."""
        if self.view is None:
            self._view_gain = self._view_drag_sign = np.zeros(0)
            self._view_node = self._view_axis = np.zeros(0, dtype=int)
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        lay, c, d = self.lay, self.c_acc, self.d_acc
        # Per node k: (is a state, entry, gain, axis, is v): the state cells of _view_rows, then u.
        template = [
            (True, STATES_PER_AXIS * axis + e, c[e], axis, e == 1)
            for axis in (0, 1)
            for e in self._view_state_entries()
        ]
        template += [(False, axis, d, axis, False) for axis in (0, 1)]
        rows = lay.row["view"]
        cells = [
            (
                rows[2 * (k - 1) + pair],
                lay.x_col(k, i) if state else lay.u_col(k, i),
                sign * gain,
                sign * is_v,
                k - 1,
                axis,
            )
            for k in range(1, self.N)
            for pair, sign in enumerate((1.0, -1.0))
            for state, i, gain, axis, is_v in template
        ]
        rows, cols, self._view_gain, self._view_drag_sign, self._view_node, self._view_axis = (
            np.array(values) for values in zip(*cells, strict=True)
        )
        return rows, cols

    @staticmethod
    def _data_index(A: sp.csc_matrix, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Positions in A.data of the (row, col) cells (all structurally present)."""
        out = np.empty(len(rows), dtype=np.int64)
        for i, (row, col) in enumerate(zip(rows, cols, strict=True)):
            start = A.indptr[col]
            out[i] = start + int(np.searchsorted(A.indices[start : A.indptr[col + 1]], row))
        return out

    def _cost_matrix(self) -> sp.csc_matrix:
        """P of 1/2 z'Pz, one block per variable (each node weighted by dt): the setpoints'
        changes |u_k - u_k-1|^2 (u_-1, the last command, in q), the terminal velocity, d, e2 and
        the Huber pairs' quadratic slacks; a small proximal term keeps it positive definite."""
        N, pp, dt = self.N, self.pp, self.dt_s
        D = _difference(N)
        inputs = 2.0 * sp.kron(D.T @ D, sp.diags([self._w_u, self._w_u, self._w_r]))
        terminal = sp.kron(sp.diags(_entries(N, N - 1)), sp.diags(_entries(STATES, VN, VE)))
        huber = (
            _entries(SLACKS, S_BAND_Q) * pp.band_weight + _entries(SLACKS, S_E2_Q) * pp.pointing_bound_weight
        )
        slacks = sp.kron(sp.eye(N), sp.diags(2.0 * dt * huber))
        P = sp.block_diag(
            (
                inputs,
                2.0 * pp.terminal_velocity_weight * terminal,
                2.0 * dt * pp.distance_weight * sp.eye(N),
                2.0 * dt * pp.pointing_weight * sp.eye(N),
                slacks,
            )
        )
        P = sp.csc_matrix(P + _PROX * sp.eye(self.lay.n))
        P.eliminate_zeros()  # as in A
        return P

    def _cost_vector(self) -> np.ndarray:
        """q's constant part: the aim inside the band and the slacks' linear parts."""
        pp, dt, lay, p = self.pp, self.dt_s, self.lay, self.law_params
        q = np.zeros(lay.n)
        q[lay.col["distance"]] = -2.0 * dt * pp.distance_weight * (p.R + min(pp.band_target_m, p.R_max))
        q[lay.s_cols(S_BAND_L)] = 2.0 * dt * pp.band_weight * pp.band_huber_m
        q[lay.s_cols(S_MIN_DISTANCE)] = dt * pp.min_distance_weight
        q[lay.s_cols(S_E2_L)] = 2.0 * dt * pp.pointing_bound_weight * E2_HUBER_RAD
        q[lay.s_cols(S_CAPS)] = dt * pp.caps_weight
        q[lay.s_cols(S_VIEW)] = dt * pp.view_weight
        return q

    def _setup_solver(self) -> None:
        """A fresh OSQP instance (rho and warm start as built: reset() must forget them too)."""
        pp = self.pp
        self._solver = osqp.OSQP()
        self._solver.setup(
            self._P_upper,
            self._q0,
            self._A_setup.copy(),  # update(Ax=) writes into the matrix set up with
            self._lo0,
            self._hi0,
            verbose=False,
            max_iter=pp.max_iter,
            time_limit=pp.solver_budget_ms / 1000.0 if pp.solver_budget_ms > 0.0 else OSQP_NO_TIME_LIMIT_S,
            eps_abs=1e-3,
            eps_rel=1e-3,
            polishing=False,
            warm_starting=True,
            adaptive_rho=True,
            adaptive_rho_interval=25,  # fixed: OSQP's time-based default would not be deterministic
            rho=_RHO,
            check_termination=25,
        )
        self._fresh = True  # as set up: nothing solved, nothing retuned since

    def reset(self) -> None:
        """Forget the solver's state: its warm start and adapted rho (engage, after a fall-back).
        A solver still as set up is kept: a new one would be the same (falling back step after
        step, the setup was a third of the law's time)."""
        if not self._fresh:
            self._setup_solver()

    def _view_band(self, car: CarPrediction, los: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The band [R, R + R_max] per node, narrowed to where the fixed camera sees the car while
        the vehicle keeps the car's speed: the airframe then tilts into the drag at that speed
        toward the car plus view_accel_room_m_s2, and the car must stay below the frame's top
        edge (VIEW_MARGIN_RAD inside). Where that is closer than R, the band slides down, no
        closer than view_band_floor_m below R (and the minimum distance). Also gives that tilt
        (as an acceleration toward the car, m/s^2) per node."""
        assert self.view is not None
        p, pp, lp = self.law_params, self.pp, self.limit_params
        speed = np.hypot(car.vn_m_s, car.ve_m_s)
        along = np.maximum(car.vn_m_s * los[:, 0] + car.ve_m_s * los[:, 1], 0.0)
        tilt_m_s2 = self.loop.drag_slope_1_s(speed) * along + pp.view_accel_room_m_s2
        top = self.view.tilt_rad + np.arctan(tilt_m_s2 / GRAVITY_M_S2) - 0.5 * self.view.vfov_rad
        top = np.maximum(top + VIEW_MARGIN_RAD, math.radians(5.0))
        d_view = self.view.height_m / np.tan(top)
        floor = max(p.R - pp.view_band_floor_m, lp.min_distance_m + 1.0)
        band_hi = np.clip(d_view, floor + 1.0, p.R + p.R_max)
        band_lo = np.clip(band_hi - 1.0, floor, p.R)
        return band_lo, band_hi, tilt_m_s2

    # ---- one step ------------------------------------------------------------------------------

    def solve(
        self,
        x0: np.ndarray,
        car: CarPrediction,
        ref: Reference,
        u_last: np.ndarray,
        r_last: float,
        dt_s: float,
        yaw_now_rad: float,
    ) -> Plan | str:
        """The plan from x0, or why there is none (a fall-back reason). Positions (the car's
        too) are relative to the vehicle now and yaws to its yaw now, yaw_now_rad (NED).

        Solved for the change from the reference z_ref (its setpoints, states, d and e2, no
        slack): small numbers, so that OSQP's relative tolerance is tight where it matters
        (the first setpoint's limits), and x = 0 is the natural warm start.
        """
        lin = self._linearise(car, ref, yaw_now_rad)
        u_last, r_last = self._last_command_inside(lin.face_rad[0], u_last, r_last)
        Ax = self._write_coefficients(lin, ref)
        lo, hi = self._bounds(x0, car, lin, u_last, r_last, dt_s)
        q = self._step_cost_vector(car, u_last, r_last)
        if self.view is not None:
            self._apply_view(car, lin, lo, hi, q)
        z_ref = self._reference_point(ref, lin)
        Az = self.A @ z_ref
        self._fresh = False
        self._solver.update(q=q + self.P @ z_ref, l=lo - Az, u=hi - Az, Ax=Ax, Ax_idx=self._changing)
        self._solver.warm_start(x=np.zeros(self.lay.n))
        return self._plan(self._solver.solve(raise_error=False), z_ref)

    def _linearise(self, car: CarPrediction, ref: Reference, yaw_now_rad: float) -> _Linearisation:
        """The distance and pointing error at the reference and their gradients (eqs. 1, 5)."""
        pn_ref, pe_ref, psi_ref = ref.states[:, PN], ref.states[:, PE], ref.states[:, PSI]
        dn, de = car.north_m - pn_ref, car.east_m - pe_ref
        d_ref = np.maximum(np.hypot(dn, de), _MIN_LOS_M)
        nn, ne = -dn / d_ref, -de / d_ref
        jn, je = de / d_ref**2, -dn / d_ref**2
        e2_ref = np.remainder(np.arctan2(de, dn) - yaw_now_rad - psi_ref + math.pi, 2.0 * math.pi) - math.pi
        return _Linearisation(
            d_ref_m=d_ref,
            n=np.column_stack((nn, ne)),
            j=np.column_stack((jn, je)),
            e2_ref_rad=e2_ref,
            d_offset_m=d_ref - nn * pn_ref - ne * pe_ref,
            e2_offset_rad=e2_ref - jn * pn_ref - je * pe_ref + psi_ref,
            face_rad=np.arctan2(ref.inputs[:, UE], ref.inputs[:, UN])[:, None] + self._face_angles[None, :],
        )

    def _last_command_inside(
        self, face0_rad: np.ndarray, u_last: np.ndarray, r_last: float
    ) -> tuple[np.ndarray, float]:
        """The last command (m/s, rad/s) pulled inside node 0's speed octagon and yaw-rate limit,
        so that the first rate limits are feasible."""
        lp = self.limit_params
        reach = float(np.max(np.cos(face0_rad) * u_last[0] + np.sin(face0_rad) * u_last[1]))
        reach /= lp.max_speed_m_s * self.inradius
        if reach > 1.0:
            u_last = u_last / reach
        return u_last, min(max(r_last, -lp.max_yaw_rate_rad_s), lp.max_yaw_rate_rad_s)

    def _write_coefficients(self, lin: _Linearisation, ref: Reference) -> np.ndarray:
        """The per-step coefficients, in the order of _map_changing_coefficients, into A.data."""
        los = -lin.n  # unit, toward the car
        face = lin.face_rad
        Ax = np.concatenate(
            (
                los.ravel(),
                (-lin.j).ravel(),
                np.stack((np.cos(face), np.sin(face)), axis=-1).ravel(),
                self._view_gains(ref) * los[self._view_node, self._view_axis],
            )
        )
        self.A.data[self._changing] = Ax
        return Ax

    def _view_gains(self, ref: Reference) -> np.ndarray:
        """The view rows' gains on their cells: the acceleration's, plus the drag slope at the
        node's reference speed on the velocity cells."""
        speed = np.hypot(ref.states[:, VN], ref.states[:, VE])
        return self._view_gain + self._view_drag_sign * self.loop.drag_slope_1_s(speed)[self._view_node]

    def _bounds(
        self,
        x0: np.ndarray,
        car: CarPrediction,
        lin: _Linearisation,
        u_last: np.ndarray,
        r_last: float,
        dt_s: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(l, u) of the rows before the shift to z_ref: the linearisation's constants, the
        minimum distance (widened by the car's position sigma, at most halfway to R), node 0."""
        lp, row = self.limit_params, self.lay.row
        lo, hi = self._lo0.copy(), self._hi0.copy()
        lo[row["distance"]] = hi[row["distance"]] = lin.d_offset_m
        lo[row["e2"]] = hi[row["e2"]] = lin.e2_offset_rad
        halfway = max(0.5 * (self.law_params.R + lp.min_distance_m), lp.min_distance_m)
        lo[row["min_distance"]] = np.minimum(lp.min_distance_m + car.sigma_m, halfway)
        self._first_node_bounds(lo, hi, x0, u_last, r_last, dt_s)
        return lo, hi

    def _first_node_bounds(
        self, lo: np.ndarray, hi: np.ndarray, x0: np.ndarray, u_last: np.ndarray, r_last: float, dt_s: float
    ) -> None:
        """Node 0's rows: the model from x0, the rate limits against the last command over the
        real control period dt_s, and the caps with x0's share of the acceleration."""
        lp, lay, inscribed = self.limit_params, self.lay, self.inradius
        dynamics = lay.first_rows("dynamics", STATES)
        lo[dynamics] = hi[dynamics] = np.concatenate(
            (self.Ad @ x0[0:3], self.Ad @ x0[3:6], self.Ady @ x0[6:8])
        )
        hi[lay.first_rows("speed_step", POLYGON_SIDES)] = (
            self._normals @ u_last + lp.max_accel_m_s2 * dt_s * inscribed
        )
        yaw_step = lp.max_yaw_accel_rad_s2 * dt_s
        yaw0 = lay.row["yaw_step"][0]
        lo[yaw0], hi[yaw0] = r_last - yaw_step, r_last + yaw_step
        a0 = self._normals @ np.array([self.c_acc @ x0[0:3], self.c_acc @ x0[3:6]])
        hi[lay.first_rows("accel", POLYGON_SIDES)] = self.loop.max_accel_m_s2 * inscribed - a0
        if self._jerk_capped:
            hi[lay.first_rows("jerk", POLYGON_SIDES)] = self.loop.max_jerk_m_s3 * self.dt_s * inscribed + a0

    def _step_cost_vector(self, car: CarPrediction, u_last: np.ndarray, r_last: float) -> np.ndarray:
        """q this step: the constant part, the last command (the setpoints' first change) and the
        car's velocity at the horizon (the terminal velocity)."""
        lay, tvw = self.lay, self.pp.terminal_velocity_weight
        q = self._q0.copy()
        q[lay.u_col(0, UN)], q[lay.u_col(0, UE)] = -2.0 * self._w_u * u_last
        q[lay.u_col(0, UR)] = -2.0 * self._w_r * r_last
        q[lay.x_col(self.N, VN)] = -2.0 * tvw * car.vn_m_s[-1]
        q[lay.x_col(self.N, VE)] = -2.0 * tvw * car.ve_m_s[-1]
        return q

    def _apply_view(
        self, car: CarPrediction, lin: _Linearisation, lo: np.ndarray, hi: np.ndarray, q: np.ndarray
    ) -> None:
        """A fixed camera: the band where it sees the car, the aim clipped into it, and the range
        of tilt toward the car on the view rows."""
        p, pp, lay = self.law_params, self.pp, self.lay
        band_lo, band_hi, hold_tilt = self._view_band(car, -lin.n)
        lo[lay.row["band_lo"]], hi[lay.row["band_hi"]] = band_lo, band_hi
        aim = p.R + min(pp.band_target_m, p.R_max)
        q[lay.col["distance"]] = -2.0 * self.dt_s * pp.distance_weight * np.clip(aim, band_lo, band_hi)
        d_ahead = lin.d_ref_m[:-1]  # the view rows' nodes, 1..N-1
        a_lo, a_hi = self.view.forward_accel_range(d_ahead)
        # Never less tilt than keeping up with the car takes: a car the frame cannot hold at
        # this distance is caught up with, not given up; well beyond the band, no cap at all
        # (the nose-up tilt that keeps a far car in a down-tilted frame is flying away from it).
        a_hi = np.maximum(a_hi, hold_tilt[:-1])
        a_hi[d_ahead > self._view_uncapped_from_m] = math.inf
        view = lay.row["view"]
        hi[view[0::2]] = a_hi
        hi[view[1::2]] = -a_lo

    def _reference_point(self, ref: Reference, lin: _Linearisation) -> np.ndarray:
        """z_ref: the reference's setpoints, states, d and e2; no slack."""
        col = self.lay.col
        z_ref = np.zeros(self.lay.n)
        z_ref[col["inputs"]] = ref.inputs.ravel()
        z_ref[col["states"]] = ref.states.ravel()
        z_ref[col["distance"]] = lin.d_ref_m
        z_ref[col["e2"]] = lin.e2_ref_rad
        return z_ref

    def _plan(self, res: Any, z_ref: np.ndarray) -> Plan | str:
        """The plan from OSQP's result (a change from z_ref), or why there is none."""
        status = res.info.status_val
        if status == osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED:
            return f"{SOLVER_LATE} (over {self.pp.solver_budget_ms:g} ms)"
        if status not in _ACCEPTED:
            return f"solver failed ({res.info.status})"
        if res.x is None or not np.all(np.isfinite(res.x)):
            return "solver returned non-finite values"
        z = z_ref + res.x
        col, N = self.lay.col, self.N
        return Plan(
            inputs=z[col["inputs"]].reshape(N, INPUTS),
            states=z[col["states"]].reshape(N, STATES),
            distance_m=z[col["distance"]],
            e2_rad=z[col["e2"]],
            iterations=int(res.info.iter),
        )
