"""Synthetic detection tracks for the estimator's tests and benchmark (one source for both).

The truth comes from the plant's code (sim_bridge.models.target), not the estimator's; detections
are the truth at 15 Hz (or the rate asked for) plus seeded noise, with optional dropouts, latency
and outliers. ``image_detections`` goes through the app's image path instead: the plant's camera
projects the car into a fixed camera on a following vehicle, and
companion.estimation.detections puts the pixel back on the ground from an attitude with noise,
so the position noise grows with range as it does in flight.
``run`` feeds them to a TargetEstimator the way the app does (a detection is fused when it
arrives, the estimate is asked for "now") and records the errors at every tick.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from companion.estimation import detections as app_detections
from companion.estimation.estimator import EstimatorParams, TargetEstimator
from companion.values import CameraConfig, Measurement, VehiclePose
from sim_bridge.models.camera import Camera, project
from sim_bridge.models.gimbal import GimbalPose
from sim_bridge.models.target import Segment, TargetModel, TargetTruth, sample_track
from sim_bridge.models.vehicle import VehicleState

RATE_HZ = 15.0
DT_S = 1.0 / RATE_HZ
POS_SIGMA_M = 0.5
TURN_START_S = 10.0  # sudden_turn: straight before, 30 deg/s after
ZIGZAG_RATE_RAD_S = math.radians(45.0)
OCCLUSION_S = (8.0, 13.0)  # occlusion: target hidden over this span


def straight() -> TargetModel:
    """Paper case 1: 5 m/s on a straight line at course pi/4."""
    return TargetModel(20.0, 0.0, math.pi / 4, [Segment(20.0, 5.0)])


def sudden_turn() -> TargetModel:
    """Paper case 2: 5 m/s north, then a sudden turn at 30 deg/s."""
    return TargetModel(20.0, 0.0, 0.0, [Segment(TURN_START_S, 5.0), Segment(10.0, 5.0, math.radians(30.0))])


def zigzag() -> TargetModel:
    """5 m/s, +-45 deg/s switching every 3 s after 4 s straight."""
    legs = [Segment(4.0, 5.0)]
    for k in range(4):
        legs.append(Segment(3.0, 5.0, ZIGZAG_RATE_RAD_S * (1 if k % 2 == 0 else -1)))
    return TargetModel(0.0, 0.0, 0.0, legs)


def stop_and_go() -> TargetModel:
    """5 m/s, brake at 2 m/s^2 to a 4 s stop, then back to 5 m/s at 2 m/s^2."""
    return TargetModel(
        0.0,
        0.0,
        math.radians(60.0),
        [Segment(6.0, 5.0), Segment(6.5, 0.0, accel=2.0), Segment(8.0, 5.0, accel=2.0)],
    )


def acceleration() -> TargetModel:
    """At rest for 3 s, then 0 -> 15 m/s at 2 m/s^2 (7.5 s), then 15 m/s."""
    return TargetModel(
        0.0,
        0.0,
        math.radians(-120.0),
        [Segment(3.0, 0.0), Segment(12.0, 15.0, accel=2.0)],
        initial_speed=0.0,
    )


def occlusion() -> TargetModel:
    """5 m/s with a gentle 10 deg/s turn, hidden for 5 s."""
    a, b = OCCLUSION_S
    w = math.radians(10.0)
    return TargetModel(
        0.0,
        0.0,
        math.radians(170.0),
        [Segment(a, 5.0, w), Segment(b - a, 5.0, w, visible=False), Segment(7.0, 5.0, w)],
    )


def _double_lane_change(speed_m_s: float, yaw_rate_deg_s: float, leg_s: float) -> list[Segment]:
    """Out and back into the lane: +w for leg_s, -w for 2 leg_s, +w for leg_s (heading back to 0)."""
    w = math.radians(yaw_rate_deg_s)
    return [Segment(leg_s, speed_m_s, w), Segment(2.0 * leg_s, speed_m_s, -w), Segment(leg_s, speed_m_s, w)]


def lane_change(speed_m_s: float, yaw_rate_deg_s: float, leg_s: float) -> TargetModel:
    """An evasive car: 6 s straight, a double lane change, 3 s straight, the mirrored one, 4 s on."""
    legs = [Segment(6.0, speed_m_s), *_double_lane_change(speed_m_s, yaw_rate_deg_s, leg_s)]
    legs += [Segment(3.0, speed_m_s), *_double_lane_change(speed_m_s, -yaw_rate_deg_s, leg_s)]
    legs.append(Segment(4.0, speed_m_s))
    return TargetModel(0.0, 0.0, math.radians(30.0), legs)


def lane_change_12() -> TargetModel:
    """12 m/s, +-60 deg/s (0.75 s, 1.5 s, 0.75 s): scenarios/suite/lane-change-12ms-60dps.toml's car."""
    return lane_change(12.0, 60.0, 0.75)


