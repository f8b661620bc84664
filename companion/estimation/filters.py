"""The two filter banks of the target estimator, built on filterpy. Pure: no I/O, no clock.

- ``ImmTrack``: the IMM of filterpy's IMMEstimator over the Cartesian state
  [n, e, vn, ve, omega], mixing one near-constant-velocity mode (omega forced to 0) with
  coordinated-turn modes, its modes stacked and stepped together (its docstring says why).
- ``CtrvTrack``: filterpy's UnscentedKalmanFilter on the polar CTRV state
  [n, e, psi, v, omega], with the heading wrapped in its mean, residual and state addition.

Both offer the same small interface to ``companion.estimation.estimator``: initialise, predict(dt),
innovation (predicted measurement and its covariance, for gating) and mode_innovations (the
same per mode), update, save/restore (so
that gating and look-ahead never alter the track) and ``polar()`` (the law's 5-state with
its covariance). Measurements are linear in the Cartesian state: z = [n, e] or
[n, e, vn, ve]. Gating, loss and re-initialisation live in the estimator, not here.

Products of 2-D arrays on the step's path are written ``a.dot(b)``: the same BLAS product as
``a @ b``, to the bit, without numpy's matmul-ufunc dispatch, which on 5x5 costs about 1 us a
call here, as much as the arithmetic (docs/benchmarks.md, issue 22).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import (
    KalmanFilter,
    MerweScaledSigmaPoints,
    UnscentedKalmanFilter,
    unscented_transform,
)
from numpy.typing import NDArray

from companion.estimation.motion_models import (
    OMEGA,
    PSI,
    Matrix,
    V,
    Vector,
    cartesian_process_noise,
    cartesian_process_noise_terms,
    cartesian_to_polar,
    ct_transition_lists,
    ctrv_process_noise,
    ctrv_transition,
    cv_transition_matrix,
    noise_powers,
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


class ImmTrack:
    """IMM over CV + CT modes on [n, e, vn, ve, omega]; speed, course and turn rate are read
    from the mixed estimate.

    The algorithm is filterpy's IMMEstimator over a CvFilter and coordinated-turn EKFs on
    KalmanFilter, step for step and in its names (mu, M, cbar, omega, likelihood): the mixing,
    each mode's predict (CvFilter's F x, the CT modes' exact arc and Jacobian), each mode's
    KalmanFilter.update (Joseph form, the closed-form likelihood), the mode probabilities and
    the combined estimate. Why it is not those objects: they take the modes one at a time in
    Python (an outer product per pair of modes to mix, four state copies per
    KalmanFilter.update), and with three modes that bookkeeping was two thirds of an update,
    450-650 us against a 300 us budget (issue 22, docs/benchmarks.md). Here the modes are
    stacked, ``xs`` (n, 5) and ``Ps`` (n, 5, 5), and each step is a few array operations over
    all of them. tests/test_estimator_imm.py flies it against filterpy's IMMEstimator on the
    same detections and asks for the same estimates.

    Every step replaces the arrays instead of writing into them, so ``save`` is the references
    and ``restore`` puts them back: the gate's trial and ``estimate``'s look-ahead copy nothing;
    and the caches of ``predict`` can be keyed by the posterior's ``xs`` itself.
    """

    def __init__(self, noise: ModelNoise) -> None:
        self.noise = noise
        yaw_psds = noise.ct_yaw_accel_psd_rad2_s3
        n_modes = 1 + len(yaw_psds)  # mode 0 is CV, then one CT mode per yaw-acceleration PSD
        stay = noise.mode_stay_probability
        self.M = np.full((n_modes, n_modes), (1.0 - stay) / (n_modes - 1))
        np.fill_diagonal(self.M, stay)
        self._q_terms = self._process_noise_terms()
        self.mu = np.full(n_modes, 1.0 / n_modes)
        self.cbar, self.omega = self._mixing_probabilities(self.mu)
        self._eyes = np.tile(np.eye(5), (n_modes, 1, 1))
        self.xs = np.zeros((n_modes, 5))
        self.Ps = np.zeros((n_modes, 5, 5))
        self.x, self.P = np.zeros(5), np.zeros((5, 5))
        # caches keyed by the posterior's xs (arrays are replaced, never written into)
        self._mixed: tuple[Matrix, Matrix, NDArray[np.float64]] | None = None
        self._last_prediction: (
            tuple[Matrix, float, tuple[Matrix, NDArray[np.float64], Vector, Matrix]] | None
        ) = None

    def initialise(self, x: Vector, P: Matrix) -> None:
        n_modes = self.M.shape[0]
        self.mu = np.full(n_modes, 1.0 / n_modes)
        self.cbar, self.omega = self._mixing_probabilities(self.mu)
        self.xs = np.tile(x, (n_modes, 1))
        self.Ps = np.tile(P, (n_modes, 1, 1))
        self.x, self.P = self._combined(self.mu, self.xs, self.Ps)

    def _mixing_probabilities(self, mu: Vector) -> tuple[Vector, Matrix]:
        """cbar[j] = P(mode j next), omega[i, j] = P(mode i now | mode j next)."""
        cbar = mu.dot(self.M)
        return cbar, self.M * mu[:, None] / cbar

    @staticmethod
    def _combined(w: Vector, xs: Matrix, Ps: NDArray[np.float64]) -> tuple[Vector, Matrix]:
        """The Gaussian mixture's mean and covariance, weights w over the modes."""
        x = w.dot(xs)
        d = xs - x
        return x, (d.T * w).dot(d) + w.dot(Ps.reshape(w.size, 25)).reshape(5, 5)

    def predict(self, dt_s: float) -> None:
        """IMMEstimator.predict: mix, then each mode's own prediction, then combine with mu.

        The mixed starts depend on the posterior only, and the look-ahead asks for many
        predictions of one posterior (each 50 Hz step, and the plausibility check at the very
        time the update then predicts to): the mixing is done once per posterior, and the last
        prediction is kept with the time step it was for.
        """
        posterior = self.xs
        last = self._last_prediction
        if last is not None and last[0] is posterior and last[1] == dt_s:
            self.xs, self.Ps, self.x, self.P = last[2]
            return
        if self._mixed is None or self._mixed[0] is not posterior:
            self._mixed = (posterior, *self._mixed_starts())
        _, x0, P0 = self._mixed
        F_cv = cv_transition_matrix(dt_s)  # CvFilter: x = F x, omega forced to 0
        rows: list[Vector | list[float]] = [F_cv.dot(x0[0])]
        jacobians: list[Matrix | list[list[float]]] = [F_cv]
        limit = self.noise.max_yaw_rate_rad_s
        for x in x0[1:].tolist():  # CtFilter: the exact arc and its Jacobian, in floats
            x1, F = ct_transition_lists(x, dt_s)
            x1[OMEGA] = min(max(x1[OMEGA], -limit), limit)
            rows.append(x1)
            jacobians.append(F)
        xs, Fs = np.array(rows), np.array(jacobians)  # one array each, not one per mode
        Q = self._process_noise(dt_s)
        self.xs = xs
        self.Ps = _symmetric_stack(Fs @ P0 @ Fs.transpose(0, 2, 1) + Q)
        self.x, self.P = self._combined(self.mu, xs, self.Ps)
        self._last_prediction = (posterior, dt_s, (self.xs, self.Ps, self.x, self.P))

    def _mixed_starts(self) -> tuple[Matrix, NDArray[np.float64]]:
        """Each mode's mixed start (x0_j, P0_j): the omega[:, j]-weighted mixture of the modes."""
        w = self.omega  # w[i, j]: mode i's share in mode j's starting point
        x0 = w.T.dot(self.xs)  # (n, 5)
        d = self.xs[None, :, :] - x0[:, None, :]  # d[j, i] = x_i - x0_j
        n_modes = w.shape[0]
        P0 = (d.transpose(0, 2, 1) * w.T[:, None, :]) @ d + w.T.dot(self.Ps.reshape(n_modes, 25)).reshape(
            n_modes, 5, 5
        )
        return x0, P0

    def _process_noise_terms(self) -> Matrix:
        """Each mode's Q (cartesian_process_noise_terms with its PSDs, and CV's fixed omega
        variance as a constant term) as coefficients of (T^3/3, T^2/2, T, 1), one row per entry
        of the (n, 5, 5) stack."""
        n = self.noise
        modes = [cartesian_process_noise_terms(n.cv_accel_psd_m2_s3, 0.0)]
        modes += [cartesian_process_noise_terms(n.ct_accel_psd_m2_s3, q) for q in n.ct_yaw_accel_psd_rad2_s3]
        C = np.concatenate((np.stack(modes), np.zeros((len(modes), 5, 5, 1))), axis=3)
        C[0, OMEGA, OMEGA, 3] = n.cv_omega_sigma_rad_s**2
        return C.reshape(-1, 4)

    def _process_noise(self, dt_s: float) -> NDArray[np.float64]:
        """Each mode's Q at dt_s: one product with the terms, not a Q built entry by entry
        (a third of the cost); each entry has one term, so cartesian_process_noise's numbers."""
        return self._q_terms.dot(np.append(noise_powers(dt_s), 1.0)).reshape(-1, 5, 5)

    def innovation(self, with_velocity: bool, R: Matrix) -> tuple[Vector, Matrix]:
        k = 4 if with_velocity else 2  # H = measurement_matrix(with_velocity): the first k states
        return self.x[:k], self.P[:k, :k] + R

    def mode_innovations(self, with_velocity: bool, R: Matrix) -> Iterator[tuple[Vector, Matrix]]:
        """Each mode's predicted measurement and its covariance (the modes' own gates), the
        likeliest mode first, each computed only when asked for."""
        k = 4 if with_velocity else 2
        for i in np.argsort(-self.mu, kind="stable"):
            yield self.xs[i, :k], self.Ps[i, :k, :k] + R

    def update(self, z: Vector, R: Matrix) -> None:
        """IMMEstimator.update: each mode's KalmanFilter.update, the mode probabilities from
        their likelihoods, the combined estimate; then omega clipped and P made symmetric."""
        k = z.size  # H selects the first k states: H x = x[:k], P H' = P[:, :, :k]
        y = z - self.xs[:, :k]
        PHT = self.Ps[:, :, :k]
        S = self.Ps[:, :k, :k] + R
        SI = np.linalg.inv(S)
        K = PHT @ SI
        xs = self.xs + (K @ y[:, :, None])[:, :, 0]
        I_KH = self._eyes.copy()
        I_KH[:, :, :k] -= K
        Kt = K.transpose(0, 2, 1)
        Ps = I_KH @ self.Ps @ I_KH.transpose(0, 2, 1) + K @ R @ Kt
        mu = self.cbar * _likelihoods(y, S, SI)
        mu /= np.sum(mu)
        self.mu = mu
        self.cbar, self.omega = self._mixing_probabilities(mu)
        x, P = self._combined(mu, xs, Ps)
        limit = self.noise.max_yaw_rate_rad_s
        xs[:, OMEGA] = np.minimum(np.maximum(xs[:, OMEGA], -limit), limit)
        self.xs, self.Ps = xs, _symmetric_stack(Ps)
        self.x, self.P = x, _symmetric(P)

    def save(self) -> tuple[object, ...]:
        return self.xs, self.Ps, self.x, self.P, self.mu, self.cbar, self.omega

    def restore(self, saved: tuple[object, ...]) -> None:
        self.xs, self.Ps, self.x, self.P, self.mu, self.cbar, self.omega = saved  # type: ignore[assignment]

    def cartesian(self) -> tuple[Vector, Matrix]:
        return self.x, self.P

    def polar(self) -> tuple[Vector, Matrix]:
        return cartesian_to_polar(*self.cartesian())


def _symmetric_stack(Ps: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (Ps + Ps.transpose(0, 2, 1))


def _likelihoods(y: Matrix, S: NDArray[np.float64], SI: NDArray[np.float64]) -> Vector:
    """Each mode's Gaussian likelihood of its innovation y (n, k) with covariance S: the
    closed form of _ClosedFormLikelihoodKF.likelihood, for all modes at once."""
    d2 = np.einsum("ni,nij,nj->n", y, SI, y)
    if y.shape[1] == 2:
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        logdet = np.log(np.maximum(det, sys.float_info.min))
    else:
        logdet = np.linalg.slogdet(S)[1]
    value = np.exp(-0.5 * (d2 + logdet + y.shape[1] * _LOG_2PI))
    return np.maximum(value, sys.float_info.min)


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
