"""The predictive law's quadratic program: one sparse QP per step, solved by OSQP. Pure.

Decision variables, per node k of the plan (N nodes of dt = horizon_s / N):
inputs u_k (NED velocity setpoint, m/s) and r_k (yaw-rate setpoint, rad/s) for k = 0..N-1;
states x_k = (p, v, w) north, (p, v, w) east, psi, omega for k = 1..N (the inner-loop model,
companion.control.inner_loop; positions relative to the vehicle now, yaw relative to its yaw
now); the distance d_k and the pointing error e2_k (eqs. 1, 5); and six slacks.

The geometry is linearised about a reference (the last plan, shifted by one step):
d_k = d_ref + n_k . (p_k - p_ref) with n_k = d(d)/d(p), and e2_k = e2_ref + j_k . (p_k - p_ref)
- (psi_k - psi_ref) with j_k = d(theta_d)/d(p). Cost, each node weighted by dt (so the
weights are per second of plan, whatever N):

    distance_weight (d_k - R - band_target_m)^2          inside the band
    band_weight huber(d_k outside [R, R + R_max], band_huber_m)
    pointing_weight e2_k^2 + pointing_bound_weight huber(|e2_k| - theta_max, 0.1 rad)
    min_distance_weight (d_min,k - d_k)+                 exact L1: the hard minimum distance
    min_distance_weight (accel or jerk over the autopilot's caps)+
    accel_weight |u_k - u_k-1|^2 / dt^2 + yaw_accel_weight (r_k - r_k-1)^2 / dt^2
    terminal_velocity_weight |v_N - v_car,N|^2            (not per second)

huber(s, h) = s^2 for s <= h, h^2 + 2 h (s - h) beyond: slack pairs (s_q in [0, h], s_l >= 0).
Constraints: the model; |u_k| <= max_speed, |u_k - u_k-1| <= max_accel dt, |r_k| <=
max_yaw_rate, |r_k - r_k-1| <= max_yaw_accel dt (k = 0 against the last command and the real
control period), as inscribed octagons (POLYGON_SIDES); the speed octagon of node k turns
each step so that a vertex (the full speed) lies along the reference setpoint.

P is constant; per step only q, the bounds and the entries of n_k, j_k and the speed
octagons change, so OSQP refactors once per step and warm-starts from the last solution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from companion.control import law, limits
from companion.control.car_prediction import CarPrediction
from companion.control.inner_loop import PSC_JERK_XY_DEFAULT_M_S3, InnerLoop
from companion.values import GRAVITY_M_S2

__all__ = ["POLYGON_SIDES", "CameraView", "Plan", "PredictiveParams", "Reference", "TrackingQp"]

POLYGON_SIDES = 8  # vector limits as inscribed octagons: at least cos(22.5 deg) = 92.4 % of a limit
E2_HUBER_RAD = 0.1
STATES = 8  # per node: (p, v, w) north, (p, v, w) east, psi, omega
INPUTS = 3  # per node: u north, u east, r
SLACKS = 7  # per node: band (quadratic, linear), minimum distance, e2 (quadratic, linear), caps, view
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
_MIN_LOS_M = 0.1  # below this the line of sight has no direction to linearise along


@dataclass(frozen=True, slots=True)
class PredictiveParams:
    """The predictive law's horizon, cost weights and solver budget (configs/default.toml [predictive])."""

    horizon_s: float = 2.0  # how far ahead the plan looks, s
    nodes: int = 10  # plan steps over the horizon
    turn_decay_s: float = 1.5  # the car's turn rate is predicted to fade with this time constant, s
    band_target_m: float = 1.0  # aim at d = R + band_target_m inside the band [R, R + R_max], m
    distance_weight: float = 3.0  # (d - R - band_target_m)^2, 1/(m^2 s)
    band_weight: float = 20.0  # leaving [R, R + R_max], quadratic for band_huber_m then linear, 1/(m^2 s)
    band_huber_m: float = 1.0
    pointing_weight: float = 10.0  # e2^2, 1/(rad^2 s)
    pointing_bound_weight: float = 200.0  # |e2| beyond theta_max (Huber, 0.1 rad), 1/(rad^2 s)
    accel_weight: float = 0.05  # |setpoint acceleration|^2, 1/((m/s^2)^2 s)
    yaw_accel_weight: float = 0.01  # (yaw-rate setpoint change / dt)^2, 1/((rad/s^2)^2 s)
    terminal_velocity_weight: float = 1.0  # |v_N - car velocity at the horizon|^2, 1/(m/s)^2
    min_distance_weight: float = 300.0  # exact penalty below the minimum distance, 1/(m s)
    caps_weight: float = 100.0  # exact penalty over the autopilot's acceleration (jerk) caps, s/m
    view_weight: float = 100.0  # penalty on acceleration that pitches a fixed camera off the car, s/m
    view_accel_room_m_s2: float = 1.0  # a fixed camera's band leaves this much acceleration toward the car
    view_band_floor_m: float = 2.5  # how far below R a fixed camera's band may slide, m
    psc_jerk_xy_m_s3: float = PSC_JERK_XY_DEFAULT_M_S3  # ArduPilot's PSC_JERK_XY, its model's jerk cap
    max_iter: int = 100  # OSQP iterations per step: the budget that decides the plan
    solver_budget_ms: float = 5.0  # OSQP time_limit: a slower solve falls back, ms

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
            "solver_budget_ms",
        ):
            value = getattr(self, name)
            if math.isnan(value) or value <= 0.0 or (math.isinf(value) and name != "turn_decay_s"):
                raise ValueError(f"PredictiveParams.{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.band_target_m) and self.band_target_m >= 0.0):
            raise ValueError(f"PredictiveParams.band_target_m must be finite and >= 0: {self.band_target_m}")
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


def _octagon_angles(sides: int) -> np.ndarray:
    """Face-normal angles of a regular polygon with a vertex at angle 0."""
    return math.pi / sides + 2.0 * math.pi * np.arange(sides) / sides


class _Rows:
    """Triplets and bounds of the constraint matrix, appended row by row."""

    def __init__(self) -> None:
        self.r: list[int] = []
        self.c: list[int] = []
        self.v: list[float] = []
        self.lo: list[float] = []
        self.hi: list[float] = []

    def add(self, entries: list[tuple[int, float]], lo: float, hi: float) -> int:
        row = len(self.lo)
        for col, val in entries:
            if val != 0.0:
                self.r.append(row)
                self.c.append(col)
                self.v.append(val)
        self.lo.append(lo)
        self.hi.append(hi)
        return row


class TrackingQp:
    """The QP for one vehicle: built once, filled in and solved once per step (``solve``)."""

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
        self._build()
        self.reset()

    # ---- layout ------------------------------------------------------------------------

    def u_col(self, k: int) -> int:
        return INPUTS * k

    def x_col(self, k: int) -> int:
        """Column of node k's state (k = 1..N)."""
        return self.off_x + STATES * (k - 1)

    def s_col(self, k: int) -> int:
        return self.off_s + SLACKS * (k - 1)

    def _build(self) -> None:
        N, pp, lp, p, dt = self.N, self.pp, self.limit_params, self.law_params, self.dt_s
        self.off_x = INPUTS * N
        self.off_d = self.off_x + STATES * N
        self.off_e = self.off_d + N
        self.off_s = self.off_e + N
        n = self.off_s + SLACKS * N
        self.n = n
        rows = _Rows()
        Ad, Bd, Ady, Bdy = self.Ad, self.Bd, self.Ady, self.Bdy
        inf = math.inf

        # Dynamics x_k+1 = Ad x_k + Bd u_k; for k = 0 the x_0 part is data (in the bounds).
        dyn0: list[int] = []  # the rows of k = 0
        for k in range(N):
            x1, u = self.x_col(k + 1), self.u_col(k)
            for axis in range(2):
                for i in range(3):
                    entries = [(x1 + 3 * axis + i, 1.0), (u + axis, -Bd[i])]
                    if k > 0:
                        entries += [(self.x_col(k) + 3 * axis + j, -Ad[i, j]) for j in range(3)]
                    row = rows.add(entries, 0.0, 0.0)
                    dyn0 += [row] if k == 0 else []
            for i in range(2):
                entries = [(x1 + 6 + i, 1.0), (u + 2, -Bdy[i])]
                if k > 0:
                    entries += [(self.x_col(k) + 6 + j, -Ady[i, j]) for j in range(2)]
                row = rows.add(entries, 0.0, 0.0)
                dyn0 += [row] if k == 0 else []
        self._rows_dyn0 = np.array(dyn0)

        # d_k - n_k . p_k = d_ref - n_k . p_ref;  e2_k - j_k . p_k + psi_k = e2_ref - j_k . p_ref + psi_ref.
        rows_d, rows_e, cells_d, cells_e = [], [], [], []
        for k in range(1, N + 1):
            pn, pe = self.x_col(k), self.x_col(k) + 3
            r = rows.add([(self.off_d + k - 1, 1.0), (pn, 1.0), (pe, 1.0)], 0.0, 0.0)
            rows_d.append(r)
            cells_d += [(r, pn), (r, pe)]
            r = rows.add(
                [(self.off_e + k - 1, 1.0), (pn, 1.0), (pe, 1.0), (self.x_col(k) + 6, 1.0)], 0.0, 0.0
            )
            rows_e.append(r)
            cells_e += [(r, pn), (r, pe)]

        # The band, the minimum distance and the e2 bound, softened by the node's slacks.
        rows_min, rows_band_lo, rows_band_hi = [], [], []
        for k in range(1, N + 1):
            d, e, s = self.off_d + k - 1, self.off_e + k - 1, self.s_col(k)
            rows_band_lo.append(rows.add([(d, 1.0), (s, 1.0), (s + 1, 1.0)], p.R, inf))
            rows_band_hi.append(rows.add([(d, 1.0), (s, -1.0), (s + 1, -1.0)], -inf, p.R + p.R_max))
            rows_min.append(rows.add([(d, 1.0), (s + 2, 1.0)], lp.min_distance_m, inf))
            rows.add([(e, 1.0), (s + 3, 1.0), (s + 4, 1.0)], -p.theta_max, inf)
            rows.add([(e, 1.0), (s + 3, -1.0), (s + 4, -1.0)], -inf, p.theta_max)
            for i, top in enumerate((pp.band_huber_m, inf, inf, E2_HUBER_RAD, inf, inf, inf)):
                rows.add([(s + i, 1.0)], 0.0, top)

        # Setpoint limits: speed, yaw rate and their rates (k = 0 against the last command).
        rate_m_s = lp.max_accel_m_s2 * dt * self.inradius
        yaw_step = lp.max_yaw_accel_rad_s2 * dt
        cells_speed, rows_rate0 = [], []
        for k in range(N):
            un, ue, r = self.u_col(k), self.u_col(k) + 1, self.u_col(k) + 2
            rows.add([(r, 1.0)], -lp.max_yaw_rate_rad_s, lp.max_yaw_rate_rad_s)
            if k == 0:
                self._row_yaw0 = rows.add([(r, 1.0)], -inf, inf)
            else:
                rows.add([(r, 1.0), (r - INPUTS, -1.0)], -yaw_step, yaw_step)
            for cn, ce in self._normals:
                row = rows.add([(un, 1.0), (ue, 1.0)], -inf, lp.max_speed_m_s * self.inradius)
                cells_speed += [(row, un), (row, ue)]
                if k == 0:
                    rows_rate0.append(rows.add([(un, cn), (ue, ce)], -inf, inf))
                else:
                    rows.add([(un, cn), (ue, ce), (un - INPUTS, -cn), (ue - INPUTS, -ce)], -inf, rate_m_s)

        # The autopilot's acceleration a_k = c . x_k + d u_k within its caps (jerk: ArduPilot), soft.
        acc_cap = self.loop.max_accel_m_s2 * self.inradius
        jerk_cap = self.loop.max_jerk_m_s3 * dt * self.inradius
        c_acc, d_acc = self.c_acc, self.d_acc

        def accel(k: int, cn: float, ce: float, sign: float) -> list[tuple[int, float]]:
            out = [(self.u_col(k), sign * cn * d_acc), (self.u_col(k) + 1, sign * ce * d_acc)]
            if k > 0:
                for j in range(3):
                    out += [
                        (self.x_col(k) + j, sign * cn * c_acc[j]),
                        (self.x_col(k) + 3 + j, sign * ce * c_acc[j]),
                    ]
            return out

        # PX4's acceleration follows the setpoint's (its loop is well damped): when the tilt cap
        # is above limits.max_accel_m_s2, the setpoint rate limit already holds it.
        accel_rows = d_acc != 0.0 or self.loop.max_accel_m_s2 < lp.max_accel_m_s2
        rows_acc0, rows_jerk0 = [], []
        for k in range(N):
            slack = (self.s_col(k + 1) + 5, -1.0)
            for cn, ce in self._normals:
                if accel_rows and (k > 0 or d_acc != 0.0):
                    row = rows.add([*accel(k, cn, ce, 1.0), slack], -inf, acc_cap)
                    if k == 0:
                        rows_acc0.append(row)
                if math.isfinite(jerk_cap) and k + 1 < N:
                    row = rows.add(
                        [*accel(k + 1, cn, ce, 1.0), *accel(k, cn, ce, -1.0), slack], -inf, jerk_cap
                    )
                    if k == 0:
                        rows_jerk0.append(row)

        # The camera: what the airframe tilts into toward the car (along the reference line of
        # sight), its acceleration plus its drag, in a range, soft (the caps' slack). Per-step
        # coefficients: los . (c x + d u + drag slope v) for each axis; the drag slope is taken
        # at the reference speed of the node.
        rows_view, cells_view, view_gain, view_axis, view_is_v = [], [], [], [], []
        if self.view is not None:
            for k in range(1, N):
                slack = self.s_col(k + 1) + 6
                cells = [
                    (self.x_col(k) + 3 * axis + j, c_acc[j], axis, j == 1)
                    for axis in range(2)
                    for j in range(3)
                    if c_acc[j] != 0.0 or j == 1
                ]
                if d_acc != 0.0:
                    cells += [(self.u_col(k), d_acc, 0, False), (self.u_col(k) + 1, d_acc, 1, False)]
                for sign in (1.0, -1.0):
                    row = rows.add([*((col, 1.0) for col, _, _, _ in cells), (slack, -1.0)], -inf, inf)
                    rows_view.append(row)
                    for col, gain, axis, is_v in cells:
                        cells_view.append((row, col))
                        view_gain.append(sign * gain)
                        view_axis.append((k - 1, axis))
                        view_is_v.append(sign if is_v else 0.0)

        A = sp.csc_matrix((rows.v, (rows.r, rows.c)), shape=(len(rows.lo), n))
        A.sum_duplicates()
        A.sort_indices()
        self._A_built = A
        self._idx_d = self._data_index(A, cells_d)
        self._idx_e = self._data_index(A, cells_e)
        self._idx_speed = self._data_index(A, cells_speed)
        self._idx_view = self._data_index(A, cells_view)
        self._idx_changing = np.concatenate((self._idx_d, self._idx_e, self._idx_speed, self._idx_view))
        self._rows_view = np.array(rows_view, dtype=int)
        self._view_gain = np.array(view_gain)
        self._view_v_sign = np.array(view_is_v)
        self._view_node = np.array([k for k, _ in view_axis], dtype=int)
        self._view_axis = np.array([a for _, a in view_axis], dtype=int)
        self._lo0, self._hi0 = np.array(rows.lo), np.array(rows.hi)
        self._rows_d, self._rows_e, self._rows_min = np.array(rows_d), np.array(rows_e), np.array(rows_min)
        self._rows_band_lo, self._rows_band_hi = np.array(rows_band_lo), np.array(rows_band_hi)
        self._d_cols = self.off_d + np.arange(N)
        self._rows_rate0 = np.array(rows_rate0)
        self._rows_acc0 = np.array(rows_acc0, dtype=int)
        self._rows_jerk0 = np.array(rows_jerk0, dtype=int)

        # Cost 1/2 x'Px + q'x.
        diag, q = np.zeros(n), np.zeros(n)
        d_target = p.R + min(pp.band_target_m, p.R_max)
        d_cols = self.off_d + np.arange(N)
        e_cols = self.off_e + np.arange(N)
        s_cols = self.off_s + SLACKS * np.arange(N)
        diag[d_cols] = 2.0 * dt * pp.distance_weight
        q[d_cols] = -2.0 * dt * pp.distance_weight * d_target
        diag[e_cols] = 2.0 * dt * pp.pointing_weight
        diag[s_cols] = 2.0 * dt * pp.band_weight
        q[s_cols + 1] = 2.0 * dt * pp.band_weight * pp.band_huber_m
        q[s_cols + 2] = dt * pp.min_distance_weight
        diag[s_cols + 3] = 2.0 * dt * pp.pointing_bound_weight
        q[s_cols + 4] = 2.0 * dt * pp.pointing_bound_weight * E2_HUBER_RAD
        q[s_cols + 5] = dt * pp.caps_weight
        q[s_cols + 6] = dt * pp.view_weight
        xN = self.x_col(N)
        diag[xN + 1] = diag[xN + 4] = 2.0 * pp.terminal_velocity_weight
        # sum_k w |u_k - u_k-1|^2 (u_-1 the last command, in q): tridiagonal.
        self._w_u, self._w_r = pp.accel_weight / dt, pp.yaw_accel_weight / dt
        main, off = np.zeros(n), np.zeros(n - INPUTS)
        for j, w in ((0, self._w_u), (1, self._w_u), (2, self._w_r)):
            cols = INPUTS * np.arange(N) + j
            main[cols] = 4.0 * w
            main[cols[-1]] = 2.0 * w
            off[cols[:-1]] = -2.0 * w
        P = sp.diags([main + diag + _PROX, off], [0, INPUTS], shape=(n, n), format="csc")
        self.P = P + sp.triu(P, k=1).T  # the full symmetric matrix, for P @ z_ref
        self._q0 = q
        self._P_upper = P

    def _setup_solver(self) -> None:
        """A fresh OSQP instance (rho and warm start as built: reset() must forget them too)."""
        pp = self.pp
        self.A = self._A_built.copy()  # OSQP's scaling comes from the matrix it is set up with
        self._solver = osqp.OSQP()
        self._solver.setup(
            self._P_upper,
            self._q0,
            self.A,
            self._lo0,
            self._hi0,
            verbose=False,
            max_iter=pp.max_iter,
            time_limit=pp.solver_budget_ms / 1000.0,
            eps_abs=1e-3,
            eps_rel=1e-3,
            polishing=False,
            warm_starting=True,
            adaptive_rho=True,
            adaptive_rho_interval=25,  # fixed: OSQP's time-based default would not be deterministic
            rho=_RHO,
            check_termination=25,
        )

    @staticmethod
    def _data_index(A: sp.csc_matrix, cells: list[tuple[int, int]]) -> np.ndarray:
        """Positions in A.data of the (row, col) cells (all structurally present)."""
        out = np.empty(len(cells), dtype=np.int64)
        for i, (row, col) in enumerate(cells):
            start = A.indptr[col]
            out[i] = start + int(np.searchsorted(A.indices[start : A.indptr[col + 1]], row))
        return out

    def reset(self) -> None:
        """Forget the solver's state: its warm start and adapted rho (engage, after a fall-back)."""
        self._setup_solver()

    def _view_coefficients(self, ref: Reference) -> np.ndarray:
        """The view rows' gains on their cells: the acceleration's, plus the drag slope at the
        node's reference speed on the velocity cells."""
        speed = np.hypot(ref.states[:, 1], ref.states[:, 4])
        return self._view_gain + self._view_v_sign * self.loop.drag_slope_1_s(speed)[self._view_node]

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

    # ---- one step ----------------------------------------------------------------------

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
        pp, lp, N = self.pp, self.limit_params, self.N
        pn_ref, pe_ref, psi_ref = ref.states[:, 0], ref.states[:, 3], ref.states[:, 6]
        dn, de = car.north_m - pn_ref, car.east_m - pe_ref
        d_ref = np.maximum(np.hypot(dn, de), _MIN_LOS_M)
        nn, ne = -dn / d_ref, -de / d_ref  # d(d)/d(p): away from the car
        jn, je = de / d_ref**2, -dn / d_ref**2  # d(theta_d)/d(p)
        e2_ref = np.remainder(np.arctan2(de, dn) - yaw_now_rad - psi_ref + math.pi, 2.0 * math.pi) - math.pi
        phi = np.arctan2(ref.inputs[:, 1], ref.inputs[:, 0])[:, None] + self._face_angles[None, :]
        los = np.column_stack((-nn, -ne))  # unit, toward the car
        Ax = np.concatenate(
            (los.ravel(), np.column_stack((-jn, -je)).ravel(),
             np.stack((np.cos(phi), np.sin(phi)), axis=-1).ravel(),
             self._view_coefficients(ref) * los[self._view_node, self._view_axis])
        )  # fmt: skip
        self.A.data[self._idx_changing] = Ax

        lo, hi = self._lo0.copy(), self._hi0.copy()
        lo[self._rows_d] = hi[self._rows_d] = d_ref - nn * pn_ref - ne * pe_ref
        lo[self._rows_e] = hi[self._rows_e] = e2_ref - jn * pn_ref - je * pe_ref + psi_ref
        halfway = max(0.5 * (self.law_params.R + lp.min_distance_m), lp.min_distance_m)
        lo[self._rows_min] = np.minimum(lp.min_distance_m + car.sigma_m, halfway)
        lo[self._rows_dyn0] = hi[self._rows_dyn0] = np.concatenate(
            (self.Ad @ x0[0:3], self.Ad @ x0[3:6], self.Ady @ x0[6:8])
        )
        # The last command inside node 0's speed octagon, so that the first rate limit is feasible.
        reach = float(np.max(np.cos(phi[0]) * u_last[0] + np.sin(phi[0]) * u_last[1]))
        reach /= lp.max_speed_m_s * self.inradius
        if reach > 1.0:
            u_last = u_last / reach
        r_last = min(max(r_last, -lp.max_yaw_rate_rad_s), lp.max_yaw_rate_rad_s)
        hi[self._rows_rate0] = self._normals @ u_last + lp.max_accel_m_s2 * dt_s * self.inradius
        yaw_step = lp.max_yaw_accel_rad_s2 * dt_s
        lo[self._row_yaw0], hi[self._row_yaw0] = r_last - yaw_step, r_last + yaw_step
        a0 = self._normals @ np.array([self.c_acc @ x0[0:3], self.c_acc @ x0[3:6]])
        if len(self._rows_acc0):
            hi[self._rows_acc0] = self.loop.max_accel_m_s2 * self.inradius - a0
        if len(self._rows_jerk0):
            hi[self._rows_jerk0] = self.loop.max_jerk_m_s3 * self.dt_s * self.inradius + a0

        q = self._q0.copy()
        if self.view is not None:
            band_lo, band_hi, hold_tilt = self._view_band(car, los)
            lo[self._rows_band_lo], hi[self._rows_band_hi] = band_lo, band_hi
            aim = self.law_params.R + min(pp.band_target_m, self.law_params.R_max)
            d_target = np.clip(aim, band_lo, band_hi)
            q[self._d_cols] = -2.0 * self.dt_s * pp.distance_weight * d_target
            a_lo, a_hi = self.view.forward_accel_range(d_ref[:-1])
            # Never less tilt than keeping up with the car takes: a car the frame cannot hold at
            # this distance is caught up with, not given up; well beyond the band, no cap at all
            # (the nose-up tilt that keeps a far car in a down-tilted frame is flying away from it).
            a_hi = np.maximum(a_hi, hold_tilt[:-1])
            a_hi[d_ref[:-1] > self._view_uncapped_from_m] = math.inf
            # rows alternate: +a - s <= a_hi, then -a - s <= -a_lo
            hi[self._rows_view[0::2]] = a_hi
            hi[self._rows_view[1::2]] = -a_lo

        q[0:2] = -2.0 * self._w_u * u_last
        q[2] = -2.0 * self._w_r * r_last
        xN = self.x_col(N)
        q[xN + 1] = -2.0 * pp.terminal_velocity_weight * car.vn_m_s[-1]
        q[xN + 4] = -2.0 * pp.terminal_velocity_weight * car.ve_m_s[-1]

        z_ref = np.zeros(self.n)
        z_ref[: self.off_x] = ref.inputs.ravel()
        z_ref[self.off_x : self.off_d] = ref.states.ravel()
        z_ref[self.off_d : self.off_e] = d_ref
        z_ref[self.off_e : self.off_s] = e2_ref
        Az = self.A @ z_ref
        self._solver.update(q=q + self.P @ z_ref, l=lo - Az, u=hi - Az, Ax=Ax, Ax_idx=self._idx_changing)
        self._solver.warm_start(x=np.zeros(self.n))
        res = self._solver.solve(raise_error=False)
        status = res.info.status_val
        if status == osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED:
            return f"solver late (over {pp.solver_budget_ms:g} ms)"
        if status not in _ACCEPTED:
            return f"solver failed ({res.info.status})"
        if res.x is None or not np.all(np.isfinite(res.x)):
            return "solver returned non-finite values"
        x = z_ref + res.x
        return Plan(
            inputs=x[: INPUTS * N].reshape(N, INPUTS),
            states=x[self.off_x : self.off_d].reshape(N, STATES),
            distance_m=x[self.off_d : self.off_e],
            e2_rad=x[self.off_e : self.off_s],
            iterations=int(res.info.iter),
        )
