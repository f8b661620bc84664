"""sim_bridge.wire packs the bytes pymavlink packs: every stream of both flavours, the detection
messages, extension fields left to their defaults, an all-zero payload, and a signed link."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge import Plant, PlantConfig, load_scenario
from sim_bridge.scenario import find_scenario
from sim_bridge.signing import setup as setup_signing
from sim_bridge.wire import Message, single_frame


def _pymavlink_bytes(msg: Message, mav: mavlink.MAVLink) -> bytes:
    return bytes(getattr(mav, f"{msg.cls.msgname.lower()}_encode")(*msg.fields).pack(mav))


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_every_stream_packs_as_pymavlink_does(autopilot: str) -> None:
    plant = Plant(load_scenario(find_scenario("sudden-turn")), PlantConfig(autopilot, start_airborne=True))
    plant.world.step(0.0, 0.02)
    plant.clock.advance()
    packed = 0
    for name in plant._stream_builders():
        for compid, msg in plant._build(name):
            if isinstance(msg, Message):
                mav = plant._mavs[compid]
                mav.seq = 201
                assert msg.pack(mav) == _pymavlink_bytes(msg, mav), name
                packed += 1
    assert packed >= 10


def test_detection_messages_and_edge_payloads_pack_as_pymavlink_does() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    nan = math.nan
    flags = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
    image = (flags, mavlink.CAMERA_TRACKING_MODE_POINT, 4, 0.25, 0.75, nan, nan, nan, nan, nan)
    cases = [
        Message(mavlink.MAVLink_camera_tracking_image_status_message, *image),
        Message(
            mavlink.MAVLink_gimbal_device_attitude_status_message,
            0,
            0,
            5,
            32,
            (1.0, 0.0, 0.0, 0.0),
            0,
            0,
            0,
            0,
        ),
        Message(mavlink.MAVLink_extended_sys_state_message, 0, 0),  # all zeros: one byte stays
        Message(mavlink.MAVLink_gps_raw_int_message, 1, 3, 2, 3, 4, 5, 6, 7, 8, 9),  # extensions default
    ]
    for msg in cases:
        assert msg.pack(mav) == _pymavlink_bytes(msg, mav), msg.cls.msgname


def test_a_signed_link_is_packed_and_signed_by_pymavlink() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    setup_signing(mav, bytes(range(32)))
    msg = Message(mavlink.MAVLink_attitude_message, 20, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    signed = msg.pack(mav)
    assert signed[2] & mavlink.MAVLINK_IFLAG_SIGNED
    parser = mavlink.MAVLink(None)
    setup_signing(parser, bytes(range(32)))
    assert parser.parse_char(signed).get_type() == "ATTITUDE"


def test_a_single_setpoint_frame_is_read_as_pymavlink_reads_it() -> None:
    cls = mavlink.MAVLink_set_position_target_local_ned_message
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    sent = mav.set_position_target_local_ned_encode(
        1234, 1, 1, 8, 0b0000_1001_1100_0111, 0, 0, 0, 2.5, -1.0, 0, 0, 0, 0, 0, 0.3
    )
    frame = bytes(sent.pack(mav))
    fields = single_frame(frame, cls)
    assert fields is not None
    got = dict(zip(cls.ordered_fieldnames, fields, strict=True))
    parsed = mavlink.MAVLink(None).parse_char(frame)
    assert got == {name: getattr(parsed, name) for name in cls.ordered_fieldnames}


def test_anything_but_one_unsigned_good_frame_of_the_message_is_left_to_the_parser() -> None:
    cls = mavlink.MAVLink_set_position_target_local_ned_message
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    frame = bytes(
        mav.set_position_target_local_ned_encode(1, 1, 1, 8, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0).pack(mav)
    )
    bad_crc = frame[:-1] + bytes([frame[-1] ^ 1])
    other = bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))
    signer = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    setup_signing(signer, bytes(range(32)))
    signed = bytes(
        signer.set_position_target_local_ned_encode(1, 1, 1, 8, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0).pack(
            signer
        )
    )
    for data in (frame + frame, frame[:-3], bad_crc, other, signed, b"", b"\xfd" * 20):
        assert single_frame(data, cls) is None
