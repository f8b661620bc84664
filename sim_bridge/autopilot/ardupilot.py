"""ArduCopter (4.x) as a GCS link shows it.

Read off ArduPilot: `ArduCopter/mode.h` (mode numbers), `ArduCopter/GCS_MAVLink_Copter.cpp`
(SET_POSITION_TARGET_LOCAL_NED only in a guided mode; LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and
BODY_OFFSET_NED, body velocities rotated by yaw; NAV_TAKEOFF param7 is the height above home),
`ArduCopter/mode_guided.cpp` (GUID_TIMEOUT: velocity goes to zero and it hovers in GUIDED),
`libraries/GCS_MAVLink/GCS_Common.cpp` (SET_MODE answered with a COMMAND_ACK whose command is
the message id 11), and the SITL recording tests/data/arducopter-sitl-4.7dev-guided.tlog
(STABILIZE on the ground at boot, base_mode 81/89, 217 armed in GUIDED).
"""

from __future__ import annotations

from sim_bridge.autopilot.base import Autopilot, Behaviour, Setpoint, SetpointIn, mavlink
from sim_bridge.autopilot.timing import ARDUPILOT_SITL
from sim_bridge.models.ardupilot_multirotor import ArduCopterMultirotor
from sim_bridge.models.vehicle import InnerLoop, Vehicle

MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ALT_HOLD": 2,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "POSHOLD": 16,
    "BRAKE": 17,
}
GUID_TIMEOUT_S = 3.0
_POSITION_MODES = ("GUIDED", "LOITER", "RTL", "POSHOLD", "BRAKE")


class ArduCopter(Autopilot):
    """ArduCopter: STABILIZE on the ground at boot, GUIDED takes velocity setpoints."""

    name = "ardupilot"
    mav_autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    default_listen = "tcp:0.0.0.0:5760"  # SITL's SERIAL0 ...
    default_out = ("127.0.0.1:14550",)  # ... and sim_vehicle.py's UDP out to a GCS
    pilot_mode = "LOITER"
    hold_mode = "LOITER"
    landed_mode = "STABILIZE"
    land_mode = "LAND"
    rtl_mode = "RTL"
    arm_failed_result = mavlink.MAV_RESULT_FAILED
    armable_modes = ("STABILIZE", "ALT_HOLD", "GUIDED", "LOITER", "POSHOLD")
    flight_sw_version = (4 << 24) | (5 << 16) | (7 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL  # 4.5.7
    acks_set_mode = True  # GCS_Common.cpp: COMMAND_ACK with command = MAVLINK_MSG_ID_SET_MODE
    armed_text = "Arming motors"
    disarmed_text = "Disarming motors"
    land_speed_m_s = 0.5  # LAND_SPEED 50 cm/s
    stream_timing = ARDUPILOT_SITL
    extra_streams_s = {"EKF_STATUS_REPORT": 0.2}  # noqa: RUF012 (class constant) a GCS waits on its flags
    # AP_Terrain's report: not streamed to a companion port by default (the recorded SITL sent
    # none); SET_MESSAGE_INTERVAL switches it on (GCS_Common maps it to MSG_TERRAIN_REPORT).
    optional_streams = ("TERRAIN_REPORT",)
    behaviours = {  # noqa: RUF012 (class constant)
        "STABILIZE": Behaviour.STICKS_CENTRED,
        "ALT_HOLD": Behaviour.STICKS_CENTRED,
        "GUIDED": Behaviour.FOLLOW,
        "LOITER": Behaviour.HOLD,
        "RTL": Behaviour.RTL,
        "LAND": Behaviour.LAND,
        "POSHOLD": Behaviour.HOLD,
        "BRAKE": Behaviour.HOLD,
    }

    @staticmethod
    def make_inner_loop(vehicle: Vehicle) -> InnerLoop:
        return ArduCopterMultirotor(vehicle)

    def custom_mode(self) -> int:
        return MODES[self.mode]

    def base_mode(self) -> int:
        flags = (
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
        if self.mode in _POSITION_MODES:
            flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def mode_from_custom(self, base_mode: int, custom_mode: int, custom_sub_mode: int) -> str | None:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        for name, number in MODES.items():
            if number == custom_mode:
                return name
        return None

    def accepts_frame(self, frame: int) -> bool:
        return frame in (
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
            mavlink.MAV_FRAME_BODY_NED,
            mavlink.MAV_FRAME_BODY_OFFSET_NED,
        )

    def takes_setpoints_now(self) -> bool:
        return self.mode == "GUIDED"

    def set_mode(self, mode: str) -> None:
        if mode != self.mode:
            self.setpoint = None  # entering GUIDED starts from a hover, not an old command
            self.taking_off = False
        super().set_mode(mode)

    def takeoff(self, param7: float, t_s: float) -> int:
        """Only armed, on the ground and in GUIDED; param7 is the height above home, m."""
        if not (self.armed and self.mode == "GUIDED" and self.on_ground):
            return mavlink.MAV_RESULT_FAILED
        if not 0.5 <= param7 <= 1000.0:
            return mavlink.MAV_RESULT_FAILED
        self.setpoint = None
        st = self.vehicle.state
        self.takeoff_down_m = self.ground_down_m - param7
        self.hold_target = (st.north, st.east, self.takeoff_down_m)
        self.taking_off = True
        return mavlink.MAV_RESULT_ACCEPTED

    taking_off = False  # a guided takeoff is climbing

    @property
    def behaviour(self) -> Behaviour:
        if self.mode == "GUIDED" and self.taking_off:
            return Behaviour.TAKEOFF
        return self.behaviours[self.mode]

    def on_takeoff_done(self) -> None:
        # A guided takeoff ends in a guided position hold at the takeoff height.
        self.taking_off = False
        st = self.vehicle.state
        self.setpoint = Setpoint(0.0, st.north, st.east, self.takeoff_down_m, None, None, None, None, 0.0)

    def active_setpoint(self, t_s: float) -> Setpoint | None:
        sp = self.setpoint
        if sp is None:
            return None
        if sp.vn is not None and t_s - sp.t_s > GUID_TIMEOUT_S:
            return None  # GUID_TIMEOUT: zero velocity, hover in GUIDED
        return sp

    def offer_setpoint(self, sp: SetpointIn, t_s: float) -> str | None:
        refused = super().offer_setpoint(sp, t_s)
        if refused is None:
            self.taking_off = False  # a guided command replaces the takeoff (mode_guided.cpp)
        return refused

    def check_failsafes(self, t_s: float) -> None:
        """ArduCopter's failsafes (radio, GCS, battery) are not emulated; GUID_TIMEOUT lives in
        active_setpoint."""
