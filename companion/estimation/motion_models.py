"""Target motion models for the estimator: transition functions, Jacobians, process noise. Pure.

Two state vectors are used (NED, units m, rad, m/s, rad/s):

- Cartesian ``[north, east, v_north, v_east, omega]`` for the IMM bank, because the IMM
  mixes states linearly, which is only sound for a state without angles;
- polar ``[north, east, psi, v, omega]`` (the law's TargetState order) for the CTRV model.

Both share the exact arc of a constant-turn motion (paper eq. 4 with v, omega held over the
step), written through two turn terms A = sin(omega T)/omega and B = (1 - cos(omega T))/omega
so that omega -> 0 goes continuously to a straight line. Headings are NED yaw: omega > 0 turns
from north towards east. Process noise is continuous white noise integrated over the step.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

N, E, VN, VE, OMEGA = 0, 1, 2, 3, 4  # Cartesian state indices
PSI, V = 2, 3  # polar state indices (north, east, omega shared)

_SERIES_BELOW = 1e-4  # |omega T| below which A, B use their Taylor series (no 0/0)
_EYE5 = np.eye(5)  # copied where a Jacobian starts as the identity: np.eye costs 6 copies' time
_CV_F = np.eye(5)
_CV_F[OMEGA, OMEGA] = 0.0


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def turn_terms(omega_rad_s: float, dt_s: float) -> tuple[float, float, float, float]:
    """A = sin(wT)/w, B = (1-cos wT)/w and their derivatives dA/dw, dB/dw."""
    w, T = omega_rad_s, dt_s
    if abs(w * T) < _SERIES_BELOW:
        return (
            T - w * w * T**3 / 6.0,
            w * T * T / 2.0,
            -w * T**3 / 3.0,
            T * T / 2.0 - w * w * T**4 / 8.0,
        )
    s, c = math.sin(w * T), math.cos(w * T)
    return s / w, (1.0 - c) / w, (T * c * w - s) / (w * w), (T * s * w - (1.0 - c)) / (w * w)


def ct_transition(x: Vector, dt_s: float) -> tuple[Vector, Matrix]:
    """Coordinated turn on the Cartesian state: the predicted state and its Jacobian F."""
    x1, F = ct_transition_lists(x.tolist(), dt_s)
    return np.array(x1), np.array(F)


def ct_transition_lists(x: list[float], dt_s: float) -> tuple[list[float], list[list[float]]]:
    """ct_transition in Python floats, for a caller that stacks several into one array."""
    n, e, vn, ve, w = x
    A, B, dA, dB = turn_terms(w, dt_s)
    s, c = math.sin(w * dt_s), math.cos(w * dt_s)
    x1 = [n + vn * A - ve * B, e + vn * B + ve * A, vn * c - ve * s, vn * s + ve * c, w]
    F = [
        [1.0, 0.0, A, -B, vn * dA - ve * dB],
        [0.0, 1.0, B, A, vn * dB + ve * dA],
        [0.0, 0.0, c, -s, -dt_s * (vn * s + ve * c)],
        [0.0, 0.0, s, c, dt_s * (vn * c - ve * s)],
        [0.0, 0.0, 0.0, 0.0, 1.0],
    ]
    return x1, F


def cv_transition_matrix(dt_s: float) -> Matrix:
    """Near-constant velocity on the Cartesian state; omega is forced to 0 (a straight-line mode)."""
    F = _CV_F.copy()
    F[N, VN] = F[E, VE] = dt_s
    return F


def cartesian_process_noise_terms(accel_psd_m2_s3: float, yaw_accel_psd_rad2_s3: float) -> np.ndarray:
    """cartesian_process_noise as coefficients: Q(T) = terms.dot(noise_powers(T)), (5, 5, 3).
    Each entry has one term, so a stack of them gives each mode's Q in one product."""
    C = np.zeros((5, 5, 3))
    q = accel_psd_m2_s3
    for pos, vel in ((N, VN), (E, VE)):
        C[pos, pos, 0] = q
        C[pos, vel, 1] = C[vel, pos, 1] = q
        C[vel, vel, 2] = q
    C[OMEGA, OMEGA, 2] = yaw_accel_psd_rad2_s3
    return C


