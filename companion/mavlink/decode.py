"""MAVLink messages (pymavlink objects) to typed events; bad values are counted and dropped.

The only place where raw fields are read. A message with a non-finite or out-of-range
field that the app would use becomes None and a count in `Decoder.counters`, so no NaN
reaches the estimator or the law, and neither do finite but impossible values (a position
1e30 m away): positions, speeds and angles are checked against what any vehicle can report.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

from companion import events as ev
from companion.mavlink.flavours import Flavour, flavour_for, flavour_named, vehicle_mode

CAMERA_TRACKING_STATUS_ACTIVE = 1
PREARM_CHECK_BIT = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
MAX_LOCAL_M = 1.0e5  # farther from the local origin than any flight (PX4 resets it on arming)
MAX_SPEED_M_S = 100.0  # faster than any multicopter or car
MAX_YAW_RAD = 2.0 * math.pi  # ATTITUDE.yaw is in [-pi, pi]; a little slack for other wrappings
MAV_COMP_ID_GIMBAL = 154
FOLLOW_TARGET_POS = 1  # est_capabilities bit 0
FOLLOW_TARGET_VEL = 2  # est_capabilities bit 1
GIMBAL_FLAG_YAW_LOCK = 16  # GIMBAL_DEVICE_FLAGS
GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME = 32
GIMBAL_FLAG_YAW_IN_EARTH_FRAME = 64
EKF_POS_HORIZ_ABS = 16  # EKF_STATUS_REPORT flags (ArduPilot: EKF_STATUS_FLAGS)
EKF_CONST_POS_MODE = 128
PARAM_TYPE_REAL32 = 9  # MAV_PARAM_TYPE_REAL32

# Messages from the autopilot vs. messages from a camera or vision component.
VEHICLE_TYPES = frozenset(
    {
        "HEARTBEAT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "HOME_POSITION",
        "TERRAIN_REPORT",
        "SYS_STATUS",
        "EKF_STATUS_REPORT",
        "GPS_RAW_INT",
        "STATUSTEXT",
        "COMMAND_ACK",
        "GIMBAL_MANAGER_INFORMATION",
        "PARAM_VALUE",
    }
)
# The parameter protocol, from the GCS (or the autopilot) through the vehicle link, to the app's
# own component: answered with its parameters (companion.tracking.ground_params).
PARAM_REQUEST_TYPES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
DETECTION_TYPES = frozenset(
    {
        "CAMERA_TRACKING_IMAGE_STATUS",
        "CAMERA_TRACKING_GEO_STATUS",
        "FOLLOW_TARGET",
        "GIMBAL_DEVICE_ATTITUDE_STATUS",
    }
)

# Every type the decoder reads: the links build pymavlink's messages for these only.
DECODED_TYPES = VEHICLE_TYPES | DETECTION_TYPES | PARAM_REQUEST_TYPES


class SourceFilter:
    """Whom the vehicle link takes messages from, the same rule in both backends: vehicle
    types from the autopilot's sysid/compid; detections from the allowed camera compids of
    the autopilot's system (gimbal attitude also from the autopilot and the gimbal device).
    The sets are built once: the check runs on every received message."""

    def __init__(self, sysid: int, compid: int, camera_compids: Iterable[int]) -> None:
        self.sysid = sysid
        self.compid = compid
        self._cameras = frozenset(camera_compids)
        self._gimbal = self._cameras | {compid, MAV_COMP_ID_GIMBAL}

    def from_autopilot(self, sysid: int, compid: int) -> bool:
        return sysid == self.sysid and compid == self.compid

    def from_camera(self, sysid: int, compid: int) -> bool:
        """One of the allowed camera components (its COMMAND_ACK answers a camera command)."""
        return sysid == self.sysid and compid in self._cameras

    def detection_allowed(self, msg_type: str, sysid: int, compid: int) -> bool:
        allowed = self._gimbal if msg_type == "GIMBAL_DEVICE_ATTITUDE_STATUS" else self._cameras
        return sysid == self.sysid and compid in allowed


# A camera that reports no active track (or a terrain report without data): not an error,
# nothing to use.
_NOTHING_TO_USE = ev.StatusText(0, "not tracking")


def _finite(*values: float) -> bool:
    return all(map(math.isfinite, values))


def _within(limit: float, *values: float) -> bool:
    """Finite and at most limit in magnitude (map, not a generator: a third of the cost)."""
    return all(map(math.isfinite, values)) and max(map(abs, values)) <= limit


def gimbal_yaw_in_earth_frame(flags: int) -> bool:
    """GIMBAL_DEVICE_FLAGS: gimbal v2 reports yaw in the earth frame with its flag, older
    gimbals with yaw lock (unless they also say vehicle frame); else relative to the heading."""
    return bool(flags & GIMBAL_FLAG_YAW_IN_EARTH_FRAME) or (
        bool(flags & GIMBAL_FLAG_YAW_LOCK) and not flags & GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME
    )


def addressed_to(msg: Any, sysid: int, compid: int) -> bool:
    """A parameter request for this component: its target_system and target_component, or for
    a PARAM_REQUEST_LIST every component of its system (target_component 0, as QGC asks)."""
    if msg.target_system != sysid:
        return False
    return msg.target_component == compid or (
        msg.target_component == 0 and msg.get_type() == "PARAM_REQUEST_LIST"
    )


def _param_id(raw: Any) -> str:
    """A param_id (16 characters, NUL-padded unless it is 16 long) as text."""
    name = raw if isinstance(raw, str) else bytes(raw).decode("ascii", "replace")
    return name.split("\0", 1)[0]


def ekf_position_ok(flags: int) -> bool:
    """ArduPilot's EKF has an absolute horizontal position and is not in constant-position mode."""
    return bool(flags & EKF_POS_HORIZ_ABS) and not flags & EKF_CONST_POS_MODE