def lane_change_8() -> TargetModel:
    """8 m/s, +-40 deg/s (1 s, 2 s, 1 s): scenarios/suite/lane-change-8ms-40dps.toml's car."""
    return lane_change(8.0, 40.0, 1.0)


def brake_in_curve() -> TargetModel:
    """11 m/s into a 30 deg/s curve, braking at 6 m/s^2 to 2 m/s in it, out at 3 m/s^2 to 8 m/s."""
    w = math.radians(30.0)
    legs = [Segment(6.0, 11.0), Segment(4.0, 2.0, w, accel=6.0), Segment(2.0, 2.0, w),
            Segment(6.0, 8.0, accel=3.0)]  # fmt: skip
    return TargetModel(0.0, 0.0, math.radians(-45.0), legs)


TRACKS: dict[str, tuple[Callable[[], TargetModel], float]] = {
    "straight": (straight, 20.0),
    "sudden_turn": (sudden_turn, 20.0),
    "zigzag": (zigzag, 16.0),
    "stop_and_go": (stop_and_go, 20.0),
    "acceleration": (acceleration, 18.0),
    "occlusion": (occlusion, 20.0),
    "lane_change_8": (lane_change_8, 21.0),
    "lane_change_12": (lane_change_12, 19.0),
    "brake_in_curve": (brake_in_curve, 18.0),
}


@dataclass(frozen=True, slots=True)
class Degradation:
    """What goes wrong with the detections (all off by default)."""

    dropout: float = 0.0  # probability a detection is missing
    latency_s: float = 0.0  # arrival after capture
    outlier: float = 0.0  # probability a detection is a false hit
    outlier_range_m: tuple[float, float] = (20.0, 50.0)  # false hit's distance from the truth


DEGRADED = Degradation(dropout=0.2, latency_s=0.1, outlier=0.05)


@dataclass(frozen=True, slots=True)
class Detection:
    arrival_s: float
    measurement: Measurement
    is_outlier: bool


def truth_of(track: str, rate_hz: float = RATE_HZ) -> list[TargetTruth]:
    make, duration_s = TRACKS[track]
    return sample_track(make(), duration_s, 1.0 / rate_hz)


def detections(truth: list[TargetTruth], seed: int, deg: Degradation = Degradation()) -> list[Detection]:
    """Noisy detections of the visible truth samples, in arrival order."""
    rng = np.random.default_rng(seed)
    cov = np.eye(2) * POS_SIGMA_M**2
    out = []
    for s in truth:
        noise = rng.normal(0.0, POS_SIGMA_M, 2)
        drop = rng.random() < deg.dropout
        false_hit = rng.random() < deg.outlier
        bearing = rng.uniform(-math.pi, math.pi)
        dist = rng.uniform(*deg.outlier_range_m)
        if not s.visible or drop:
            continue
        n, e = s.north + noise[0], s.east + noise[1]
        if false_hit:
            n, e = s.north + dist * math.cos(bearing), s.east + dist * math.sin(bearing)
        m = Measurement(t_s=s.t_s, north=n, east=e, cov_pos=cov)
        out.append(Detection(s.t_s + deg.latency_s, m, false_hit))
    return out


# The image path: the suite's camera (scenarios/suite, companion.evaluation.manoeuvres._SUITE_CAMERA),
# fixed to the nose of a vehicle that follows the car at R, and the app's default calibration.
IMAGE_CAMERA = Camera(source="image", rate_hz=10.0, latency_s=0.08, noise_px=2.0, hfov_deg=80.0,
                      vfov_deg=50.0, pan_deg=0.0, tilt_deg=45.0)  # fmt: skip
