"""The stacked IMM bank (filters.ImmTrack) is filterpy's IMMEstimator over a CV mode and CT modes,
step for step: both flown on the same detections give the same estimates."""

from __future__ import annotations

import math

import numpy as np
import pytest
from estimator_tracks import detections, lane_change, truth_of
from filterpy.kalman import IMMEstimator

from companion.estimation.estimator import EstimatorParams, TargetEstimator
from companion.estimation.filters import CvFilter, ImmTrack, ModelNoise, _ClosedFormLikelihoodKF, _symmetric
from companion.estimation.motion_models import OMEGA, cartesian_process_noise, ct_transition
from sim_bridge.models.target import sample_track

NOISE = EstimatorParams().noise()


class _CtFilter(_ClosedFormLikelihoodKF):
    """A coordinated-turn mode on filterpy's KalmanFilter: the exact arc and its Jacobian."""

    def __init__(self, noise: ModelNoise, yaw_accel_psd_rad2_s3: float) -> None:
        super().__init__(dim_x=5, dim_z=2)
        self.noise, self.yaw_accel_psd_rad2_s3, self.dt_s = noise, yaw_accel_psd_rad2_s3, 0.0

    def predict(self, u: None = None, B: None = None, F: None = None, Q: None = None) -> None:
        x1, Fj = ct_transition(self.x, self.dt_s)
        limit = self.noise.max_yaw_rate_rad_s
        x1[OMEGA] = min(max(x1[OMEGA], -limit), limit)
        self.Q = cartesian_process_noise(self.dt_s, self.noise.ct_accel_psd_m2_s3, self.yaw_accel_psd_rad2_s3)
        self.x, self.P = x1, _symmetric(Fj @ self.P @ Fj.T + self.Q)


class _FilterpyImm:
    """The bank as it was built on filterpy's objects (before issue 22)."""

    def __init__(self, noise: ModelNoise, x: np.ndarray, P: np.ndarray) -> None:
        self.noise = noise
        self.filters = [CvFilter(noise)] + [_CtFilter(noise, q) for q in noise.ct_yaw_accel_psd_rad2_s3]
        for f in self.filters:
            f.x, f.P = x.copy(), P.copy()
        n = len(self.filters)
        M = np.full((n, n), (1.0 - noise.mode_stay_probability) / (n - 1))
        np.fill_diagonal(M, noise.mode_stay_probability)
        self.imm = IMMEstimator(self.filters, np.full(n, 1.0 / n), M)

    def predict(self, dt_s: float) -> None:
        for f in self.filters:
            f.dt_s = dt_s
        self.imm.predict()

    def update(self, z: np.ndarray, R: np.ndarray) -> None:
        for f in self.filters:
            f.H, f.R, f.dim_z = np.eye(z.size, 5), R, z.size
        self.imm.update(z)
        limit = self.noise.max_yaw_rate_rad_s
        for f in self.filters:
            f.x[OMEGA] = min(max(f.x[OMEGA], -limit), limit)
            f.P = _symmetric(f.P)
        self.imm.P = _symmetric(self.imm.P)


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(np.abs(a - b) <= 1e-9 * (1.0 + np.abs(b))))


def _fly_both(measurements: list[tuple[float, np.ndarray, np.ndarray]]) -> None:
    t0, z0, R0 = measurements[0]
    x, P = np.zeros(5), np.diag([R0[0, 0], R0[1, 1], 64.0, 64.0, 0.04])
    x[:2] = z0[:2]
    ours, ref = ImmTrack(NOISE), _FilterpyImm(NOISE, x, P)
    ours.initialise(x, P)
    t = t0
    for t_s, z, R in measurements[1:]:
        for bank in (ours, ref):
            bank.predict(t_s - t)
        assert _close(ours.x, ref.imm.x) and _close(ours.P, ref.imm.P)
        for bank in (ours, ref):
            bank.update(z, R)
        t = t_s
        assert _close(ours.mu, ref.imm.mu)
        assert _close(ours.x, ref.imm.x) and _close(ours.P, ref.imm.P)
        for i, f in enumerate(ref.filters):
            assert _close(ours.xs[i], f.x) and _close(ours.Ps[i], f.P)


@pytest.mark.parametrize("track", ["sudden_turn", "zigzag", "stop_and_go"])
def test_the_stacked_bank_is_filterpys_imm_on_position_detections(track: str) -> None:
    dets = detections(truth_of(track), seed=1)
    _fly_both(
        [
            (d.measurement.t_s, np.array([d.measurement.north, d.measurement.east]), d.measurement.cov_pos)
            for d in dets
        ]
    )


def test_the_stacked_bank_is_filterpys_imm_on_position_and_velocity_detections() -> None:
    truth = sample_track(lane_change(12.0, 60.0, 0.75), 19.0, 0.1)
    rng = np.random.default_rng(4)
    measurements = []
    for d, s in zip(detections(truth, seed=2), truth, strict=True):
        m = d.measurement
        vel = s.speed * np.array([math.cos(s.heading), math.sin(s.heading)]) + rng.normal(0.0, 0.5, 2)
        R = np.zeros((4, 4))
        R[:2, :2], R[2:, 2:] = m.cov_pos, np.eye(2) * 0.25
        measurements.append((m.t_s, np.array([m.north, m.east, *vel]), R))
    _fly_both(measurements)


def test_a_look_ahead_before_each_update_leaves_the_filter_bit_for_bit_the_same() -> None:
    """The intake predicts to a detection's time (plausibility) and the update then predicts to
    it again; the bank keeps that prediction, and the look-ahead between updates reuses the
    mixing: neither may change the filter against one that is only updated."""
    plain, looked = TargetEstimator(EstimatorParams()), TargetEstimator(EstimatorParams())
    for k, d in enumerate(detections(truth_of("zigzag"), seed=5)):
        m = d.measurement
        # the last look-ahead at the update's own time (kept), or past it (not the update's)
        for t in (m.t_s - 0.03, m.t_s + 0.02, m.t_s) if k % 2 else (m.t_s, m.t_s + 0.02):
            looked.estimate(t)
        assert plain.update(m) == looked.update(m)
        assert plain._track is not None and looked._track is not None
        (xa, Pa), (xb, Pb) = plain._track.bank.cartesian(), looked._track.bank.cartesian()
        assert np.array_equal(xa, xb) and np.array_equal(Pa, Pb)
