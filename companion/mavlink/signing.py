"""MAVLink 2 signing for the app's links: sign what it sends, drop unsigned or wrongly signed
input (RADIO_STATUS excepted), immune to pymavlink's forged-timestamp lockout.

pymavlink packs and checks signatures (MAVLink.signing: secret_key, link_id, timestamp,
sign_outgoing, allow_unsigned_callback). Its 2.4.50 ``check_signature`` stores the stream's
timestamp before it compares the signature, so one forged packet (any genuine packet with a
newer timestamp; its CRC does not cover the signature block) makes every later genuine packet
of that stream look like a replay: a vehicle's state stops reaching the app. ``check_signature``
here is the same check with the signature compared first; pymavlink has no option for it,
hence the replacement. sim_bridge.signing is the plant's copy (the plant never imports the app
and the app does not depend on the simulator).

Keys: 32 bytes, read by companion.signing_key. Timestamps: 10 us since 2015-01-01 00:00 UTC.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
import types
from typing import Any

EPOCH_2015_S = 1420070400  # 2015-01-01T00:00:00Z, the signing epoch
RADIO_STATUS_ID = 109  # SiK radios inject it unsigned; the MAVLink signing guide allows it
NEW_STREAM_SLACK = 6_000_000  # a new stream may be up to 60 s behind our clock (pymavlink's rule)
_TIMESTAMP = struct.Struct("<IH")


def check_signature(mav: Any, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
    """pymavlink's MAVLink.check_signature with the signature compared before the stream's
    timestamp is stored: a forged packet changes nothing."""
    signing = mav.signing
    tlow, thigh = _TIMESTAMP.unpack(msgbuf[-12:-6])
    timestamp = tlow + (thigh << 32)
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    stream = (msgbuf[-13], srcSystem, srcComponent)
    last = signing.stream_timestamps.get(stream)
    if last is not None and timestamp <= last:
        return False  # a replay, or older than what this stream already sent
    if last is None and timestamp + NEW_STREAM_SLACK < signing.timestamp:
        return False
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def _allow_unsigned(mav: Any, msg_id: int) -> bool:
    return msg_id == RADIO_STATUS_ID


def share(mav: Any, signed: Any) -> None:
    """Make mav check signatures with signed's state: the parsers of one link (one per source
    or per datagram) keep one record of the streams' timestamps, so a replay is seen as one."""
    mav.signing = signed.signing
    mav.check_signature = types.MethodType(check_signature, mav)


def setup(mav: Any, key: bytes, link_id: int = 0) -> None:
    """Sign mav's output with key; refuse unsigned or wrongly signed input but RADIO_STATUS."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = int((time.time() - EPOCH_2015_S) * 100_000)
    mav.signing.allow_unsigned_callback = _allow_unsigned
    mav.check_signature = types.MethodType(check_signature, mav)
