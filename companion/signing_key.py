"""The MAVLink 2 signing key as the config gives it: 64 hex digits or a key file. Pure but for
reading that file; below the config, which checks the key at start, and the links, which use it."""

from __future__ import annotations

from pathlib import Path

KEY_LEN = 32


def load_key(text: str) -> bytes:
    """The key from 64 hex digits or a key file; ValueError (never echoing the key) if not."""
    t = text.strip()
    if len(t) == 2 * KEY_LEN and all(c in "0123456789abcdefABCDEF" for c in t):
        return bytes.fromhex(t)
    p = Path(t)
    if not p.is_file():
        raise ValueError("neither 64 hex digits nor a readable key file")
    raw = p.read_bytes()
    if len(raw) == KEY_LEN:
        return raw
    digits = raw.strip()
    if len(digits) == 2 * KEY_LEN and all(chr(c) in "0123456789abcdefABCDEF" for c in digits):
        return bytes.fromhex(digits.decode("ascii"))
    raise ValueError(f"key file {p}: expected 64 hex digits or 32 bytes")
