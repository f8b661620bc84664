"""The target estimator: detections in, the law's TargetState out. Pure: no I/O, no clock.

Detections are timestamped positions (north, east, NED m) with a 2x2 covariance, and a
velocity with its covariance when the source has one (CAMERA_TRACKING_GEO_STATUS,
FOLLOW_TARGET). The timestamp is the capture time on the caller's monotonic timeline.
The track lives at the time of the last fused detection; ``estimate(t_s)`` predicts it to
the time the setpoint will act, on a copy, so asking never changes the filter.

Around the filter bank (companion.estimation.filters) this module does what is not
filtering: validation of the input, start from the first detection, Mahalanobis gating (an
outlier is counted and leaves the track untouched), coasting and loss, out-of-order drops,
the low-speed rules (heading held and flagged invalid, turn rate reported 0) and the reset of
a non-finite track. Once there is a track, only a confirmed candidate replaces it
(companion.estimation.confirmation: M of the last N rejected detections on one
constant-velocity path), and only once the track has accepted nothing for
ConfirmationParams.quiet_s: a stream of detections that never forms a consistent path cannot
move the track, and no stream moves it while it still accepts detections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.stats import chi2

from companion.estimation.confirmation import Confirmation, ConfirmationParams
from companion.estimation.filters import CtrvTrack, ImmTrack, ModelNoise
from companion.estimation.motion_models import OMEGA, PSI, VE, VN, Matrix, V, Vector
from companion.values import Measurement, TargetState

__all__ = [
    "MODELS",
    "RESULTS",
    "Estimate",
    "EstimatorParams",
    "TargetEstimator",
    "TargetSource",
    "position_sigma_m",
    "track_lost",
    "track_quality",
]

MODELS = ("imm", "ctrv")
RESULTS = ("initialised", "accepted", "outlier", "out_of_order", "invalid", "reinitialised")


@dataclass(frozen=True, slots=True)
class EstimatorParams:
    """Estimator settings; every field is validated in __post_init__ (ValueError names it).

    The process noise below is the single tuning used by every test and by the benchmark.
    """

    model: str = "imm"  # "imm" (CV + coordinated turns) or "ctrv" (UKF); see docs/estimator.md
    # chi-square gate of a lost track and of the candidates (confirmation), in (0, 1)
    gate_probability: float = 0.999
    # chi-square gate of a live track, over the union of its modes, in (0, 1): wide, so that a
    # swerving car's detections are fused rather than rejected (docs/estimator.md)
    live_gate_probability: float = 1.0 - 1e-9
    lost_after_s: float = 1.0  # lost when no detection was accepted for this long, s
    lost_pos_sigma_m: float = 5.0  # ... or when the position 1-sigma (major axis) exceeds this, m
    reinit_distance_m: float = 10.0  # a lost track takes no detection this far off (to candidates), m
    min_speed_m_s: float = 0.5  # below this, course and turn rate are not observable, m/s
    heading_valid_sigma_rad: float = 0.15  # heading_valid needs its 1-sigma below this, rad
    # velocity_valid needs the velocity vector's RMS error (1-sigma) below this, m/s
    velocity_valid_sigma_m_s: float = 0.5
    init_speed_sigma_m_s: float = 8.0  # velocity prior of a new track, per axis, m/s
    init_yaw_rate_sigma_rad_s: float = 0.2  # turn-rate prior of a new track, rad/s
    max_yaw_rate_rad_s: float = 1.5  # turn-rate bound of the ground target, rad/s
    cv_accel_psd_m2_s3: float = 0.01  # CV mode / CTRV along-track white acceleration, m^2/s^3
    ct_accel_psd_m2_s3: float = 0.2  # CT modes' white acceleration, m^2/s^3
    # one CT mode per value: a steady turn and a turn onset, rad^2/s^3
    ct_yaw_accel_psd_rad2_s3: tuple[float, ...] = (0.003, 0.35)
    ctrv_yaw_accel_psd_rad2_s3: float = 0.05  # CTRV white yaw acceleration, rad^2/s^3
    cv_omega_sigma_rad_s: float = 0.01  # CV mode's omega spread (keeps P > 0), rad/s
    mode_stay_probability: float = 0.995  # IMM: probability a mode persists over one update

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"EstimatorParams.model must be one of {MODELS}, got {self.model!r}")
        for name in ("gate_probability", "live_gate_probability", "mode_stay_probability"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value < 1.0):
                raise ValueError(f"EstimatorParams.{name} must be in (0, 1), got {value!r}")
        for name in (
            "lost_after_s",
            "lost_pos_sigma_m",
            "reinit_distance_m",
            "min_speed_m_s",
            "heading_valid_sigma_rad",
            "velocity_valid_sigma_m_s",
            "init_speed_sigma_m_s",
            "init_yaw_rate_sigma_rad_s",
            "max_yaw_rate_rad_s",
            "cv_accel_psd_m2_s3",
            "ct_accel_psd_m2_s3",
            "ctrv_yaw_accel_psd_rad2_s3",
            "cv_omega_sigma_rad_s",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"EstimatorParams.{name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"EstimatorParams.{name} must be finite and > 0, got {value!r}")
        qs = self.ct_yaw_accel_psd_rad2_s3
        if (
            not isinstance(qs, tuple)
            or not qs
            or not all(isinstance(q, int | float) and math.isfinite(q) and q > 0.0 for q in qs)
        ):
            raise ValueError(
                "EstimatorParams.ct_yaw_accel_psd_rad2_s3 must be a non-empty tuple of finite "
                f"values > 0, got {qs!r}"
            )

    def noise(self) -> ModelNoise:
        """The part of the settings the filter banks use."""
        return ModelNoise(
            cv_accel_psd_m2_s3=self.cv_accel_psd_m2_s3,
            ct_accel_psd_m2_s3=self.ct_accel_psd_m2_s3,
            ct_yaw_accel_psd_rad2_s3=self.ct_yaw_accel_psd_rad2_s3,
            cv_omega_sigma_rad_s=self.cv_omega_sigma_rad_s,
            ctrv_yaw_accel_psd_rad2_s3=self.ctrv_yaw_accel_psd_rad2_s3,
            max_yaw_rate_rad_s=self.max_yaw_rate_rad_s,
            mode_stay_probability=self.mode_stay_probability,
            ctrv_switch_heading_sigma_rad=self.heading_valid_sigma_rad,
            ctrv_switch_speed_m_s=self.min_speed_m_s,
            init_yaw_rate_sigma_rad_s=self.init_yaw_rate_sigma_rad_s,
        )


@dataclass(frozen=True, slots=True)
class Estimate:
    """The track predicted to ``t_s``.

    ``cov`` is 5x5 over (north, east, heading, speed, yaw_rate) of the filter; the reported
    target may differ from the filter mean where the low-speed rules apply (held heading,
    turn rate 0). ``quality`` in [0, 1] falls linearly with the time since the last accepted
    detection (0 at lost_after_s) and with the position sigma (0 at lost_pos_sigma_m).
    ``velocity_valid``: the velocity vector's 1-sigma is within velocity_valid_sigma_m_s, so
    the car's motion is known while its course may not be (pulling away from a stop).
    """

    t_s: float
    target: TargetState
    cov: np.ndarray
    quality: float
    is_lost: bool
    heading_valid: bool
    last_update_s: float
    velocity_valid: bool


def _valid_cov(c: object) -> bool:
    if not isinstance(c, np.ndarray) or c.shape != (2, 2) or not np.isfinite(c).all():
        return False
    if abs(float(c[0, 1]) - float(c[1, 0])) > 1e-9 * (1.0 + float(np.abs(c).max())):
        return False
    a, b, d = float(c[0, 0]), float(c[1, 0]), float(c[1, 1])
    if c.dtype == np.float64 and 1e-100 < a < 1e100 and 1e-100 < d < 1e100 and a * d - b * b > 1e-9 * a * d:
        # positive definite by a margin that no rounding closes (no value near under- or
        # overflow), so Cholesky would succeed: it is left the cases near singular or extreme
        # (its wrapper is most of a detection's check)
        return True
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        return False
    return True


def _measurement_vectors(m: Measurement) -> tuple[Vector, Matrix] | None:
    """z and R of a detection, or None when it is not finite or its covariance is not PD."""
    try:
        t, n, e = float(m.t_s), float(m.north), float(m.east)
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(t) and math.isfinite(n) and math.isfinite(e)):
        return None
    if not _valid_cov(m.cov_pos):
        return None
    if m.vel is None:
        return np.array([n, e]), np.array(m.cov_pos, dtype=float)
    try:
        vn, ve = (float(v) for v in m.vel)
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(vn) and math.isfinite(ve)) or not _valid_cov(m.cov_vel):
        return None
    R = np.zeros((4, 4))
    R[:2, :2] = m.cov_pos
    R[2:, 2:] = m.cov_vel  # type: ignore[assignment]  # checked by _valid_cov
    return np.array([n, e, vn, ve]), R


class TargetSource(Protocol):
    """What the tracker asks of a target estimator: TargetEstimator, or a substitute with its
    interface (the evaluation's oracle)."""

    counters: dict[str, int]

    @property
    def track_time_s(self) -> float | None: ...

    def update(self, m: Measurement) -> str: ...

    def estimate(self, t_s: float) -> Estimate | None: ...

    def reset(self) -> None: ...


def position_sigma_m(P: Matrix) -> float:
    """1-sigma of the position's major axis: the larger eigenvalue of P's 2x2 position block, m."""
    a, b, c = float(P[0, 0]), float(P[0, 1]), float(P[1, 1])
    return math.sqrt(max(0.5 * (a + c) + math.hypot(0.5 * (a - c), b), 0.0))


def track_lost(p: EstimatorParams, age_s: float, pos_sigma_m: float) -> bool:
    """The loss rule: no accepted detection for lost_after_s, or the position too uncertain."""
    return age_s > p.lost_after_s or pos_sigma_m > p.lost_pos_sigma_m


def track_quality(p: EstimatorParams, age_s: float, pos_sigma_m: float) -> float:
    """Estimate.quality: 1 fresh and sharp, falling linearly to 0 at either loss bound."""
    if track_lost(p, age_s, pos_sigma_m):
        return 0.0
    return max(0.0, 1.0 - age_s / p.lost_after_s) * max(0.0, 1.0 - pos_sigma_m / p.lost_pos_sigma_m)


@dataclass(slots=True)
class _Track:
    bank: ImmTrack | CtrvTrack
    t_s: float  # time of the last fused detection (the bank's time)
    held_heading_rad: float | None = None  # last heading that was valid


def gate_statistic(bank: ImmTrack | CtrvTrack, z: Vector, R: Matrix, gate: float) -> float:
    """Squared Mahalanobis distance of a detection for the gate: the smallest over the modes,
    or the first within ``gate``.

    The validation region is the union of the modes' own gates (Bar-Shalom, Willett and Tian,
    "Tracking and Data Fusion", IMM-PDAF), not the gate of the mixed estimate: at a
    manoeuvre's onset the mixed covariance is still the straight-line mode's, and would
    reject the very detections that show the manoeuvre. The modes come likeliest first, and
    once one takes the detection the others' covariances are not computed: the union's answer
    is the same. Call after ``bank.predict``.
    """
    d2 = math.inf
    for zp, S in bank.mode_innovations(z.size == 4, R):
        y = z - zp
        d2 = min(d2, float(y.dot(np.linalg.solve(S, y))))
        if d2 <= gate:
            break
    return d2


def _velocity_variance(bank: ImmTrack | CtrvTrack) -> float:
    """E|v - v_true|^2 of the velocity vector, m^2/s^2: from the Cartesian covariance, as the
    polar one has no speed variance at v = 0 (a new track's)."""
    P = bank.cartesian()[1]
    return float(P[VN, VN] + P[VE, VE])


def _finite(x: Vector, P: Matrix) -> bool:
    # math.isfinite over the values: a third of np.isfinite's cost on arrays this small
    return all(map(math.isfinite, x.tolist())) and all(map(math.isfinite, P.ravel().tolist()))


class TargetEstimator:
    """Turns detections into the law's TargetState (see the module docstring)."""

    def __init__(
        self, params: EstimatorParams | None = None, confirmation: ConfirmationParams | None = None
    ) -> None:
        self.params = params or EstimatorParams()
        self._confirm = Confirmation(confirmation, self.params.gate_probability)
        self._noise = self.params.noise()
        # (position only, position and velocity) for a lost track and for a live one
        self._gate_lost = tuple(float(chi2.ppf(self.params.gate_probability, k)) for k in (2, 4))
        self._gate_live = tuple(float(chi2.ppf(self.params.live_gate_probability, k)) for k in (2, 4))
        self.counters: dict[str, int] = dict.fromkeys((*RESULTS, "resets"), 0)
        self._track: _Track | None = None

    @property
    def confirmation(self) -> ConfirmationParams:
        """The rule a candidate must pass to start or replace a track."""
        return self._confirm.params

    @property
    def track_time_s(self) -> float | None:
        """Time of the track's last fused detection, s (None: no track): what is not later is
        "out_of_order"."""
        return self._track.t_s if self._track is not None else None

    def reset(self) -> None:
        """Forget the track and the candidates (counters are kept: they count over the estimator's life)."""
        self._track = None
        self._confirm.clear()

    def _new_bank(self, z: Vector, R: Matrix) -> ImmTrack | CtrvTrack:
        p = self.params
        x = np.zeros(5)
        P = np.zeros((5, 5))
        x[:2] = z[:2]
        P[:2, :2] = R[:2, :2]
        if z.size == 4:
            x[2:4] = z[2:4]
            P[2:4, 2:4] = R[2:4, 2:4]
        else:
            P[2, 2] = P[3, 3] = p.init_speed_sigma_m_s**2
        P[OMEGA, OMEGA] = p.init_yaw_rate_sigma_rad_s**2
        bank: ImmTrack | CtrvTrack = ImmTrack(self._noise) if p.model == "imm" else CtrvTrack(self._noise)
        bank.initialise(x, P)
        return bank

    def _start(self, z: Vector, R: Matrix, t_s: float) -> None:
        self._track = _Track(self._new_bank(z, R), t_s)
        self._confirm.clear()  # what the old track rejected says nothing about the new one

    def _non_finite_reset(self) -> None:
        self.counters["resets"] += 1
        self._track = None

    def update(self, m: Measurement) -> str:
        """Fuse one detection; returns what happened to it (one of RESULTS), and counts it."""
        result = self._update(m)
        self.counters[result] += 1
        return result

    def _update(self, m: Measurement) -> str:
        zr = _measurement_vectors(m)
        if zr is None:
            return "invalid"
        z, R = zr
        t_s = float(m.t_s)
        track = self._track
        if track is None:
            self._start(z, R, t_s)
            return "initialised"
        if t_s <= track.t_s:
            return "out_of_order"
        bank = track.bank
        saved = bank.save()
        try:
            with np.errstate(all="ignore"):  # a non-finite result is caught just below
                bank.predict(t_s - track.t_s)
                lost = track_lost(self.params, t_s - track.t_s, position_sigma_m(bank.cartesian()[1]))
                gate = (self._gate_lost if lost else self._gate_live)[z.size == 4]
                if lost:
                    d2, far = self._lost_gate_statistic(bank, z, R)
                else:  # a live track gates over the union of its modes
                    d2, far = gate_statistic(bank, z, R, gate), False
        except (np.linalg.LinAlgError, ValueError, OverflowError):
            d2, lost = math.nan, True
        if not math.isfinite(d2):
            # the track went bad (a NaN or a non-PD covariance): start again from this detection
            self._non_finite_reset()
            self._start(z, R, t_s)
            return "reinitialised"
        if d2 > gate or far:
            bank.restore(saved)
            return self._confirm_new(track, z, R, t_s)
        try:
            with np.errstate(all="ignore"):
                bank.update(z, R)
        except (np.linalg.LinAlgError, ValueError, OverflowError):
            self._non_finite_reset()
            self._start(z, R, t_s)
            return "reinitialised"
        xp, Pp = bank.polar()
        if not _finite(xp, Pp):
            self._non_finite_reset()
            self._start(z, R, t_s)
            return "reinitialised"
        track.t_s = t_s
        if self._heading_valid(xp, Pp):
            track.held_heading_rad = float(xp[PSI])
        return "accepted"

    def _lost_gate_statistic(self, bank: ImmTrack | CtrvTrack, z: Vector, R: Matrix) -> tuple[float, bool]:
        """A lost track re-acquires only inside the narrow gate of its mixed estimate and within
        reinit_distance_m of it, else through confirmation: the squared Mahalanobis distance,
        and whether the detection is too far."""
        zp, S = bank.innovation(z.size == 4, R)
        y = z - zp
        far = float(np.hypot(*y[:2])) > self.params.reinit_distance_m
        return float(y.dot(np.linalg.solve(S, y))), far

    def _confirm_new(self, track: _Track, z: Vector, R: Matrix, t_s: float) -> str:
        """A detection the track did not take: to the candidates (companion.estimation.
        confirmation). A confirmed one replaces the track once the track has accepted nothing
        for quiet_s, never while it still does; until then the detection is an outlier."""
        if not self._confirm.offer(t_s, z[:2], R[:2, :2]):
            return "outlier"  # not later than the last one offered: a copy, or out of order
        candidate = self._confirm.confirmed(after_t_s=track.t_s)
        if candidate is None or t_s - track.t_s < self._confirm.params.quiet_s:
            return "outlier"
        x, P = candidate.state()
        self._start(x, P, candidate.t_s)
        return "reinitialised"

    def _heading_valid(self, xp: Vector, Pp: Matrix) -> bool:
        p = self.params
        return bool(
            xp[V] >= p.min_speed_m_s and math.sqrt(max(Pp[PSI, PSI], 0.0)) <= p.heading_valid_sigma_rad
        )

    def estimate(self, t_s: float) -> Estimate | None:
        """The track predicted to t_s (never before its last fused detection), or None when
        there is no track. The filter is left as it was."""
        track = self._track
        if track is None or not math.isfinite(t_s):
            return None
        p = self.params
        t_s = max(float(t_s), track.t_s)
        bank = track.bank
        saved = bank.save()
        try:
            with np.errstate(all="ignore"):  # a non-finite result is caught just below
                if t_s > track.t_s:
                    bank.predict(t_s - track.t_s)
                # the position block is the same in both states (identity rows in both
                # Jacobians), and a non-finite Cartesian P makes the polar one non-finite
                xp, Pp = bank.polar()
                velocity_var = _velocity_variance(bank)
            ok = _finite(xp, Pp)
            pos_sigma = position_sigma_m(Pp) if ok else math.nan
        except (np.linalg.LinAlgError, ValueError, OverflowError):
            ok, pos_sigma, velocity_var = False, math.nan, math.nan
        finally:
            bank.restore(saved)
        if not ok or not math.isfinite(pos_sigma):
            self._non_finite_reset()
            return None
        age_s = t_s - track.t_s
        is_lost = track_lost(self.params, age_s, pos_sigma)
        heading_valid = self._heading_valid(xp, Pp) and not is_lost
        velocity_valid = math.sqrt(max(velocity_var, 0.0)) <= p.velocity_valid_sigma_m_s and not is_lost
        north, east, heading, speed, omega = xp.tolist()
        slow = speed < p.min_speed_m_s
        # only a slow target's course is noise; a moving one keeps the filter's, flagged
        if slow and track.held_heading_rad is not None:
            heading = track.held_heading_rad
        # R_t = v/omega -> 0 with a stopped target would make the law's g equal omega_t
        limit = p.max_yaw_rate_rad_s  # np.clip's value in floats: a tenth of its cost
        yaw_rate = 0.0 if slow else min(max(omega, -limit), limit)
        quality = track_quality(p, age_s, pos_sigma)
        target = TargetState(north=north, east=east, heading=heading, speed=speed, yaw_rate=yaw_rate)
        return Estimate(
            t_s=t_s,
            target=target,
            cov=Pp,
            quality=quality,
            is_lost=is_lost,
            heading_valid=heading_valid,
            last_update_s=track.t_s,
            velocity_valid=velocity_valid,
        )