class Decoder:
    """Stateless per message except for the counters of what it dropped and why. The
    autopilot's flavour decodes its modes: the configured one, or the first that
    HEARTBEAT.autopilot names."""

    def __init__(self, autopilot: str = "auto") -> None:
        self.flavour: Flavour | None = None if autopilot == "auto" else flavour_named(autopilot)
        self.counters: Counter[str] = Counter()
        # Looked up once, not by building the method name on every message.
        self._handlers: dict[str, Callable[[Any], ev.Event | None]] = {
            t: getattr(self, "_" + t.lower()) for t in DECODED_TYPES
        }

    def _drop(self, why: str) -> None:
        self.counters[why] += 1

    def decode(self, msg: Any) -> ev.Event | None:
        t = msg.get_type()
        handler = self._handlers.get(t)
        if handler is None:
            return None
        out = handler(msg)
        if out is None:
            self._drop(f"invalid_{t.lower()}")
        return out if out is not _NOTHING_TO_USE else None

    def _heartbeat(self, m: Any) -> ev.Event | None:
        if self.flavour is None:
            self.flavour = flavour_for(m.autopilot)
            if self.flavour is None:
                return None  # not an autopilot the app knows (a GCS, a camera on its ids)
        return ev.Heartbeat(vehicle_mode(self.flavour, m.custom_mode, bool(m.base_mode & ARMED_FLAG)))

    def _gimbal_manager_information(self, m: Any) -> ev.Event | None:
        ranges = (m.pitch_min, m.pitch_max, m.yaw_min, m.yaw_max)
        if not _within(MAX_YAW_RAD, *ranges) or m.pitch_min > m.pitch_max or m.yaw_min > m.yaw_max:
            return None
        return ev.GimbalManager(m.gimbal_device_id, *ranges)

    def _param_value(self, m: Any) -> ev.Event | None:
        """PX4 sends an integer parameter's bytes in the float (PARAM_ENCODE_BYTEWISE); ArduPilot
        casts the integer to float."""
        value = m.param_value
        if m.param_type != PARAM_TYPE_REAL32 and self.flavour is not None and self.flavour.name == "px4":
            value = float(struct.unpack("<i", struct.pack("<f", value))[0])
        name = _param_id(m.param_id)
        if not math.isfinite(value) or not name:
            return None
        return ev.ParamValue(name, float(value))

    def _param_request_list(self, m: Any) -> ev.Event | None:
        return ev.ParamRequestList()

    def _param_request_read(self, m: Any) -> ev.Event | None:
        name = _param_id(m.param_id)
        return ev.ParamRequestRead(name, m.param_index) if name or m.param_index >= 0 else None

    def _param_set(self, m: Any) -> ev.Event | None:
        name = _param_id(m.param_id)
        if not name:
            return None
        value = float(m.param_value) if math.isfinite(m.param_value) else None
        return ev.ParamSet(name, value, m.param_type == PARAM_TYPE_REAL32)

    def _local_position_ned(self, m: Any) -> ev.Event | None:
        if not (_within(MAX_LOCAL_M, m.x, m.y, m.z) and _within(MAX_SPEED_M_S, m.vx, m.vy, m.vz)):
            return None
        return ev.LocalPosition(m.time_boot_ms * 1e-3, m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz)

    def _attitude(self, m: Any) -> ev.Event | None:
        if not (_within(math.pi, m.roll, m.pitch) and _within(MAX_YAW_RAD, m.yaw)):
            return None
        return ev.Attitude(m.time_boot_ms * 1e-3, m.roll, m.pitch, m.yaw)

    def _home_position(self, m: Any) -> ev.Event | None:
        lat, lon = m.latitude * 1e-7, m.longitude * 1e-7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and _within(MAX_LOCAL_M, m.x, m.y, m.z)):
            return None
        return ev.HomePosition(lat, lon, m.altitude * 1e-3, m.x, m.y, m.z)

    def _terrain_report(self, m: Any) -> ev.Event | None:
        """ArduPilot sends spacing 0 and current_height 0 while it has no terrain data: not an
        error, nothing to use. Otherwise the height must be finite and above the terrain."""
        if m.spacing == 0 and m.current_height == 0.0:
            self._drop("terrain_unknown")
            return _NOTHING_TO_USE
        if not (math.isfinite(m.current_height) and 0.0 < m.current_height <= MAX_LOCAL_M):
            return None
        return ev.TerrainHeight(float(m.current_height))

    def _gimbal_device_attitude_status(self, m: Any) -> ev.Event | None:
        q = tuple(float(x) for x in m.q)
        if not _finite(*q) or not 0.5 <= sum(x * x for x in q) <= 1.5:  # a unit quaternion, roughly
            return None
        return ev.GimbalAttitude(
            m.time_boot_ms * 1e-3, (q[0], q[1], q[2], q[3]), gimbal_yaw_in_earth_frame(m.flags)
        )

    def _camera_tracking_image_status(self, m: Any) -> ev.Event | None:
        if m.tracking_status != CAMERA_TRACKING_STATUS_ACTIVE:
            self._drop("image_not_tracking")
            return _NOTHING_TO_USE
        if not _finite(m.point_x, m.point_y) or not (0.0 <= m.point_x <= 1.0 and 0.0 <= m.point_y <= 1.0):
            return None
        return ev.ImageDetection(m.point_x, m.point_y)

    def _camera_tracking_geo_status(self, m: Any) -> ev.Event | None:
        if m.tracking_status != CAMERA_TRACKING_STATUS_ACTIVE:
            self._drop("geo_not_tracking")
            return _NOTHING_TO_USE
        if not (abs(m.lat) <= 900_000_000 and abs(m.lon) <= 1_800_000_000):
            return None
        vel = (m.vel_n, m.vel_e, m.vel_d)
        return ev.GeoDetection(
            m.lat, m.lon, m.alt, m.h_acc, vel if _finite(vel[0], vel[1]) else None, m.vel_acc
        )

    def _follow_target(self, m: Any) -> ev.Event | None:
        if not m.est_capabilities & FOLLOW_TARGET_POS:
            return None  # no position estimate: nothing to measure
        if not (abs(m.lat) <= 900_000_000 and abs(m.lon) <= 1_800_000_000):
            return None
        vel = (float(m.vel[0]), float(m.vel[1]), float(m.vel[2]))
        has_vel = bool(m.est_capabilities & FOLLOW_TARGET_VEL)
        if has_vel and not _finite(vel[0], vel[1]):
            return None
        cov = (float(m.position_cov[0]), float(m.position_cov[1]), float(m.position_cov[2]))
        return ev.FollowTarget(m.timestamp, m.lat, m.lon, m.alt, vel if has_vel else None, cov)

    def _sys_status(self, m: Any) -> ev.Event | None:
        return ev.ArmReadiness(prearm_ok=bool(m.onboard_control_sensors_health & PREARM_CHECK_BIT))

    def _ekf_status_report(self, m: Any) -> ev.Event | None:
        return ev.ArmReadiness(ekf_position_ok=ekf_position_ok(m.flags))

    def _gps_raw_int(self, m: Any) -> ev.Event | None:
        return ev.ArmReadiness(gps_fix_type=m.fix_type)

    def _statustext(self, m: Any) -> ev.Event | None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
        return ev.StatusText(m.severity, text.rstrip("\x00").strip())

    def _command_ack(self, m: Any) -> ev.Event | None:
        return ev.CommandAck(m.command, m.result, m.get_srcComponent())