APP_CAMERA = CameraConfig(hfov_deg=80.0, vfov_deg=50.0, tilt_deg=45.0, noise_px=2.0, attitude_noise_deg=1.0)
FOLLOW_R_M = 10.0
FOLLOW_ALT_M = 10.0
FOLLOW_GAIN_1_S = 1.0  # velocity command per metre off the station behind the car, 1/s
FOLLOW_TAU_S = 0.5  # the vehicle's velocity loop: acceleration = velocity error / tau
FOLLOW_MAX_ACCEL_M_S2 = 5.0  # the suite's airframe (scenarios/suite: max_accel)
_VEHICLE_DT_S = 0.02  # 50 Hz, the autopilot's state rate
_G = 9.81


def _follower(
    car: TargetModel, duration_s: float, follow_r_m: float = FOLLOW_R_M
) -> list[tuple[TargetTruth, VehicleState]]:
    """The car and a multicopter holding station R behind it at 50 Hz: the car's velocity fed
    forward plus a proportional pull to the station, through a velocity loop with bounded
    acceleration; nose on the car, tilted by its acceleration as a multicopter is."""
    truth = sample_track(car, duration_s, _VEHICLE_DT_S)

    def station(s: TargetTruth) -> np.ndarray:
        return np.array([s.north, s.east]) - follow_r_m * np.array([math.cos(s.heading), math.sin(s.heading)])

    def car_velocity(s: TargetTruth) -> np.ndarray:
        return s.speed * np.array([math.cos(s.heading), math.sin(s.heading)])

    pos, vel = station(truth[0]), car_velocity(truth[0])
    out = []
    for s in truth:
        cmd = car_velocity(s) + FOLLOW_GAIN_1_S * (station(s) - pos)
        acc = (cmd - vel) / FOLLOW_TAU_S
        norm = float(np.hypot(*acc))
        if norm > FOLLOW_MAX_ACCEL_M_S2:
            acc *= FOLLOW_MAX_ACCEL_M_S2 / norm
        yaw = math.atan2(s.east - pos[1], s.north - pos[0])
        fwd = acc[0] * math.cos(yaw) + acc[1] * math.sin(yaw)
        right = -acc[0] * math.sin(yaw) + acc[1] * math.cos(yaw)
        v = VehicleState(north=float(pos[0]), east=float(pos[1]), down=-FOLLOW_ALT_M,
                         roll=math.atan2(right, _G), pitch=-math.atan2(fwd, _G), yaw=yaw)  # fmt: skip
        out.append((s, v))
        vel = vel + acc * _VEHICLE_DT_S
        pos = pos + vel * _VEHICLE_DT_S
    return out


def image_detections(
    car: TargetModel,
    duration_s: float,
    seed: int,
    follow_r_m: float = FOLLOW_R_M,
    cam: Camera = IMAGE_CAMERA,
    app_cam: CameraConfig = APP_CAMERA,
) -> tuple[list[TargetTruth], list[Detection]]:
    """The car seen by the camera of a follower follow_r_m behind it, at cam.rate_hz, as the app
    turns it into measurements.

    The plant's camera model projects the car's ground point (pixel noise cam.noise_px); the
    app's detections module puts it back on the ground from the attitude the autopilot reports,
    which is off by app_cam.attitude_noise_deg (1 sigma, each axis), the capture time known
    (from the gimbal's time stamp) and the detection arriving cam.latency_s later. Frames where
    the car is outside the picture are missing. Returns the truth at the frame times and the
    detections in arrival order.
    """
    rng = np.random.default_rng(seed)
    every = round(1.0 / (cam.rate_hz * _VEHICLE_DT_S))
    mount = GimbalPose(math.radians(cam.pan_deg), math.radians(cam.tilt_deg))
    att_sigma = math.radians(app_cam.attitude_noise_deg)
    truth, out = [], []
    for s, v in _follower(car, duration_s, follow_r_m)[::every]:
        truth.append(s)
        noise_px = rng.normal(0.0, cam.noise_px, 2)
        att_err = rng.normal(0.0, att_sigma, 3)
        px = project(cam, v, mount, s.north, s.east, 0.0)
        if px is None:
            continue
        u, w = px[0] + noise_px[0] / cam.width_px, px[1] + noise_px[1] / cam.height_px
        if not (0.0 <= u <= 1.0 and 0.0 <= w <= 1.0):
            continue
        pose = VehiclePose(v.north, v.east, v.down, v.roll + att_err[0],
                                          v.pitch + att_err[1], v.yaw + att_err[2])  # fmt: skip
        r = app_detections.camera_to_ned_fixed(pose, app_cam)
        m = app_detections.image_point_to_measurement(s.t_s, u, w, r, pose, app_cam)
        if m is not None:
            out.append(Detection(s.t_s + cam.latency_s, m, False))
    return truth, out


