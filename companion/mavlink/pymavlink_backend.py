"""The pymavlink backend: the shared receive side (companion.mavlink.backend.LinkBackend: the
autopilot's address pinned, detections only from it or from the --detections link's one
sender), COMMAND_LONG with ACK and bounded retry, HEARTBEAT at 1 Hz, and the setpoints, texts
and gimbal commands packed by pymavlink.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

from companion.actions import (
    CameraStopTracking,
    CameraTrackPoint,
    GimbalPoint,
    NamedValues,
    SendParam,
    Setpoint,
)
from companion.clocks import Clock
from companion.config import Config
from companion.mavlink.backend import LinkBackend, OnEvent
from companion.mavlink.flavours import MAV_CMD_DO_SET_MODE, Flavour
from companion.mavlink.frames import Encoder
from companion.mavlink.wire import (
    GIMBAL_MANAGER_INFORMATION_ID,
    GIMBAL_POINT_FLAGS,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_FRAME_BODY_NED,
    RESULT_NAMES,
    TYPE_MASK_VEL_YAWRATE,
    camera_command,
    gimbal_take_command,
    mavlink2,
    terrain_reports_command,
)

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
PARAM_TYPE_REAL32 = 9  # MAV_PARAM_TYPE_REAL32
# The messages sent every step or so, packed without pymavlink's objects (frames.Encoder).
_SETPOINT = Encoder(mavlink2.MAVLink_set_position_target_local_ned_message)
_NAMED_VALUE = Encoder(mavlink2.MAVLink_named_value_float_message)
_GIMBAL_POINT = Encoder(mavlink2.MAVLink_gimbal_manager_set_pitchyaw_message)


def stream_intervals(cfg: Config) -> dict[int, float]:
    """Message id -> rate (Hz) requested with SET_MESSAGE_INTERVAL."""
    rate = cfg.tracker.setpoint_rate_hz
    return {
        mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: rate,
        mavlink2.MAVLINK_MSG_ID_ATTITUDE: rate,
        mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
        mavlink2.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
        mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
        mavlink2.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0,
        mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    }


class PymavlinkBackend(LinkBackend):
    name = "pymavlink"

    def __init__(
        self,
        cfg: Config,
        connect: str,
        detections_url: str | None = None,
        log_dir: Path | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__(cfg, connect, detections_url, log_dir, clock)
        self._streams_requested = False
        self.gimbal_compid = cfg.vehicle.compid  # the gimbal manager: the autopilot, unless it says

    def _on_autopilot_heartbeat(self) -> None:
        if not self._streams_requested:
            self._streams_requested = True
            self._spawn(self._request_streams())

    async def start(self, on_event: OnEvent) -> None:
        self.on_event = on_event
        await self._open_links()
        self._spawn(self._heartbeat_loop())

    async def _heartbeat_loop(self) -> None:
        while True:
            msg = mavlink2.MAVLink_heartbeat_message(
                MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE, 3
            )
            self.vehicle.send(msg)
            if self.det_link is not None:
                self.det_link.send(msg)
            # The 1 Hz HEARTBEAT period itself, on the wall clock on every clock: nothing the
            # autopilot does depends on when it arrives, and it must go out while no state comes.
            await asyncio.sleep(1.0)

    async def _request_streams(self) -> None:
        for msg_id, rate_hz in stream_intervals(self.cfg).items():
            await self.command(MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / rate_hz), retries=1)

    # ---- commands --------------------------------------------------------------------

    async def command(
        self,
        command: int,
        params: tuple[float, ...],
        retries: int | None = None,
        timeout_s: float | None = None,
        compid: int | None = None,
    ) -> tuple[bool, str]:
        """COMMAND_LONG to the autopilot (or another component of its system), waiting for
        that component's COMMAND_ACK; refused or unanswered: retried."""
        tc, vc = self.cfg.tracker, self.cfg.vehicle
        retries = tc.command_retries if retries is None else retries
        timeout_s = tc.command_timeout_s if timeout_s is None else timeout_s
        compid = vc.compid if compid is None else compid
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        q: asyncio.Queue[int] = asyncio.Queue()
        self._acks[(compid, command)] = q
        reason = "no COMMAND_ACK"
        try:
            for attempt in range(retries + 1):
                msg = mavlink2.MAVLink_command_long_message(vc.sysid, compid, command, attempt, *p)
                self.vehicle.send(msg)
                try:
                    while True:
                        result = await self.clock.wait_for(q.get(), timeout_s)
                        if result != 5:  # IN_PROGRESS: the final ACK follows
                            break
                except TimeoutError:
                    reason = "no COMMAND_ACK"
                    continue
                if result == 0:
                    return True, ""
                reason = RESULT_NAMES.get(result, str(result))
                if self.last_statustext and compid == vc.compid:  # the autopilot's reason, said
                    reason += f" ({self.last_statustext})"
                if result in (3,) or attempt == retries:  # UNSUPPORTED will not change with a retry
                    break
                await self.clock.sleep(timeout_s)  # back off before the retry: the autopilot is busy
        finally:
            self._acks.pop((compid, command), None)
        return False, reason

    async def set_mode(self, flavour: Flavour, kind: str) -> tuple[bool, str]:
        mode = flavour.OFFBOARD if kind == "offboard" else flavour.HOLD
        return await self.command(MAV_CMD_DO_SET_MODE, mode.params)

    async def arm(self) -> tuple[bool, str]:
        return await self.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))

    async def takeoff(self, flavour: Flavour, height_m: float, home_amsl_m: float) -> tuple[bool, str]:
        alt = flavour.takeoff_altitude(height_m, home_amsl_m)
        return await self.command(MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, alt))

    async def gimbal_take(self) -> tuple[bool, str]:
        vc = self.cfg.vehicle
        return await self.command(*gimbal_take_command(vc.own_sysid, vc.own_compid))

    async def camera_command(self, a: CameraTrackPoint | CameraStopTracking) -> tuple[bool, str]:
        command, params = camera_command(a)
        return await self.command(command, params, compid=self.cfg.camera.compids[0])

    def request_terrain_reports(self, rate_hz: float) -> None:
        vc = self.cfg.vehicle
        command, params = terrain_reports_command(rate_hz)
        p = (*params, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.vehicle.send(mavlink2.MAVLink_command_long_message(vc.sysid, vc.compid, command, 0, *p))

    def request_gimbal_information(self) -> None:
        vc = self.cfg.vehicle
        msg_id = GIMBAL_MANAGER_INFORMATION_ID
        self.vehicle.send(
            mavlink2.MAVLink_command_long_message(
                vc.sysid, vc.compid, MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0
            )
        )

    def read_params(self, names: tuple[str, ...]) -> None:
        vc = self.cfg.vehicle
        for name in names:
            msg = mavlink2.MAVLink_param_request_read_message(vc.sysid, vc.compid, name.encode(), -1)
            self.vehicle.send(msg)

    def param_value(self, p: SendParam) -> None:
        msg = mavlink2.MAVLink_param_value_message
        self.vehicle.send(msg(p.name.encode(), p.value, PARAM_TYPE_REAL32, p.count, p.index))

    # ---- streams ---------------------------------------------------------------------

    def send_setpoint(self, sp: Setpoint) -> None:
        vc = self.cfg.vehicle
        self.vehicle.send_fields(
            _SETPOINT,
            sp.time_boot_ms & 0xFFFFFFFF,
            vc.sysid,
            vc.compid,
            MAV_FRAME_BODY_NED,
            TYPE_MASK_VEL_YAWRATE,
            0.0,
            0.0,
            0.0,
            sp.vx,
            sp.vy,
            sp.vz,
            0.0,
            0.0,
            0.0,
            0.0,
            sp.yaw_rate,
        )

    def statustext(self, text: str, severity: int) -> None:
        data = text.encode("utf-8", "replace")[:50]
        self.vehicle.send(mavlink2.MAVLink_statustext_message(severity, data))

    def named_values(self, nv: NamedValues) -> None:
        for name, value in nv.values:
            self.vehicle.send_fields(_NAMED_VALUE, nv.time_boot_ms & 0xFFFFFFFF, name.encode(), value)

    def gimbal_point(self, gp: GimbalPoint) -> None:
        vc = self.cfg.vehicle
        self.vehicle.send_fields(
            _GIMBAL_POINT, vc.sysid, self.gimbal_compid, GIMBAL_POINT_FLAGS, 0, gp.pitch_rad, gp.yaw_rad,
            math.nan, math.nan,
        )  # fmt: skip
