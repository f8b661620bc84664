"""The values the core passes between its parts: the target, the vehicle, a measurement, the camera;
and gravity.

A leaf: it imports nothing of the project, so the law, the estimator, the limits and the
configuration can all take these types without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY_M_S2 = 9.80665  # standard gravity


@dataclass(frozen=True, slots=True)
class TargetState:
    """The target as the law needs it (eq. 4): NED position m, course rad, speed m/s, turn rate rad/s."""

    north: float
    east: float
    heading: float
    speed: float
    yaw_rate: float


@dataclass(frozen=True, slots=True)
class OwnState:
    """The vehicle's horizontal pose: NED north/east in m, yaw in rad."""

    north: float
    east: float
    yaw: float


@dataclass(frozen=True, slots=True)
class OwnMotion:
    """The vehicle's horizontal state: NED north/east (m), yaw (rad), NED velocity vn/ve (m/s)."""

    north: float
    east: float
    yaw: float
    vn: float = 0.0
    ve: float = 0.0

    @property
    def pose(self) -> OwnState:
        return OwnState(self.north, self.east, self.yaw)


@dataclass(frozen=True, slots=True)
class VehiclePose:
    """Vehicle position (local NED, m) and attitude (rad) at the detection's capture time."""

    north_m: float
    east_m: float
    down_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class Measurement:
    """One detection: capture time s, NED position m with 2x2 covariance m^2, and optionally
    a NED velocity (vn, ve) m/s with its 2x2 covariance (m/s)^2."""

    t_s: float
    north: float
    east: float
    cov_pos: np.ndarray
    vel: tuple[float, float] | None = None
    cov_vel: np.ndarray | None = None


@dataclass(frozen=True, slots=True)
class CameraConfig:
    width_px: int = 1280
    height_px: int = 720
    hfov_deg: float = 80.0
    vfov_deg: float = 50.0
    pan_deg: float = 0.0  # fixed mounting: right of the nose
    tilt_deg: float = 45.0  # fixed mounting: down from the horizon
    noise_px: float = 2.0  # 1-sigma pixel noise of the tracker's point
    attitude_noise_deg: float = 1.0  # 1-sigma error of the camera's pointing
    latency_s: float = 0.05  # capture-to-message delay of messages with no time field
    geo_noise_m: float = 1.0  # 1-sigma position error used when h_acc is not given
    compids: tuple[int, ...] = (100,)  # components allowed to send detections (100 = CAMERA)