def noise_powers(dt_s: float) -> Vector:
    """(T^3/3, T^2/2, T): what cartesian_process_noise_terms' coefficients multiply."""
    T = dt_s
    return np.array((T**3 / 3.0, T**2 / 2.0, T))


def cartesian_process_noise(dt_s: float, accel_psd_m2_s3: float, yaw_accel_psd_rad2_s3: float) -> Matrix:
    """White-noise acceleration on (north, east) and white-noise yaw acceleration on omega.

    With ``yaw_accel_psd_rad2_s3`` the omega variance grows by psd * T (a random walk); the
    CV mode passes a tiny value only to keep its P positive definite.
    """
    return cartesian_process_noise_terms(accel_psd_m2_s3, yaw_accel_psd_rad2_s3).dot(noise_powers(dt_s))


def ctrv_transition(x: Vector, dt_s: float) -> Vector:
    """Constant turn rate and velocity on the polar state (heading not wrapped here)."""
    n, e, psi, v, w = (float(s) for s in x)
    A, B, _, _ = turn_terms(w, dt_s)
    vn, ve = v * math.cos(psi), v * math.sin(psi)
    return np.array([n + vn * A - ve * B, e + vn * B + ve * A, psi + w * dt_s, v, w])


def ctrv_process_noise(
    x: Vector, dt_s: float, accel_psd_m2_s3: float, yaw_accel_psd_rad2_s3: float
) -> Matrix:
    """White-noise along-track acceleration and white-noise yaw acceleration for CTRV.

    Along-track noise is rotated into (north, east) by the current heading; the lateral
    position uncertainty comes through psi and omega, as the model intends.
    """
    T = dt_s
    cpsi, spsi = math.cos(float(x[PSI])), math.sin(float(x[PSI]))
    Q = np.zeros((5, 5))
    qa, qy = accel_psd_m2_s3, yaw_accel_psd_rad2_s3
    along = np.array([cpsi, spsi])
    Q[:2, :2] = qa * T**3 / 3.0 * np.outer(along, along)
    Q[:2, V] = Q[V, :2] = qa * T**2 / 2.0 * along
    Q[V, V] = qa * T
    Q[PSI, PSI] = qy * T**3 / 3.0
    Q[PSI, OMEGA] = Q[OMEGA, PSI] = qy * T**2 / 2.0
    Q[OMEGA, OMEGA] = qy * T
    return Q


def cartesian_to_polar(x: Vector, P: Matrix, max_heading_sigma_rad: float = math.pi) -> tuple[Vector, Matrix]:
    """[n, e, vn, ve, omega] -> [n, e, psi, v, omega] with the covariance through the Jacobian.

    At low speed the heading variance (1/v^2) is unbounded; it is capped at
    ``max_heading_sigma_rad`` by scaling its row and column together, which keeps P PSD.
    """
    vn, ve = float(x[VN]), float(x[VE])
    v = math.hypot(vn, ve)
    v_j = max(v, 1e-6)
    J = _EYE5.copy()
    J[PSI, VN], J[PSI, VE] = -ve / v_j**2, vn / v_j**2
    J[V, VN], J[V, VE] = vn / v_j, ve / v_j
    Pp = J.dot(P).dot(J.T)  # .dot: @'s product without its dispatch (filters' docstring)
    sigma_psi = math.sqrt(max(Pp[PSI, PSI], 0.0))
    if sigma_psi > max_heading_sigma_rad:
        k = max_heading_sigma_rad / sigma_psi
        Pp[PSI, :] *= k
        Pp[:, PSI] *= k
    xp = np.array([x[N], x[E], math.atan2(ve, vn), v, x[OMEGA]])
    return xp, Pp


def polar_to_cartesian(x: Vector, P: Matrix) -> tuple[Vector, Matrix]:
    """[n, e, psi, v, omega] -> [n, e, vn, ve, omega] with the covariance through the Jacobian."""
    psi, v = float(x[PSI]), float(x[V])
    c, s = math.cos(psi), math.sin(psi)
    J = _EYE5.copy()
    J[VN, PSI], J[VN, V] = -v * s, c
    J[VE, PSI], J[VE, V] = v * c, s
    return np.array([x[N], x[E], v * c, v * s, x[OMEGA]]), J.dot(P).dot(J.T)
