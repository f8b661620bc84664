"""The MAVLink peer side of the tests that talk to the plant (or the app) over real sockets.

- `MavClient`: a small asyncio pymavlink peer (UDP or TCP) that keeps every message it got;
  `of(type, compid)`: the predicate its wait_for takes.
- `px4_plant`: a started PX4-flavoured plant on the sudden turn, sending to a client's port.
- `mavsdk_on_plant`: a running plant and MAVSDK, as a ground station, connected to it.
- `free_udp_port`: a UDP port on 127.0.0.1 that is free just now.
- `SCENARIO`, `TLOG_PX4`: the scenario px4_plant flies; the recorded PX4 SITL offboard flight.
- `BODY_VEL_YAWRATE`: the SET_POSITION_TARGET_LOCAL_NED type mask for body velocity + yaw rate.
- `KEY`, `OTHER_KEY`, `forge_newer`: MAVLink 2 signing keys for the tests; a genuine signed
  packet with its signature timestamp moved ahead (pymavlink's forged-timestamp flaw).
"""

from __future__ import annotations

import asyncio
import os
import socket
import struct
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge import Plant, PlantConfig, Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "sim_bridge" / "data" / "sudden-turn.toml"
TLOG_PX4 = ROOT / "tests" / "data" / "px4-sitl-v1.14-offboard.tlog"
BODY_VEL_YAWRATE = 0x05C7
KEY = bytes(range(32))
OTHER_KEY = bytes(32 * [7])
ONE_HOUR = 360_000_000  # signing-timestamp units (10 us)


class UdpSocket:
    """A second address on 127.0.0.1 (non-blocking UDP) that counts what it is sent."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])

    def received(self) -> int:
        """How many datagrams came since the last call (read and dropped)."""
        n = 0
        while True:
            try:
                self.sock.recv(65536)
            except BlockingIOError:
                return n
            n += 1

    def close(self) -> None:
        self.sock.close()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MavClient(asyncio.DatagramProtocol):
    """A pymavlink peer on asyncio (UDP or TCP); keeps every message it got, in order."""

    def __init__(self, sysid: int = 245, compid: int = 190) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.log: list[Any] = []
        self.arrived: list[float] = []  # time.monotonic() of each message in log
        self.on_message: Callable[[Any], None] | None = None
        self._changed = asyncio.Event()
        self._udp: asyncio.DatagramTransport | None = None
        self._remote: tuple[str, int] | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._reader_task: asyncio.Task[None] | None = None

    @classmethod
    async def udp(cls, port: int = 0, remote: tuple[str, int] | None = None, **kw: Any) -> MavClient:
        client = cls(**kw)
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: client, local_addr=("127.0.0.1", port))
        client._remote = remote
        return client

    @classmethod
    async def tcp(cls, port: int, **kw: Any) -> MavClient:
        client = cls(**kw)
        reader, client._writer = await asyncio.open_connection("127.0.0.1", port)

        async def read() -> None:
            while data := await reader.read(65536):
                client._feed(data)

        client._reader_task = asyncio.create_task(read())
        return client

    @property
    def port(self) -> int:
        assert self._udp is not None
        return self._udp.get_extra_info("sockname")[1]

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._udp = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self._remote is None:
            self._remote = addr  # answer whoever talks to us, like mavutil's udpin
        self._feed(data)

    def _feed(self, data: bytes) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            self.log.append(msg)
            self.arrived.append(time.monotonic())
            if self.on_message is not None:
                self.on_message(msg)
        self._changed.set()

    def send_raw(self, buf: bytes) -> None:
        if self._writer is not None:
            self._writer.write(buf)
        else:
            assert self._udp is not None and self._remote is not None
            self._udp.sendto(buf, self._remote)

    def send(self, msg: Any) -> None:
        self.send_raw(msg.pack(self.mav))

    def command(self, cmd: int, *params: float, compid: int = 1) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(self.mav.command_long_encode(1, compid, cmd, 0, *p))

    async def wait_for(self, pred: Callable[[Any], bool], timeout_s: float = 10.0, start: int = 0) -> Any:
        """The first message (from log index ``start`` on) for which pred holds."""
        i = start

        async def scan() -> Any:
            nonlocal i
            while True:
                while i < len(self.log):
                    msg = self.log[i]
                    i += 1
                    if pred(msg):
                        return msg
                self._changed.clear()
                await self._changed.wait()

        return await asyncio.wait_for(scan(), timeout_s)

    async def ack(self, cmd: int, start: int = 0, timeout_s: float = 10.0) -> int:
        msg = await self.wait_for(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout_s, start
        )
        return msg.result

    def close(self) -> None:
        if self._udp is not None:
            self._udp.close()
        if self._writer is not None:
            self._writer.close()
        if self._reader_task is not None:
            self._reader_task.cancel()


def of(mtype: str, compid: int | None = None) -> Callable[[Any], bool]:
    return lambda m: m.get_type() == mtype and (compid is None or m.get_srcComponent() == compid)


async def px4_plant(client_port: int, **kw: Any) -> Plant:
    cfg = PlantConfig(autopilot="px4", listen="udp:127.0.0.1:0", out=(f"127.0.0.1:{client_port}",), **kw)
    plant = Plant(load_scenario(SCENARIO), cfg)
    await plant.start()
    return plant


@asynccontextmanager
async def mavsdk_ground_station(port: int) -> AsyncIterator[System]:
    """MAVSDK as a ground station listening on 127.0.0.1:port, and the autopilot it found there."""
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as ms:
        await ms.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await ms.first_autopilot(10.0)
        assert system is not None
        yield system


@asynccontextmanager
async def mavsdk_on_plant(scenario: Scenario, **cfg: Any) -> AsyncIterator[tuple[Plant, System]]:
    """The plant (PlantConfig's keywords) running on a free port, and the autopilot MAVSDK found
    there as a ground station; the plant stopped at the end."""
    port = free_udp_port()
    plant = Plant(scenario, PlantConfig(listen="udp:127.0.0.1:0", out=(f"127.0.0.1:{port}",), **cfg))
    await plant.start()
    run = asyncio.create_task(plant.run_until_done())
    try:
        async with mavsdk_ground_station(port) as system:
            yield plant, system
    finally:
        run.cancel()
        await plant.stop()


def forge_newer(genuine: bytes, ahead: int = ONE_HOUR) -> bytes:
    """The genuine packet with its signature timestamp moved ahead; the signature is now wrong."""
    buf = bytearray(genuine)
    tlow, thigh = struct.unpack("<IH", buf[-12:-6])
    ts = tlow + (thigh << 32) + ahead
    buf[-12:-6] = struct.pack("<IH", ts & 0xFFFFFFFF, ts >> 32)
    return bytes(buf)
