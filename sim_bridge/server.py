"""The plant: vehicle, autopilot, camera, gimbal and target behind one MAVLink 2 endpoint.

One asyncio task steps the physics on the plant clock (sim_bridge.clock) and sends what the
components emit; the receive path (asyncio datagram protocol or TCP streams, no threads)
parses whole datagrams or stream chunks with pymavlink and hands each message to the
autopilot, gimbal or stream table. Bad bytes, CRC failures and unknown messages are counted
in ``counters`` and dropped. Per step k (plant time t_k):

1. scenario events due at t_k (link_drop, pilot_takeover, plant_freeze, target_jump);
2. output: detections due at t_k (before the state, so the client sees them first),
   STATUSTEXTs, then the streams due (LOCAL_POSITION_NED last: it is what a client answers);
3. wait: lockstep answer, or the wall time of the next step;
4. physics: autopilot (modes, failsafes, airframe), gimbal, target, camera capture, truth.

Scenario time starts at plant start (t = 0 at step 0): the target drives from the first step,
whether a client is connected or not. A client that needs time to connect, take off and engage
spends it inside the scenario, which is what settle_s is for; ``start_airborne`` saves the
takeoff.
"""

from __future__ import annotations

import asyncio
import math
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from sim_bridge.autopilot import FLAVOURS, Autopilot, SetpointIn
from sim_bridge.autopilot.base import FORCE_DISARM_MAGIC, mavlink
from sim_bridge.clock import PlantClock, give_passes
from sim_bridge.models.camera import Detection
from sim_bridge.models.camera_tracker import ACCEPTED, NOT_THERE
from sim_bridge.models.gimbal import MANAGER_RANGES_RAD, euler_quaternion, vehicle_frame_quaternion
from sim_bridge.report import Sample, TraceWriter, write_report
from sim_bridge.scenario import Scenario
from sim_bridge.signing import setup as setup_signing
from sim_bridge.wire import Message, single_frame
from sim_bridge.world import World

SYSID = 1
COMPID_AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
COMPID_CAMERA = mavlink.MAV_COMP_ID_CAMERA  # 100
COMPID_GIMBAL = mavlink.MAV_COMP_ID_GIMBAL  # 154
MAX_UDP_PEERS = 16  # the most recent peers of a UDP socket that get the output
TCP_MAX_BACKLOG_BYTES = 1 << 20  # a TCP client that stops reading loses output beyond this

# Default stream intervals, s (HEARTBEAT from each component). A step is the fastest rate.
DEFAULT_STREAMS_S: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 0.2,
    "HOME_POSITION": 2.0,
    "GPS_RAW_INT": 0.2,
    "GLOBAL_POSITION_INT": 0.1,
    "GIMBAL_DEVICE_ATTITUDE_STATUS": 0.1,
    "ATTITUDE": 0.02,
    "LOCAL_POSITION_NED": 0.02,
}
# Messages PX4 v1.14 sends that pymavlink 2.4.50's dialects do not define (it decodes them as
# UNKNOWN_<id> from sysid 0, compid 0): id, CRC extra (found on the recorded frames) and the
# payload as recorded. A client must count and drop them, not trip on them.
UNKNOWN_TO_PYMAVLINK: dict[str, tuple[int, int, Callable[[int], bytes]]] = {
    "LINK_NODE_STATUS": (8, 117, lambda us: struct.pack("<Q", us) + bytes(28)),
    "TIME_ESTIMATE_TO_TARGET": (380, 232, lambda us: b"\xff" * 20),
}

GIMBAL_CAP_FLAGS = (  # the plant's pan-tilt mount: pitch and yaw, following the vehicle or locked
    mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_FOLLOW
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK
)

# A camera with a tracker (scenario [camera] tracker = "commanded"), as CAMERA_INFORMATION says it.
CAMERA_CAP_FLAGS = (
    mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_POINT | mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE
)
# The camera tracker's outcomes (sim_bridge.models.camera_tracker) as MAV_RESULT: a point with
# nothing to track there is FAILED ("valid, but execution has failed"), bad values are DENIED.
TRACKER_RESULTS = {ACCEPTED: mavlink.MAV_RESULT_ACCEPTED, NOT_THERE: mavlink.MAV_RESULT_FAILED}

# Streams a client may switch on with SET_MESSAGE_INTERVAL but that are off by default.
OPTIONAL_STREAMS = ("ATTITUDE_QUATERNION", "EKF_STATUS_REPORT")
STATE_MESSAGE = "LOCAL_POSITION_NED"  # the message a lockstep client answers
TERRAIN_SPACING_M = 100  # ArduPilot's TERRAIN_SPACING default

_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
_EKF_GOOD = (
    mavlink.EKF_ATTITUDE
    | mavlink.EKF_VELOCITY_HORIZ
    | mavlink.EKF_VELOCITY_VERT
    | mavlink.EKF_POS_HORIZ_REL
    | mavlink.EKF_POS_HORIZ_ABS
    | mavlink.EKF_POS_VERT_ABS
    | mavlink.EKF_PRED_POS_HORIZ_REL
    | mavlink.EKF_PRED_POS_HORIZ_ABS
)
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """How to run a plant. Endpoint URLs: ``udp:HOST:PORT`` (bind; port 0 = any free port) or
    ``tcp:HOST:PORT`` (serve); ``out`` are UDP ``HOST:PORT`` destinations that always get the
    output (sent from the UDP listen socket, or from an extra socket when listening on TCP).
    ``None`` takes the flavour's SITL defaults (PX4: udp:0.0.0.0:14580 -> 127.0.0.1:14540;
    ArduPilot: tcp:0.0.0.0:5760 and UDP out to 127.0.0.1:14550).
    """

    autopilot: str = "px4"
    listen: str | None = None
    out: tuple[str, ...] | None = None
    speedup: float = 1.0
    lockstep: bool = False
    answer_timeout_s: float = 0.05  # lockstep: wall time to wait for the client's answer
    start_timeout_s: float = 30.0  # lockstep: wall time to wait for the first answer ever
    start_airborne: bool = False  # at the scenario's [vehicle] alt, armed, in the hold mode
    duration_s: float | None = None  # None: the scenario's duration_s
    signing_key: bytes | None = None  # MAVLink 2 signing: sign output, drop unsigned input
    # tcp: the timeline starts when the first TCP client connects, as ArduCopter SITL's SERIAL0
    # does (the `sim-bridge` command sets it when it listens on TCP)
    wait_for_client: bool = False


