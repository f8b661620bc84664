"""The limit: the best any tracker could do on a scenario, with the car's true path known. Pure.

One trajectory optimisation over the whole flight, offline (not a receding horizon: the whole
path is one QP, so nothing is lost at a window's edge): the NED velocity and yaw-rate
setpoints of every node, DT_S apart and held in between, flown through the flavour's
inner-loop model (the one the predictive law plans with, companion.control.inner_loop,
discretised exactly at DT_S) and inside the limits every law is held to
(companion.control.limits: speed, the setpoints' acceleration, yaw rate and yaw acceleration)
and the autopilot's (its acceleration cap and, on ArduPilot, its jerk cap PSC_JERK_XY). Vector
limits are inscribed POLYGON_SIDES-gons, so the limit never exceeds one (and is at most 2 %
short of it). The cost, per second of flight:

    DISTANCE_WEIGHT (d - R)^2 + BAND_WEIGHT (d outside [R, R + R_max])^2 + POINTING_WEIGHT e2^2
    + VIEW_WEIGHT (a fixed camera: tilt that pitches it off the car, |e2| beyond its half
    horizontal field of view)+ + a small SMOOTH_WEIGHT on the setpoints' rates of change

d and the bearing (eqs. 1, 2, 5) are linearised about the last iterate (sequential convex
programming: SCP_ITERATIONS QPs, each solved by OSQP for the change from the iterate, a
proximal term on the positions keeping each step where the linearisation holds); the first
iterate is a leash of length R dragged behind the car. The camera, as in the predictive law's
view rows (tracking_qp.CameraView), but with the truth: a fixed camera pitches with the
airframe, which tilts into its acceleration plus the drag it holds off, so the specific force
toward the car is kept where the camera still sees it, that bound linear in d; and |e2| within
half its horizontal field of view. A pan-tilt mount has no row here: it is pointed at the car
at every plant step when the optimum is flown (companion.evaluation.limit_flight), within the
mount's rate and tilt limits.

What it assumes: the car's whole path is known in advance (no estimator, no latency, no
noise); the vehicle is at rest in the autopilot's own hold until engage_s, when the autopilot
takes the setpoints (PX4 takes OFFBOARD behind a second of them, ArduPilot GUIDED at once), so
its setpoints before are zero; the autopilot flies exactly its linear model (the model's fit
errors, 0.27 m/s RMS on PX4, 0.72 on ArduPilot, are not in it), PX4's tilt limit capping the
velocity loop's demand with the drag it holds off (inner_loop.accel_row); the height is held
exactly. What it costs: a few seconds to a minute per scenario and camera (OSQP, a 30 s
scenario has 300 nodes, about 5 k variables and 25 k rows).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from companion.control.inner_loop import InnerLoop
from companion.control.limits import LimitParams
from sim_bridge.models.camera import Camera
from sim_bridge.models.target import TargetTruth
from sim_bridge.models.vehicle import GRAVITY_M_S2

__all__ = ["CAMERAS", "DT_S", "INPUTS", "STATES", "LimitProblem", "LimitTrajectory", "State", "solve"]

CAMERAS = ("fixed", "pan-tilt")
DT_S = 0.1  # node spacing: the setpoints are held this long (the laws send every 20 ms)
POLYGON_SIDES = 16  # inscribed: a vector limit is met to within cos(11.25 deg) = 98.1 %
BOUND_SHARE = 0.999  # every bound this much inside: the QP meets its rows to OSQP's 1e-3 only
SCP_ITERATIONS = 6
DISTANCE_WEIGHT = 1.0  # 1/(m^2 s)
BAND_WEIGHT = 100.0  # 1/(m^2 s)
POINTING_WEIGHT = 10.0  # 1/(rad^2 s): 0.1 rad of e2 costs as much as 0.3 m of d - R
VIEW_WEIGHT = 1000.0  # s/m (per m/s^2 of tilt) and 1/(rad s): exact penalties, the view first
VIEW_QUADRATIC_WEIGHT = 100.0  # s/m^2 and 1/(rad^2 s): on top, so that OSQP converges
SMOOTH_WEIGHT = 1e-3  # 1/((m/s^2)^2 s): only to make the optimum unique
PROXIMAL_WEIGHT = 0.3  # 1/m^2 per node: how far one SCP step wants to move the positions
TRUST_M = 2.0  # and how far it may: a box on each node's position about the iterate
# The car this far inside the frame's edges: the roll a crab adds is not in the view rows.
VIEW_MARGIN_RAD = math.radians(4.0)
# OSQP's tolerances are on the change from the iterate (then polished where it can be).
OSQP_SETTINGS = {
    "verbose": False,
    "eps_abs": 1e-3,
    "eps_rel": 1e-3,
    "max_iter": 20000,
    "polishing": True,
    "warm_starting": True,
}
MAX_TILT_RAD = 1.2  # the tilt bound is held at this angle beyond (tan grows without bound)
MIN_LOS_M = 0.1  # below this the line of sight has no direction to linearise along
STATES = 8  # per node: (p, v, w) north, (p, v, w) east, psi, omega (inner_loop's model)
PN, VN, WN, PE, VE, WE, PSI, OMEGA = range(STATES)
INPUTS = 3  # per node: u north, u east (m/s), r (rad/s)
UN, UE, UR = range(INPUTS)


class State:
    """The indices of a node's state (PN .. OMEGA) and setpoint (UN, UE, UR), by name."""

    PN, VN, WN, PE, VE, WE, PSI, OMEGA = range(STATES)
    UN, UE, UR = range(INPUTS)


