"""Detections to measurements: camera pixels and geodetic fixes to local NED positions. Pure.

Three sources, one output (companion.estimation.Measurement, NED metres, vehicle time):

- CAMERA_TRACKING_IMAGE_STATUS: the tracked point's pixel ray, rotated into NED by the
  gimbal attitude (GIMBAL_DEVICE_ATTITUDE_STATUS) or by the fixed mounting and the vehicle
  attitude, intersected with flat ground at a given height (ground_down_m: the intake's, from
  the configured height above home or the autopilot's TERRAIN_REPORT; a slope or a car on a
  bridge is not modelled, and a ground a metres off moves the point a/height of its range
  along the ray). Its covariance comes from the pixel noise and the pointing error, pushed
  through the ray-ground intersection (a numerical Jacobian: the intersection is three lines
  of algebra, its derivative is not worth writing).
- CAMERA_TRACKING_GEO_STATUS and FOLLOW_TARGET: geodetic to NED with pymap3d around home.

Camera frame: x along the optical axis, y to the image's right, z to its bottom (FRD-like,
as MAVLink's gimbal frames). point_x, point_y are normalised to 0..1 from the top-left corner;
a pinhole camera whose horizontal field of view spans the image width.

Times (chosen by the tracker): CAMERA_TRACKING_* carry no time field, so their capture time
is the time_boot_ms of the GIMBAL_DEVICE_ATTITUDE_STATUS sent with the frame when one is recent,
else the latest vehicle time minus the configured latency. FOLLOW_TARGET.timestamp is on the
sender's clock (its boot, or Unix time on a phone), never taken as the vehicle's: a detector
that booted with the autopilot is a few seconds off it, which no window can tell from a real
delay. A SenderClock dates each beacon by its arrival (the same latency rule), with the
sender's stamps giving only the spacing between its messages, or by its stamp when the stamps
are never more than the latency behind their arrival (see SenderClock.capture_time).

Products of 2-D arrays are ``a.dot(b)``, as in companion.estimation.filters (the same numbers
as ``@``, without its dispatch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from companion.values import CameraConfig, Measurement, VehiclePose

MAX_RANGE_M = 500.0  # a ray meeting the ground farther than this is too flat to use
MIN_RAY_DOWN = 0.02  # the ray's down component (unit vector) below which it misses the ground
# The sender's clock may drift from the vehicle's this fast (1000 ppm: ten times a poor
# crystal's), so the least delay seen is let rise by it, s per s.
MAX_CLOCK_DRIFT = 1.0e-3
# A message this much later than the least delay says the sender's clock stepped (it restarted,
# or NTP set it): its offset is learnt again from this message.
CLOCK_STEP_S = 1.0


@dataclass(frozen=True, slots=True)
class Home:
    """Geodetic origin for geo detections and where home is in the local NED frame."""

    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    north_m: float = 0.0  # home's position in the local frame (HOME_POSITION.x, y, z)
    east_m: float = 0.0
    down_m: float = 0.0


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rotation of a body FRD vector into NED (aerospace ZYX Euler angles)."""
    return _rot_z(yaw_rad).dot(_rot_y(pitch_rad)).dot(_rot_x(roll_rad))


def quaternion_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z), MAVLink's order."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-6:
        raise ValueError(f"not a rotation quaternion: {q!r}")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def camera_to_ned_fixed(pose: VehiclePose, cam: CameraConfig) -> np.ndarray:
    """Camera-to-NED rotation of a camera bolted to the airframe at (pan, tilt down)."""
    mount = _rot_z(math.radians(cam.pan_deg)).dot(_rot_y(-math.radians(cam.tilt_deg)))
    return body_to_ned(pose.roll_rad, pose.pitch_rad, pose.yaw_rad).dot(mount)


