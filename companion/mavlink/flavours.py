"""PX4 and ArduPilot differences, one class each: modes, the commands to change them,
takeoff altitude and when the vehicle can be armed; HEARTBEAT.custom_mode decoded into a
VehicleMode. Pure.

Sources: PX4 `px4_custom_mode.h` (main mode in bits 16-23, sub mode in bits 24-31 of
HEARTBEAT.custom_mode) and ArduCopter's mode numbers (`ArduCopter/mode.h`); the recordings
in tests/data check both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from companion import autopilot
from companion.events import ArmReadiness, VehicleMode

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

GPS_FIX_3D = 3


@dataclass(frozen=True, slots=True)
class ModeCommand:
    """DO_SET_MODE's params 1-3 for one mode."""

    name: str
    params: tuple[float, float, float]


class Px4:
    facts = autopilot.PX4
    name = facts.name
    _MAIN: ClassVar[dict[int, str]] = {
        1: "MANUAL",
        2: "ALTCTL",
        3: "POSCTL",
        4: "AUTO",
        5: "ACRO",
        6: "OFFBOARD",
        7: "STABILIZED",
        8: "RATTITUDE",
    }
    _AUTO: ClassVar[dict[int, str]] = {
        1: "READY",
        2: "TAKEOFF",
        3: "LOITER",
        4: "MISSION",
        5: "RTL",
        6: "LAND",
        8: "FOLLOW_TARGET",
        9: "PRECLAND",
    }
    OFFBOARD = ModeCommand(facts.offboard_mode, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0))
    HOLD = ModeCommand(facts.hold_mode, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3))

    @staticmethod
    def main_sub(custom_mode: int) -> tuple[int, int]:
        return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF

    def mode_name(self, custom_mode: int) -> str:
        main, sub = self.main_sub(custom_mode)
        name = self._MAIN.get(main, f"MAIN{main}")
        if main == 4:
            return f"AUTO.{self._AUTO.get(sub, f'SUB{sub}')}"
        return name

    def is_offboard(self, custom_mode: int) -> bool:
        return self.main_sub(custom_mode)[0] == 6

    def takeoff_altitude(self, height_m: float, home_amsl_m: float) -> float:
        """NAV_TAKEOFF param7: PX4 wants AMSL."""
        return home_amsl_m + height_m

    def arm_blocker(self, r: ArmReadiness) -> str | None:
        """Why arming would be refused now, or None when the autopilot says it is ready."""
        if r.prearm_ok is None:
            return "no SYS_STATUS yet"
        return None if r.prearm_ok else "pre-arm checks not passed (SYS_STATUS)"


class ArduPilot:
    facts = autopilot.ARDUPILOT
    name = facts.name
    _MODES: ClassVar[dict[int, str]] = {
        0: "STABILIZE",
        1: "ACRO",
        2: "ALT_HOLD",
        3: "AUTO",
        4: "GUIDED",
        5: "LOITER",
        6: "RTL",
        7: "CIRCLE",
        9: "LAND",
        11: "DRIFT",
        13: "SPORT",
        14: "FLIP",
        15: "AUTOTUNE",
        16: "POSHOLD",
        17: "BRAKE",
        18: "THROW",
        19: "AVOID_ADSB",
        20: "GUIDED_NOGPS",
        21: "SMART_RTL",
    }
    OFFBOARD = ModeCommand(facts.offboard_mode, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 0))
    HOLD = ModeCommand(facts.hold_mode, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 17, 0))

    def mode_name(self, custom_mode: int) -> str:
        return self._MODES.get(custom_mode, f"MODE{custom_mode}")

    def is_offboard(self, custom_mode: int) -> bool:
        return custom_mode == 4

    def takeoff_altitude(self, height_m: float, home_amsl_m: float) -> float:
        """NAV_TAKEOFF param7: ArduCopter wants the height above home."""
        return height_m

    def arm_blocker(self, r: ArmReadiness) -> str | None:
        if r.ekf_position_ok is None or r.gps_fix_type is None:
            return "no EKF_STATUS_REPORT or GPS_RAW_INT yet"
        if r.gps_fix_type < GPS_FIX_3D:
            return f"GPS fix type {r.gps_fix_type} < 3"
        if not r.ekf_position_ok:
            return "EKF has no absolute horizontal position (EKF_STATUS_REPORT)"
        return None


Flavour = Px4 | ArduPilot


def vehicle_mode(flavour: Flavour, custom_mode: int, armed: bool) -> VehicleMode:
    """HEARTBEAT.custom_mode decoded in the flavour's layout."""
    return VehicleMode(flavour.name, flavour.mode_name(custom_mode), flavour.is_offboard(custom_mode), armed)


def flavour_for(autopilot: int) -> Flavour | None:
    """The flavour from HEARTBEAT.autopilot; None for anything else (a GCS, a camera)."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return Px4()
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilot()
    return None


def flavour_named(name: str) -> Flavour:
    return Px4() if name == "px4" else ArduPilot()
