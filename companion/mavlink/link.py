"""One MAVLink 2 link over an asyncio transport: parse, count and drop bad data, send, log.

Parsing is pymavlink's MAVLink object (parse_buffer) in robust mode: a fresh parser per UDP
datagram (whole packets), one per source on a byte stream (TCP, serial), so a truncated packet
cannot corrupt what follows it. MAVLink 1 packets and packets that fail their CRC are counted
and dropped. A datagram's frames that pymavlink would take as they are skip its byte-by-byte
parser (companion.mavlink.frames), and those of a type the reader does not decode
(``decode_types``) are never built into objects. On udpin links we send only to the peer the
caller chose (the autopilot's address), never to whoever wrote last. With a signing key
(companion.mavlink.signing) everything sent is signed and every parser refuses unsigned,
wrongly signed and replayed packets (rx_bad_signature).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from companion.mavlink import frames, signing
from companion.mavlink.tlog import TlogWriter
from companion.mavlink.transport import Address, Transport, open_transport
from companion.mavlink.url import Endpoint
from companion.mavlink.wire import mavlink2

MAVLINK2_MAGIC = 0xFD
MAX_SOURCES = 32  # parsers kept per link; a flood of new addresses cannot exhaust memory

OnMessage = Callable[[Any, Address], None]
_FAST_DECODER = frames.FrameDecoder()  # its table of the dialect's layouts, made once

log = logging.getLogger("companion")


class _Sink:
    """The file the sending MAVLink object writes packed messages to."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link

    def write(self, buf: bytes) -> None:
        self.link._write(buf)