def camera_to_ned_gimbal(
    q: tuple[float, float, float, float], yaw_in_earth_frame: bool, vehicle_yaw_rad: float
) -> np.ndarray:
    """Camera-to-NED rotation from GIMBAL_DEVICE_ATTITUDE_STATUS.

    Gimbal v2: roll and pitch are relative to the horizon; yaw is relative to the vehicle's
    heading unless it is in the earth frame.
    """
    r = quaternion_to_matrix(q)
    return r if yaw_in_earth_frame else _rot_z(vehicle_yaw_rad).dot(r)


def _ground_point(
    u: float, v: float, r_cam_ned: np.ndarray, pose: VehiclePose, ground_down_m: float
) -> tuple[float, float] | None:
    """Where the ray through normalised image-plane coordinates (u, v) meets the ground."""
    # np.linalg.norm's arithmetic (the dot's square root) without its wrapper: a third of the cost
    ray = r_cam_ned.dot((1.0, u, v))
    norm = math.sqrt(ray.dot(ray))
    x, y, z = ray.tolist()
    ray_n, ray_e, ray_d = x / norm, y / norm, z / norm
    height = ground_down_m - pose.down_m
    if ray_d < MIN_RAY_DOWN or height <= 0.0:
        return None
    t = height / ray_d
    if t > MAX_RANGE_M:
        return None
    return pose.north_m + t * ray_n, pose.east_m + t * ray_e


def image_point_to_measurement(
    t_s: float,
    point_x: float,
    point_y: float,
    r_cam_ned: np.ndarray,
    pose: VehiclePose,
    cam: CameraConfig,
    ground_down_m: float = 0.0,
) -> Measurement | None:
    """A tracked image point to a ground position with covariance; None if it misses the ground."""
    if not all(math.isfinite(x) for x in (t_s, point_x, point_y)):
        return None
    if not (0.0 <= point_x <= 1.0 and 0.0 <= point_y <= 1.0):
        return None
    if not all(map(math.isfinite, r_cam_ned.ravel().tolist())):
        return None
    th = math.tan(math.radians(cam.hfov_deg) / 2.0)
    tv = math.tan(math.radians(cam.vfov_deg) / 2.0)
    u = (2.0 * point_x - 1.0) * th
    v = (2.0 * point_y - 1.0) * tv
    p0 = _ground_point(u, v, r_cam_ned, pose, ground_down_m)
    if p0 is None:
        return None
    # Image-plane sigmas: pixel noise, plus the pointing error seen as an angle (d tan = sec^2).
    att = math.radians(cam.attitude_noise_deg)
    su = math.hypot(cam.noise_px * 2.0 * th / cam.width_px, att * (1.0 + u * u))
    sv = math.hypot(cam.noise_px * 2.0 * tv / cam.height_px, att * (1.0 + v * v))
    jac = np.zeros((2, 2))
    for col, (du, dv) in enumerate(((su, 0.0), (0.0, sv))):
        pp = _ground_point(u + du, v + dv, r_cam_ned, pose, ground_down_m)
        pm = _ground_point(u - du, v - dv, r_cam_ned, pose, ground_down_m)
        if pp is None or pm is None:
            return None  # so close to the horizon that one sigma leaves the ground
        jac[:, col] = [(pp[0] - pm[0]) / 2.0, (pp[1] - pm[1]) / 2.0]
    cov = jac.dot(jac.T)  # J already carries one sigma per column
    return Measurement(t_s, float(p0[0]), float(p0[1]), cov_pos=cov, vel=None, cov_vel=None)


def geodetic_to_local(lat_deg: float, lon_deg: float, alt_m: float, home: Home) -> np.ndarray:
    """Geodetic (deg, deg, m AMSL) to the local NED frame (m) around home."""
    n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, home.lat_deg, home.lon_deg, home.alt_m)
    return np.array([n + home.north_m, e + home.east_m, d + home.down_m])


def _finite_pos(x: float) -> bool:
    return math.isfinite(x) and x > 0.0


