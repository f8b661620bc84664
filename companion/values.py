"""The values the core passes between its parts: the target, the vehicle, a measurement, the camera;
and gravity.

A leaf (it imports only the key declarations, companion.config_keys), so the law, the
estimator, the limits and the configuration can all take these types without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.config_keys import choice, integer, integers, number

GRAVITY_M_S2 = 9.80665  # standard gravity
START_TRACKER = ("off", "on_engage")  # [camera] start_tracker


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
    """The camera: its image, its fixed mounting and its noise; the [camera] keys."""

    width_px: int = integer(1280, 16, 16384, "image width", "px")
    height_px: int = integer(720, 16, 16384, "image height", "px")
    hfov_deg: float = number(80.0, "deg", 1.0, 179.0, "horizontal field of view")
    vfov_deg: float = number(50.0, "deg", 1.0, 179.0, "vertical field of view")
    pan_deg: float = number(
        0.0, "deg", -180.0, 180.0,
        "fixed mounting, used when no `GIMBAL_DEVICE_ATTITUDE_STATUS` arrives: pan right of the nose",
    )  # fmt: skip
    tilt_deg: float = number(45.0, "deg", -90.0, 90.0, "fixed mounting: tilt down from the horizon")
    noise_px: float = number(2.0, "px", 0.01, 500.0, "1-sigma noise of the tracked image point")
    attitude_noise_deg: float = number(
        1.0, "deg", 0.0, 30.0, "1-sigma error of the camera's pointing (gimbal + attitude)"
    )
    latency_s: float = number(
        0.05, "s", 0.0, 5.0, "capture-to-message delay of detections that carry no time (`CAMERA_TRACKING_*`)"
    )
    geo_noise_m: float = number(
        1.0, "m", 0.01, 1000.0, "1-sigma position error of geodetic detections that give no accuracy"
    )
    compids: tuple[int, ...] = integers(
        (100,), 1, 255,
        "component ids allowed to send detections on the vehicle link (100 = `MAV_COMP_ID_CAMERA`)",
    )  # fmt: skip
    start_tracker: str = choice(
        "off",
        START_TRACKER,
        "the camera's own tracker (a MAVLink camera that tracks, camera protocol v2): `on_engage`"
        " sends `MAV_CMD_CAMERA_TRACK_POINT` (the image centre, `tracker_radius`) to the first of"
        " `compids` each time the app takes command (the vehicle in OFFBOARD/GUIDED with the app"
        " streaming), and `MAV_CMD_CAMERA_STOP_TRACKING` at the safe stop if the camera took it;"
        " the answer is logged and sent as STATUSTEXT. `off`: nothing is sent (a camera that"
        " always reports, or one a ground station starts)",
    )
    tracker_radius: float = number(
        0.1,
        "",
        0.0,
        1.0,
        "the radius of that point, normalised (1 = the image's width): the car must be this near"
        " the image centre for the camera to lock on",
    )