@dataclass(slots=True)
class RunResult:
    """Per-tick errors (NaN where undefined) and what the estimator said."""

    t_s: list[float] = field(default_factory=list)
    pos_err_m: list[float] = field(default_factory=list)
    speed_err_m_s: list[float] = field(default_factory=list)
    course_err_rad: list[float] = field(default_factory=list)  # NaN when the truth is slow
    yaw_rate_est_rad_s: list[float] = field(default_factory=list)
    yaw_rate_true_rad_s: list[float] = field(default_factory=list)
    speed_true_m_s: list[float] = field(default_factory=list)
    nees_pos: list[float] = field(default_factory=list)
    is_lost: list[bool] = field(default_factory=list)
    heading_valid: list[bool] = field(default_factory=list)
    results: dict[str, int] = field(default_factory=dict)
    outliers_injected: int = 0
    outliers_accepted: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            k: np.asarray(getattr(self, k))
            for k in self.__dataclass_fields__
            if k not in ("results", "outliers_injected", "outliers_accepted")
        }


def run(params: EstimatorParams, truth: list[TargetTruth], dets: list[Detection]) -> RunResult:
    """Fuse each detection at its arrival, then estimate at every 15 Hz tick."""
    est = TargetEstimator(params)
    res = RunResult()
    k = 0
    slow = params.min_speed_m_s
    for s in truth:
        while k < len(dets) and dets[k].arrival_s <= s.t_s + 1e-9:
            result = est.update(dets[k].measurement)
            res.outliers_injected += dets[k].is_outlier
            res.outliers_accepted += dets[k].is_outlier and result == "accepted"
            k += 1
        e = est.estimate(s.t_s)
        if e is None:
            continue
        dn, de = e.target.north - s.north, e.target.east - s.east
        res.t_s.append(s.t_s)
        res.pos_err_m.append(math.hypot(dn, de))
        res.speed_err_m_s.append(e.target.speed - s.speed)
        res.course_err_rad.append(
            math.remainder(e.target.heading - s.heading, 2 * math.pi) if s.speed > slow else math.nan
        )
        res.yaw_rate_est_rad_s.append(e.target.yaw_rate)
        res.yaw_rate_true_rad_s.append(s.yaw_rate)
        res.speed_true_m_s.append(s.speed)
        d = np.array([dn, de])
        res.nees_pos.append(float(d @ np.linalg.solve(e.cov[:2, :2], d)))
        res.is_lost.append(e.is_lost)
        res.heading_valid.append(e.heading_valid)
    res.results = dict(est.counters)
    return res