SLACKS = 5  # per node: below the band, above it, view tilt high, view tilt low, outside hfov
S_LO, S_HI, S_VIEW_HI, S_VIEW_LO, S_FOV = range(SLACKS)


@dataclass(frozen=True, slots=True)
class LimitProblem:
    """One scenario for one flavour and camera: the car's truth every dt_s from t = 0 (the
    last sample at the flight's end), the vehicle's start (at rest, height_m above the car),
    the band, the loop model, the limits and the camera (camera_kind: one of CAMERAS)."""

    track: Sequence[TargetTruth]
    dt_s: float
    start_north_m: float
    start_east_m: float
    start_yaw_rad: float
    height_m: float
    R_m: float
    R_max_m: float
    loop: InnerLoop
    limits: LimitParams
    camera: Camera
    camera_kind: str
    engage_s: float = 0.0  # the autopilot flies its own hold until then: the setpoints before are 0

    def __post_init__(self) -> None:
        if self.camera_kind not in CAMERAS:
            raise ValueError(f"camera_kind {self.camera_kind!r}: expected one of {', '.join(CAMERAS)}")
        per_node = DT_S / self.dt_s
        if abs(per_node - round(per_node)) > 1e-9 or len(self.track) < 2:
            raise ValueError(f"the track's step {self.dt_s} s must divide DT_S = {DT_S} s")

    @property
    def per_node(self) -> int:
        """Truth samples per node interval."""
        return round(DT_S / self.dt_s)

    @property
    def held_nodes(self) -> int:
        """Node intervals at the start whose setpoints are zero: the vehicle held at rest until
        engage_s (PX4 takes OFFBOARD only behind a second of setpoints)."""
        return min(math.ceil(self.engage_s / DT_S - 1e-9), self.nodes)

    @property
    def nodes(self) -> int:
        """Node intervals over the flight (the last one may end after it)."""
        return math.ceil((len(self.track) - 1) / self.per_node)


@dataclass(frozen=True, slots=True)
class LimitTrajectory:
    """The optimum: setpoints (N, 3) per node interval, the states (N + 1, 8) at the nodes, the
    SCP's largest linearisation error of d at the last iterate (m), and per SCP step OSQP's
    status and iterations."""

    inputs: np.ndarray
    states: np.ndarray
    linearisation_error_m: float
    solves: tuple[tuple[str, int], ...] = ()


