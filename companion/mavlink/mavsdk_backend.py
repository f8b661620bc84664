"""The MAVSDK backend (mavsdk 4.x): MAVSDK's Offboard and Action plugins, on the app's own link.

Setpoints go through Offboard.set_velocity_body (MAVSDK builds the same BODY_NED 0x05C7
message, stamped with its own clock, so the plant's lockstep does not apply: use a speed-up),
called on the loop as the tracker makes them, as are the fire-and-forget messages (texts,
named values, gimbal commands, through MavlinkDirect; see _attach); mode changes through
offboard.start() and action.hold() on PX4 (a DO_SET_MODE command otherwise); arming and
takeoff through ActionAsync.

MAVSDK's own UDP server takes anyone: with mavsdk 4.1.0 on udpin, a second sender that claims
sysid 1 has its CAMERA_TRACKING_* delivered like the autopilot's, is sent MAVSDK's output
(HEARTBEAT, commands, setpoints to system 1) as well, and MavlinkDirect does not say which
address a message came from. So MAVSDK gets a raw:// connection instead: the app's
MavlinkLink (companion.mavlink.backend.LinkBackend, the same receive side as the pymavlink
backend) owns the socket, pins the autopilot's address, decodes what it reads itself, passes
MAVSDK only the messages from the autopilot's address, and sends MAVSDK's output only there.
MAVSDK packs its messages unsigned: with a signing key this backend is refused (exit 2).
MAVSDK calls back from its own thread; each call is handed to the loop, nothing polls.
"""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path
from typing import Any

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.system import System
from mavsdk.component_type import ComponentType
from mavsdk.mavsdk import Configuration, Mavsdk
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed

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
from companion.mavlink.wire import (
    GIMBAL_MANAGER_INFORMATION_ID,
    GIMBAL_POINT_FLAGS,
    MAV_CMD_REQUEST_MESSAGE,
    RESULT_NAMES,
    camera_command,
    gimbal_take_command,
    terrain_reports_command,
)


