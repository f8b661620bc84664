"""The pan-tilt mount: two rate-limited axes fixed to the airframe. Pure, no I/O.

Pan and tilt are relative to the airframe, so the camera looks where the vehicle's roll, pitch
and yaw and the two axes point it (see `camera_to_ned`). Commands follow
GIMBAL_MANAGER_SET_PITCHYAW semantics (pitch negative down, NaN = ignore, a rate alone is a rate
command); yaw is relative to the vehicle's heading unless the flags ask for the earth frame
(GIMBAL_MANAGER_FLAGS_YAW_LOCK / _YAW_IN_EARTH_FRAME). With GIMBAL_MANAGER_FLAGS_PITCH_LOCK the
pitch is relative to the horizon, as a stabilising gimbal holds it (PX4's and ArduPilot's
managers, QGroundControl's commands): the axes are then driven, at their rates, to the angles
that put the line of sight at that pitch and heading whatever the airframe's roll and pitch
(two axes cannot undo a roll about the line of sight itself, which moves the image, not the
line). Without it the pitch is the tilt axis's own, as on the paper's unstabilised mount.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_bridge.models.vehicle import Rotation

MAX_PAN_RATE_RAD_S = math.radians(90.0)
MAX_TILT_RATE_RAD_S = math.radians(60.0)
TILT_MIN_RAD = math.radians(-30.0)  # up
TILT_MAX_RAD = math.radians(90.0)  # straight down
# What its manager announces (GIMBAL_MANAGER_INFORMATION): pitch (up positive) min/max, yaw
# (vehicle frame) min/max, rad.
MANAGER_RANGES_RAD = (-TILT_MAX_RAD, -TILT_MIN_RAD, -math.pi, math.pi)
FLAGS_EARTH_YAW = 16 | 64  # GIMBAL_MANAGER_FLAGS_YAW_LOCK | GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
FLAG_PITCH_LOCK = 8  # GIMBAL_MANAGER_FLAGS_PITCH_LOCK: the pitch relative to the horizon


@dataclass(slots=True)
class GimbalPose:
    """Mount angles: pan right of the nose, tilt down from the airframe's x-y plane, rad; rates rad/s."""

    pan: float
    tilt: float
    pan_rate: float = 0.0
    tilt_rate: float = 0.0


class Gimbal:
    """Pan and tilt that slew to their targets at bounded rates."""

    def __init__(self, pan_rad: float, tilt_rad: float) -> None:
        self.pose = GimbalPose(pan_rad, tilt_rad)
        self._pan_target: float | None = pan_rad
        self._earth_yaw_target: float | None = None
        self._tilt_target: float | None = tilt_rad
        self._horizon_pitch_target: float | None = None  # PITCH_LOCK: up positive, rad
        self._pan_rate_cmd = 0.0
        self._tilt_rate_cmd = 0.0

    def command(
        self, pitch_rad: float, yaw_rad: float, pitch_rate: float, yaw_rate: float, flags: int
    ) -> bool:
        """A GIMBAL_MANAGER_SET_PITCHYAW / DO_GIMBAL_MANAGER_PITCHYAW; False if it says nothing usable."""
        vals = (pitch_rad, yaw_rad, pitch_rate, yaw_rate)
        if any(math.isinf(v) for v in vals) or all(math.isnan(v) for v in vals):
            return False
        self._horizon_pitch_target = None
        if math.isfinite(pitch_rad) and flags & FLAG_PITCH_LOCK:
            self._tilt_target, self._horizon_pitch_target = None, pitch_rad
        elif math.isfinite(pitch_rad):
            self._tilt_target = min(max(-pitch_rad, TILT_MIN_RAD), TILT_MAX_RAD)
        elif math.isfinite(pitch_rate):
            self._tilt_target, self._tilt_rate_cmd = None, -pitch_rate
        if math.isfinite(yaw_rad):
            if flags & FLAGS_EARTH_YAW:
                self._pan_target, self._earth_yaw_target = None, yaw_rad
            else:
                self._pan_target, self._earth_yaw_target = math.remainder(yaw_rad, 2 * math.pi), None
        elif math.isfinite(yaw_rate):
            self._pan_target = self._earth_yaw_target = None
            self._pan_rate_cmd = yaw_rate
        return True

    def step(self, dt_s: float, roll_rad: float, pitch_rad: float, yaw_rad: float) -> None:
        """The axes slewed toward their targets for dt_s, the airframe at this attitude."""
        p = self.pose
        if self._earth_yaw_target is not None:
            pan_target: float | None = math.remainder(self._earth_yaw_target - yaw_rad, 2 * math.pi)
        else:
            pan_target = self._pan_target
        tilt_target = self._tilt_target
        if self._horizon_pitch_target is not None:
            heading = yaw_rad + (pan_target if pan_target is not None else p.pan)
            pan_target, tilt_target = _axes_for(
                self._horizon_pitch_target, heading, roll_rad, pitch_rad, yaw_rad
            )
        if pan_target is not None:
            want = math.remainder(pan_target - p.pan, 2 * math.pi) / dt_s
        else:
            want = self._pan_rate_cmd
        p.pan_rate = min(max(want, -MAX_PAN_RATE_RAD_S), MAX_PAN_RATE_RAD_S)
        p.pan = math.remainder(p.pan + p.pan_rate * dt_s, 2 * math.pi)
        want = (tilt_target - p.tilt) / dt_s if tilt_target is not None else self._tilt_rate_cmd
        p.tilt_rate = min(max(want, -MAX_TILT_RATE_RAD_S), MAX_TILT_RATE_RAD_S)
        p.tilt = min(max(p.tilt + p.tilt_rate * dt_s, TILT_MIN_RAD), TILT_MAX_RAD)