class _Columns:
    """Where each variable lies: states x_0..x_N, inputs u_0..u_N-1, d_0..d_N, e2_0..e2_N,
    slacks per node 0..N; each block node-major."""

    def __init__(self, nodes: int) -> None:
        self.N = nodes
        self.x0 = 0
        self.u0 = self.x0 + STATES * (nodes + 1)
        self.d0 = self.u0 + INPUTS * nodes
        self.e0 = self.d0 + nodes + 1
        self.s0 = self.e0 + nodes + 1
        self.n = self.s0 + SLACKS * (nodes + 1)

    def x(self, k: np.ndarray | int, i: int) -> np.ndarray:
        return self.x0 + STATES * np.asarray(k) + i

    def u(self, k: np.ndarray | int, i: int) -> np.ndarray:
        return self.u0 + INPUTS * np.asarray(k) + i

    def d(self, k: np.ndarray | int) -> np.ndarray:
        return self.d0 + np.asarray(k)

    def e2(self, k: np.ndarray | int) -> np.ndarray:
        return self.e0 + np.asarray(k)

    def s(self, k: np.ndarray | int, i: int) -> np.ndarray:
        return self.s0 + SLACKS * np.asarray(k) + i


class _Rows:
    """The constraint rows l <= A z <= u, added a group at a time: m rows of t entries each."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.lo: list[np.ndarray] = []
        self.hi: list[np.ndarray] = []
        self.m = 0

    def add(self, cols: list[np.ndarray], vals: list[Any], lo: Any, hi: Any) -> None:
        """One group: entry j of row r at column cols[j][r] with value vals[j] (a scalar or per row)."""
        m = len(np.atleast_1d(cols[0]))
        r = self.m + np.arange(m)
        for c, v in zip(cols, vals, strict=True):
            self.rows.append(r)
            self.cols.append(np.broadcast_to(c, (m,)))
            self.vals.append(np.broadcast_to(np.asarray(v, dtype=float), (m,)))
        self.lo.append(np.broadcast_to(np.asarray(lo, dtype=float), (m,)))
        self.hi.append(np.broadcast_to(np.asarray(hi, dtype=float), (m,)))
        self.m += m

    def matrices(self, n: int) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
        rows, cols, vals = (np.concatenate(x) for x in (self.rows, self.cols, self.vals))
        A = sp.csc_matrix((vals, (rows, cols)), shape=(self.m, n))
        return A, np.concatenate(self.lo), np.concatenate(self.hi)


def _face_normals() -> np.ndarray:
    """(sides, 2) unit normals of the inscribed polygon's faces."""
    a = math.pi / POLYGON_SIDES + 2.0 * math.pi * np.arange(POLYGON_SIDES) / POLYGON_SIDES
    return np.column_stack((np.cos(a), np.sin(a)))


# The polygon's vertices are on the circle: all of it is held a little inside.
INRADIUS = BOUND_SHARE * math.cos(math.pi / POLYGON_SIDES)


def _car_at_nodes(prob: LimitProblem) -> tuple[np.ndarray, np.ndarray]:
    """The car's north and east (N + 1,) at the nodes (the last sample held past the end)."""
    idx = np.minimum(np.arange(prob.nodes + 1) * prob.per_node, len(prob.track) - 1)
    north = np.array([prob.track[i].north for i in idx])
    east = np.array([prob.track[i].east for i in idx])
    return north, east


def _leash(prob: LimitProblem, car_n: np.ndarray, car_e: np.ndarray) -> np.ndarray:
    """The first iterate's states: a point dragged toward R behind the car at up to full speed,
    its nose on the car (velocities from its positions; inner-loop states zero)."""
    states = np.zeros((prob.nodes + 1, STATES))
    p = np.array([prob.start_north_m, prob.start_east_m])
    step_m = prob.limits.max_speed_m_s * DT_S
    for k in range(prob.nodes + 1):
        if k <= prob.held_nodes:
            states[k, PN], states[k, PE] = p
            continue
        car = np.array([car_n[k], car_e[k]])
        los = car - p
        d = max(float(np.hypot(*los)), MIN_LOS_M)
        move = los * (1.0 - prob.R_m / d)
        length = float(np.hypot(*move))
        if length > step_m:
            move *= step_m / length
        p = p + move
        states[k, PN], states[k, PE] = p
    states[:, PSI] = np.unwrap(np.arctan2(car_e - states[:, PE], car_n - states[:, PN]))
    states[: prob.held_nodes + 1, PSI] = prob.start_yaw_rad
    states[1:, VN] = np.diff(states[:, PN]) / DT_S
    states[1:, VE] = np.diff(states[:, PE]) / DT_S
    return states


