"""PX4 (v1.14) as its offboard link shows it.

Read off PX4-Autopilot: `src/modules/commander/px4_custom_mode.h` (main mode in custom_mode
bits 16-23, AUTO sub mode in bits 24-31), `src/modules/mavlink/mavlink_receiver.cpp`
(SET_POSITION_TARGET_LOCAL_NED: MAV_FRAME_LOCAL_NED and MAV_FRAME_BODY_NED only, a body
velocity rotated by yaw), `src/modules/commander/Commander.cpp` (DO_SET_MODE answered
TEMPORARILY_REJECTED when the mode cannot be entered; arming from an external command;
offboard loss after COM_OF_LOSS_T), `src/modules/commander/HealthAndArmingChecks/checks/
offboardCheck.cpp` (OFFBOARD available once a setpoint is more recent than COM_OF_LOSS_T),
and the SITL recordings tests/data/px4-sitl-v1.14-offboard.tlog (base_mode 29/157 in AUTO
modes, 17/145 in OFFBOARD; AUTO.LOITER on the ground at boot) and
tests/data/px4-sih-v1.14-body-steps.tlog (the stream timing and extra messages; the flight's
response is the inner loop's, sim_bridge.models.px4_multirotor).
"""

from __future__ import annotations

import math

from sim_bridge.autopilot.base import Autopilot, Behaviour, mavlink
from sim_bridge.autopilot.timing import PX4_SIH
from sim_bridge.models.px4_multirotor import Px4Multirotor
from sim_bridge.models.vehicle import InnerLoop, Vehicle

# (main mode, sub mode) of px4_custom_mode.h
MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
AUTO_MAIN_MODE = 4
COM_OF_LOSS_T_S = 1.0  # offboard signal lost after this long without setpoints
MIS_TAKEOFF_ALT_M = 2.5  # takeoff height when NAV_TAKEOFF leaves param7 NaN

# base_mode flags as the recording shows them, by mode family.
_BASE_AUTO = (
    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)
_BASE_OFFBOARD = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_BASE_MANUAL = (
    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)


class Px4(Autopilot):
    """PX4 multicopter: Hold on the ground at boot, OFFBOARD behind a setpoint stream."""

    name = "px4"
    mav_autopilot = mavlink.MAV_AUTOPILOT_PX4
    default_listen = "udp:0.0.0.0:14580"  # PX4 SITL's offboard link ...
    default_out = ("127.0.0.1:14540",)  # ... sends to the companion's 14540
    pilot_mode = "POSCTL"
    hold_mode = "AUTO.LOITER"
    landed_mode = "AUTO.LOITER"
    land_mode = "AUTO.LAND"
    rtl_mode = "AUTO.RTL"
    armable_modes = ("AUTO.LOITER", "POSCTL", "ALTCTL", "MANUAL", "STABILIZED")
    flight_sw_version = (1 << 24) | (14 << 16) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL  # 1.14.0
    armed_text = "Armed by external command"
    disarmed_text = "Disarmed by external command"
    behaviours = {  # noqa: RUF012 (class constant)
        "MANUAL": Behaviour.STICKS_CENTRED,
        "ALTCTL": Behaviour.STICKS_CENTRED,
        "STABILIZED": Behaviour.STICKS_CENTRED,
        "POSCTL": Behaviour.HOLD,
        "AUTO.TAKEOFF": Behaviour.TAKEOFF,
        "AUTO.LOITER": Behaviour.HOLD,
        "AUTO.RTL": Behaviour.RTL,
        "AUTO.LAND": Behaviour.LAND,
        "OFFBOARD": Behaviour.FOLLOW,
    }
    stream_timing = PX4_SIH
    # As the recording's offboard link: attitude quaternion at 50 Hz, TIMESYNC requests at 10 Hz,
    # PING at 1 Hz, and two messages pymavlink's dialects do not know, at 1 Hz.
    extra_streams_s = {  # noqa: RUF012 (class constant)
        "ATTITUDE_QUATERNION": 0.02,
        "TIMESYNC": 0.1,
        "PING": 1.0,
        "LINK_NODE_STATUS": 1.0,
        "TIME_ESTIMATE_TO_TARGET": 1.0,
    }
    prearm_ready_s = 7.0  # PX4 1.14 SITL set the PREARM_CHECK health bit 7 s after boot

    @staticmethod
    def make_inner_loop(vehicle: Vehicle) -> InnerLoop:
        return Px4Multirotor(vehicle)

    def custom_mode(self) -> int:
        main, sub = MODES[self.mode]
        return (main << 16) | (sub << 24)

    def base_mode(self) -> int:
        main, _ = MODES[self.mode]
        flags = _BASE_AUTO if main == AUTO_MAIN_MODE else _BASE_MANUAL
        if self.mode == "OFFBOARD":
            flags = _BASE_OFFBOARD
        if self.armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def mode_from_custom(self, base_mode: int, custom_mode: int, custom_sub_mode: int) -> str | None:
        """DO_SET_MODE (param2 main, param3 sub) and SET_MODE (packed custom_mode) both land here."""
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if custom_mode > 0xFF:  # SET_MODE carries the HEARTBEAT packing
            custom_mode, custom_sub_mode = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if custom_mode == AUTO_MAIN_MODE and custom_sub_mode == 0:
            custom_sub_mode = MODES["AUTO.LOITER"][1]
        for name, (main, sub) in MODES.items():
            if main == custom_mode and (sub == custom_sub_mode or main != AUTO_MAIN_MODE):
                return name
        return None

    def accepts_frame(self, frame: int) -> bool:
        return frame in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED)

    def offboard_signal(self, t_s: float) -> bool:
        """Commander's offboard_control_signal_present: setpoints are fresh."""
        return t_s - self.last_setpoint_t_s <= COM_OF_LOSS_T_S

    def mode_entry_result(self, mode: str, t_s: float) -> int:
        # offboardCheck.cpp: OFFBOARD is available as soon as an offboard setpoint is more
        # recent than COM_OF_LOSS_T; no stream has to have run for any time before.
        if mode == "OFFBOARD" and not self.offboard_signal(t_s):
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if mode == "AUTO.TAKEOFF" and not self.armed:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        return mavlink.MAV_RESULT_ACCEPTED

    def takeoff(self, param7: float, t_s: float) -> int:
        """param7 is the AMSL altitude on PX4; NaN takes MIS_TAKEOFF_ALT above home."""
        if not self.armed:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        height = MIS_TAKEOFF_ALT_M if not math.isfinite(param7) else param7 - self.home_alt_amsl_m
        if not 0.5 <= height <= 1000.0:
            return mavlink.MAV_RESULT_DENIED
        self.set_mode("AUTO.TAKEOFF")
        self.takeoff_down_m = self.ground_down_m - height
        return mavlink.MAV_RESULT_ACCEPTED

    def on_takeoff_done(self) -> None:
        self.set_mode("AUTO.LOITER")

    def on_landed(self) -> None:
        self.text("Landing detected")
        self.armed = False
        self.text("Disarmed by landing")

    def check_failsafes(self, t_s: float) -> None:
        if self.mode == "OFFBOARD" and not self.offboard_signal(t_s):
            self.set_mode("AUTO.LOITER")
            self.text("Failsafe activated: no offboard signal, Hold", mavlink.MAV_SEVERITY_CRITICAL)
