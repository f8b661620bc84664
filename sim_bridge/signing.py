"""MAVLink 2 signing for the plant: sign what it sends, accept only well-signed input.

pymavlink packs and checks signatures (MAVLink.signing: secret_key, link_id, timestamp,
sign_outgoing, allow_unsigned_callback); this module sets that up on one MAVLink object and
replaces one method. pymavlink 2.4.50's ``check_signature`` stores the stream's timestamp
before it compares the signature, so one forged packet (right CRC, wrong signature) with a
newer timestamp makes the next genuine packet of that stream look like a replay and be
rejected. ``check_signature`` here is the same check with the two steps in the safe order;
pymavlink has no option for it, hence the hand-written replacement.

Timestamps are the MAVLink 2 signing unit: 10 us since 2015-01-01 00:00 UTC.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
import types
from pathlib import Path
from typing import Any

EPOCH_2015_S = 1420070400  # 2015-01-01T00:00:00Z, the signing epoch
KEY_LEN = 32
RADIO_STATUS_ID = 109  # SiK radios inject it unsigned; the MAVLink signing guide allows it
NEW_STREAM_SLACK = 6_000_000  # a new stream may be up to 60 s behind our clock (pymavlink's rule)
_TIMESTAMP = struct.Struct("<IH")


def timestamp_now() -> int:
    """The current signing timestamp (10 us units since 2015-01-01 UTC)."""
    return int((time.time() - EPOCH_2015_S) * 100_000)


def load_key(text: str) -> bytes:
    """A 32-byte key from 64 hex digits, or from a file holding them (or 32 raw bytes).

    Raises ValueError with one line naming what was wrong."""
    t = text.strip()
    if len(t) == 2 * KEY_LEN and all(c in "0123456789abcdefABCDEF" for c in t):
        return bytes.fromhex(t)
    p = Path(t)
    if not p.is_file():
        raise ValueError("signing key: neither 64 hex digits nor a readable key file")  # no echo
    raw = p.read_bytes()
    if len(raw) == KEY_LEN:
        return raw
    try:
        return load_key(raw.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        raise ValueError(f"signing key file {p}: expected 64 hex digits or 32 bytes") from None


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


def setup(mav: Any, key: bytes, link_id: int = 0, sign_outgoing: bool = True) -> None:
    """Sign mav's output with key and make it reject unsigned or wrongly signed input (except
    RADIO_STATUS), immune to the forged-timestamp rejection (see the module docstring)."""
    if len(key) != KEY_LEN:
        raise ValueError(f"signing key: {len(key)} bytes, expected {KEY_LEN}")
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.timestamp = timestamp_now()
    mav.signing.allow_unsigned_callback = _allow_unsigned
    mav.check_signature = types.MethodType(check_signature, mav)