def make_parser(signed: mavlink2.MAVLink | None = None) -> mavlink2.MAVLink:
    """A robust parser; with ``signed``, checking signatures with that object's signing state."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True  # bad bytes come back as MAVLink_bad_data, not as exceptions
    if signed is not None:
        signing.share(mav, signed)
    return mav


class MavlinkLink:
    """Receive MAVLink 2 messages into on_message(msg, source address); send to the peer."""

    def __init__(
        self,
        endpoint: Endpoint,
        own_sysid: int,
        own_compid: int,
        on_message: OnMessage,
        tlog: TlogWriter | None = None,
        on_lost: Callable[[str], None] | None = None,
        signing_key: bytes | None = None,
        connect_timeout_s: float = 0.0,
        decode_types: frozenset[str] | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.connect_timeout_s = connect_timeout_s  # tcp: how long a refused connect is retried
        self.on_message = on_message
        self.on_lost = on_lost  # a stream (serial, TCP) ended: called once with why
        self.tlog = tlog
        self.mav = mavlink2.MAVLink(_Sink(self), own_sysid, own_compid)
        self._signed: mavlink2.MAVLink | None = None  # holds the receive side's signing state
        if signing_key is not None:
            signing.setup(self.mav, signing_key)
            self._signed = make_parser()
            signing.setup(self._signed, signing_key)
        self._parsers: dict[Address, mavlink2.MAVLink] = {}  # stream links: one per source
        # datagram links: the ids built into pymavlink's messages (None: all), the rest RawMessage
        self._decode_ids = frozenset(
            mid for mid, name in frames.TYPE_NAMES.items() if decode_types is None or name in decode_types
        )
        self._frame_decoder = make_parser()  # its decode() only: no buffer, no signing state
        self._datagrams = endpoint.kind in ("udpin", "udpout")
        self.transport: Transport | None = None
        self.closed = False
        self.counters = {
            "rx_messages": 0,
            "rx_bad_data": 0,
            "rx_bad_signature": 0,
            "rx_mavlink1": 0,
            "rx_unknown": 0,
            "rx_sources_dropped": 0,
            "rx_socket_errors": 0,
            "tx_messages": 0,
            "tx_no_peer": 0,
        }

    async def open(self) -> None:
        self.transport = await open_transport(
            self.endpoint, self._on_data, self._on_error, self._on_lost, self.connect_timeout_s
        )

    @property
    def peer(self) -> Address:
        return self.transport.peer if self.transport is not None else None

    def set_peer(self, addr: Address) -> None:
        """Send to this address from now on (udpin: the autopilot's, from its HEARTBEAT)."""
        if self.transport is not None and addr is not None:
            self.transport.peer = addr

    def send(self, msg: Any) -> None:
        """Pack and send one message (pymavlink's MAVLink_*_message) to the peer."""
        self.mav.send(msg)

    def send_fields(self, encoder: frames.Encoder, *fields: Any) -> None:
        """One message of the encoder's type, its fields in pymavlink's constructor order: the
        bytes pymavlink would send, packed by the encoder (signed links: by pymavlink)."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            self.send(encoder.message_type(*fields))
            return
        buf = encoder.frame(mav.seq, mav.srcSystem, mav.srcComponent, fields)
        self._write(buf)
        mav.seq = (mav.seq + 1) % 256  # the sequence and counts as pymavlink's send keeps them
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)

    def send_bytes(self, buf: bytes) -> None:
        """Already packed MAVLink (MAVSDK's output through its raw:// connection) to the peer."""
        self._write(buf)

    def _write(self, buf: bytes) -> None:
        if self.transport is None or not self.transport.send(buf):
            self.counters["tx_no_peer"] += 1
            return
        self.counters["tx_messages"] += 1
        if self.tlog is not None:
            self.tlog.write(buf)

    def _on_error(self, exc: Exception) -> None:
        self.counters["rx_socket_errors"] += 1

    def _on_lost(self) -> None:
        if self.closed:
            return  # our own close()
        self.closed = True
        if self.on_lost is not None:
            what = "device lost" if self.endpoint.kind == "serial" else "connection lost"
            self.on_lost(f"{self.endpoint}: {what}")

    def _on_data(self, data: bytes, addr: Address) -> None:
        if self._datagrams:
            self._on_datagram(data, addr)
            return
        parser = self._parsers.get(addr)
        if parser is None:
            if len(self._parsers) >= MAX_SOURCES:
                self.counters["rx_sources_dropped"] += 1
                return
            parser = self._parsers[addr] = make_parser(self._signed)
        if not self._parse(parser, data, addr):
            del self._parsers[addr]  # its buffer may hold the junk: start clean

    def _on_datagram(self, data: bytes, addr: Address) -> None:
        """A datagram holds whole packets: its frames one by one while pymavlink would take each
        as it is; from the first it would not, the rest to a fresh parser (3 us), so a truncated
        tail cannot swallow the start of the next datagram. Signed links: all to the parser."""
        start, n = 0, len(data)
        if self._signed is None:
            while start < n:
                end = frames.checked_frame(data, start)
                if end is None:
                    break
                buf = data[start:end]
                msg = self._frame_message(frames.frame_msgid(data, start), buf)
                if msg is None:
                    self.counters["rx_bad_data"] += 1
                else:
                    self._accept(msg, buf, addr)
                start = end
        if start < n:
            self._parse(make_parser(self._signed), data[start:] if start else data, addr)

    def _frame_message(self, msgid: int, buf: bytes) -> Any:
        """pymavlink's message for a checked frame of a decoded type, else a RawMessage; None
        if pymavlink refuses it after all (as its parser would: bad data)."""
        if msgid not in self._decode_ids:
            return frames.RawMessage(frames.TYPE_NAMES[msgid], buf)
        try:
            msg = _FAST_DECODER.decode(msgid, buf)
            return msg if msg is not None else self._frame_decoder.decode(bytearray(buf))
        except mavlink2.MAVError:
            return None

    def _parse(self, parser: mavlink2.MAVLink, data: bytes, addr: Address) -> bool:
        """Deliver the messages in data; False if the parser choked on it."""
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises bare MAVError/struct.error on junk
            self.counters["rx_bad_data"] += 1
            return False
        for msg in msgs:
            if isinstance(msg, mavlink2.MAVLink_bad_data) or msg.get_type() == "BAD_DATA":
                bad_signature = getattr(msg, "reason", "") == "Invalid signature"
                self.counters["rx_bad_signature" if bad_signature else "rx_bad_data"] += 1
                continue
            if msg.get_type().startswith("UNKNOWN_"):
                # An id outside the dialect: no CRC extra to check it by, so it may be noise.
                self.counters["rx_unknown"] += 1
                continue
            buf = msg.get_msgbuf()
            if not buf or buf[0] != MAVLINK2_MAGIC:
                if not self.counters["rx_mavlink1"]:
                    log.warning(
                        "%s: MAVLink 1 %s from %s (sysid %d) dropped: the app reads MAVLink 2 only"
                        " (pymavlink: set MAVLINK20=1 before importing it); counted as rx_mavlink1,"
                        " said once", self.endpoint, msg.get_type(), _address(addr),
                        msg.get_srcSystem(),
                    )  # fmt: skip
                self.counters["rx_mavlink1"] += 1
                continue
            self._accept(msg, buf, addr)
        return True

    def _accept(self, msg: Any, buf: bytes | bytearray, addr: Address) -> None:
        self.counters["rx_messages"] += 1
        if self.tlog is not None:
            self.tlog.write(buf)
        self.on_message(msg, addr)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
        self.closed = True


def _address(addr: Address) -> str:
    return f"{addr[0]}:{addr[1]}" if addr is not None else "the link"
