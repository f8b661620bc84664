"""The one small interface both backends (pymavlink, mavsdk) offer the asyncio shell, and the
receive side they share.

A backend connects, delivers validated events (companion.events) with the time they arrived
on the app's clock (companion.clocks), and carries out the tracker's actions. The tracker
never sees which one.

Both receive through `LinkBackend`: the vehicle link is our own MavlinkLink (the mavsdk
backend feeds MAVSDK from it through a raw:// connection), so one rule decides who is heard:

- vehicle state only with the autopilot's sysid/compid, and only from the autopilot's
  address: on udpin learned from its first HEARTBEAT and kept (another address may take over
  only after link_timeout_s without a HEARTBEAT from it);
- detections and gimbal attitude (decode.DETECTION_TYPES) only from the allowed camera
  components and only from that same address (the autopilot or mavlink-router forwards the
  camera's messages from there); so too a camera's COMMAND_ACK (to `camera_command`);
- on a --detections link, detections only from one sender: ``[detections] peer`` or, if that
  is "", the first sender of a detection;
- parameter requests (decode.PARAM_REQUEST_TYPES) from any sysid (the GCS's 255), but only
  from that same address and only those addressed to the app's own component (own_sysid,
  own_compid; a PARAM_REQUEST_LIST also to component 0); never from a --detections link;
- nothing is ever sent to anyone else (the links send only to their pinned peer).

Every message dropped is counted by reason (``counters()``: rx_filtered_source,
rx_wrong_address, rx_detection_wrong_address, detections_rx_wrong_address); each address other
than the pinned one is logged once, not once per datagram.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import socket
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from companion import events as ev
from companion.actions import (
    CameraStopTracking,
    CameraTrackPoint,
    GimbalPoint,
    NamedValues,
    SendParam,
    Setpoint,
)
from companion.clocks import Clock, WallClock
from companion.config import Config, parse_peer
from companion.errors import UsageError
from companion.events import Event
from companion.mavlink.decode import (
    DECODED_TYPES,
    DETECTION_TYPES,
    PARAM_REQUEST_TYPES,
    VEHICLE_TYPES,
    Decoder,
    SourceFilter,
    addressed_to,
)
from companion.mavlink.flavours import Flavour
from companion.mavlink.link import MavlinkLink
from companion.mavlink.tlog import TlogWriter
from companion.mavlink.transport import Address
from companion.mavlink.url import parse_url

log = logging.getLogger("companion")
MAX_HEARD_LOGGED = 200  # -v: first messages of a (type, source) said, at most

OnEvent = Callable[[Event, float], None]  # event, its arrival on the app's clock (s)
MAX_STRANGERS_LOGGED = 16  # then one line says the rest are counted only


class Backend(Protocol):
    name: str

    async def start(self, on_event: OnEvent) -> None:
        """Open the links, start receiving and sending HEARTBEAT at 1 Hz."""

    async def close(self) -> None:
        """Stop the tasks and close the links."""

    def send_setpoint(self, sp: Setpoint) -> None:
        """Body-frame velocity and yaw rate (SET_POSITION_TARGET_LOCAL_NED, 0x05C7)."""

    async def set_mode(self, flavour: Flavour, kind: str) -> tuple[bool, str]:
        """Ask for the flavour's "offboard" or "hold" mode; (accepted, reason if not)."""

    async def arm(self) -> tuple[bool, str]:
        """Arm; (accepted, the autopilot's reason if not)."""

    async def takeoff(self, flavour: Flavour, height_m: float, home_amsl_m: float) -> tuple[bool, str]:
        """Take off to height_m above home."""

    def statustext(self, text: str, severity: int) -> None:
        """STATUSTEXT to the GCS (truncated to 50 characters)."""

    def named_values(self, nv: NamedValues) -> None:
        """NAMED_VALUE_FLOAT for each value."""

    async def gimbal_take(self) -> tuple[bool, str]:
        """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: become the gimbal's primary controller."""

    def gimbal_point(self, gp: GimbalPoint) -> None:
        """GIMBAL_MANAGER_SET_PITCHYAW."""

    def request_gimbal_information(self) -> None:
        """MAV_CMD_REQUEST_MESSAGE for GIMBAL_MANAGER_INFORMATION, not waited for: the answer
        is the message itself."""

    def request_terrain_reports(self, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for TERRAIN_REPORT at rate_hz, not waited for: the
        answer is the stream (an autopilot without terrain data refuses or sends none)."""

    def read_params(self, names: tuple[str, ...]) -> None:
        """PARAM_REQUEST_READ for each name: each answer comes back as a PARAM_VALUE."""

    async def camera_command(self, a: CameraTrackPoint | CameraStopTracking) -> tuple[bool, str]:
        """A camera command to the first of camera.compids, retried as the autopilot's are;
        (accepted, reason if not)."""

    def param_value(self, p: SendParam) -> None:
        """PARAM_VALUE of one of the app's own parameters (REAL32), from the app's component."""

    def counters(self) -> dict[str, int]:
        """What was received, sent and dropped, by reason."""


class StrangerLog:
    """Logs each address other than a link's pinned peer once (a flood of datagrams, or of
    forged source addresses, is one line each for the first MAX_STRANGERS_LOGGED, then one)."""

    def __init__(self, link: str, peer_name: str) -> None:
        self.link = link
        self.peer_name = peer_name
        self._seen: set[Address] = set()
        self._full = False

    def seen(self, addr: Address, peer: Address, reason: str) -> None:
        if addr in self._seen or self._full:
            return
        if len(self._seen) >= MAX_STRANGERS_LOGGED:
            self._full = True
            log.warning("%s link: more strangers; no longer logged one by one (see the counters)", self.link)
            return
        self._seen.add(addr)
        log.warning(
            "%s link: dropping MAVLink from %s: not the %s %s (counted as %s; logged once)",
            self.link, _fmt(addr), self.peer_name, _fmt(peer), reason,
        )  # fmt: skip


def _fmt(addr: Address) -> str:
    return f"{addr[0]}:{addr[1]}" if addr is not None else "(none yet)"


def resolve_peer(text: str) -> tuple[str, int]:
    """``[detections] peer`` to the (IPv4 address, port) its datagrams come from; UsageError if
    the host does not resolve."""
    host, port = parse_peer(text)
    try:
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except OSError as exc:
        why = exc.strerror or exc
        raise UsageError(f"detections.peer = {text!r}: cannot resolve {host!r} ({why})") from None
    addr = info[0][4]
    return str(addr[0]), int(addr[1])


class LinkBackend:
    """The receive side and lifecycle both backends share (see the module docstring); a
    backend adds its sending and commands."""

    name = "link"

    def __init__(
        self,
        cfg: Config,
        connect: str,
        detections_url: str | None = None,
        log_dir: Path | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.cfg = cfg
        self.clock = clock or WallClock()
        vc = cfg.vehicle
        self.tlog = TlogWriter(log_dir / "mavlink.tlog") if log_dir is not None else None
        own = (vc.own_sysid, vc.own_compid)
        self.vehicle = MavlinkLink(
            parse_url(connect), *own, self._on_vehicle_msg, self.tlog, self._on_lost, vc.signing_key,
            vc.connect_timeout_s, DECODED_TYPES,
        )  # fmt: skip
        self.det_link = None
        if detections_url:
            self.det_link = MavlinkLink(
                parse_url(detections_url), *own, self._on_det_msg, self.tlog, None, vc.signing_key,
                decode_types=DETECTION_TYPES,
            )  # fmt: skip
        self.det_peer = resolve_peer(cfg.detections.peer) if cfg.detections.peer else None
        self.decoder = Decoder(vc.autopilot)
        self.sources = SourceFilter(vc.sysid, vc.compid, cfg.camera.compids)
        self.on_event: OnEvent = lambda e, w: None
        self.drops: Counter[str] = Counter()
        self._vehicle_strangers = StrangerLog("vehicle", "autopilot's address")
        self._det_strangers = StrangerLog("detections", "pinned sender")
        self._peer_heartbeat_s = -math.inf
        self.pinned_peer: Address = None  # pin_vehicle_peer: the only address the autopilot speaks from
        self.last_statustext = ""
        self._heard: set[tuple[str, int, int, Address]] | None = None  # -v: each kind of message said once
        self._acks: dict[tuple[int, int], asyncio.Queue[int]] = {}  # (compid, command) awaited
        self._tasks: set[asyncio.Task[Any]] = set()  # done ones leave (see _spawn)

    # ---- lifecycle -------------------------------------------------------------------

    def _spawn(self, coro: Any) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def pin_vehicle_peer(self, addr: Address) -> None:
        """The autopilot is at this address and nowhere else (a udpin link: `companion demo`
        knows its plant's): set before start(), no HEARTBEAT from elsewhere is ever taken."""
        self.pinned_peer = addr

    async def _open_links(self) -> None:
        if log.isEnabledFor(logging.DEBUG):
            self._heard = set()
        await self.vehicle.open()
        if self.pinned_peer is not None:
            self.vehicle.set_peer(self.pinned_peer)
        if self.det_link is not None:
            await self.det_link.open()
            if self.det_peer is not None:
                self.det_link.set_peer(self.det_peer)

    async def close(self) -> None:
        tasks = list(self._tasks)
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        await self._close_client()
        self.vehicle.close()
        if self.det_link is not None:
            self.det_link.close()
        if self.tlog is not None:
            self.tlog.close()

    async def _close_client(self) -> None:
        """What the backend itself holds (MAVSDK): closed before the links."""

    # ---- receive ---------------------------------------------------------------------

    def _from_peer(self, addr: Address, heartbeat: bool) -> bool:
        """Whether a message with the autopilot's ids came from the autopilot's address.

        A udpin link learns that address from the first autopilot HEARTBEAT and keeps it: the
        ids are easy to spoof, so a HEARTBEAT from elsewhere must not divert the setpoints.
        Only after link_timeout_s without a HEARTBEAT from it may another address take over
        (the autopilot restarted on a new port)."""
        now = self.clock.now_s()
        if addr != self.vehicle.peer:
            if self.pinned_peer is not None or not heartbeat:
                return False
            if now - self._peer_heartbeat_s <= self.cfg.tracker.link_timeout_s:
                return False
            self.vehicle.set_peer(addr)
        if heartbeat:
            self._peer_heartbeat_s = now
        return True

    def _on_autopilot_heartbeat(self) -> None:
        """A HEARTBEAT from the autopilot's ids and address."""

    def _forward(self, msg: Any) -> None:
        """A message from the autopilot's address, whatever its type (MAVSDK takes them all)."""

    def _on_vehicle_msg(self, msg: Any, addr: Address) -> None:
        t = msg.get_type()
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if self._heard is not None and (t, sysid, compid, addr) not in self._heard:
            self._heard.add((t, sysid, compid, addr))  # -v: what arrives, from whom, once each
            log.debug("vehicle link: first %s from %s (sysid %d, compid %d)", t, _fmt(addr), sysid, compid)
            if len(self._heard) >= MAX_HEARD_LOGGED:  # a flood of forged sources: stop saying
                log.debug("vehicle link: %d kinds of message heard; no more said", MAX_HEARD_LOGGED)
                self._heard = None
        autopilot = self.sources.from_autopilot(sysid, compid)
        if autopilot and t in VEHICLE_TYPES:
            pinned = self._from_peer(addr, t == "HEARTBEAT")
        else:
            pinned = addr == self.vehicle.peer
        if pinned:
            self._forward(msg)
        if t in PARAM_REQUEST_TYPES and pinned:
            self._on_param_request(msg)
            return
        if t in VEHICLE_TYPES:
            allowed = autopilot or (t == "COMMAND_ACK" and self.sources.from_camera(sysid, compid))
            reason = "rx_wrong_address"
        elif t in DETECTION_TYPES:
            allowed = self.sources.detection_allowed(t, sysid, compid)
            reason = "rx_detection_wrong_address"
        elif pinned:
            return  # a message the app does not read, from the autopilot's address
        else:
            allowed, reason = True, "rx_wrong_address"
        if not allowed:
            reason = "rx_filtered_source"  # the ids say it is not for us, whatever the address
        if not pinned and self.vehicle.peer is not None:
            self._vehicle_strangers.seen(addr, self.vehicle.peer, reason)
        if not (allowed and pinned):
            self.drops[reason] += 1
            return
        if t == "HEARTBEAT":
            self._on_autopilot_heartbeat()
        self._deliver(msg)

    def _on_param_request(self, msg: Any) -> None:
        """A parameter request from the autopilot's address (the GCS's, routed by the autopilot
        or mavlink-router, or the autopilot's own): delivered if it is for the app's component,
        else counted (rx_param_other_component: QGC asking the autopilot, say)."""
        vc = self.cfg.vehicle
        if not addressed_to(msg, vc.own_sysid, vc.own_compid):
            self.drops["rx_param_other_component"] += 1
            return
        self._deliver(msg)

    def _on_det_msg(self, msg: Any, addr: Address) -> None:
        if msg.get_type() not in DETECTION_TYPES:
            return
        link = self.det_link
        assert link is not None
        if link.peer is None:
            link.set_peer(addr)  # no [detections] peer: the first sender is the one (udpin)
            log.info("detections link: taking detections from %s only", _fmt(addr))
        if addr != link.peer:
            self.drops["detections_rx_wrong_address"] += 1
            self._det_strangers.seen(addr, link.peer, "detections_rx_wrong_address")
            return
        self._deliver(msg)

    def _on_lost(self, text: str) -> None:
        self.on_event(ev.LinkClosed(text), self.clock.now_s())

    def _deliver(self, msg: Any) -> None:
        e = self.decoder.decode(msg)
        if e is None:
            return
        if isinstance(e, ev.CommandAck):
            q = self._acks.get((e.compid, e.command))
            if q is not None:
                q.put_nowait(e.result)
        elif isinstance(e, ev.StatusText):
            self.last_statustext = e.text
        elif isinstance(e, ev.LocalPosition):
            self.clock.saw_vehicle_time(e.t_s)  # before its event: the state arrives at its own time
        self.on_event(e, self.clock.now_s())

    def counters(self) -> dict[str, int]:
        out = {f"vehicle_{k}": v for k, v in self.vehicle.counters.items()}
        if self.det_link is not None:
            out |= {f"detections_{k}": v for k, v in self.det_link.counters.items()}
        for reason in (
            "rx_filtered_source",
            "rx_wrong_address",
            "rx_detection_wrong_address",
            "rx_param_other_component",
        ):
            out[reason] = self.drops[reason]
        if self.det_link is not None:
            out["detections_rx_wrong_address"] = self.drops["detections_rx_wrong_address"]
        out |= {f"decode_{k}": v for k, v in self.decoder.counters.items()}
        return out