def geo_to_measurement(
    t_s: float,
    lat_e7: int,
    lon_e7: int,
    alt_m: float,
    h_acc_m: float,
    vel_ned: tuple[float, float, float] | None,
    vel_acc_m_s: float,
    home: Home,
    cam: CameraConfig,
) -> Measurement | None:
    """CAMERA_TRACKING_GEO_STATUS to a measurement (h_acc, vel_acc: 1-sigma, NaN = unknown)."""
    lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
    if not (math.isfinite(t_s) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return None
    alt = alt_m if math.isfinite(alt_m) else home.alt_m
    ned = geodetic_to_local(lat, lon, alt, home)
    if not np.all(np.isfinite(ned)):
        return None
    sigma = h_acc_m if _finite_pos(h_acc_m) else cam.geo_noise_m
    vel: tuple[float, float] | None = None
    cov_vel = None
    if vel_ned is not None and all(math.isfinite(x) for x in vel_ned[:2]):
        vel = (float(vel_ned[0]), float(vel_ned[1]))
        sv = vel_acc_m_s if _finite_pos(vel_acc_m_s) else 0.5
        cov_vel = np.eye(2) * sv * sv
    return Measurement(
        t_s,
        float(ned[0]),
        float(ned[1]),
        cov_pos=np.eye(2) * sigma * sigma,
        vel=vel,
        cov_vel=cov_vel,
    )


class SenderClock:
    """The vehicle time of a sender's messages, from their arrival (vehicle time when received).

    The offset (vehicle time - sender time) is the least seen, so the fastest message is dated
    at its arrival and a later one that was held up on the way by its own stamp: jitter on the
    way does not reach the filter, a duplicate gets its original's time (and the estimator drops
    it), and any sender clock works: boot, hours off, Unix time. A message more than
    CLOCK_STEP_S later than that means the sender's clock stepped: the offset starts again.
    A stamp of 0 is no stamp: such a message is dated by its arrival alone."""

    def __init__(self) -> None:
        self.offset_s: float | None = None
        self.last_arrival_s = 0.0

    def vehicle_time(self, sender_t_s: float, arrival_t_s: float) -> float:
        if sender_t_s <= 0.0:
            return arrival_t_s  # no stamp (a sender that leaves it 0): its arrival, each one
        offset_s = arrival_t_s - sender_t_s
        if self.offset_s is not None:
            drifted_s = self.offset_s + MAX_CLOCK_DRIFT * max(arrival_t_s - self.last_arrival_s, 0.0)
            if offset_s - drifted_s <= CLOCK_STEP_S:
                offset_s = min(offset_s, drifted_s)
        self.offset_s, self.last_arrival_s = offset_s, arrival_t_s
        return sender_t_s + offset_s

    def capture_time(self, sender_t_s: float, arrival_t_s: float, latency_s: float) -> float:
        """The message's capture time: its vehicle_time less the configured latency, unless its
        stamps are never more than latency_s behind their arrival (the least delay in [0,
        latency_s]): then the sender is on the vehicle's clock (the autopilot's own camera, one
        synchronised by TIMESYNC) and its stamp is the capture time. A sender whose own clock
        is that close to the vehicle's is misdated by latency_s at most."""
        arrival_s = self.vehicle_time(sender_t_s, arrival_t_s)
        if sender_t_s > 0.0 and self.offset_s is not None and 0.0 <= self.offset_s <= latency_s:
            return sender_t_s
        return arrival_s - latency_s


def follow_target_to_measurement(
    t_s: float,
    lat_e7: int,
    lon_e7: int,
    alt_m: float,
    vel_ned: tuple[float, float, float] | None,
    position_cov: tuple[float, float, float],
    home: Home,
    cam: CameraConfig,
) -> Measurement | None:
    """FOLLOW_TARGET to a measurement; position_cov[0], [1] taken as variances, m^2, if given."""
    var = [c for c in position_cov[:2] if _finite_pos(c)]
    h_acc = math.sqrt(max(var)) if len(var) == 2 else math.nan
    return geo_to_measurement(t_s, lat_e7, lon_e7, alt_m, h_acc, vel_ned, math.nan, home, cam)
