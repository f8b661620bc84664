"""The MAVLink links over real UDP sockets: URLs, bad bytes counted and dropped, NaN never
past the decoder, answers only to the autopilot, and detections on a second endpoint."""

from __future__ import annotations

import asyncio
import math
import os
import random
import socket
import struct
from pathlib import Path

os.environ["MAVLINK20"] = "1"

import fastcrc
import pytest
from flights import SUDDEN_TURN, expect_paper_bounds
from mavlink_peer import free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion import events as ev
from companion.config import load_config
from companion.errors import UsageError
from companion.evaluation.bounds import PAPER_CONFIG, paper_bounds
from companion.evaluation.flight import Flight, fly
from companion.mavlink import frames
from companion.mavlink.decode import DECODED_TYPES, Decoder
from companion.mavlink.link import MavlinkLink
from companion.mavlink.url import Endpoint, parse_url
from sim_bridge.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("url", "want"),
    [
        ("udpin://0.0.0.0:14540", Endpoint("udpin", "0.0.0.0", 14540)),
        ("udpin:0.0.0.0:14540", Endpoint("udpin", "0.0.0.0", 14540)),
        ("udp://:14540", Endpoint("udpin", "0.0.0.0", 14540)),
        ("udpout://10.0.0.2:14550", Endpoint("udpout", "10.0.0.2", 14550)),
        ("udpout:10.0.0.2:14550", Endpoint("udpout", "10.0.0.2", 14550)),
        ("tcp://127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
        ("tcp:127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
        ("serial:///dev/ttyAMA0:921600", Endpoint("serial", device="/dev/ttyAMA0", baud=921600)),
    ],
)
def test_urls_in_mavsdk_and_pymavlink_forms(url: str, want: Endpoint) -> None:
    assert parse_url(url) == want


@pytest.mark.parametrize("url", ["14540", "ftp://x:1", "udpout://h:0", "tcp://h:x", "serial://ttyS0:9600"])
def test_bad_urls_are_usage_errors(url: str) -> None:
    with pytest.raises(UsageError, match="connection URL"):
        parse_url(url)


def _pack(msg: object, sysid: int = 1, compid: int = 1) -> bytes:
    mav = mavlink2.MAVLink(None, sysid, compid)
    return msg.pack(mav)  # type: ignore[attr-defined]


def _heartbeat() -> object:
    return mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)


