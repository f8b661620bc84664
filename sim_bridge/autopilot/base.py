"""What every emulated autopilot does: arming, modes, setpoint checks, and flying the airframe.

A flavour (px4.py, ardupilot.py) says which modes it has, how they appear in HEARTBEAT, which
setpoint frames it takes, what its failsafes do and which inner loop flies its airframe
(sim_bridge.models.px4_multirotor, .ardupilot_multirotor). This module turns a mode into a
velocity demand on that loop. Pure: plant time comes in as arguments, output goes out as
STATUSTEXT entries in `texts` and mode names in `mode_history`.
"""

from __future__ import annotations

import math
import os
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields, is_dataclass
from enum import Enum

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.autopilot.timing import StreamTiming
from sim_bridge.models.vehicle import InnerLoop, Vehicle, VelocityDemand

FORCE_DISARM_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2 that overrides the checks
ABSURD_SPEED_M_S = 100.0  # no multicopter flies this; a setpoint beyond it is a bug upstream
ABSURD_YAW_RATE_RAD_S = 20.0
ABSURD_POSITION_M = 1.0e5
HOLD_GAIN_1_S = 1.0  # position-hold P gain, (m/s) per m
HOLD_MAX_SPEED_M_S = 5.0
YAW_GAIN_1_S = 2.0  # yaw-angle setpoint P gain, (rad/s) per rad
GROUND_EPS_M = 0.05

# type_mask bits of SET_POSITION_TARGET_LOCAL_NED (POSITION_TARGET_TYPEMASK in common.xml).
_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111 << 3
_IGNORE_ACC = 0b111 << 6
_IGNORE_YAW = 1 << 10
_IGNORE_YAW_RATE = 1 << 11