def _parse_hostport(text: str, what: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{what}: {text!r} is not HOST:PORT")
    return host, int(port)


def parse_listen(url: str) -> tuple[str, str, int]:
    """('udp' | 'tcp', host, port) from ``udp:HOST:PORT`` / ``udpin:...`` / ``tcp:...``, or the
    app's URL spelling (``udpin://HOST:PORT``, ``tcp://HOST:PORT``)."""
    scheme, sep, rest = url.partition(":")
    kinds = {"udp": "udp", "udpin": "udp", "tcp": "tcp", "tcpin": "tcp"}
    if not sep or scheme not in kinds:
        raise ValueError(f"listen: {url!r} is not udp:HOST:PORT or tcp:HOST:PORT")
    host, port = _parse_hostport(rest.removeprefix("//"), "listen")
    return kinds[scheme], host, port


def parse_out(text: str) -> tuple[str, int]:
    """(host, port) from ``HOST:PORT``, ``udp:HOST:PORT``, ``udpout:...`` or ``udpout://...``."""
    for prefix in ("udpout:", "udp:"):
        text = text.removeprefix(prefix)
    return _parse_hostport(text.removeprefix("//"), "out")


def _as_int(x: float) -> int | None:
    return int(x) if math.isfinite(x) and abs(x) < 2**31 else None


def _clear_buffer(parser: Any) -> None:
    """Forget a parser's buffered bytes but not its signing state (a fresh parser would accept
    a replay of anything from the last minute as a new stream)."""
    parser.buf, parser.buf_index = bytearray(), 0
    parser.expected_length, parser.have_prefix_error = mavlink.HEADER_LEN_V1 + 2, False


class _RawMessage(mavlink.MAVLink_message):
    """A message the dialect does not define, packed from its id, CRC extra and payload bytes
    (with the link's sequence numbers and signing)."""

    def __init__(self, msg_id: int, name: str, crc_extra: int, payload: bytes) -> None:
        super().__init__(msg_id, name)
        self._raw_crc_extra = crc_extra
        self._raw_payload = payload

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self._raw_crc_extra, self._raw_payload, force_mavlink1)


class _UdpLink(asyncio.DatagramProtocol):
    """One UDP socket: sends to its fixed destinations and to every peer that wrote to it."""

    def __init__(self, plant: Plant, remotes: list[tuple[str, int]]) -> None:
        self.plant = plant
        self.remotes = list(remotes)
        self.peers: list[tuple[str, int]] = []
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if addr not in self.peers and addr not in self.remotes:
            self.peers.append(addr)
            if len(self.peers) > MAX_UDP_PEERS:
                self.peers.pop(0)  # a port scan or stray senders must not make every send fan out
        self.plant._on_bytes(("udp", id(self), addr), data)

    def error_received(self, exc: Exception) -> None:
        self.plant.counters["send_errors"] += 1  # e.g. nobody listening at a destination yet

    def send(self, buf: bytes) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        for addr in self.remotes:
            self.transport.sendto(buf, addr)
        for addr in self.peers:
            self.transport.sendto(buf, addr)


