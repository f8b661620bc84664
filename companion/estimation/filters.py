"""The two filter banks of the target estimator, built on filterpy. Pure: no I/O, no clock.

- ``ImmTrack``: filterpy's IMMEstimator over the Cartesian state [n, e, vn, ve, omega],
  mixing one near-constant-velocity mode (omega forced to 0) with coordinated-turn modes.
- ``CtrvTrack``: filterpy's UnscentedKalmanFilter on the polar CTRV state
  [n, e, psi, v, omega], with the heading wrapped in its mean, residual and state addition.

Both offer the same small interface to ``companion.estimation.estimator``: initialise, predict(dt),
innovation (predicted measurement and its covariance, for gating) and mode_innovations (the
same per mode), update, save/restore (so
that gating and look-ahead never alter the track) and ``polar()`` (the law's 5-state with
its covariance). Measurements are linear in the Cartesian state: z = [n, e] or
[n, e, vn, ve]. Gating, loss and re-initialisation live in the estimator, not here.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import (
    IMMEstimator,
    KalmanFilter,
    MerweScaledSigmaPoints,
    UnscentedKalmanFilter,
    unscented_transform,
)

from companion.estimation.motion_models import (
    OMEGA,
    PSI,
    Matrix,
    V,
    Vector,
    cartesian_process_noise,
    cartesian_to_polar,
    ct_transition,
    ctrv_process_noise,
    ctrv_transition,
    cv_transition_matrix,
    polar_to_cartesian,
    wrap_angle,
)

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True, slots=True)
class ModelNoise:
    """Process noise and bounds shared by the banks (continuous white-noise densities)."""

    cv_accel_psd_m2_s3: float  # CV mode and CTRV along-track acceleration
    ct_accel_psd_m2_s3: float  # CT modes' acceleration
    ct_yaw_accel_psd_rad2_s3: tuple[float, ...]  # one CT mode per value
    cv_omega_sigma_rad_s: float  # keeps the CV mode's omega variance > 0
    ctrv_yaw_accel_psd_rad2_s3: float
    max_yaw_rate_rad_s: float  # omega is clipped to this (a physical bound of the car)
    mode_stay_probability: float  # IMM Markov chain diagonal, per update
    ctrv_switch_heading_sigma_rad: float  # CTRV leaves its CV start-up once psi is this good
    ctrv_switch_speed_m_s: float
    init_yaw_rate_sigma_rad_s: float  # turn-rate prior when CTRV leaves its start-up


def measurement_matrix(with_velocity: bool) -> Matrix:
    """H for z = [n, e] or [n, e, vn, ve] on the Cartesian state."""
    return np.eye(4 if with_velocity else 2, 5)


def _symmetric(P: Matrix) -> Matrix:
    return 0.5 * (P + P.T)


class _ClosedFormLikelihoodKF(KalmanFilter):
    """filterpy's KalmanFilter with the Gaussian likelihood computed from y and S directly.

    filterpy evaluates it through scipy.stats.multivariate_normal, about 100 us per call on
    this machine (bench/bench_estimator.py): more than a whole update. The IMM needs it for
    every mode on every update.
    """

    @property
    def likelihood(self) -> float:
        y = np.asarray(self.y).ravel()
        d2 = float(y @ self.SI @ y)
        S = self.S
        if y.size == 2:  # the usual position-only case, without numpy's LAPACK call overhead
            logdet = math.log(max(S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0], sys.float_info.min))
        else:
            logdet = float(np.linalg.slogdet(S)[1])
        value = math.exp(-0.5 * (d2 + logdet + y.size * _LOG_2PI))
        return max(value, sys.float_info.min)


class CvFilter(_ClosedFormLikelihoodKF):
    """Near-constant velocity mode; ``dt_s`` is set by the bank before each predict."""

    def __init__(self, noise: ModelNoise) -> None:
        super().__init__(dim_x=5, dim_z=2)
        self.noise = noise
        self.dt_s = 0.0

    def predict(self, u: None = None, B: None = None, F: None = None, Q: None = None) -> None:
        n = self.noise
        Qm = cartesian_process_noise(self.dt_s, n.cv_accel_psd_m2_s3, 0.0)
        Qm[OMEGA, OMEGA] = n.cv_omega_sigma_rad_s**2
        super().predict(F=cv_transition_matrix(self.dt_s), Q=Qm)


class CtFilter(_ClosedFormLikelihoodKF):
    """Coordinated-turn mode, an EKF: filterpy's KalmanFilter.predict is linear (x = F x), so
    the prediction is replaced by the exact arc with its Jacobian; the update stays linear."""

    def __init__(self, noise: ModelNoise, yaw_accel_psd_rad2_s3: float) -> None:
        super().__init__(dim_x=5, dim_z=2)
        self.noise = noise
        self.yaw_accel_psd_rad2_s3 = yaw_accel_psd_rad2_s3
        self.dt_s = 0.0

    def predict(self, u: None = None, B: None = None, F: None = None, Q: None = None) -> None:
        x1, Fj = ct_transition(self.x, self.dt_s)
        limit = self.noise.max_yaw_rate_rad_s
        x1[OMEGA] = min(max(x1[OMEGA], -limit), limit)
        self.F = Fj
        self.Q = cartesian_process_noise(self.dt_s, self.noise.ct_accel_psd_m2_s3, self.yaw_accel_psd_rad2_s3)
        self.x = x1
        self.P = _symmetric(Fj @ self.P @ Fj.T + self.Q)
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()


class ImmTrack:
    """IMM over CV + CT modes on [n, e, vn, ve, omega]; speed, course and turn rate are read
    from the mixed estimate."""

    def __init__(self, noise: ModelNoise) -> None:
        self.noise = noise
        self.filters: list[CvFilter | CtFilter] = [CvFilter(noise)] + [
            CtFilter(noise, q) for q in noise.ct_yaw_accel_psd_rad2_s3
        ]
        n_modes = len(self.filters)
        stay = noise.mode_stay_probability
        self._M = np.full((n_modes, n_modes), (1.0 - stay) / (n_modes - 1))
        np.fill_diagonal(self._M, stay)
        self.imm: IMMEstimator | None = None

    def initialise(self, x: Vector, P: Matrix) -> None:
        for f in self.filters:
            f.x = x.copy()
            f.P = P.copy()
        n_modes = len(self.filters)
        self.imm = IMMEstimator(self.filters, np.full(n_modes, 1.0 / n_modes), self._M)

    def predict(self, dt_s: float) -> None:
        for f in self.filters:
            f.dt_s = dt_s
        assert self.imm is not None
        self.imm.predict()

    def innovation(self, with_velocity: bool, R: Matrix) -> tuple[Vector, Matrix]:
        assert self.imm is not None
        H = measurement_matrix(with_velocity)
        return H @ self.imm.x, H @ self.imm.P @ H.T + R

    def mode_innovations(self, with_velocity: bool, R: Matrix) -> Iterator[tuple[Vector, Matrix]]:
        """Each mode's predicted measurement and its covariance (the modes' own gates), the
        likeliest mode first, each computed only when asked for."""
        assert self.imm is not None
        H = measurement_matrix(with_velocity)
        for i in np.argsort(-self.imm.mu, kind="stable"):
            f = self.filters[i]
            yield H @ f.x, H @ f.P @ H.T + R

    def update(self, z: Vector, R: Matrix) -> None:
        H = measurement_matrix(z.size == 4)
        for f in self.filters:
            f.H, f.R, f.dim_z = H, R, z.size
        assert self.imm is not None
        self.imm.update(z)
        limit = self.noise.max_yaw_rate_rad_s
        for f in self.filters:
            f.x[OMEGA] = min(max(f.x[OMEGA], -limit), limit)
            f.P = _symmetric(f.P)
        self.imm.P = _symmetric(self.imm.P)

    def save(self) -> list[tuple[Vector, Matrix]]:
        assert self.imm is not None
        return [(f.x.copy(), f.P.copy()) for f in self.filters] + [(self.imm.x.copy(), self.imm.P.copy())]

    def restore(self, saved: list[tuple[Vector, Matrix]]) -> None:
        assert self.imm is not None
        for f, (x, P) in zip(self.filters, saved[:-1], strict=True):
            f.x, f.P = x, P
        self.imm.x, self.imm.P = saved[-1]

    def cartesian(self) -> tuple[Vector, Matrix]:
        assert self.imm is not None
        return self.imm.x, self.imm.P

    def polar(self) -> tuple[Vector, Matrix]:
        return cartesian_to_polar(*self.cartesian())


def _ctrv_mean(sigmas: Matrix, Wm: Vector) -> Vector:
    """Weighted mean of sigma points with the heading averaged on the circle."""
    x = Wm @ sigmas
    x[PSI] = math.atan2(float(Wm @ np.sin(sigmas[:, PSI])), float(Wm @ np.cos(sigmas[:, PSI])))
    return x


def _ctrv_residual(a: Vector, b: Vector) -> Vector:
    d = np.subtract(a, b)
    d[PSI] = wrap_angle(float(d[PSI]))
    return d


def _ctrv_add(x: Vector, dx: Vector) -> Vector:
    s = np.add(x, dx)
    s[PSI] = wrap_angle(float(s[PSI]))
    return s


def _h_position(x: Vector) -> Vector:
    return x[:2].copy()


def _h_position_velocity(x: Vector) -> Vector:
    return np.array([x[0], x[1], x[V] * math.cos(x[PSI]), x[V] * math.sin(x[PSI])])


class CtrvTrack:
    """CTRV on a UKF. It starts as the CV filter alone (same tuning as the IMM's CV mode):
    from position-only detections the heading is unobservable until the target has moved,
    and a polar filter started at v = 0 cannot learn a direction (its Jacobian in psi is
    v times zero). It switches to the UKF once speed and heading are determined."""

    def __init__(self, noise: ModelNoise) -> None:
        self.noise = noise
        self.startup: CvFilter | None = None
        points = MerweScaledSigmaPoints(5, alpha=1.0, beta=2.0, kappa=0.0, subtract=_ctrv_residual)
        self.ukf = UnscentedKalmanFilter(
            dim_x=5,
            dim_z=2,
            dt=0.0,
            hx=_h_position,
            fx=ctrv_transition,
            points=points,
            x_mean_fn=_ctrv_mean,
            residual_x=_ctrv_residual,
            state_add=_ctrv_add,
        )

    def initialise(self, x: Vector, P: Matrix) -> None:
        self.startup = CvFilter(self.noise)
        self.startup.x, self.startup.P = x.copy(), P.copy()
        self._maybe_leave_startup()

    def _maybe_leave_startup(self) -> None:
        assert self.startup is not None
        xp, Pp = cartesian_to_polar(self.startup.x, self.startup.P)
        n = self.noise
        if xp[V] > n.ctrv_switch_speed_m_s and math.sqrt(Pp[PSI, PSI]) < (n.ctrv_switch_heading_sigma_rad):
            # the CV mode's omega is 0 by construction: give the turn rate its prior back
            Pp[OMEGA, :] = Pp[:, OMEGA] = 0.0
            Pp[OMEGA, OMEGA] = n.init_yaw_rate_sigma_rad_s**2
            self.ukf.x, self.ukf.P = xp, Pp
            self.startup = None

    def predict(self, dt_s: float) -> None:
        if self.startup is not None:
            self.startup.dt_s = dt_s
            self.startup.predict()
            return
        n = self.noise
        self.ukf.Q = ctrv_process_noise(self.ukf.x, dt_s, n.cv_accel_psd_m2_s3, n.ctrv_yaw_accel_psd_rad2_s3)
        self.ukf.predict(dt=dt_s)
        self._constrain()

    def innovation(self, with_velocity: bool, R: Matrix) -> tuple[Vector, Matrix]:
        if self.startup is not None:
            H = measurement_matrix(with_velocity)
            return H @ self.startup.x, H @ self.startup.P @ H.T + R
        hx = _h_position_velocity if with_velocity else _h_position
        sigmas_h = np.array([hx(s) for s in self.ukf.sigmas_f])
        zp, S = unscented_transform(sigmas_h, self.ukf.Wm, self.ukf.Wc, R)
        return zp, S

    def mode_innovations(self, with_velocity: bool, R: Matrix) -> Iterator[tuple[Vector, Matrix]]:
        """One model: its own innovation."""
        yield self.innovation(with_velocity, R)

    def update(self, z: Vector, R: Matrix) -> None:
        if self.startup is not None:
            self.startup.update(z, R=R, H=measurement_matrix(z.size == 4))
            self.startup.P = _symmetric(self.startup.P)
            self._maybe_leave_startup()
            return
        hx = _h_position_velocity if z.size == 4 else _h_position
        self.ukf.update(z, R=R, hx=hx)
        self._constrain()

    def _constrain(self) -> None:
        """v >= 0 (a negative speed is the same motion with psi + pi), |omega| bounded, P sym."""
        x, P = self.ukf.x, self.ukf.P
        if x[V] < 0.0:
            x[V] = -x[V]
            x[PSI] = wrap_angle(float(x[PSI]) + math.pi)
            P[V, :] *= -1.0
            P[:, V] *= -1.0
        limit = self.noise.max_yaw_rate_rad_s
        x[OMEGA] = min(max(x[OMEGA], -limit), limit)
        self.ukf.P = _symmetric(P)

    def save(self) -> tuple[Vector, Matrix, Matrix, bool]:
        if self.startup is not None:
            return self.startup.x.copy(), self.startup.P.copy(), np.empty(0), True
        return self.ukf.x.copy(), self.ukf.P.copy(), self.ukf.sigmas_f.copy(), False

    def restore(self, saved: tuple[Vector, Matrix, Matrix, bool]) -> None:
        x, P, sigmas, in_startup = saved
        if in_startup:
            assert self.startup is not None
            self.startup.x, self.startup.P = x, P
        else:
            self.ukf.x, self.ukf.P, self.ukf.sigmas_f = x, P, sigmas

    def cartesian(self) -> tuple[Vector, Matrix]:
        if self.startup is not None:
            return self.startup.x, self.startup.P
        return polar_to_cartesian(self.ukf.x, self.ukf.P)

    def polar(self) -> tuple[Vector, Matrix]:
        if self.startup is not None:
            return cartesian_to_polar(self.startup.x, self.startup.P)
        return self.ukf.x.copy(), self.ukf.P.copy()
