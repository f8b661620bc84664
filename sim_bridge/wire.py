"""MAVLink 2 messages packed straight from their field values, for the plant's streams, and
the plant's most common input read straight off its datagram.

pymavlink's ``x_encode(...).pack(mav)`` builds a message object, a header object and a
bytearray per message, about 6 us of CPU; the plant sends 4.4 messages per 20 ms step, most of
them the same few streams. ``Message(cls, fields).pack(mav)`` makes the same bytes (header,
payload in wire order with its trailing zeros cut, CRC with the class's CRC extra) in about
1 us. A signed link goes through pymavlink's own packing: signing stays pymavlink's.
``single_frame(data, cls)`` reads a datagram that is exactly one unsigned MAVLink 2 frame of
cls with a good CRC (a lockstep client's setpoint: one per step) without pymavlink's parser
(about 20 us a datagram); anything else is left to the parser.
"""

from __future__ import annotations

import inspect
import struct
import sys
from typing import Any

from fastcrc import crc16

MAGIC_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sysid, compid, id (24 bit)


class _Layout:
    """How one message class's fields (its encode's order) go onto the wire."""

    __slots__ = ("arrays", "crc_extra", "defaults", "id_high", "id_low", "order", "unpacker")

    def __init__(self, cls: Any) -> None:
        params = list(inspect.signature(_encode(cls)).parameters.values())[1:]
        self.defaults = tuple(q.default for q in params)  # the extension fields' (encode's) defaults
        names = list(cls.fieldnames)
        wire = list(cls.ordered_fieldnames)
        self.order = None if names == wire else tuple(names.index(n) for n in wire)
        self.arrays = tuple(
            cls.array_lengths[i] > 0 and cls.fieldtypes[names.index(n)] != "char" for i, n in enumerate(wire)
        )
        self.unpacker = cls.unpacker
        self.crc_extra = bytes([cls.crc_extra])
        self.id_low, self.id_high = cls.id & 0xFFFF, cls.id >> 16

    def payload(self, fields: tuple[Any, ...]) -> bytes:
        fields += self.defaults[len(fields) :]
        if self.order is None and not any(self.arrays):
            return self.unpacker.pack(*fields)
        values: list[Any] = []
        for wire_i, field_i in enumerate(self.order or range(len(fields))):
            if self.arrays[wire_i]:
                values.extend(fields[field_i])
            else:
                values.append(fields[field_i])
        return self.unpacker.pack(*values)


_LAYOUTS: dict[Any, _Layout] = {}


def _encode(cls: Any) -> Any:
    """The dialect's ``MAVLink.<name>_encode`` of a message class (its defaults are the wire's)."""
    return getattr(sys.modules[cls.__module__].MAVLink, f"{cls.msgname.lower()}_encode")


class Message:
    """One message as its class and field values, in the class's (and its encode function's)
    order, the extension fields optional; ``pack`` as pymavlink's messages do."""

    __slots__ = ("cls", "fields")

    def __init__(self, cls: Any, *fields: Any) -> None:
        self.cls = cls
        self.fields = fields

    def pack(self, mav: Any) -> bytes:
        """The frame from mav's system, component and sequence number (as pymavlink packs it)."""
        if mav.signing.sign_outgoing:
            return bytes(_encode(self.cls)(mav, *self.fields).pack(mav))
        layout = _LAYOUTS.get(self.cls)
        if layout is None:
            layout = _LAYOUTS[self.cls] = _Layout(self.cls)
        payload = layout.payload(self.fields).rstrip(b"\0") or b"\0"  # MAVLink 2 keeps one byte
        header = _HEADER.pack(
            MAGIC_V2,
            len(payload),
            0,
            0,
            mav.seq,
            mav.srcSystem,
            mav.srcComponent,
            layout.id_low,
            layout.id_high,
        )
        frame = header + payload
        return frame + crc16.mcrf4xx(frame[1:] + layout.crc_extra).to_bytes(2, "little")


def single_frame(data: bytes, cls: Any) -> tuple[Any, ...] | None:
    """The fields, in wire order (cls.ordered_fieldnames), of data if it is exactly one unsigned
    MAVLink 2 frame of message cls with a good CRC; else None."""
    if len(data) < 13 or data[0] != MAGIC_V2 or data[2] != 0:  # incompat flags: no signature
        return None
    layout = _LAYOUTS.get(cls)
    if layout is None:
        layout = _LAYOUTS[cls] = _Layout(cls)
    size = layout.unpacker.size
    n = data[1]
    if (
        len(data) != 12 + n
        or n > size
        or data[7] | data[8] << 8 != layout.id_low
        or data[9] != layout.id_high
    ):
        return None
    if crc16.mcrf4xx(data[1 : 10 + n] + layout.crc_extra) != data[10 + n] | data[11 + n] << 8:
        return None
    return layout.unpacker.unpack(data[10 : 10 + n] + bytes(size - n))  # the cut zeros restored