class Behaviour(Enum):
    """How a mode moves the airframe."""

    FOLLOW = "follow"  # the client's setpoints (PX4 OFFBOARD, ArduCopter GUIDED)
    HOLD = "hold"  # hold the position where the mode began (Hold, LOITER, BRAKE, POSCTL)
    STICKS_CENTRED = "sticks_centred"  # a manual mode with no pilot input: zero velocity
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A checked SET_POSITION_TARGET_LOCAL_NED, already in NED (m, m/s, rad, rad/s).

    ``None`` marks a field the type_mask ignores. ``t_s`` is the plant time it arrived.
    """

    t_s: float
    north: float | None
    east: float | None
    down: float | None
    vn: float | None
    ve: float | None
    vd: float | None
    yaw: float | None
    yaw_rate: float | None


@dataclass(frozen=True, slots=True)
class SetpointIn:
    """The fields of SET_POSITION_TARGET_LOCAL_NED as they came off the wire."""

    frame: int
    type_mask: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    yaw: float
    yaw_rate: float


class Autopilot(ABC):
    """One emulated autopilot flying one Vehicle. Subclasses fill in the flavour."""

    name: str  # "px4" | "ardupilot"
    mav_autopilot: int  # HEARTBEAT.autopilot
    default_listen: str  # the real SITL's endpoint, see sim_bridge.server
    default_out: tuple[str, ...]
    pilot_mode: str  # where a pilot taking over puts it
    hold_mode: str  # where start_airborne puts it
    landed_mode: str  # the mode at power-up on the ground
    land_mode: str
    rtl_mode: str  # where MAV_CMD_NAV_RETURN_TO_LAUNCH puts it
    behaviours: dict[str, Behaviour]
    armable_modes: tuple[str, ...]  # modes an arm command is allowed in, on the ground
    arm_failed_result: int = mavlink.MAV_RESULT_DENIED
    acks_set_mode: bool = False  # whether a SET_MODE message gets a COMMAND_ACK
    flight_sw_version: int  # AUTOPILOT_VERSION: major << 24 | minor << 16 | patch << 8 | type
    prearm_ready_s: float | None = None  # plant time when SYS_STATUS reports PREARM_CHECK healthy
    extra_streams_s: dict[str, float] = {}  # noqa: RUF012 (class constant) flavour's own streams, s
    optional_streams: tuple[str, ...] = ()  # the flavour's streams that are off until asked for
    stream_timing: StreamTiming = StreamTiming()  # when the state goes out and its stamps

    def __init__(self, vehicle: Vehicle, home_alt_amsl_m: float, ground_down_m: float = 0.0) -> None:
        self.vehicle = vehicle
        self.inner_loop = self.make_inner_loop(vehicle)
        self.home_alt_amsl_m = home_alt_amsl_m
        self.ground_down_m = ground_down_m
        self.armed = False
        self.mode = self.landed_mode
        self.mode_history: list[str] = [self.mode]
        self.texts: list[tuple[int, str]] = []  # (MAV_SEVERITY, text), drained by the server
        self.setpoint: Setpoint | None = None
        self.last_setpoint_t_s = -math.inf
        st = vehicle.state
        self.hold_target = (st.north, st.east, st.down)
        self.takeoff_down_m = st.down
        self.home_ne = (st.north, st.east)
        self.refused_modes: set[str] = set()  # fault injection: requests for these are DENIED

    def parameters(self) -> dict[str, float]:
        """The autopilot parameters the plant models, by their real names and in their units
        (its inner loop's: Px4Params, ArduCopterParams), as PARAM_VALUE reports them."""
        p = getattr(self.inner_loop, "params", None)
        if p is None or not is_dataclass(p):
            return {}
        values = {f.name: getattr(p, f.name) for f in fields(p) if f.name.isupper()}
        return {name: float(v) for name, v in values.items() if v is not None}

    # --- flavour hooks -------------------------------------------------------------------
    @staticmethod
    @abstractmethod
    def make_inner_loop(vehicle: Vehicle) -> InnerLoop:
        """The flavour's velocity, attitude and rate loops on its SITL airframe
        (sim_bridge.models.px4_multirotor, sim_bridge.models.ardupilot_multirotor)."""

    @abstractmethod
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode for the current mode."""

    @abstractmethod
    def base_mode(self) -> int:
        """HEARTBEAT.base_mode for the current mode and arming state."""

    @abstractmethod
    def mode_from_custom(self, base_mode: int, custom_mode: int, custom_sub_mode: int) -> str | None:
        """The mode a SET_MODE / DO_SET_MODE asks for, or None if this autopilot has none such."""

    @abstractmethod
    def accepts_frame(self, frame: int) -> bool:
        """Whether SET_POSITION_TARGET_LOCAL_NED in this MAV_FRAME is taken at all."""

    def mode_entry_result(self, mode: str, t_s: float) -> int:
        """MAV_RESULT for switching to ``mode`` now (before any side effects): any mode by default."""
        return mavlink.MAV_RESULT_ACCEPTED

    @abstractmethod
    def takeoff(self, param7: float, t_s: float) -> int:
        """MAV_CMD_NAV_TAKEOFF; returns the MAV_RESULT."""

    def can_arm(self) -> bool:
        """Whether arming now is allowed: on the ground, in an armable mode."""
        return self.on_ground and self.mode in self.armable_modes

    def active_setpoint(self, t_s: float) -> Setpoint | None:
        """The setpoint a FOLLOW mode flies now, None for zero velocity (a timeout); by default
        the last one taken, however old (a flavour's own loss failsafe ends the mode instead)."""
        return self.setpoint

    @abstractmethod
    def check_failsafes(self, t_s: float) -> None:
        """Flavour failsafes, run before each physics step."""

    def takes_setpoints_now(self) -> bool:
        """Whether an arriving setpoint is stored (PX4: always; ArduCopter: only in GUIDED)."""
        return True

    @abstractmethod
    def on_takeoff_done(self) -> None:
        """What the flavour does when the takeoff altitude is reached."""

    def on_landed(self) -> None:
        """Land finished: both autopilots disarm on touchdown."""
        self.armed = False

    # --- state ---------------------------------------------------------------------------
    @property
    def behaviour(self) -> Behaviour:
        return self.behaviours[self.mode]

    @property
    def in_offboard(self) -> bool:
        """True while the client's setpoints fly the vehicle (report's offboard_fraction)."""
        return self.armed and self.behaviour is Behaviour.FOLLOW

    @property
    def reported_vd_m_s(self) -> float:
        """The vertical speed the autopilot believes and reports (LOCAL_POSITION_NED.vz), m/s
        down: the truth plus its estimator's error (PX4's drifts; sim_bridge.models.px4_multirotor)."""
        return self.vehicle.state.vd + self.inner_loop.vd_error_m_s

    @property
    def on_ground(self) -> bool:
        return self.vehicle.state.down >= self.ground_down_m - GROUND_EPS_M

    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state."""
        if self.on_ground and not (self.armed and self.behaviour is Behaviour.TAKEOFF):
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.behaviour is Behaviour.TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.behaviour is Behaviour.LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def system_status(self) -> int:
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    def text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.texts.append((severity, text))

    def set_mode(self, mode: str) -> None:
        """Switch now (no checks): a hold mode holds where the vehicle is."""
        if mode == self.mode:
            return
        st = self.vehicle.state
        self.hold_target = (st.north, st.east, st.down)
        self.mode = mode
        self.mode_history.append(mode)

    def request_mode(self, mode: str | None, t_s: float) -> int:
        """A mode change from any GCS (SET_MODE or DO_SET_MODE); returns the MAV_RESULT."""
        if mode is None or mode not in self.behaviours:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if mode in self.refused_modes:
            self.text(f"{mode} refused", mavlink.MAV_SEVERITY_WARNING)
            return mavlink.MAV_RESULT_DENIED
        result = self.mode_entry_result(mode, t_s)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self.set_mode(mode)
        return result

    def pilot_takeover(self) -> None:
        """A pilot flips the RC mode switch: the autopilot obeys and stays there."""
        self.set_mode(self.pilot_mode)
        self.text(f"Pilot took over: {self.pilot_mode}", mavlink.MAV_SEVERITY_WARNING)

    def start_airborne(self, alt_m: float) -> None:
        """Put the vehicle in the air at alt_m above the ground, armed, in the hold mode."""
        st = self.vehicle.state
        st.down = self.ground_down_m - alt_m
        self.armed = True
        self.mode = self.hold_mode
        self.mode_history = [self.mode]
        self.hold_target = (st.north, st.east, st.down)
        self.inner_loop.reset()

    # --- commands ------------------------------------------------------------------------
    def arm_disarm(self, arm: bool, force: bool) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        if arm:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if not force and not self.can_arm():
                return self.arm_failed_result
            self.armed = True
            self.text(self.armed_text)
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.on_ground and not force:
            return self.arm_failed_result
        self.armed = False
        self.text(self.disarmed_text)
        return mavlink.MAV_RESULT_ACCEPTED

    armed_text = "Armed"
    disarmed_text = "Disarmed"

    # --- setpoints -----------------------------------------------------------------------
    def offer_setpoint(self, sp: SetpointIn, t_s: float) -> str | None:
        """Check and store a setpoint; returns None if taken, else why it was refused."""
        if not self.accepts_frame(sp.frame):
            return "frame"
        if not self.takes_setpoints_now():
            return "mode"
        use_pos = (sp.type_mask & _IGNORE_POS) != _IGNORE_POS
        use_vel = (sp.type_mask & _IGNORE_VEL) != _IGNORE_VEL
        use_yaw = not sp.type_mask & _IGNORE_YAW
        use_yaw_rate = not sp.type_mask & _IGNORE_YAW_RATE
        if not (use_pos or use_vel):
            return "type_mask"  # acceleration-only setpoints are not emulated
        used = [*(sp.x, sp.y, sp.z)[: 3 * use_pos], *(sp.vx, sp.vy, sp.vz)[: 3 * use_vel]]
        used += [sp.yaw] * use_yaw + [sp.yaw_rate] * use_yaw_rate
        if not all(math.isfinite(v) for v in used):
            return "nonfinite"
        if use_pos and max(abs(sp.x), abs(sp.y), abs(sp.z)) > ABSURD_POSITION_M:
            return "absurd"
        if use_vel and math.sqrt(sp.vx**2 + sp.vy**2 + sp.vz**2) > ABSURD_SPEED_M_S:
            return "absurd"
        if use_yaw_rate and abs(sp.yaw_rate) > ABSURD_YAW_RATE_RAD_S:
            return "absurd"
        st = self.vehicle.state
        body = sp.frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
        offset = body or sp.frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED
        c, s = (math.cos(st.yaw), math.sin(st.yaw)) if body else (1.0, 0.0)
        north = east = down = vn = ve = vd = None
        if use_pos:
            north, east, down = c * sp.x - s * sp.y, s * sp.x + c * sp.y, sp.z
            if offset:
                north, east, down = north + st.north, east + st.east, down + st.down
        if use_vel:
            # Rotated by the yaw at arrival only, as both autopilots do; vz is never rotated.
            vn, ve, vd = c * sp.vx - s * sp.vy, s * sp.vx + c * sp.vy, sp.vz
        self.last_setpoint_t_s = t_s
        self.setpoint = Setpoint(
            t_s,
            north,
            east,
            down,
            vn,
            ve,
            vd,
            sp.yaw if use_yaw else None,
            sp.yaw_rate if use_yaw_rate else None,
        )
        return None

    # --- motion --------------------------------------------------------------------------
    def step(self, t_s: float, dt_s: float) -> None:
        """Run failsafes, turn the mode into a velocity demand, and fly it through the flavour's
        inner loop for dt_s (s)."""
        self.check_failsafes(t_s)
        st = self.vehicle.state
        b = self.behaviour if self.armed else Behaviour.STICKS_CENTRED
        demand = self._demand(b, t_s)
        if self.on_ground and (not self.armed or demand.vd >= 0.0):
            # On the ground and not asked to climb (disarmed, or armed and idle): it stays put.
            st.down = self.ground_down_m
            self.vehicle.stop()
            self.inner_loop.reset()
            if self.armed and b is Behaviour.LAND:
                self.on_landed()
            return
        self.inner_loop.step(demand, dt_s)
        if b is Behaviour.TAKEOFF and abs(st.down - self.takeoff_down_m) < 0.2:
            self.on_takeoff_done()
        elif b is Behaviour.RTL and math.hypot(st.north - self.home_ne[0], st.east - self.home_ne[1]) < 1.0:
            self.set_mode(self.land_mode)
        if st.down > self.ground_down_m:
            st.down = self.ground_down_m
            st.vd = min(st.vd, 0.0)
            if self.armed and self.behaviour is Behaviour.LAND:
                self.on_landed()

    land_speed_m_s = 0.7
    rtl_speed_m_s = 5.0

    def _demand(self, b: Behaviour, t_s: float) -> VelocityDemand:
        """The velocity and yaw rate the behaviour asks of the inner loop now."""
        st = self.vehicle.state
        if b is Behaviour.FOLLOW:
            return self._setpoint_demand(self.active_setpoint(t_s))
        if b is Behaviour.HOLD:
            return self._fly_to(*self.hold_target, HOLD_MAX_SPEED_M_S)
        if b is Behaviour.TAKEOFF:
            n, e, _ = self.hold_target
            return self._fly_to(n, e, self.takeoff_down_m, HOLD_MAX_SPEED_M_S)
        if b is Behaviour.LAND:
            n, e, _ = self.hold_target
            demand = self._fly_to(n, e, st.down, HOLD_MAX_SPEED_M_S)
            demand.vd = self.land_speed_m_s
            return demand
        if b is Behaviour.RTL:
            return self._fly_to(*self.home_ne, st.down, self.rtl_speed_m_s)
        return VelocityDemand()  # STICKS_CENTRED: zero velocity, the autopilot's own hover

    def _fly_to(self, north: float, east: float, down: float, max_speed_m_s: float) -> VelocityDemand:
        st = self.vehicle.state
        vn = HOLD_GAIN_1_S * (north - st.north)
        ve = HOLD_GAIN_1_S * (east - st.east)
        speed = math.hypot(vn, ve)
        if speed > max_speed_m_s:
            vn, ve = vn * max_speed_m_s / speed, ve * max_speed_m_s / speed
        return VelocityDemand(vn, ve, HOLD_GAIN_1_S * (down - st.down), 0.0)

    def _setpoint_demand(self, sp: Setpoint | None) -> VelocityDemand:
        st = self.vehicle.state
        if sp is None:
            return VelocityDemand()
        vn = sp.vn or 0.0
        ve = sp.ve or 0.0
        vd = sp.vd or 0.0
        if sp.north is not None and sp.east is not None and sp.down is not None:
            vn += HOLD_GAIN_1_S * (sp.north - st.north)
            ve += HOLD_GAIN_1_S * (sp.east - st.east)
            vd += HOLD_GAIN_1_S * (sp.down - st.down)
        if sp.yaw_rate is not None:
            r = sp.yaw_rate
        elif sp.yaw is not None:
            r = YAW_GAIN_1_S * math.remainder(sp.yaw - st.yaw, 2.0 * math.pi)
        else:
            r = 0.0
        return VelocityDemand(vn, ve, vd, r)