class MavsdkBackend(LinkBackend):
    name = "mavsdk"

    def __init__(
        self,
        cfg: Config,
        connect: str,
        detections_url: str | None = None,
        log_dir: Path | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__(cfg, connect, detections_url, log_dir, clock)
        self.counts = {"setpoints": 0, "send_errors": 0}
        self._ms: Mavsdk | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._offboard: OffboardAsync | None = None
        self._action: ActionAsync | None = None
        self._direct: MavlinkDirectAsync | None = None
        self._offboard_now: Offboard | None = None  # the synchronous plugins under the wrappers
        self._direct_now: MavlinkDirect | None = None
        self._ready = asyncio.Event()

    async def start(self, on_event: OnEvent) -> None:
        self.on_event = on_event
        await self._open_links()
        loop = self._loop = asyncio.get_running_loop()
        conf = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        conf.system_id = self.cfg.vehicle.own_sysid
        conf.component_id = self.cfg.vehicle.own_compid
        self._ms = Mavsdk(conf)
        await loop.run_in_executor(None, self._ms.add_any_connection_with_handle, "raw://")
        self._ms.subscribe_raw_bytes_to_be_sent(self._from_mavsdk)

    def _from_mavsdk(self, data: bytes) -> None:
        """MAVSDK's thread: its packed output, to the autopilot's address only (via the loop)."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self.vehicle.send_bytes, data)

    def _forward(self, msg: Any) -> None:
        if self._ms is not None:
            self._ms.pass_received_raw_bytes(bytes(msg.get_msgbuf()))
            if self._offboard is None:
                self._attach()

    def _attach(self) -> None:
        """Take the autopilot once MAVSDK has discovered it: checked (not waited for) after each
        message passed to it, on the loop. Not first_autopilot_async: with mavsdk 4.1.0 a wait
        cancelled at shutdown can still call back into MAVSDK's teardown, which then finds a
        System it did not know of and aborts the process (seen in about 1 in 30 closes)."""
        assert self._ms is not None
        raw = self._ms.first_autopilot(0.0)
        if raw is None:
            return
        system = System(raw)
        self._offboard = OffboardAsync(system)
        self._action = ActionAsync(system)
        self._direct = MavlinkDirectAsync(system)
        # The wrapper runs every call in a thread pool (run_in_executor): a hop of 0.6-1 ms of
        # CPU per call, 30-60x the call itself (bench/bench_stream.py), 3-5 % of a core at 50 Hz.
        # Calls that only queue a message (setpoints, fire-and-forget messages) go to the plugin
        # under it (mavsdk 4.x keeps it as _plugin; pinned in pyproject.toml) on the loop.
        self._offboard_now = self._offboard._plugin
        self._direct_now = self._direct._plugin
        self._ready.set()

    async def _close_client(self) -> None:
        ms, self._ms = self._ms, None
        self._offboard = self._action = self._direct = None
        self._offboard_now = self._direct_now = None  # nothing reaches MAVSDK while it goes
        if ms is not None:
            await asyncio.get_running_loop().run_in_executor(None, ms.destroy)

    # ---- setpoints: sent at once, on the loop ---------------------------------------

    def send_setpoint(self, sp: Setpoint) -> None:
        """set_velocity_body only queues one MAVLink message (it waits on nothing: 20 us of CPU),
        so it is called here, through the plugin under mavsdk's asyncio wrapper (see _attach);
        before the autopilot is found there is nobody to send to."""
        if self._offboard_now is None:
            return
        try:
            self._offboard_now.set_velocity_body(
                VelocityBodyYawspeed(sp.vx, sp.vy, sp.vz, math.degrees(sp.yaw_rate))
            )
            self.counts["setpoints"] += 1
        except Exception:  # MAVSDK raises its OffboardError on a refused setpoint
            self.counts["send_errors"] += 1

    # ---- commands --------------------------------------------------------------------

    async def _command_long(
        self, command: int, params: tuple[float, ...], compid: int | None = None
    ) -> tuple[bool, str]:
        """COMMAND_LONG to the autopilot (or compid, of its system), MAVSDK waiting for the ACK."""
        await self._ready.wait()
        assert self._direct is not None
        vc = self.cfg.vehicle
        compid = vc.compid if compid is None else compid
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        fields = {"target_system": vc.sysid, "target_component": compid, "command": command,
                  "confirmation": 0} | {f"param{i + 1}": p[i] for i in range(7)}  # fmt: skip
        msg = MavlinkMessage("COMMAND_LONG", vc.own_sysid, vc.own_compid, vc.sysid, compid,
                             json.dumps(fields))  # fmt: skip
        try:
            ack = await self._direct.send_command(msg)
        except Exception as exc:  # MavlinkDirectError: no final COMMAND_ACK
            return False, f"no COMMAND_ACK ({exc})"
        result = json.loads(ack.fields_json).get("result", -1)
        return (True, "") if result == 0 else (False, RESULT_NAMES.get(result, str(result)))

    async def _call(self, coro: Any) -> tuple[bool, str]:
        try:
            await coro
        except Exception as exc:  # MAVSDK's ActionError / OffboardError carry the reason
            return False, str(exc)
        return True, ""

    async def set_mode(self, flavour: Flavour, kind: str) -> tuple[bool, str]:
        """Refusals are retried (tracker.command_retries, command_timeout_s apart), as the
        pymavlink backend does: PX4 refuses OFFBOARD until it has seen the stream."""
        await self._ready.wait()
        assert self._offboard is not None and self._action is not None
        tc = self.cfg.tracker
        ok, reason = False, ""
        for attempt in range(tc.command_retries + 1):
            if flavour.name == "px4":
                call = self._offboard.start() if kind == "offboard" else self._action.hold()
                ok, reason = await self._call(call)
            else:
                mode = flavour.OFFBOARD if kind == "offboard" else flavour.HOLD
                ok, reason = await self._command_long(MAV_CMD_DO_SET_MODE, mode.params)
            if ok or attempt == tc.command_retries:
                break
            await self.clock.sleep(tc.command_timeout_s)  # back off before the retry
        return ok, reason

    async def arm(self) -> tuple[bool, str]:
        await self._ready.wait()
        assert self._action is not None
        return await self._call(self._action.arm())

    async def takeoff(self, flavour: Flavour, height_m: float, home_amsl_m: float) -> tuple[bool, str]:
        await self._ready.wait()
        assert self._action is not None
        ok, reason = await self._call(self._action.set_takeoff_altitude(height_m))
        return await self._call(self._action.takeoff()) if ok else (ok, reason)

    async def gimbal_take(self) -> tuple[bool, str]:
        vc = self.cfg.vehicle
        return await self._command_long(*gimbal_take_command(vc.own_sysid, vc.own_compid))

    async def camera_command(self, a: CameraTrackPoint | CameraStopTracking) -> tuple[bool, str]:
        """Retried on a refusal as set_mode is (MAVSDK retries an unanswered one itself)."""
        command, params = camera_command(a)
        tc = self.cfg.tracker
        ok, reason = False, ""
        for attempt in range(tc.command_retries + 1):
            ok, reason = await self._command_long(command, params, self.cfg.camera.compids[0])
            if ok or reason == "UNSUPPORTED" or attempt == tc.command_retries:
                break
            await self.clock.sleep(tc.command_timeout_s)
        return ok, reason

    # ---- fire-and-forget messages -----------------------------------------------------

    def _send(self, name: str, fields: dict[str, Any]) -> None:
        """One message, queued at once on the loop (as the setpoints, see _attach)."""
        if self._direct_now is None:
            return
        vc = self.cfg.vehicle
        msg = MavlinkMessage(name, vc.own_sysid, vc.own_compid, vc.sysid, vc.compid, json.dumps(fields))
        try:
            self._direct_now.send_message(msg)
        except Exception:  # MavlinkDirectError: count, the next one may pass
            self.counts["send_errors"] += 1

    def statustext(self, text: str, severity: int) -> None:
        self._send("STATUSTEXT", {"severity": severity, "text": text[:50], "id": 0, "chunk_seq": 0})

    def named_values(self, nv: NamedValues) -> None:
        for name, value in nv.values:
            self._send("NAMED_VALUE_FLOAT", {"time_boot_ms": nv.time_boot_ms, "name": name, "value": value})

    def gimbal_point(self, gp: GimbalPoint) -> None:
        vc = self.cfg.vehicle
        # JSON has no NaN; MAVSDK takes null for "ignore this field".
        self._send(
            "GIMBAL_MANAGER_SET_PITCHYAW",
            {"target_system": vc.sysid, "target_component": vc.compid,
             "flags": GIMBAL_POINT_FLAGS, "gimbal_device_id": 0,
             "pitch": gp.pitch_rad, "yaw": gp.yaw_rad, "pitch_rate": None, "yaw_rate": None},
        )  # fmt: skip

    def request_gimbal_information(self) -> None:
        vc = self.cfg.vehicle
        params = {"param1": GIMBAL_MANAGER_INFORMATION_ID} | {f"param{i}": 0.0 for i in range(2, 8)}
        target = {"target_system": vc.sysid, "target_component": vc.compid}
        self._send("COMMAND_LONG", target | {"command": MAV_CMD_REQUEST_MESSAGE, "confirmation": 0} | params)

    def request_terrain_reports(self, rate_hz: float) -> None:
        vc = self.cfg.vehicle
        command, p = terrain_reports_command(rate_hz)
        params = {f"param{i + 1}": p[i] if i < len(p) else 0.0 for i in range(7)}
        target = {"target_system": vc.sysid, "target_component": vc.compid}
        self._send("COMMAND_LONG", target | {"command": command, "confirmation": 0} | params)

    def read_params(self, names: tuple[str, ...]) -> None:
        vc = self.cfg.vehicle
        for name in names:
            target = {"target_system": vc.sysid, "target_component": vc.compid}
            self._send("PARAM_REQUEST_READ", target | {"param_id": name, "param_index": -1})

    def param_value(self, p: SendParam) -> None:
        self._send(
            "PARAM_VALUE",
            {"param_id": p.name, "param_value": p.value, "param_type": 9, "param_count": p.count,
             "param_index": p.index},
        )  # fmt: skip

    def counters(self) -> dict[str, int]:
        return self.counts | super().counters()
