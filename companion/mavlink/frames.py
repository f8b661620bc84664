"""MAVLink 2 frames read straight off a datagram and packed without pymavlink's objects, for
the link's common cases.

pymavlink's parser takes a datagram byte stream through ``parse_char`` and builds a message
object for every frame, read or not: about 10-13 us a frame on this machine, a third of the
frames (ATTITUDE_QUATERNION, TIMESYNC, GPS_RAW_INT, ...) read by nobody in the app.
``checked_frame`` accepts only a frame that pymavlink would accept as it is (MAVLink 2, no
incompatibility flag, so unsigned, its length exact, an id of the dialect, its CRC with
the id's CRC extra right); anything else is left to pymavlink's parser, so bad data is
counted and dropped exactly as before. A frame of a type the reader does not decode becomes a
``RawMessage``: its type, source and bytes, which is all that routing, counting, the tlog and
MAVSDK's raw connection use.

A checked frame of a decoded type without numeric arrays becomes pymavlink's own message
class through ``FrameDecoder``: the payload unpacked and the object built as pymavlink's
``decode`` builds it, without its header checks (done) and its second CRC (3.5 us instead of
7.5; the test compares every attribute).

Sending, ``Encoder`` packs the few types the app sends every step or so (setpoints,
NAMED_VALUE_FLOAT, gimbal pitch and yaw) byte for byte as pymavlink's ``pack`` does for an
unsigned sender, without building a message object and its header object first (6 us instead
of 20; tests/test_app_link.py compares the bytes).
"""

from __future__ import annotations

import struct
from typing import Any

import fastcrc

from companion.mavlink.wire import mavlink2

MAGIC_V2 = 0xFD
HEADER_LEN = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
CRC_LEN = 2
_crc16 = fastcrc.crc16.mcrf4xx  # pymavlink's own CRC when fastcrc is installed (a dependency)
_CRC_EXTRA = {mid: bytes((cls.crc_extra,)) for mid, cls in mavlink2.mavlink_map.items()}
TYPE_NAMES = {mid: cls.msgname for mid, cls in mavlink2.mavlink_map.items()}


def checked_frame(data: bytes, start: int) -> int | None:
    """The end of the frame at data[start:] if pymavlink would take it as it is, else None."""
    n = len(data)
    if n - start < HEADER_LEN + CRC_LEN or data[start] != MAGIC_V2 or data[start + 2] != 0:
        return None  # short, MAVLink 1 or junk, signed or an unknown incompatibility flag
    end = start + HEADER_LEN + data[start + 1] + CRC_LEN
    if end > n:
        return None
    extra = _CRC_EXTRA.get(frame_msgid(data, start))
    if extra is None:
        return None  # an id outside the dialect: pymavlink counts it (rx_unknown)
    crc = _crc16(extra, _crc16(data[start + 1 : end - CRC_LEN]))
    if crc != data[end - 2] | data[end - 1] << 8:
        return None
    return end


def frame_msgid(data: bytes, start: int) -> int:
    return data[start + 7] | data[start + 8] << 8 | data[start + 9] << 16


class RawMessage:
    """A checked frame of a type its reader does not decode: pymavlink's message methods that
    routing uses (type, source, bytes), no fields."""

    __slots__ = ("_buf", "_type")

    def __init__(self, msg_type: str, buf: bytes) -> None:
        self._type = msg_type
        self._buf = buf

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:
        return self._buf[5]

    def get_srcComponent(self) -> int:
        return self._buf[6]

    def get_msgbuf(self) -> bytes:
        return self._buf


class Encoder:
    """Packs one message type (no numeric array fields) as pymavlink's ``pack`` does for an
    unsigned MAVLink 2 sender: the payload in wire order with its trailing zeros trimmed (one
    byte kept), the header, the CRC with the type's extra."""

    def __init__(self, cls: Any) -> None:
        wire: struct.Struct = cls.unpacker
        if len(wire.unpack(bytes(wire.size))) != len(cls.fieldnames):
            raise ValueError(f"{cls.msgname}: numeric array fields are not packed here")
        self.message_type = cls  # pymavlink's class: what a signed link sends instead
        self._payload = wire
        self._order = tuple(cls.fieldnames.index(name) for name in cls.ordered_fieldnames)
        self._msgid = struct.pack("<I", cls.id)[:3]
        self._extra = bytes((cls.crc_extra,))

    def frame(self, seq: int, sysid: int, compid: int, fields: tuple[Any, ...]) -> bytes:
        """The frame of a message with these fields, in the order pymavlink's constructor takes."""
        payload = self._payload.pack(*[fields[i] for i in self._order]).rstrip(b"\0") or b"\0"
        head = bytes((MAGIC_V2, len(payload), 0, 0, seq, sysid, compid)) + self._msgid + payload
        crc = _crc16(self._extra, _crc16(head[1:]))
        return head + crc.to_bytes(CRC_LEN, "little")


class FrameDecoder:
    """pymavlink's message for a checked frame (``checked_frame``) of a type without numeric
    arrays, built as its ``decode`` builds it; None for the other types (pymavlink's then)."""

    def __init__(self) -> None:
        self._layouts: dict[int, tuple[Any, struct.Struct, tuple[int, ...], bool]] = {}
        for mid, cls in mavlink2.mavlink_map.items():
            wire: struct.Struct = cls.unpacker
            if len(wire.unpack(bytes(wire.size))) == len(cls.fieldnames):
                has_text = "s" in wire.format
                self._layouts[mid] = (cls, wire, tuple(cls.orders), has_text)

    def decode(self, msgid: int, frame: bytes) -> Any:
        layout = self._layouts.get(msgid)
        if layout is None:
            return None
        cls, wire, order, has_text = layout
        buf = bytearray(frame)
        payload = buf[HEADER_LEN:-CRC_LEN]
        if len(payload) < wire.size:
            payload.extend(bytes(wire.size - len(payload)))  # MAVLink 2 trims trailing zeros
        values = wire.unpack(payload[: wire.size])
        fields = [values[i] for i in order]
        if has_text:
            fields = [v.rstrip(b"\0") if isinstance(v, bytes) else v for v in fields]
        msg = cls(*fields)
        msg._msgbuf = buf
        msg._payload = buf[6:-CRC_LEN]  # pymavlink's own slice
        msg._crc = buf[-2] | buf[-1] << 8
        msg._header = mavlink2.MAVLink_header(msgid, 0, buf[3], buf[1], buf[4], buf[5], buf[6])
        return msg