class Plant:
    """A scenario flown behind MAVLink. See the module docstring for the step order."""

    def __init__(self, scenario: Scenario, config: PlantConfig | None = None) -> None:
        cfg = config or PlantConfig()
        if cfg.autopilot not in FLAVOURS:
            raise ValueError(f"autopilot: {cfg.autopilot!r} is not one of {', '.join(FLAVOURS)}")
        if not cfg.speedup > 0.0 or not math.isfinite(cfg.speedup):
            raise ValueError(f"speedup: {cfg.speedup!r} must be a positive number")
        self.scenario = scenario
        self.config = cfg
        flavour = FLAVOURS[cfg.autopilot]
        self._listen = parse_listen(cfg.listen or flavour.default_listen)
        self._out = [parse_out(o) for o in (cfg.out if cfg.out is not None else flavour.default_out)]
        self.duration_s = cfg.duration_s if cfg.duration_s is not None else scenario.duration_s
        self.world = World(scenario, cfg.autopilot, cfg.start_airborne)
        # The world's parts, by the names the handlers and the tests use.
        self.vehicle = self.world.vehicle
        self.autopilot: Autopilot = self.world.autopilot
        self.gimbal = self.world.gimbal
        self.target = self.world.target
        self.rng = self.world.rng
        self.camera = self.world.camera
        self.ground_truth = self.world.ground_truth
        self.clock = PlantClock(flavour.stream_timing, cfg.speedup, cfg.answer_timeout_s, cfg.start_timeout_s)
        self.counters: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.setpoints_received = 0
        self.detections_sent = 0
        self.done = asyncio.Event()
        self.bound_port: int | None = None  # the listen port actually bound
        self.tcp = self._listen[0] == "tcp"  # serves TCP (else binds UDP)
        self.out_port: int | None = None  # TCP flavour: the port of the UDP out socket
        self._trace: TraceWriter | None = None
        self._mavs = {c: self._codec(c) for c in (COMPID_AUTOPILOT, COMPID_CAMERA, COMPID_GIMBAL)}
        self._parsers: dict[object, Any] = {}
        self._udp: list[_UdpLink] = []
        self._tcp_server: asyncio.Server | None = None
        self._tcp_writers: dict[int, asyncio.StreamWriter] = {}
        self._tcp_tasks: set[asyncio.Task[None]] = set()
        self.client_connected = asyncio.Event()  # a TCP client has connected (wait_for_client)
        self._stream_defaults_s = {**DEFAULT_STREAMS_S, **flavour.extra_streams_s}
        self.has_gimbal = scenario.camera.gimbal
        self.params = self.autopilot.parameters()  # PARAM_VALUE's, in index order
        if not self.has_gimbal:
            del self._stream_defaults_s["GIMBAL_DEVICE_ATTITUDE_STATUS"]
        self._stream_steps = {name: 0 for name in (*OPTIONAL_STREAMS, *flavour.optional_streams)}
        self._stream_steps.update({name: self._steps(s) for name, s in self._stream_defaults_s.items()})
        self._stream_last: dict[str, int] = {}
        self._events = list(scenario.events)
        self._link_down_until_s = -math.inf
        self._burst_until_s = -math.inf
        self._frozen = False
        self._queued: list[tuple[object, bytes]] = []
        self._waiters: list[tuple[Callable[[Plant], bool], asyncio.Future[None]]] = []
        self._wall_elapsed_s = 0.0
        self._datagrams_this_step = 0
        self._ping_seq = 0
        self._builders = self._stream_builders()

    # --- public API ----------------------------------------------------------------------
    async def start(self, trace_path: str | Path | None = None) -> None:
        """Bind the endpoint(s). Raises OSError if a port is taken."""
        loop = asyncio.get_running_loop()
        kind, host, port = self._listen
        if kind == "udp":
            link = _UdpLink(self, self._out)
            transport, _ = await loop.create_datagram_endpoint(lambda: link, local_addr=(host, port))
            self._udp.append(link)
            self.bound_port = transport.get_extra_info("sockname")[1]
        else:
            self._tcp_server = await asyncio.start_server(self._on_tcp_client, host, port)
            self.bound_port = self._tcp_server.sockets[0].getsockname()[1]
            if self._out:
                link = _UdpLink(self, self._out)
                transport, _ = await loop.create_datagram_endpoint(lambda: link, local_addr=("0.0.0.0", 0))
                self._udp.append(link)
                self.out_port = transport.get_extra_info("sockname")[1]
        if trace_path is not None:
            self._trace = TraceWriter(trace_path)
            self._trace.write(self.truth)

    async def run_until_done(self) -> dict[str, Any]:
        """Fly the timeline to duration_s and return the report (sockets stay open)."""
        clock = self.clock
        end_k = round(self.duration_s / clock.timing.send_period_s)
        if self.config.wait_for_client and self._tcp_server is not None:
            await self.client_connected.wait()
        clock.start()
        while True:
            t = clock.t_s
            await self._fire_events(t)
            sent_state = self._emit(t)
            if clock.step_index >= end_k:
                break
            if self.config.lockstep and sent_state and t >= self._burst_until_s:
                await self._await_answer()
            elif self.config.lockstep:
                await give_passes(
                    self._datagrams_this_step
                )  # a burst or a silent link: no answer to wait for
            else:
                await clock.pace(self._datagrams_this_step)
            self._datagrams_this_step = 0
            self._step()
        self._wall_elapsed_s = clock.wall_elapsed_s()
        if self._trace is not None:
            self._trace.close()
            self._trace = None
        self.done.set()
        self._check_waiters()
        return self.report()

    async def stop(self) -> None:
        """Close every socket."""
        for link in self._udp:
            if link.transport is not None:
                link.transport.close()
        for writer in list(self._tcp_writers.values()):
            writer.close()  # each client's reader then sees EOF and its task ends by itself
        if self._tcp_tasks:
            await asyncio.wait(list(self._tcp_tasks), timeout=1.0)
        if self._tcp_server is not None:
            self._tcp_server.close()
            await self._tcp_server.wait_closed()
        if self._trace is not None:
            self._trace.close()
            self._trace = None

    async def __aenter__(self) -> Plant:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    async def wait_until(self, predicate: Callable[[Plant], bool], timeout_s: float) -> None:
        """Return once predicate(plant) holds (checked after every step and every input);
        raises TimeoutError after timeout_s of wall time."""
        if predicate(self):
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        entry = (predicate, fut)
        self._waiters.append(entry)
        try:
            await asyncio.wait_for(fut, timeout_s)
        finally:
            if entry in self._waiters:
                self._waiters.remove(entry)

    def report(self) -> dict[str, Any]:
        """The ground-truth report. Everything but ``link`` and ``wall`` is reproducible in
        lockstep with a deterministic client."""
        lat = sorted(self.clock.latencies_s)

        def pct(p: float) -> float | None:
            return round(1000.0 * lat[min(len(lat) - 1, int(p * len(lat)))], 3) if lat else None

        sim_s = self.clock.t_s
        wall_s = self._wall_elapsed_s or self.clock.wall_elapsed_s()
        extra = {
            "seed": self.scenario.seed,
            "lockstep": self.config.lockstep,
            "refused_setpoints": dict(sorted(self.refused.items())),
            "detections": {
                "captures": self.camera.captures,
                "dropped": self.camera.dropped,
                "false_hits": self.camera.false_hits,
                "sent": self.detections_sent,
            },
            "link": dict(sorted(self.counters.items())),
            "wall": {
                "elapsed_s": round(wall_s, 3),
                "speedup_achieved": round(sim_s / wall_s, 3) if wall_s > 0 else None,
                "latency_ms": {"p50": pct(0.5), "p99": pct(0.99), "n": len(lat)},
                "lockstep_timeouts": self.clock.timeouts,
            },
        }
        return self.ground_truth.to_dict(self.setpoints_received, extra)

    # --- stepping ------------------------------------------------------------------------
    def _steps(self, interval_s: float) -> int:
        return max(1, round(interval_s / self.clock.timing.send_period_s))

    @property
    def truth(self) -> Sample:
        """The last step's ground truth."""
        return self.world.truth

    def _step(self) -> None:
        clock = self.clock
        self.world.step(clock.t_s, clock.dt_s)
        clock.advance()
        self.world.observe(clock.t_s)
        if self._trace is not None:
            self._trace.write(self.truth)
        self._check_waiters()

    async def _await_answer(self) -> None:
        clock = self.clock
        if await clock.wait_answer(clock.answer_timeout_s):
            return
        start = time.monotonic()
        while not clock.answered_once and time.monotonic() - start < clock.start_timeout_s:
            # No client yet: show it the same step again until it answers.
            self.counters["lockstep_resends"] += 1
            self._emit_streams(("HEARTBEAT", "ATTITUDE", STATE_MESSAGE))
            self._check_waiters()
            if await clock.wait_answer(clock.answer_timeout_s):
                return
        clock.timeouts += 1

    async def _fire_events(self, t_s: float) -> None:
        while self._events and self._events[0].at_s <= t_s + 1e-9:
            ev = self._events.pop(0)
            self.counters[f"event_{ev.kind}"] += 1
            if ev.kind == "link_drop":
                self._link_down_until_s = t_s + ev.duration_s
            elif ev.kind == "pilot_takeover":
                self.autopilot.pilot_takeover()
            elif ev.kind == "plant_freeze":
                await self._freeze(t_s, ev.duration_s)
            elif ev.kind == "target_jump":
                self.target.jump(ev.forward_m, ev.right_m)

    async def _freeze(self, t_s: float, duration_s: float) -> None:
        """A stalled plant: nothing is stepped, sent or read for duration_s (wall-scaled); then
        the missed steps run back to back and their output leaves as a burst."""
        self._frozen = True
        await asyncio.sleep(duration_s / self.config.speedup)
        self._frozen = False
        self._burst_until_s = t_s + duration_s
        queued, self._queued = self._queued, []
        for key, data in queued:
            self._on_bytes(key, data)

    # --- output --------------------------------------------------------------------------
    def _codec(self, compid: int) -> Any:
        mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=compid)
        mav.robust_parsing = True
        if self.config.signing_key is not None:
            setup_signing(mav, self.config.signing_key)
        return mav

    def _send(self, compid: int, msg: Any) -> None:
        if self._frozen or self._link_down():
            return
        self._datagrams_this_step += 1
        mav = self._mavs[compid]
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256  # as MAVLink.send does: clients count lost packets by it
        for link in self._udp:
            link.send(buf)
        for writer in self._tcp_writers.values():
            if writer.transport.get_write_buffer_size() > TCP_MAX_BACKLOG_BYTES:
                self.counters["tcp_output_dropped"] += 1
                continue
            writer.write(buf)

    def _link_down(self) -> bool:
        return self.clock.t_s < self._link_down_until_s

    def _emit(self, t_s: float) -> bool:
        """Send what is due at t_s; True if the state (LOCAL_POSITION_NED) went out."""
        if self._link_down():
            self.camera.due(t_s)  # what the link would have carried is lost, not delayed
            return False
        for det in self.camera.due(t_s):
            self._send_detection(det)
        ap = self.autopilot
        while ap.texts:
            severity, text = ap.texts.pop(0)
            self._send(COMPID_AUTOPILOT, self._mav.statustext_encode(severity, text.encode()[:50]))
        k = self.clock.step_index
        due = [
            name
            for name, n in self._stream_steps.items()
            if n > 0 and k - self._stream_last.get(name, -(10**9)) >= n
        ]
        # State last: a client answers it, so everything else of this step must be there first.
        due.sort(key=lambda name: name == STATE_MESSAGE)
        for name in due:
            self._stream_last[name] = k
        self._emit_streams(tuple(due))
        return STATE_MESSAGE in due

    def _emit_streams(self, names: tuple[str, ...]) -> None:
        for name in names:
            if name == STATE_MESSAGE:
                self.clock.state_sent(self.clock.time_boot_ms)
            for compid, msg in self._build(name):
                self._send(compid, msg)

    @property
    def _mav(self) -> Any:
        return self._mavs[COMPID_AUTOPILOT]

    def _build(self, name: str) -> list[tuple[int, Any]]:
        """The message(s) of one stream now, with the component that sends each."""
        if name in UNKNOWN_TO_PYMAVLINK:
            msg_id, crc_extra, payload = UNKNOWN_TO_PYMAVLINK[name]
            return [(COMPID_AUTOPILOT, _RawMessage(msg_id, name, crc_extra, payload(self._time_boot_us)))]
        return self._builders[name]()

    def _stream_builders(self) -> dict[str, Callable[[], list[tuple[int, Any]]]]:
        """Each stream's builder (UNKNOWN_TO_PYMAVLINK's are packed raw by _build)."""
        return {
            "HEARTBEAT": self._heartbeats,
            "ATTITUDE": self._attitude,
            "ATTITUDE_QUATERNION": self._attitude_quaternion,
            "LOCAL_POSITION_NED": self._local_position_ned,
            "GLOBAL_POSITION_INT": self._global_position_int,
            "GPS_RAW_INT": self._gps_raw_int,
            "SYS_STATUS": self._sys_status,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
            "HOME_POSITION": self._home_position,
            "EKF_STATUS_REPORT": self._ekf_status_report,
            "TERRAIN_REPORT": self._terrain_report,
            "GIMBAL_DEVICE_ATTITUDE_STATUS": self._gimbal_device_attitude_status,
            "TIMESYNC": self._timesync,
            "PING": self._ping,
            "AUTOPILOT_VERSION": self._autopilot_version,
            "GIMBAL_MANAGER_INFORMATION": self._gimbal_manager_information,
            "CAMERA_INFORMATION": self._camera_information,
        }

    @property
    def _time_boot_us(self) -> int:
        return self.clock.time_boot_ms * 1000

    def _heartbeats(self) -> list[tuple[int, Any]]:
        """One HEARTBEAT per component: the autopilot's, the camera's, the gimbal's."""
        ap, beat, active = self.autopilot, mavlink.MAVLink_heartbeat_message, mavlink.MAV_STATE_ACTIVE
        autopilot = Message(
            beat,
            mavlink.MAV_TYPE_QUADROTOR,
            ap.mav_autopilot,
            ap.base_mode(),
            ap.custom_mode(),
            ap.system_status(),
        )
        camera = Message(beat, mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, active)
        gimbal = Message(beat, mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, active)
        beats = [(COMPID_AUTOPILOT, autopilot), (COMPID_CAMERA, camera)]
        return [*beats, (COMPID_GIMBAL, gimbal)] if self.has_gimbal else beats

    def _attitude(self) -> list[tuple[int, Any]]:
        st = self.vehicle.state
        rates = (st.roll_rate, st.pitch_rate, st.yaw_rate)
        att_ms = self.clock.attitude_time_boot_ms
        msg = Message(mavlink.MAVLink_attitude_message, att_ms, st.roll, st.pitch, st.yaw, *rates)
        return [(COMPID_AUTOPILOT, msg)]

    def _attitude_quaternion(self) -> list[tuple[int, Any]]:
        st = self.vehicle.state
        q = euler_quaternion(st.roll, st.pitch, st.yaw)
        rates = (st.roll_rate, st.pitch_rate, st.yaw_rate)
        att_ms = self.clock.attitude_time_boot_ms
        return [(COMPID_AUTOPILOT, Message(mavlink.MAVLink_attitude_quaternion_message, att_ms, *q, *rates))]

    def _local_position_ned(self) -> list[tuple[int, Any]]:
        st = self.vehicle.state
        vd = self.autopilot.reported_vd_m_s  # what the autopilot believes (PX4's estimate drifts)
        ms = self.clock.time_boot_ms
        msg = Message(
            mavlink.MAVLink_local_position_ned_message, ms, st.north, st.east, st.down, st.vn, st.ve, vd
        )
        return [(COMPID_AUTOPILOT, msg)]

    def _global_position_int(self) -> list[tuple[int, Any]]:
        st = self.vehicle.state
        lat, lon, alt = self.world.vehicle_geodetic()
        hdg_cdeg = round(math.degrees(st.yaw) % 360.0 * 100.0) % 36000
        msg = Message(
            mavlink.MAVLink_global_position_int_message,
            self.clock.time_boot_ms,
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000.0),
            round(-st.down * 1000.0),
            round(st.vn * 100.0),
            round(st.ve * 100.0),
            round(self.autopilot.reported_vd_m_s * 100.0),
            hdg_cdeg,
        )
        return [(COMPID_AUTOPILOT, msg)]

    def _gps_raw_int(self) -> list[tuple[int, Any]]:
        st = self.vehicle.state
        lat, lon, alt = self.world.vehicle_geodetic()
        cog_cdeg = round(math.degrees(math.atan2(st.ve, st.vn)) % 360.0 * 100.0) % 36000
        msg = Message(
            mavlink.MAVLink_gps_raw_int_message,
            self._time_boot_us,
            mavlink.GPS_FIX_TYPE_3D_FIX,
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000.0),
            80,  # eph, cm
            120,  # epv, cm
            round(math.hypot(st.vn, st.ve) * 100.0),
            cog_cdeg,
            12,  # satellites visible
        )
        return [(COMPID_AUTOPILOT, msg)]

    def _sys_status(self) -> list[tuple[int, Any]]:
        ap = self.autopilot
        ready = ap.prearm_ready_s is not None and self.clock.t_s >= ap.prearm_ready_s
        health = _SENSORS | (mavlink.MAV_SYS_STATUS_PREARM_CHECK if ready else 0)
        load = (200, 16200, -1, 90, 0, 0, 0, 0, 0, 0)  # load, voltage, current, battery %, drops, errors
        msg = Message(mavlink.MAVLink_sys_status_message, _SENSORS, _SENSORS, health, *load)
        return [(COMPID_AUTOPILOT, msg)]

    def _extended_sys_state(self) -> list[tuple[int, Any]]:
        landed = self.autopilot.landed_state()
        msg = Message(mavlink.MAVLink_extended_sys_state_message, mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        return [(COMPID_AUTOPILOT, msg)]

    def _home_position(self) -> list[tuple[int, Any]]:
        hn, he = self.autopilot.home_ne
        lat, lon, alt = self.world.geodetic(hn, he, 0.0)
        msg = self._mav.home_position_encode(
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000.0),
            hn,
            he,
            0.0,
            (1.0, 0.0, 0.0, 0.0),
            0.0,
            0.0,
            0.0,
            self._time_boot_us,
        )
        return [(COMPID_AUTOPILOT, msg)]

    def _terrain_report(self) -> list[tuple[int, Any]]:
        """The flat ground under the vehicle, as AP_Terrain reports it with its data loaded
        (TERRAIN_SPACING 100 m; pending 0 of the 4x4 blocks around it)."""
        st = self.vehicle.state
        lat, lon, _ = self.world.vehicle_geodetic()
        ground_down_m = self.autopilot.ground_down_m
        terrain_amsl_m = self.autopilot.home_alt_amsl_m - ground_down_m
        height_m = ground_down_m - st.down
        msg = self._mav.terrain_report_encode(
            round(lat * 1e7), round(lon * 1e7), TERRAIN_SPACING_M, terrain_amsl_m, height_m, 0, 16
        )
        return [(COMPID_AUTOPILOT, msg)]

    def _ekf_status_report(self) -> list[tuple[int, Any]]:
        msg = self._mav.ekf_status_report_encode(_EKF_GOOD, 0.01, 0.01, 0.01, 0.01, 0.0)
        return [(COMPID_AUTOPILOT, msg)]

    def _gimbal_device_attitude_status(self) -> list[tuple[int, Any]]:
        st, p = self.vehicle.state, self.gimbal.pose
        ms = self.clock.time_boot_ms
        msg = self._gimbal_status(ms, st.roll, st.pitch, p.pan, p.tilt, p.pan_rate, p.tilt_rate)
        return [(COMPID_GIMBAL, msg)]

    def _timesync(self) -> list[tuple[int, Any]]:
        # PX4 asks every link for its time (tc1 = 0) and estimates the offset from replies.
        return [(COMPID_AUTOPILOT, Message(mavlink.MAVLink_timesync_message, 0, self._time_boot_us * 1000))]

    def _ping(self) -> list[tuple[int, Any]]:
        self._ping_seq += 1
        return [(COMPID_AUTOPILOT, self._mav.ping_encode(self._time_boot_us, self._ping_seq - 1, 0, 0))]

    def _autopilot_version(self) -> list[tuple[int, Any]]:
        msg = self._mav.autopilot_version_encode(
            _CAPABILITIES, self.autopilot.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1
        )
        return [(COMPID_AUTOPILOT, msg)]

    def _gimbal_manager_information(self) -> list[tuple[int, Any]]:
        """The autopilot's gimbal manager (PX4 and ArduPilot 4.3+ both run one), on request."""
        msg = self._mav.gimbal_manager_information_encode(
            self.clock.time_boot_ms,
            GIMBAL_CAP_FLAGS,
            COMPID_GIMBAL,
            0.0,
            0.0,
            *MANAGER_RANGES_RAD,
        )
        return [(COMPID_AUTOPILOT, msg)]

    def _camera_information(self) -> list[tuple[int, Any]]:
        """The camera's, on request: its image size and its tracker (no definition file)."""
        cam = self.scenario.camera
        msg = self._mav.camera_information_encode(
            self.clock.time_boot_ms,
            b"sim_bridge".ljust(32, b"\0"),
            b"tracking camera".ljust(32, b"\0"),
            0,
            math.nan,
            math.nan,
            math.nan,
            cam.width_px,
            cam.height_px,
            0,
            CAMERA_CAP_FLAGS,
            0,
            b"",
            COMPID_GIMBAL if self.has_gimbal else 0,
        )
        return [(COMPID_CAMERA, msg)]

    def _param_request_read(self, msg: Any) -> None:
        """PARAM_REQUEST_READ by name (param_index -1) or index, answered as the autopilots do:
        one PARAM_VALUE, or nothing for a name they do not have."""
        if msg.target_system != SYSID or msg.target_component not in (0, COMPID_AUTOPILOT):
            return
        names = list(self.params)
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else None
        else:
            name = _param_name(msg.param_id)
        if name in self.params:
            self._send_param(name, names.index(name))

    def _param_request_list(self, msg: Any) -> None:
        if msg.target_system == SYSID and msg.target_component in (0, COMPID_AUTOPILOT):
            for i, name in enumerate(self.params):
                self._send_param(name, i)

    def _send_param(self, name: str, index: int) -> None:
        value = self.params[name]
        out = self._mav.param_value_encode(
            name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, len(self.params), index
        )
        self._send(COMPID_AUTOPILOT, out)

    def _gimbal_status(
        self, ms: int, roll: float, pitch: float, pan: float, tilt: float, pan_rate: float, tilt_rate: float
    ) -> Any:
        """GIMBAL_DEVICE_ATTITUDE_STATUS (q: gimbal.vehicle_frame_quaternion)."""
        return Message(
            mavlink.MAVLink_gimbal_device_attitude_status_message,
            0,
            0,
            ms,
            mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
            vehicle_frame_quaternion(roll, pitch, pan, tilt),
            0.0,
            -tilt_rate,
            pan_rate,
            0,
            pan,
            pan_rate,
        )

    def _send_detection(self, det: Detection) -> None:
        mav = self._mav
        ms = round(det.capture_t_s * 1000.0)
        self.detections_sent += 1
        if det.source == "follow_target":
            lat, lon, alt = self.world.geodetic(det.north, det.east, det.down)
            var = det.sigma**2
            msg = mav.follow_target_encode(
                ms,
                0b11,  # est_capabilities: POS | VEL
                round(lat * 1e7),
                round(lon * 1e7),
                alt,
                (det.vn, det.ve, det.vd),
                (0.0, 0.0, 0.0),
                (1.0, 0.0, 0.0, 0.0),
                (0.0, 0.0, 0.0),
                (var, var, var),
                0,
            )
            self._send(COMPID_CAMERA, msg)
            return
        if det.lost:
            self._send_lost(det.source)
            return
        if self.has_gimbal:  # the capture's stamp and pose: the gimbal status just before it
            status = self._gimbal_status(ms, det.roll, det.pitch, det.pan, det.tilt, 0.0, 0.0)
            self._send(COMPID_GIMBAL, status)
        if det.source == "image":
            msg = Message(
                mavlink.MAVLink_camera_tracking_image_status_message,
                mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE,
                mavlink.CAMERA_TRACKING_MODE_POINT,
                mavlink.CAMERA_TRACKING_TARGET_DATA_IN_STATUS,
                det.point_x,
                det.point_y,
                math.nan,
                math.nan,
                math.nan,
                math.nan,
                math.nan,
            )
        else:
            lat, lon, alt = self.world.geodetic(det.north, det.east, det.down)
            st = self.vehicle.state
            dist = math.dist((det.north, det.east, det.down), (st.north, st.east, st.down))
            msg = mav.camera_tracking_geo_status_encode(
                mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE,
                round(lat * 1e7),
                round(lon * 1e7),
                alt,
                det.sigma,
                det.sigma,
                det.vn,
                det.ve,
                det.vd,
                0.5 * det.sigma,
                dist,
                math.atan2(det.ve, det.vn),
                math.nan,
            )
        self._send(COMPID_CAMERA, msg)

    def _send_lost(self, source: str) -> None:
        """The camera's tracker lost the car: one status in ERROR with no target, then silence."""
        error = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ERROR
        if source == "image":
            nan = (math.nan,) * 7
            msg = self._mav.camera_tracking_image_status_encode(
                error, mavlink.CAMERA_TRACKING_MODE_NONE, 0, *nan  # target_data 0: none
            )
        else:
            nan = (math.nan,) * 9
            msg = self._mav.camera_tracking_geo_status_encode(error, 0, 0, *nan)
        self._send(COMPID_CAMERA, msg)

    # --- input ---------------------------------------------------------------------------
    async def _on_tcp_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        key = id(writer)
        self._tcp_writers[key] = writer
        self.client_connected.set()
        task = asyncio.current_task()
        if task is not None:
            self._tcp_tasks.add(task)
        try:
            while data := await reader.read(65536):
                self._on_bytes(("tcp", key), data)
        except ConnectionError:
            self.counters["tcp_resets"] += 1
        finally:
            self._tcp_writers.pop(key, None)
            self._parsers.pop(("tcp", key), None)
            writer.close()
            if task is not None:
                self._tcp_tasks.discard(task)

    def _on_bytes(self, key: object, data: bytes) -> None:
        if self._frozen:
            self._queued.append((key, data))
            return
        self.counters["bytes_in"] += len(data)
        if self._link_down():
            self.counters["dropped_link_down"] += 1
            return
        if self._fast_setpoint(key, data):
            return
        parser = self._parsers.get(key)
        if parser is None:
            parser = self._parsers[key] = self._codec(COMPID_AUTOPILOT)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            # pymavlink's parser can raise on some malformed input even when robust; the
            # plant must not die of it: count, drop the peer's buffered bytes and go on.
            self.counters["parse_exceptions"] += 1
            _clear_buffer(parser)
            return
        if isinstance(key, tuple) and key[0] == "udp" and parser.buf_len() > 0:
            # A datagram holds whole packets: a cut-off tail must not swallow the start of the
            # sender's next datagram.
            self.counters["truncated_datagrams"] += 1
            _clear_buffer(parser)
        for msg in msgs:
            mtype = msg.get_type()
            if mtype == "BAD_DATA" and getattr(msg, "reason", "") == "Invalid signature":
                self.counters["signature_rejected"] += 1  # unsigned, wrongly signed or replayed
                continue
            if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN_"):
                self.counters["bad_packets"] += 1
                self.counters["bad_bytes"] += len(getattr(msg, "data", b""))
                continue
            self.counters[f"in_{mtype}"] += 1
            try:
                self._handle(msg)
            except Exception:
                # A CRC-valid message with values no handler expected: same rule as bad bytes.
                self.counters["handler_errors"] += 1
        self._check_waiters()

    def _check_waiters(self) -> None:
        if not self._waiters:
            return  # the usual case, per step and per input: no copy of an empty list
        for predicate, fut in list(self._waiters):
            if not fut.done() and predicate(self):
                fut.set_result(None)

    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        target_sys = getattr(msg, "target_system", 0)
        if target_sys not in (0, SYSID):
            return
        t = self.clock.t_s
        if mtype == "SET_POSITION_TARGET_LOCAL_NED":
            sp = SetpointIn(
                msg.coordinate_frame,
                msg.type_mask,
                msg.x,
                msg.y,
                msg.z,
                msg.vx,
                msg.vy,
                msg.vz,
                msg.yaw,
                msg.yaw_rate,
            )
            self._setpoint(sp, msg.time_boot_ms)
        elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg)
        elif mtype == "SET_MODE":
            mode = self.autopilot.mode_from_custom(msg.base_mode, msg.custom_mode, 0)
            result = self.autopilot.request_mode(mode, t)
            if self.autopilot.acks_set_mode:
                self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, msg, COMPID_AUTOPILOT)
        elif mtype == "GIMBAL_MANAGER_SET_PITCHYAW" and self.has_gimbal:
            if msg.target_component in (0, COMPID_AUTOPILOT, COMPID_GIMBAL):
                self.gimbal.command(msg.pitch, msg.yaw, msg.pitch_rate, msg.yaw_rate, msg.flags)
        elif mtype == "PARAM_REQUEST_READ":
            self._param_request_read(msg)
        elif mtype == "PARAM_REQUEST_LIST":
            self._param_request_list(msg)
        elif mtype == "TIMESYNC":
            if msg.tc1 == 0:
                self._send(
                    COMPID_AUTOPILOT, self._mav.timesync_encode(self.clock.time_boot_ms * 1_000_000, msg.ts1)
                )
        else:
            self.counters["ignored"] += 1

    def _setpoint(self, sp: SetpointIn, time_boot_ms: int) -> None:
        """A SET_POSITION_TARGET_LOCAL_NED for this system, from the parser or _fast_setpoint."""
        self.setpoints_received += 1
        refused = self.autopilot.offer_setpoint(sp, self.clock.t_s)
        if refused is not None:
            self.refused[refused] += 1
        self.clock.setpoint_stamp(time_boot_ms)

    def _fast_setpoint(self, key: object, data: bytes) -> bool:
        """A UDP datagram that is one unsigned SET_POSITION_TARGET_LOCAL_NED (the lockstep answer,
        every step), handled without pymavlink's parser; False: the parser's to read."""
        if self.config.signing_key is not None or not isinstance(key, tuple) or key[0] != "udp":
            return False  # signatures are pymavlink's to check; a TCP stream may split frames
        f = single_frame(data, mavlink.MAVLink_set_position_target_local_ned_message)
        if f is None:
            return False
        time_boot_ms, x, y, z, vx, vy, vz, _, _, _, yaw, yaw_rate, type_mask, target_system, _, frame = f
        self.counters["in_SET_POSITION_TARGET_LOCAL_NED"] += 1
        if target_system in (0, SYSID):
            try:
                self._setpoint(SetpointIn(frame, type_mask, x, y, z, vx, vy, vz, yaw, yaw_rate), time_boot_ms)
            except Exception:
                self.counters["handler_errors"] += 1  # as _on_bytes counts the parser's messages
        self._check_waiters()
        return True

    def _ack(self, command: int, result: int, msg: Any, compid: int) -> None:
        ack = self._mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self._send(compid, ack)

    def _command(self, msg: Any) -> None:
        """COMMAND_LONG / COMMAND_INT, acknowledged by the component they address."""
        comp = msg.target_component
        if comp not in (0, COMPID_AUTOPILOT, COMPID_CAMERA, COMPID_GIMBAL):
            return
        cmd = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            p += [float(msg.x), float(msg.y), msg.z]
        else:
            p += [msg.param5, msg.param6, msg.param7]
        ap = self.autopilot
        t = self.clock.t_s
        follow_up: list[str] = []
        responder = COMPID_AUTOPILOT if comp == 0 else comp
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if cmd in (mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE):
            if self.has_gimbal and comp in (0, COMPID_AUTOPILOT, COMPID_GIMBAL):
                ok = cmd == mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE or self.gimbal.command(
                    math.radians(p[0]),
                    math.radians(p[1]),
                    math.radians(p[2]),
                    math.radians(p[3]),
                    _as_int(p[4]) or 0,
                )
                result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        elif comp == COMPID_CAMERA:
            result, follow_up = self._camera_command(cmd, p)
        elif comp == COMPID_GIMBAL:
            pass  # the gimbal takes no other command: UNSUPPORTED
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result = ap.arm_disarm(p[0] > 0.5, p[1] == FORCE_DISARM_MAGIC)
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            result = ap.takeoff(p[6], t)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            result = ap.request_mode(ap.land_mode, t) if ap.armed else mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = ap.request_mode(ap.rtl_mode, t) if ap.armed else mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            base, main, sub = _as_int(p[0]), _as_int(p[1]), _as_int(p[2])
            mode = (
                ap.mode_from_custom(base, main, sub or 0) if base is not None and main is not None else None
            )
            result = ap.request_mode(mode, t)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(_as_int(p[0]), p[1])
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            name = self._stream_name(_as_int(p[0]))
            if name is not None:
                result, follow_up = mavlink.MAV_RESULT_ACCEPTED, [name]
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, follow_up = mavlink.MAV_RESULT_ACCEPTED, ["AUTOPILOT_VERSION"]
        self._ack(cmd, result, msg, responder)
        for name in follow_up:
            for compid, out in self._build(name):
                self._send(compid, out)

    def _camera_command(self, cmd: int, p: list[float]) -> tuple[int, list[str]]:
        """A command to the camera: with a tracker (scenario tracker = "commanded") its track
        and stop commands and CAMERA_INFORMATION on request; anything else UNSUPPORTED."""
        tracker = self.camera.tracker
        t = self.clock.t_s
        if tracker is None:
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        info = mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE and _as_int(p[0]) == info:
            return mavlink.MAV_RESULT_ACCEPTED, ["CAMERA_INFORMATION"]
        if cmd == mavlink.MAV_CMD_CAMERA_TRACK_POINT:
            outcome = tracker.track_point(t, p[0], p[1], p[2], self.world.car_in_image())
        elif cmd == mavlink.MAV_CMD_CAMERA_TRACK_RECTANGLE:
            outcome = tracker.track_rectangle(t, (p[0], p[1], p[2], p[3]), self.world.car_in_image())
        elif cmd == mavlink.MAV_CMD_CAMERA_STOP_TRACKING:
            tracker.stop(t)
            outcome = ACCEPTED
        else:
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        return TRACKER_RESULTS.get(outcome, mavlink.MAV_RESULT_DENIED), []

    def _stream_name(self, msg_id: int | None) -> str | None:
        """The name of a message the plant can produce, by id."""
        cls = mavlink.mavlink_map.get(msg_id) if msg_id is not None else None
        if cls is None:
            return None
        name = cls.msgname
        on_request = name == "AUTOPILOT_VERSION" or (name == "GIMBAL_MANAGER_INFORMATION" and self.has_gimbal)
        return name if name in self._stream_steps or on_request else None

    def _set_interval(self, msg_id: int | None, interval_us: float) -> int:
        name = self._stream_name(msg_id)
        if name not in self._stream_steps or not math.isfinite(interval_us):
            return mavlink.MAV_RESULT_UNSUPPORTED
        if interval_us < 0:
            self._stream_steps[name] = 0
        elif interval_us == 0:
            default_s = self._stream_defaults_s.get(name)
            self._stream_steps[name] = self._steps(default_s) if default_s is not None else 0
        else:
            self._stream_steps[name] = self._steps(interval_us * 1e-6)
        return mavlink.MAV_RESULT_ACCEPTED


def _param_name(param_id: str | bytes) -> str:
    """PARAM_REQUEST_READ's char[16] param_id (NUL-padded unless 16 long) as text."""
    raw = param_id.encode("latin-1") if isinstance(param_id, str) else param_id
    return raw.split(b"\0", 1)[0].decode("ascii", "replace")


async def run_plant(
    scenario: Scenario,
    config: PlantConfig | None = None,
    report_path: str | Path | None = None,
    trace_path: str | Path | None = None,
    on_started: Callable[[Plant], None] | None = None,
) -> dict[str, Any]:
    """Start a plant, fly the scenario to its end, write the report/trace, close, return the report.

    ``on_started`` is called once the sockets are bound (e.g. to read plant.bound_port).
    """
    plant = Plant(scenario, config)
    await plant.start(trace_path)
    try:
        if on_started is not None:
            on_started(plant)
        report = await plant.run_until_done()
    finally:
        await plant.stop()
    if report_path is not None:
        write_report(report, report_path)
    return report