@dataclass(frozen=True, slots=True)
class _Geometry:
    """d and e2 at the iterate and their gradients in the position (eqs. 1, 2, 5)."""

    d_m: np.ndarray
    n: np.ndarray  # (N + 1, 2): d(d)/d(p)
    theta_rad: np.ndarray  # the bearing, unwrapped next to the iterate's yaw
    j: np.ndarray  # (N + 1, 2): d(theta)/d(p)


def _geometry(ref: np.ndarray, car_n: np.ndarray, car_e: np.ndarray) -> _Geometry:
    dn, de = car_n - ref[:, PN], car_e - ref[:, PE]
    d = np.maximum(np.hypot(dn, de), MIN_LOS_M)
    theta = np.arctan2(de, dn)
    theta = ref[:, PSI] + np.remainder(theta - ref[:, PSI] + math.pi, 2.0 * math.pi) - math.pi
    return _Geometry(
        d_m=d,
        n=np.column_stack((-dn / d, -de / d)),
        theta_rad=theta,
        j=np.column_stack((-de / d**2, dn / d**2)),
    )


def _dynamics(prob: LimitProblem, c: _Columns, rows: _Rows) -> None:
    """x_0 the start at rest; x_k+1 = Ad x_k + Bd u_k per axis (exact zero-order hold)."""
    x_start = np.zeros(STATES)
    x_start[PN], x_start[PE], x_start[PSI] = prob.start_north_m, prob.start_east_m, prob.start_yaw_rad
    for i in range(STATES):
        rows.add([c.x(0, i)], [1.0], x_start[i], x_start[i])
    k = np.arange(prob.nodes)
    Ad, Bd = prob.loop.discrete(DT_S)
    for base, u in ((PN, UN), (PE, UE)):
        for i in range(3):
            cols = [c.x(k + 1, base + i), *(c.x(k, base + j) for j in range(3)), c.u(k, u)]
            rows.add(cols, [1.0, *(-Ad[i, j] for j in range(3)), -Bd[i]], 0.0, 0.0)
    Ady, Bdy = prob.loop.yaw_discrete(DT_S)
    for i in range(2):
        cols = [c.x(k + 1, PSI + i), c.x(k, PSI), c.x(k, OMEGA), c.u(k, UR)]
        rows.add(cols, [1.0, -Ady[i, 0], -Ady[i, 1], -Bdy[i]], 0.0, 0.0)


def _limits(prob: LimitProblem, c: _Columns, rows: _Rows) -> None:
    """The setpoints' speed and acceleration (against the last, zero at the start), the yaw
    rate and its rate of change, the autopilot's acceleration cap and (ArduPilot) jerk cap."""
    lp, loop, N = prob.limits, prob.loop, prob.nodes
    k = np.arange(N)
    prev = np.arange(1, N)
    acc_c, acc_d = loop.accel_row()
    for nn, ne in _face_normals():
        rows.add([c.u(k, UN), c.u(k, UE)], [nn, ne], -np.inf, lp.max_speed_m_s * INRADIUS)
        step = lp.max_accel_m_s2 * DT_S * INRADIUS
        rows.add([c.u(0, UN), c.u(0, UE)], [nn, ne], -np.inf, step)
        cols = [c.u(prev, UN), c.u(prev, UE), c.u(prev - 1, UN), c.u(prev - 1, UE)]
        rows.add(cols, [nn, ne, -nn, -ne], -np.inf, step)
        # the asked acceleration a_k = c . x_k + d u_k, one column per axis entry
        cols, vals = _accel_terms(c, k, acc_c, acc_d, nn, ne)
        rows.add(cols, vals, -np.inf, loop.max_accel_m_s2 * INRADIUS)
        if math.isfinite(loop.max_jerk_m_s3):  # against the last, zero at the start (at rest)
            jerk = loop.max_jerk_m_s3 * DT_S * INRADIUS
            rows.add([col[:1] for col in cols], vals, -np.inf, jerk)
            prev_cols, _ = _accel_terms(c, prev - 1, acc_c, acc_d, nn, ne)
            rows.add([col[1:] for col in cols] + prev_cols, vals + [-v for v in vals], -np.inf, jerk)
    yaw_rate = BOUND_SHARE * lp.max_yaw_rate_rad_s
    yaw_step = BOUND_SHARE * lp.max_yaw_accel_rad_s2 * DT_S
    rows.add([c.u(k, UR)], [1.0], -yaw_rate, yaw_rate)
    rows.add([c.u(0, UR)], [1.0], -yaw_step, yaw_step)
    rows.add([c.u(prev, UR), c.u(prev - 1, UR)], [1.0, -1.0], -yaw_step, yaw_step)
    held = np.arange(prob.held_nodes)
    for i in range(INPUTS):
        rows.add([c.u(held, i)], [1.0], 0.0, 0.0)


