"""The plant's MAVLink surface as a pymavlink peer sees it: components, streams, commands, bad bytes.

Also home of `MavClient`, the small asyncio pymavlink peer the other plant tests use.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import os
import random
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
import pymap3d
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge import Plant, PlantConfig, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "sudden-turn.toml"
TLOG_PX4 = ROOT / "tests" / "data" / "px4-sitl-v1.14-offboard.tlog"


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


def first_heartbeat_of_recording() -> Any:
    log = mavutil.mavlink_connection(str(TLOG_PX4))
    return log.recv_match(type="HEARTBEAT", condition="HEARTBEAT.get_srcComponent() == 1")


async def test_px4_flavour_heartbeats_like_the_recorded_px4_sitl_and_has_camera_and_gimbal() -> None:
    client = await MavClient.udp()
    plant = await px4_plant(client.port, speedup=10.0, duration_s=3.0)
    run = asyncio.create_task(plant.run_until_done())
    try:
        hb = await client.wait_for(of("HEARTBEAT", 1))
        real = first_heartbeat_of_recording()
        assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status) == (
            real.type,
            real.autopilot,
            real.base_mode,
            real.custom_mode,
            real.system_status,
        )
        cam = await client.wait_for(of("HEARTBEAT", 100))
        gim = await client.wait_for(of("HEARTBEAT", 154))
        assert (cam.type, gim.type) == (mavlink.MAV_TYPE_CAMERA, mavlink.MAV_TYPE_GIMBAL)
        assert {m.get_srcSystem() for m in client.log} == {1}
        await run
    finally:
        await plant.stop()
        client.close()


async def test_streams_run_at_their_rates_on_plant_time_and_global_position_is_home() -> None:
    client = await MavClient.udp()
    plant = await px4_plant(client.port, speedup=10.0, duration_s=4.0)
    try:
        await plant.run_until_done()
        await client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms == 4000)
    finally:
        await plant.stop()
        client.close()
    count: dict[str, int] = {}
    for m in client.log:
        count[m.get_type()] = count.get(m.get_type(), 0) + 1
    # 0..4 s inclusive at 50 Hz, 10 Hz, 1 Hz (three components).
    assert count["LOCAL_POSITION_NED"] == 201 and count["ATTITUDE"] == 201
    assert count["GLOBAL_POSITION_INT"] == 41
    assert count["HEARTBEAT"] == 3 * 5
    for name in ("SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION", "GIMBAL_DEVICE_ATTITUDE_STATUS"):
        assert count.get(name, 0) > 0, name
    stamps = [m.time_boot_ms for m in client.log if m.get_type() == "LOCAL_POSITION_NED"]
    assert stamps == list(range(0, 4001, 20))
    sc = load_scenario(SCENARIO)
    gp = next(m for m in client.log if m.get_type() == "GLOBAL_POSITION_INT")
    lat, lon, alt = pymap3d.ned2geodetic(sc.vehicle.north, sc.vehicle.east, 0.0, sc.home.lat_deg,
                                         sc.home.lon_deg, sc.home.alt_m)  # fmt: skip
    assert (gp.lat, gp.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert gp.alt == pytest.approx(alt * 1000.0, abs=1) and gp.relative_alt == 0


async def test_set_message_interval_and_request_message_are_acknowledged_and_obeyed() -> None:
    client = await MavClient.udp()
    plant = await px4_plant(client.port, speedup=10.0, duration_s=30.0)
    run = asyncio.create_task(plant.run_until_done())
    try:
        await client.wait_for(of("HEARTBEAT", 1))
        client.command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000
        )
        assert await client.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == mavlink.MAV_RESULT_ACCEPTED
        mark = len(client.log)
        first = await client.wait_for(of("LOCAL_POSITION_NED"), start=mark)
        later = [first]
        while len(later) < 6:
            later.append(
                await client.wait_for(of("LOCAL_POSITION_NED"), start=client.log.index(later[-1]) + 1)
            )
        gaps = {b.time_boot_ms - a.time_boot_ms for a, b in itertools.pairwise(later[1:])}
        assert gaps == {100}
        mark = len(client.log)
        client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert await client.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, mark) == mavlink.MAV_RESULT_ACCEPTED
        ver = await client.wait_for(of("AUTOPILOT_VERSION"), start=mark)
        assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000)  # no such message
        assert await client.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mark) == mavlink.MAV_RESULT_UNSUPPORTED
    finally:
        run.cancel()
        await plant.stop()
        client.close()


async def test_garbage_bytes_and_corrupt_packets_are_counted_and_dropped_and_the_plant_answers_on() -> None:
    client = await MavClient.udp()
    plant = await px4_plant(client.port, speedup=10.0, duration_s=30.0)
    run = asyncio.create_task(plant.run_until_done())
    try:
        await client.wait_for(of("HEARTBEAT", 1))
        rnd = random.Random(7)
        for _ in range(50):
            client.send_raw(bytes(rnd.getrandbits(8) for _ in range(rnd.randint(1, 300))))
        good = client.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        buf = bytearray(good.pack(client.mav))
        buf[-1] ^= 0xFF  # CRC broken
        client.send_raw(bytes(buf))
        # Garbage and a good message in one datagram: the good one still counts.
        nan_sp = client.mav.set_position_target_local_ned_encode(
            0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0x05C7, 0, 0, 0, math.nan, 0, 0, 0, 0, 0, 0, 0
        )
        client.send_raw(b"garbage!" + nan_sp.pack(client.mav))
        mark = len(client.log)
        client.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
        assert await client.ack(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mark) == 0
        await plant.wait_until(lambda p: p.refused["nonfinite"] == 1, 5.0)
        assert plant.counters["bad_packets"] > 10 and plant.counters["bad_bytes"] > 1000
        assert plant.counters["handler_errors"] == 0 and not run.done()
        await client.wait_for(of("HEARTBEAT", 1), start=len(client.log))
    finally:
        run.cancel()
        await plant.stop()
        client.close()


async def test_px4_flavour_autopilot_sends_only_messages_the_real_px4_offboard_link_sends() -> None:
    client = await MavClient.udp()
    plant = await px4_plant(client.port, speedup=10.0, duration_s=3.0)
    try:
        await plant.run_until_done()
        await client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms == 3000)
    finally:
        await plant.stop()
        client.close()
    ours = {m.get_type() for m in client.log if m.get_srcComponent() == 1}
    log = mavutil.mavlink_connection(str(TLOG_PX4))
    real = set()
    while (m := log.recv_match()) is not None:
        if m.get_srcComponent() == 1:
            real.add(m.get_type())
    assert len(ours) >= 8 and ours <= real, ours - real
