"""A .tlog writer: each MAVLink packet prefixed by its 8-byte big-endian microseconds since
the Unix epoch (pymavlink's format; MAVExplorer and QGroundControl open it)."""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO


class TlogWriter:
    """Append packets in and out of a link to one file."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO = path.open("wb")

    def write(self, packet: bytes) -> None:
        self._f.write(struct.pack(">Q", int(time.time() * 1e6)) + packet)

    def close(self) -> None:
        self._f.close()