def _accel_terms(
    c: _Columns, k: np.ndarray, acc_c: np.ndarray, acc_d: float, nn: float, ne: float
) -> tuple[list[np.ndarray], list[float]]:
    """The columns and values of (nn, ne) . a_k, a_k the asked acceleration (inner_loop.accel_row)."""
    cols, vals = [], []
    for base, u, weight in ((PN, UN, nn), (PE, UE, ne)):
        for i in np.flatnonzero(acc_c):
            cols.append(c.x(k, base + int(i)))
            vals.append(weight * float(acc_c[i]))
        cols.append(c.u(k, u))
        vals.append(weight * acc_d)
    return cols, vals


def _geometry_rows(
    prob: LimitProblem, c: _Columns, rows: _Rows, g: _Geometry, ref: np.ndarray, trust_m: float
) -> None:
    """d and e2 linearised at the iterate; the band's slacks; all slacks non-negative; each
    node's position within trust_m of the iterate's."""
    k = np.arange(prob.nodes + 1)
    pn, pe = ref[:, PN], ref[:, PE]
    d_const = g.d_m - g.n[:, 0] * pn - g.n[:, 1] * pe
    rows.add([c.d(k), c.x(k, PN), c.x(k, PE)], [1.0, -g.n[:, 0], -g.n[:, 1]], d_const, d_const)
    e_const = g.theta_rad - g.j[:, 0] * pn - g.j[:, 1] * pe
    cols = [c.e2(k), c.x(k, PN), c.x(k, PE), c.x(k, PSI)]
    rows.add(cols, [1.0, -g.j[:, 0], -g.j[:, 1], 1.0], e_const, e_const)
    rows.add([c.d(k), c.s(k, S_LO)], [1.0, 1.0], prob.R_m, np.inf)
    rows.add([c.d(k), c.s(k, S_HI)], [1.0, -1.0], -np.inf, prob.R_m + prob.R_max_m)
    for i in range(SLACKS):
        rows.add([c.s(k, i)], [1.0], 0.0, np.inf)
    for i in (PN, PE):  # the trust region: d and the bearing are linear only near the iterate
        rows.add([c.x(k, i)], [1.0], ref[:, i] - trust_m, ref[:, i] + trust_m)


def _tilt_terms(prob: LimitProblem, c: _Columns, k: np.ndarray, ref: np.ndarray, los: np.ndarray) -> tuple:
    """The columns and values of los . (a + D(v)): the acceleration the airframe tilts into
    along the line of sight, the drag linear at the iterate's speed (the realised
    acceleration: PX4 its w, ArduPilot (v_s - v) / tau)."""
    loop = prob.loop
    slope = loop.drag_slope_1_s(np.hypot(ref[k, VN], ref[k, VE]))
    cols, vals = [], []
    for axis, (p_v, p_w) in enumerate(((VN, WN), (VE, WE))):
        if loop.flavour == "px4":
            coef_v, coef_w = slope, 1.0
        else:
            coef_v, coef_w = slope - 1.0 / loop.lag_s, 1.0 / loop.lag_s
        cols += [c.x(k, p_v), c.x(k, p_w)]
        vals += [los[k, axis] * coef_v, los[k, axis] * coef_w]
    return cols, vals


