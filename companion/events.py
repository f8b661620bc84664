"""What a backend delivers to the tracker: typed, validated values, never raw MAVLink.

Every float here is finite (decode.py drops messages that are not; a PARAM_SET's value is
None instead, so that its refusal can be answered); times are vehicle time in seconds (the
autopilot's time_boot_ms / 1000) unless named now_s (the shell's clock, companion.clocks).
Bit fields and enumerations are decoded where they arrive (companion.mavlink): modes by
name, flags as booleans. The shell's own happenings (bring-up, a refused command) are events
too.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class VehicleMode:
    """The autopilot's flight mode as its ground station names it."""

    flavour: str  # "px4" or "ardupilot" (companion.autopilot)
    name: str  # "OFFBOARD", "AUTO.LOITER", "GUIDED", "BRAKE", ...
    is_offboard: bool  # PX4 OFFBOARD / ArduPilot GUIDED: the mode our setpoints fly
    armed: bool


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """An autopilot's HEARTBEAT (one of a flavour the app knows)."""

    mode: VehicleMode


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED: m and m/s in the local NED frame."""

    t_s: float
    time_boot_ms: int
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float


@dataclass(frozen=True, slots=True)
class Attitude:
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class HomePosition:
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    north_m: float  # home in the local frame
    east_m: float
    down_m: float


@dataclass(frozen=True, slots=True)
class TerrainHeight:
    """TERRAIN_REPORT.current_height: the vehicle's height above the terrain (ArduPilot's
    terrain database), finite and positive."""

    height_m: float


@dataclass(frozen=True, slots=True)
class GimbalAttitude:
    t_s: float
    q: tuple[float, float, float, float]  # w, x, y, z
    yaw_in_earth_frame: bool  # else the yaw is relative to the vehicle's heading (gimbal v2)


@dataclass(frozen=True, slots=True)
class GimbalManager:
    """GIMBAL_MANAGER_INFORMATION from the autopilot: it manages a gimbal we may take (gimbal
    protocol v2); its pitch (up positive) and yaw (vehicle frame) ranges, rad."""

    device_id: int
    pitch_min_rad: float
    pitch_max_rad: float
    yaw_min_rad: float
    yaw_max_rad: float


@dataclass(frozen=True, slots=True)
class ParamValue:
    """PARAM_VALUE from the autopilot: one parameter by name, in the autopilot's own units."""

    name: str
    value: float


@dataclass(frozen=True, slots=True)
class ParamRequestList:
    """PARAM_REQUEST_LIST from the vehicle link, addressed to the app's component (or to
    every component of its system): all of the app's parameters, please."""


@dataclass(frozen=True, slots=True)
class ParamRequestRead:
    """PARAM_REQUEST_READ addressed to the app's component: by name, or by index (>= 0)."""

    name: str
    index: int


@dataclass(frozen=True, slots=True)
class ParamSet:
    """PARAM_SET addressed to the app's component. value None: not a finite number on the
    wire (the one float here that may not have been, so that its refusal can be answered)."""

    name: str
    value: float | None
    real32: bool  # param_type MAV_PARAM_TYPE_REAL32, the only type the app serves


@dataclass(frozen=True, slots=True)
class ImageDetection:
    """CAMERA_TRACKING_IMAGE_STATUS with an active track: the point, normalised 0..1."""

    point_x: float
    point_y: float


@dataclass(frozen=True, slots=True)
class GeoDetection:
    """CAMERA_TRACKING_GEO_STATUS with an active track (NaN accuracies/velocities: unknown)."""

    lat_e7: int
    lon_e7: int
    alt_m: float
    h_acc_m: float
    vel_ned_m_s: tuple[float, float, float] | None
    vel_acc_m_s: float


@dataclass(frozen=True, slots=True)
class FollowTarget:
    """FOLLOW_TARGET with its position estimate (est_capabilities' position bit); the velocity
    only when its bit is set."""

    timestamp_ms: int  # the sender's clock (ms): its boot or the epoch
    lat_e7: int
    lon_e7: int
    alt_m: float
    vel_ned_m_s: tuple[float, float, float] | None
    position_cov: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class ArmReadiness:
    """What the autopilot says about being armable (PX4 SYS_STATUS; ArduPilot EKF + GPS);
    None: not reported (yet)."""

    prearm_ok: bool | None = None  # PX4: SYS_STATUS health bit PREARM_CHECK
    ekf_position_ok: bool | None = None  # ArduPilot EKF: absolute horizontal position, not constant
    gps_fix_type: int | None = None  # GPS_FIX_TYPE: 3 = 3D

    def merged(self, newer: ArmReadiness) -> ArmReadiness:
        """These facts updated with those the newer report has (each message carries one)."""
        return ArmReadiness(
            newer.prearm_ok if newer.prearm_ok is not None else self.prearm_ok,
            newer.ekf_position_ok if newer.ekf_position_ok is not None else self.ekf_position_ok,
            newer.gps_fix_type if newer.gps_fix_type is not None else self.gps_fix_type,
        )


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class CommandAck:
    command: int
    result: int
    compid: int  # the component that answered (the autopilot, the camera)


@dataclass(frozen=True, slots=True)
class LinkClosed:
    """The vehicle link's stream ended (serial device unplugged, TCP closed): it cannot return."""

    text: str


@dataclass(frozen=True, slots=True)
class BringupStarted:
    """The shell began arming and taking off (--arm --takeoff): no setpoints, no engagement."""


@dataclass(frozen=True, slots=True)
class BringupDone:
    """The vehicle is at its takeoff height: track, and engage once the target is seen."""


@dataclass(frozen=True, slots=True)
class CommandFailed:
    """A mode request ("offboard" / "hold") refused or unanswered after its retries."""

    kind: str
    reason: str


@dataclass(frozen=True, slots=True)
class CameraCommandDone:
    """The camera's answer to a track ("track_point") or stop ("stop_tracking") command, after
    its retries: accepted, or the reason it was not (a MAV_RESULT's name, or no COMMAND_ACK)."""

    kind: str
    accepted: bool
    reason: str


Event = (
    Heartbeat
    | LocalPosition
    | Attitude
    | HomePosition
    | TerrainHeight
    | GimbalAttitude
    | GimbalManager
    | ParamValue
    | ParamRequestList
    | ParamRequestRead
    | ParamSet
    | ImageDetection
    | GeoDetection
    | FollowTarget
    | ArmReadiness
    | StatusText
    | CommandAck
    | LinkClosed
    | BringupStarted
    | BringupDone
    | CommandFailed
    | CameraCommandDone
)