def _axes_for(
    horizon_pitch_rad: float, heading_rad: float, roll_rad: float, pitch_rad: float, yaw_rad: float
) -> tuple[float, float]:
    """The pan and tilt (within the tilt axis's range) that point the line of sight at this
    pitch above the horizon and this heading, from an airframe at this attitude, rad."""
    c = math.cos(horizon_pitch_rad)
    line_ned = (c * math.cos(heading_rad), c * math.sin(heading_rad), -math.sin(horizon_pitch_rad))
    x, y, z = Rotation(roll_rad, pitch_rad, yaw_rad).to_body(*line_ned)
    tilt = math.atan2(z, math.hypot(x, y))
    return math.atan2(y, x), min(max(tilt, TILT_MIN_RAD), TILT_MAX_RAD)


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def body_to_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation of FRD body axes into NED (aerospace z-y-x Euler angles), rad."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def camera_to_body(pan: float, tilt: float) -> np.ndarray:
    """Camera axes (x along the optical axis, y right, z down in the image) into body FRD."""
    return rot_z(pan) @ rot_y(-tilt)


def camera_to_ned(roll: float, pitch: float, yaw: float, pan: float, tilt: float) -> np.ndarray:
    return body_to_ned(roll, pitch, yaw) @ camera_to_body(pan, tilt)


def ned_to_camera(
    roll: float, pitch: float, yaw: float, pan: float, tilt: float, n: float, e: float, d: float
) -> tuple[float, float, float]:
    """A NED vector in camera axes: camera_to_ned(...).T @ (n, e, d), without numpy (the plant's
    projection runs every step)."""
    x, y, z = Rotation(roll, pitch, yaw).to_body(n, e, d)
    cp, sp, ct, st = math.cos(pan), math.sin(pan), math.cos(tilt), math.sin(tilt)
    x1, y1 = cp * x + sp * y, cp * y - sp * x  # rot_z(pan).T
    return ct * x1 + st * z, y1, ct * z - st * x1  # rot_y(-tilt).T


Quaternion = tuple[float, float, float, float]


def euler_quaternion(roll: float, pitch: float, yaw: float) -> Quaternion:
    """Unit quaternion (w, x, y, z, w >= 0) of body_to_ned(roll, pitch, yaw), in closed form."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q = (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def vehicle_frame_quaternion(roll: float, pitch: float, pan: float, tilt: float) -> Quaternion:
    """GIMBAL_DEVICE_ATTITUDE_STATUS.q: the camera's attitude in MAVLink's vehicle frame (the
    earth frame turned by the heading), so with the airframe's roll and pitch in it, rad:
    quaternion(camera_to_ned(roll, pitch, 0, pan, tilt)), as the product of the airframe's
    and the mount's quaternions (no matrices: it goes out at 10 Hz and with every detection)."""
    aw, ax, ay, az = euler_quaternion(roll, pitch, 0.0)
    mw, mx, my, mz = euler_quaternion(0.0, -tilt, pan)  # camera_to_body = rot_z(pan) @ rot_y(-tilt)
    q = (
        aw * mw - ax * mx - ay * my - az * mz,
        aw * mx + ax * mw + ay * mz - az * my,
        aw * my - ax * mz + ay * mw + az * mx,
        aw * mz + ax * my - ay * mx + az * mw,
    )
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def quaternion(r: np.ndarray) -> Quaternion:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method, w >= 0).

    Hand-written: numpy has no rotation type and scipy is not a dependency of the plant.
    """
    t = float(np.trace(r))
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    sign = -1.0 if q[0] < 0.0 else 1.0
    return (sign * float(q[0]), sign * float(q[1]), sign * float(q[2]), sign * float(q[3]))