def _view_rows(prob: LimitProblem, c: _Columns, rows: _Rows, g: _Geometry, ref: np.ndarray) -> None:
    """A fixed camera: the tilt toward the car within what keeps the car in the frame, that
    bound linear in d about the iterate (nearer, the car is lower in the frame), and |e2|
    within half the horizontal field of view (all soft)."""
    cam = prob.camera
    k = np.arange(1, prob.nodes + 1)
    cols, vals = _tilt_terms(prob, c, k, ref, -g.n)
    half = 0.5 * math.radians(cam.vfov_deg) - VIEW_MARGIN_RAD
    for sign, slack in ((1.0, S_VIEW_HI), (-1.0, S_VIEW_LO)):
        bound, slope = _tilt_bound(prob, g.d_m[k], sign * half)
        const = sign * (bound - slope * g.d_m[k])
        signed = [*(sign * v for v in vals), -sign * slope, -1.0]
        rows.add([*cols, c.d(k), c.s(k, slack)], signed, -np.inf, const)
    half_h = 0.5 * math.radians(cam.hfov_deg) - VIEW_MARGIN_RAD
    rows.add([c.e2(k), c.s(k, S_FOV)], [1.0, -1.0], -np.inf, half_h)
    rows.add([c.e2(k), c.s(k, S_FOV)], [1.0, 1.0], -half_h, np.inf)