def rms(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


@dataclass(frozen=True, slots=True)
class Accuracy:
    """RMS errors from ``from_s`` on (course where the truth moves faster than min speed)."""

    pos_rms_m: float
    speed_rms_m_s: float
    course_rms_deg: float
    yaw_rate_rms_deg_s: float


def accuracy(res: RunResult, from_s: float = 3.0) -> Accuracy:
    a = res.arrays()
    sel = a["t_s"] >= from_s
    return Accuracy(
        pos_rms_m=rms(a["pos_err_m"][sel]),
        speed_rms_m_s=rms(a["speed_err_m_s"][sel]),
        course_rms_deg=math.degrees(rms(a["course_err_rad"][sel])),
        yaw_rate_rms_deg_s=math.degrees(rms(a["yaw_rate_est_rad_s"][sel] - a["yaw_rate_true_rad_s"][sel])),
    )


@functools.cache
def seeded_run(params: EstimatorParams, track: str, seed: int, deg: Degradation) -> RunResult:
    """run() on one of TRACKS with detections(seed, deg), kept for the process: the accuracy
    tests ask for the same clean sudden-turn runs three times (turn response, NEES, the clean
    side of the degraded comparison). Callers must not change the result, and pass every
    argument by position, as functools.cache keys on how it was called."""
    truth = truth_of(track)
    return run(params, truth, detections(truth, seed, deg))


def mean_accuracy(
    params: EstimatorParams, track: str, seeds: range, deg: Degradation = Degradation()
) -> Accuracy:
    """Accuracy averaged (RMS over the pooled ticks) over seeded runs."""
    runs = [seeded_run(params, track, seed, deg) for seed in seeds]
    pooled = RunResult()
    for r in runs:
        for name in (
            "t_s",
            "pos_err_m",
            "speed_err_m_s",
            "course_err_rad",
            "yaw_rate_est_rad_s",
            "yaw_rate_true_rad_s",
        ):
            getattr(pooled, name).extend(getattr(r, name))
    return accuracy(pooled)


@dataclass(frozen=True, slots=True)
class TurnResponse:
    """The sudden turn's turn-rate response, from the turn's start.

    The step response is that of the ensemble mean over the seeded runs (it separates the
    filter's lag and overshoot from its noise); the noise is the per-run RMS error once settled.
    """

    settle_s: float  # after this, the mean estimate stays within 20 % of the truth
    peak_ratio: float  # max of the mean estimate over the truth (1.5 = 50 % overshoot)
    first_within_s: float  # worst run: first time its own estimate is within 20 %
    within_by_1_5_s: float  # fraction of runs whose own estimate is within 20 % by 1.5 s
    settled_rms_deg_s: float  # per-run RMS error from settle_band_after_s on
    settle_band_after_s: float = 1.5


def turn_response(params: EstimatorParams, seeds: range, deg: Degradation = Degradation()) -> TurnResponse:
    runs = [seeded_run(params, "sudden_turn", s, deg) for s in seeds]
    n = min(len(r.t_s) for r in runs)
    t = np.asarray(runs[0].t_s[-n:])
    W = np.array([r.yaw_rate_est_rad_s[-n:] for r in runs])
    w = float(runs[0].yaw_rate_true_rad_s[-1])
    mean = W.mean(axis=0)
    turning = t >= TURN_START_S
    outside = turning & (np.abs(mean - w) > 0.2 * w)
    settle = float(t[outside].max() - TURN_START_S + DT_S) if outside.any() else 0.0
    firsts = []
    for row in W:
        inside = turning & (np.abs(row - w) <= 0.2 * w)
        firsts.append(float(t[inside].min() - TURN_START_S) if inside.any() else math.inf)
    late = t >= TURN_START_S + 1.5
    return TurnResponse(
        settle_s=settle,
        peak_ratio=float(mean[turning].max() / w),
        first_within_s=max(firsts),
        within_by_1_5_s=sum(f <= 1.5 + 1e-9 for f in firsts) / len(firsts),
        settled_rms_deg_s=math.degrees(float(np.sqrt(np.mean((W[:, late] - w) ** 2)))),
    )


def mean_nees(params: EstimatorParams, track: str, seeds: range, from_s: float = 1.0) -> np.ndarray:
    """Position NEES averaged over the seeded runs, one value per tick from from_s on."""
    runs = [seeded_run(params, track, s, Degradation()) for s in seeds]
    n = min(len(r.t_s) for r in runs)
    t = np.asarray(runs[0].t_s[-n:])
    return np.array([r.nees_pos[-n:] for r in runs]).mean(axis=0)[t >= from_s]


@dataclass(frozen=True, slots=True)
class OcclusionResponse:
    lost_after_s: float  # from the last detection before the occlusion to is_lost
    recovered_after_s: float  # from the first detection after it to a good track for good


def occlusion_response(params: EstimatorParams, seed: int) -> OcclusionResponse:
    """Good track: not lost, position within 1.5 m, speed within 1 m/s, course within 15 deg."""
    truth = truth_of("occlusion")
    dets = detections(truth, seed)
    res = run(params, truth, dets)
    a = res.arrays()
    start, end = OCCLUSION_S
    last_before = max(d.measurement.t_s for d in dets if d.measurement.t_s < start)
    first_after = min(d.measurement.t_s for d in dets if d.measurement.t_s >= end)
    lost_t = a["t_s"][(a["t_s"] > last_before) & a["is_lost"]]
    good = (
        ~a["is_lost"]
        & (a["pos_err_m"] < 1.5)
        & (np.abs(a["speed_err_m_s"]) < 1.0)
        & (np.abs(np.nan_to_num(a["course_err_rad"])) < math.radians(15.0))
    )
    after = a["t_s"] >= first_after
    bad_after = a["t_s"][after & ~good]
    recovered = float(bad_after.max() + DT_S - first_after) if bad_after.size else 0.0
    return OcclusionResponse(
        lost_after_s=float(lost_t.min() - last_before) if lost_t.size else math.inf,
        recovered_after_s=recovered,
    )
