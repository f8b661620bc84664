"""The app's one hold on pymavlink's dialect: MAVLink 2 chosen before pymavlink loads, and the
values the app puts on the wire that pymavlink names (or that are the app's own choice).

Import ``mavlink2`` and ``mavutil`` from here, never pymavlink directly: mavutil reads the
MAVLINK20 environment variable once, when it is first imported.
"""

from __future__ import annotations

import os
import struct
from functools import cache

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.actions import CameraStopTracking, CameraTrackPoint

MAV_FRAME_BODY_NED = mavlink2.MAV_FRAME_BODY_NED
# SET_POSITION_TARGET_LOCAL_NED: velocity and yaw rate only (position, acceleration, yaw ignored).
TYPE_MASK_VEL_YAWRATE = 0x05C7
GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME = mavlink2.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME
# GIMBAL_MANAGER_SET_PITCHYAW as QGroundControl points a gimbal: the pitch relative to the
# horizon (a stabilising gimbal holds it; PX4's manager reads the pitch in the body frame
# without PITCH_LOCK), the yaw relative to the vehicle's heading.
GIMBAL_POINT_FLAGS = (
    mavlink2.GIMBAL_MANAGER_FLAGS_ROLL_LOCK
    | mavlink2.GIMBAL_MANAGER_FLAGS_PITCH_LOCK
    | GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME
)
MAV_CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
GIMBAL_MANAGER_INFORMATION_ID = mavlink2.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION
MAV_CMD_CAMERA_TRACK_POINT = mavlink2.MAV_CMD_CAMERA_TRACK_POINT  # 2004
MAV_CMD_CAMERA_STOP_TRACKING = mavlink2.MAV_CMD_CAMERA_STOP_TRACKING  # 2010
MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE = mavlink2.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE  # 1001
_RESULTS = mavlink2.enums["MAV_RESULT"]
_END = mavlink2.MAV_RESULT_ENUM_END
RESULT_NAMES = {k: e.name.removeprefix("MAV_RESULT_") for k, e in _RESULTS.items() if k != _END}
RESULT_NAMES[6] = "CANCELLED"  # MAVLink's, newer than this pymavlink's dialect


@cache
def _float32s(n: int) -> struct.Struct:
    return struct.Struct(f"<{n}f")


def float32(*values: float) -> tuple[float, ...]:
    """The values as a MAVLink float field carries them: rounded to float32 (IEEE single, to
    nearest), back as Python floats. What the app decodes from the wire, for a path that
    leaves the wire out (companion.evaluation.model_plant)."""
    s = _float32s(len(values))
    return s.unpack(s.pack(*values))


def camera_command(a: CameraTrackPoint | CameraStopTracking) -> tuple[int, tuple[float, ...]]:
    """The COMMAND_LONG (command, params) of a camera action. Target camera id (param 4 of the
    track point, param 1 of the stop) 0: the component addressed is the camera."""
    if isinstance(a, CameraTrackPoint):
        return MAV_CMD_CAMERA_TRACK_POINT, (a.x, a.y, a.radius, 0.0)
    return MAV_CMD_CAMERA_STOP_TRACKING, (0.0,)


def terrain_reports_command(rate_hz: float) -> tuple[int, tuple[float, ...]]:
    """The COMMAND_LONG (command, params) that asks for TERRAIN_REPORT at rate_hz."""
    return MAV_CMD_SET_MESSAGE_INTERVAL, (float(mavlink2.MAVLINK_MSG_ID_TERRAIN_REPORT), 1e6 / rate_hz)


def gimbal_take_command(own_sysid: int, own_compid: int) -> tuple[int, tuple[float, ...]]:
    """The COMMAND_LONG (command, params) that makes (own_sysid, own_compid) the gimbal's
    primary controller, no secondary one changed (-1), on the manager's first gimbal (0)."""
    return MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, (own_sysid, own_compid, -1, -1, 0, 0, 0)


__all__ = [
    "GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME",
    "GIMBAL_MANAGER_INFORMATION_ID",
    "GIMBAL_POINT_FLAGS",
    "MAV_CMD_CAMERA_STOP_TRACKING",
    "MAV_CMD_CAMERA_TRACK_POINT",
    "MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE",
    "MAV_CMD_REQUEST_MESSAGE",
    "MAV_FRAME_BODY_NED",
    "RESULT_NAMES",
    "TYPE_MASK_VEL_YAWRATE",
    "camera_command",
    "float32",
    "gimbal_take_command",
    "mavlink2",
    "mavutil",
]