async def test_bad_bytes_and_mavlink1_are_counted_dropped_and_the_stream_goes_on() -> None:
    got: list[str] = []
    done = asyncio.Event()

    def on_msg(m: object, addr: object) -> None:
        got.append(m.get_type())  # type: ignore[attr-defined]
        if m.get_type() == "HEARTBEAT":  # type: ignore[attr-defined]
            done.set()

    link = MavlinkLink(parse_url("udpin://127.0.0.1:0"), 1, 191, on_msg)
    await link.open()
    port = link.transport.local_address[1]  # type: ignore[union-attr]
    good = _pack(mavlink2.MAVLink_attitude_message(1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    corrupt = bytearray(good)
    corrupt[12] ^= 0xFF  # a payload byte: the CRC no longer matches
    mav1 = mavlink2.MAVLink(None, 1, 1)
    v1 = _heartbeat().pack(mav1, force_mavlink1=True)  # type: ignore[attr-defined]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        noise = random.Random(5).randbytes(300)  # fixed: random bytes can look like a packet
        for junk in (bytes(corrupt), noise, b"\xfd\x09", v1, good + _pack(_heartbeat())):
            s.sendto(junk, ("127.0.0.1", port))
        await asyncio.wait_for(done.wait(), 5.0)
    link.close()
    assert got == ["ATTITUDE", "HEARTBEAT"]
    assert link.counters["rx_bad_data"] >= 2
    assert link.counters["rx_mavlink1"] == 1


@pytest.mark.parametrize(
    ("cls", "fields"),
    [
        (
            mavlink2.MAVLink_set_position_target_local_ned_message,
            (123456, 1, 1, 8, 0x05C7, 0.0, 0.0, 0.0, 1.5, -2.25, 0.1, 0.0, 0.0, 0.0, 0.0, 0.3),
        ),
        (mavlink2.MAVLink_set_position_target_local_ned_message, (0,) * 16),  # all trimmed but one
        (mavlink2.MAVLink_named_value_float_message, (99, b"d_m", 12.5)),
        (mavlink2.MAVLink_named_value_float_message, (99, b"ten_chars_", -1e-3)),
        (mavlink2.MAVLink_gimbal_manager_set_pitchyaw_message, (1, 154, 7, 0, -0.4, 0.2, math.nan, math.nan)),
    ],
)
def test_encoded_frames_are_pymavlinks_bytes(cls: type, fields: tuple[object, ...]) -> None:
    encoder = frames.Encoder(cls)
    for seq in (0, 200):
        mav = mavlink2.MAVLink(None, 1, 191)
        mav.seq = seq
        assert encoder.frame(seq, 1, 191, fields) == cls(*fields).pack(mav)


def test_checked_frames_are_the_ones_pymavlinks_parser_takes() -> None:
    good = _pack(mavlink2.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    assert frames.checked_frame(good + good, 0) == len(good)
    assert frames.checked_frame(good + good, len(good)) == 2 * len(good)
    corrupt = bytearray(good)
    corrupt[12] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = b"\xff\xff\x00"  # an id outside the dialect
    flagged = bytearray(good)
    flagged[2] = 0x02  # an incompatibility flag pymavlink refuses
    v1 = _heartbeat().pack(mavlink2.MAVLink(None, 1, 1), force_mavlink1=True)  # type: ignore[attr-defined]
    for bad in (bytes(corrupt), bytes(unknown), bytes(flagged), good[:-1], v1, b"\xfd"):
        assert frames.checked_frame(bad, 0) is None


def _frame(cls: type, payload: bytes, seq: int = 7) -> bytes:
    """A MAVLink 2 frame of cls with this payload and its right CRC."""
    head = bytes((0xFD, len(payload), 0, 0, seq, 1, 1)) + struct.pack("<I", cls.id)[:3]  # type: ignore[attr-defined]
    crc = fastcrc.crc16.mcrf4xx(bytes((cls.crc_extra,)), fastcrc.crc16.mcrf4xx(head[1:] + payload))  # type: ignore[attr-defined]
    return head + payload + crc.to_bytes(2, "little")


@pytest.mark.parametrize("name", sorted(DECODED_TYPES | {"NAMED_VALUE_FLOAT"}))
def test_fast_decoded_frames_are_pymavlinks_messages(name: str) -> None:
    cls = next(c for c in mavlink2.mavlink_map.values() if c.msgname == name)
    fast = frames.FrameDecoder()
    rng = random.Random(name)
    size = cls.unpacker.size
    for payload in (rng.randbytes(size), rng.randbytes(size // 2), b"\0"):
        buf = _frame(cls, payload)
        want = mavlink2.MAVLink(None).decode(bytearray(buf))
        got = fast.decode(cls.id, buf)
        if got is None:  # a type with numeric arrays: pymavlink's decode
            assert len(cls.unpacker.unpack(bytes(size))) != len(cls.fieldnames)
            return
        assert type(got) is type(want)
        names = cls.fieldnames
        assert repr([getattr(got, f) for f in names]) == repr([getattr(want, f) for f in names])  # NaN too
        for attr in ("_msgbuf", "_payload", "_crc", "_signed", "_link_id", "_fieldnames", "_type"):
            assert getattr(got, attr) == getattr(want, attr), attr
        assert vars(got._header) == vars(want._header)


def test_a_datagram_reads_as_pymavlinks_parser_reads_it_and_unread_types_stay_raw() -> None:
    got: list[object] = []
    url = parse_url("udpin://127.0.0.1:0")
    link = MavlinkLink(url, 1, 191, lambda m, a: got.append(m), decode_types=frozenset({"ATTITUDE"}))
    att = _pack(mavlink2.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    timesync = _pack(mavlink2.MAVLink_timesync_message(5, 6), 1, 7)
    corrupt = bytearray(att)
    corrupt[12] ^= 0xFF
    link._on_data(att + timesync + bytes(corrupt) + att + att[:5], ("127.0.0.1", 1))
    assert [m.get_type() for m in got] == ["ATTITUDE", "TIMESYNC", "ATTITUDE"]  # type: ignore[attr-defined]
    assert got[0].pitch == pytest.approx(0.2)  # type: ignore[attr-defined]
    raw = got[1]
    assert isinstance(raw, frames.RawMessage)
    assert (raw.get_srcSystem(), raw.get_srcComponent(), raw.get_msgbuf()) == (1, 7, timesync)
    assert link.counters["rx_bad_data"] == 1 and link.counters["rx_messages"] == 3


def test_non_finite_vehicle_state_never_leaves_the_decoder() -> None:
    d = Decoder()
    mav = mavlink2.MAVLink(None, 1, 1)
    nan_pos = mavlink2.MAVLink_local_position_ned_message(10, math.nan, 0, -10, 0, 0, 0)
    inf_att = mavlink2.MAVLink_attitude_message(10, 0.0, math.inf, 0.0, 0, 0, 0)
    bad_q = mavlink2.MAVLink_gimbal_device_attitude_status_message(1, 1, 10, 0, [math.nan] * 4, 0, 0, 0, 0)
    bad_px = mavlink2.MAVLink_camera_tracking_image_status_message(1, 1, 0, math.nan, 0.5, 0, 0, 0, 0, 0)
    for m in (nan_pos, inf_att, bad_q, bad_px):
        parsed = mavlink2.MAVLink(None).parse_buffer(m.pack(mav))[0]
        assert d.decode(parsed) is None
    assert sum(d.counters.values()) == 4
    ok = mavlink2.MAVLink(None).parse_buffer(
        mavlink2.MAVLink_local_position_ned_message(10, 1.0, 2.0, -10, 0, 0, 0).pack(mav)
    )[0]
    assert isinstance(d.decode(ok), ev.LocalPosition)


async def test_udpin_answers_only_the_autopilot_not_a_stray_sender() -> None:
    heard = asyncio.Event()

    def on_msg(m: object, addr: object) -> None:
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:  # type: ignore[attr-defined]
            link.set_peer(addr)  # type: ignore[arg-type]
            heard.set()

    link = MavlinkLink(parse_url("udpin://127.0.0.1:0"), 1, 191, on_msg)
    await link.open()
    port = link.transport.local_address[1]  # type: ignore[union-attr]
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as autopilot,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stray,
    ):
        autopilot.bind(("127.0.0.1", 0))
        stray.bind(("127.0.0.1", 0))
        stray.setblocking(False)
        stray.sendto(_pack(_heartbeat(), 255, 190), ("127.0.0.1", port))  # a GCS that writes first
        autopilot.sendto(_pack(_heartbeat()), ("127.0.0.1", port))
        await asyncio.wait_for(heard.wait(), 5.0)
        stray.sendto(_pack(_heartbeat(), 255, 190), ("127.0.0.1", port))  # ... and again, last
        link.send(mavlink2.MAVLink_statustext_message(6, b"to the autopilot"))
        loop = asyncio.get_running_loop()
        data = await asyncio.wait_for(loop.sock_recv(autopilot, 2048), 5.0)
        assert mavlink2.MAVLink(None).parse_buffer(data)[0].get_type() == "STATUSTEXT"
        with pytest.raises(BlockingIOError):
            stray.recv(2048)
    link.close()


class _Relay(asyncio.DatagramProtocol):
    """A vision process on its own link: forwards the camera's messages, nothing else."""

    def __init__(self, to: tuple[str, int]) -> None:
        self.to = to
        self.parser = mavlink2.MAVLink(None)
        self.transport: asyncio.DatagramTransport | None = None
        self.forwarded = 0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        for m in self.parser.parse_buffer(data) or []:
            if m.get_srcComponent() in (100, 154) and self.transport is not None:
                self.transport.sendto(bytes(m.get_msgbuf()), self.to)
                self.forwarded += 1


async def test_detections_on_a_second_endpoint_track_the_turn() -> None:
    cfg = load_config(PAPER_CONFIG)
    # Nothing on the vehicle link counts as a camera: only the --detections link can feed us.
    from dataclasses import replace

    cfg = replace(cfg, camera=replace(cfg.camera, compids=(99,)))
    det_port = free_udp_port()
    loop = asyncio.get_running_loop()
    relay_t, relay = await loop.create_datagram_endpoint(
        lambda: _Relay(("127.0.0.1", det_port)), local_addr=("127.0.0.1", 0)
    )
    relay_port = relay_t.get_extra_info("sockname")[1]
    try:
        flight = await fly(Flight(load_scenario(SUDDEN_TURN), cfg, "px4",
                                  lockstep=True, detections=f"udpin://127.0.0.1:{det_port}",
                                  plant_out_extra=(f"127.0.0.1:{relay_port}",)))  # fmt: skip
    finally:
        relay_t.close()
    counters = flight.app.backend.counters()
    assert relay.forwarded > 1000
    assert counters["detections_rx_messages"] > 1000
    assert counters["rx_filtered_source"] > 500  # the camera on the vehicle link: ignored
    expect_paper_bounds(flight.report, paper_bounds(cfg))


def test_a_link_that_cannot_open_is_one_line_and_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from companion.commands import cli

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()[1]  # nothing listens once it is closed
    # A TCP autopilot that is not up is retried (tests/test_tcp_connect.py): here for 1 s.
    cfg = tmp_path / "tcp.toml"
    cfg.write_text("[vehicle]\nconnect_timeout_s = 1\n", encoding="utf-8")
    for url in (f"tcp://127.0.0.1:{closed}", f"serial://{tmp_path}/no-such-tty:57600"):
        assert cli.main(["run", "--connect", url, "--config", str(cfg), "--no-record"]) == 1
        err = capsys.readouterr().err
        errors = [line for line in err.splitlines() if "error:" in line]
        assert len(errors) == 1 and "cannot open" in errors[0] and "Traceback" not in err, err
