"""What the tracker asks the shell to do: setpoints, mode requests, notices, gimbal, camera,
telemetry.

The tracker (companion.tracker) returns these; the asyncio shell (companion.app) carries them
out through a backend (companion.mavlink). Plain frozen values, no behaviour (but Record
saying its target for a person).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Setpoint:
    """SET_POSITION_TARGET_LOCAL_NED, BODY_NED, type_mask 0x05C7 (m/s, rad/s)."""

    vx: float
    vy: float
    vz: float
    yaw_rate: float
    time_boot_ms: int


@dataclass(frozen=True, slots=True)
class RequestMode:
    """Ask the autopilot for its offboard mode ("offboard") or its hold mode ("hold")."""

    kind: str


@dataclass(frozen=True, slots=True)
class Notice:
    """A log line at the level of its MAV_SEVERITY (companion.app.log_level), also sent as
    STATUSTEXT unless it is DEBUG (7): 6 = INFO, 4 = WARNING, 3 = ERROR."""

    text: str
    severity: int = 6


@dataclass(frozen=True, slots=True)
class GimbalTake:
    """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: make us the gimbal's primary controller."""


@dataclass(frozen=True, slots=True)
class GimbalPoint:
    """GIMBAL_MANAGER_SET_PITCHYAW: pitch (rad, up positive) and yaw (rad, vehicle frame)."""

    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class RequestGimbalInformation:
    """MAV_CMD_REQUEST_MESSAGE for GIMBAL_MANAGER_INFORMATION: is there a gimbal to take?"""


@dataclass(frozen=True, slots=True)
class RequestTerrainReports:
    """MAV_CMD_SET_MESSAGE_INTERVAL for TERRAIN_REPORT at rate_hz, not waited for."""

    rate_hz: float


@dataclass(frozen=True, slots=True)
class CameraTrackPoint:
    """MAV_CMD_CAMERA_TRACK_POINT to the camera: track what is at (x, y) within radius
    (normalised image: x right, y down, 0..1; radius 1 = the image's width)."""

    x: float
    y: float
    radius: float


@dataclass(frozen=True, slots=True)
class CameraStopTracking:
    """MAV_CMD_CAMERA_STOP_TRACKING to the camera."""


@dataclass(frozen=True, slots=True)
class ReadParams:
    """PARAM_REQUEST_READ for each name, from the autopilot."""

    names: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class SendParam:
    """PARAM_VALUE of one of the app's own parameters (MAV_PARAM_TYPE_REAL32), from its component."""

    name: str
    value: float
    index: int
    count: int


@dataclass(frozen=True, slots=True)
class NamedValues:
    """NAMED_VALUE_FLOAT d, e1, e2 for the GCS."""

    time_boot_ms: int
    values: tuple[tuple[str, float], ...]


@dataclass(frozen=True, slots=True)
class Record:
    """One control step's internals, for the CSV and the live status line."""

    t_s: float
    mode: str
    north: float
    east: float
    down: float
    yaw: float
    target_north: float
    target_east: float
    target_heading: float
    target_speed: float
    target_yaw_rate: float
    distance: float
    e1: float
    e2: float
    e3: float
    gamma: float
    vx: float
    vy: float
    vz: float
    yaw_rate: float
    engaged: bool
    course_known: bool = True  # False: the target's course not yet known (flown as stopped)
    detections: int = 0  # detections taken by the estimator so far (the summary's in-view share)

    def target_text(self, aligned: bool = False) -> str:
        """The target for a person: d, e2 and v_t; `no target`; v_t while the course is not
        yet known said so (the law is handed a stopped car then). aligned: fixed widths."""
        if math.isnan(self.distance):
            return "no target"
        d, e2 = (f"{self.distance:5.1f}", f"{math.degrees(self.e2):+6.1f}") if aligned else (
            f"{self.distance:.1f}", f"{math.degrees(self.e2):+.1f}")  # fmt: skip
        v_t = f"{self.target_speed:4.1f}m/s" if aligned else f"{self.target_speed:.1f}m/s"
        return f"d={d}m e2={e2}deg v_t={v_t if self.course_known else 'course not yet known'}"


Action = (
    Setpoint
    | RequestMode
    | Notice
    | GimbalTake
    | GimbalPoint
    | RequestGimbalInformation
    | RequestTerrainReports
    | CameraTrackPoint
    | CameraStopTracking
    | ReadParams
    | SendParam
    | NamedValues
    | Record
)