def _tilt_bound(prob: LimitProblem, d_m: np.ndarray, edge_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """The specific force toward the car (m/s^2) that pitches the camera's frame edge (edge_rad
    off its axis) onto the car at distance d_m, g tan(atan(h / d) - tilt + edge), and its slope
    in d (m/s^2 per m)."""
    angle = np.arctan2(prob.height_m, d_m) - math.radians(prob.camera.tilt_deg) + edge_rad
    inside = np.abs(angle) < MAX_TILT_RAD
    angle = np.clip(angle, -MAX_TILT_RAD, MAX_TILT_RAD)
    d_angle = -prob.height_m / (prob.height_m**2 + d_m**2)
    return GRAVITY_M_S2 * np.tan(angle), np.where(inside, GRAVITY_M_S2 / np.cos(angle) ** 2 * d_angle, 0.0)


def _cost(prob: LimitProblem, c: _Columns) -> tuple[sp.csc_matrix, np.ndarray]:
    """P and q of 1/2 z'Pz + q'z (see the module docstring); the proximal term apart."""
    N, dt = prob.nodes, DT_S
    diag, q = np.zeros(c.n), np.zeros(c.n)
    k = np.arange(N + 1)
    diag[c.d(k)] = 2.0 * dt * DISTANCE_WEIGHT
    q[c.d(k)] = -2.0 * dt * DISTANCE_WEIGHT * prob.R_m
    diag[c.e2(k)] = 2.0 * dt * POINTING_WEIGHT
    for i in (S_LO, S_HI):
        diag[c.s(k, i)] = 2.0 * dt * BAND_WEIGHT
    for i in (S_VIEW_HI, S_VIEW_LO, S_FOV):
        q[c.s(k, i)] = dt * VIEW_WEIGHT
        diag[c.s(k, i)] = 2.0 * dt * VIEW_QUADRATIC_WEIGHT
    D = sp.eye(N) - sp.eye(N, k=-1)  # u_k - u_k-1, u_-1 = 0 (at rest)
    block = sp.kron((2.0 * SMOOTH_WEIGHT / dt) * (D.T @ D), sp.eye(INPUTS)).tocoo()
    smooth = sp.coo_matrix((block.data, (block.row + c.u0, block.col + c.u0)), shape=(c.n, c.n))
    return sp.csc_matrix(sp.diags(diag) + smooth), q


def _proximal(c: _Columns) -> sp.dia_matrix:
    """PROXIMAL_WEIGHT |p - p_ref|^2 per node (on the change from the iterate), and a touch on
    every variable to keep P positive definite."""
    diag = np.full(c.n, 1e-6)
    k = np.arange(c.N + 1)
    diag[c.x(k, PN)] = diag[c.x(k, PE)] = 2.0 * PROXIMAL_WEIGHT
    return sp.diags(diag)


def _iterate_point(c: _Columns, ref: np.ndarray, ref_inputs: np.ndarray, g: _Geometry) -> np.ndarray:
    """z at the iterate: its states and setpoints, d and e2 there, no slack."""
    z = np.zeros(c.n)
    z[: c.u0] = ref.ravel()
    z[c.u0 : c.d0] = ref_inputs.ravel()
    z[c.d0 : c.e0] = g.d_m
    z[c.e0 : c.s0] = g.theta_rad - ref[:, PSI]
    return z


class _ScpSolver:
    """One OSQP problem for every SCP step: the same sparsity, its values, bounds and linear
    cost updated about each new iterate, the last step's duals its warm start. Each QP is for
    the change from the iterate, whose numbers are small, so that OSQP's relative tolerance
    is tight where it matters. The first step, from the leash (which no airframe can fly),
    has no trust region and no camera: it makes a flyable iterate; each step after moves the
    positions by TRUST_M at most, with the camera's rows."""

    def __init__(self, prob: LimitProblem, car_n: np.ndarray, car_e: np.ndarray) -> None:
        self.prob, self.car_n, self.car_e = prob, car_n, car_e
        self.c = _Columns(prob.nodes)
        self.P, self.q = _cost(prob, self.c)
        self.osqp: osqp.OSQP | None = None
        self.solves: list[tuple[str, int]] = []  # (status, iterations) per step

    def _rows(
        self, g: _Geometry, ref: np.ndarray, first: bool
    ) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
        """The rows about the iterate; the first step's without a trust region and with the
        camera's rows relaxed (their bounds infinite, so that the sparsity stays)."""
        prob, c, rows = self.prob, self.c, _Rows()
        _dynamics(prob, c, rows)
        _limits(prob, c, rows)
        _geometry_rows(prob, c, rows, g, ref, math.inf if first else TRUST_M)
        camera_from = rows.m
        if prob.camera_kind == "fixed":
            _view_rows(prob, c, rows, g, ref)
        A, lo, hi = rows.matrices(c.n)
        if first:
            lo[camera_from:], hi[camera_from:] = -np.inf, np.inf
        return A, lo, hi

    def step(self, ref: np.ndarray, ref_inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One QP about the iterate (ref, ref_inputs): the new states (N + 1, 8) and setpoints (N, 3)."""
        c = self.c
        g = _geometry(ref, self.car_n, self.car_e)
        A, lo, hi = self._rows(g, ref, first=self.osqp is None)
        z_ref = _iterate_point(c, ref, ref_inputs, g)
        Az = A @ z_ref
        q = self.q + self.P @ z_ref
        if self.osqp is None:
            self.osqp = osqp.OSQP()
            P = sp.triu(self.P + _proximal(c), format="csc")
            self.osqp.setup(P, q, A, lo - Az, hi - Az, **OSQP_SETTINGS)
        else:
            self.osqp.update(q=q, l=lo - Az, u=hi - Az, Ax=A.data)
            self.osqp.warm_start(x=np.zeros(c.n))  # the duals stay the last step's
        res = self.osqp.solve(raise_error=False)
        if res.x is None or not np.all(np.isfinite(res.x)):
            raise RuntimeError(f"the limit's QP failed: {res.info.status}")
        self.solves.append((str(res.info.status), int(res.info.iter)))
        z = z_ref + res.x
        N = self.prob.nodes
        return z[: c.u0].reshape(N + 1, STATES), z[c.u0 : c.d0].reshape(N, INPUTS)


def solve(prob: LimitProblem) -> LimitTrajectory:
    """The optimum over the whole flight (the module docstring)."""
    car_n, car_e = _car_at_nodes(prob)
    states = _leash(prob, car_n, car_e)
    inputs = np.column_stack((states[1:, VN], states[1:, VE], np.zeros(prob.nodes)))
    solver = _ScpSolver(prob, car_n, car_e)
    error = math.inf
    for _ in range(SCP_ITERATIONS):
        ref = states
        states, inputs = solver.step(ref, inputs)
        error = _linearisation_error(ref, states, car_n, car_e)
    return LimitTrajectory(inputs, states, error, tuple(solver.solves))


def _linearisation_error(ref: np.ndarray, states: np.ndarray, car_n: np.ndarray, car_e: np.ndarray) -> float:
    """The largest gap between d and its linearisation at ref, at the new states (m)."""
    g = _geometry(ref, car_n, car_e)
    lin = g.d_m + g.n[:, 0] * (states[:, PN] - ref[:, PN]) + g.n[:, 1] * (states[:, PE] - ref[:, PE])
    true = np.hypot(car_n - states[:, PN], car_e - states[:, PE])
    return float(np.max(np.abs(true - lin)))
