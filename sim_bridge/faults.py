"""A fault-injecting UDP relay between the plant and its client (the app).

    plant --out--> [plant side] relay [client side] --> client (udpin)
    client  -->    [client side] relay [plant side] --> plant's listen port

The relay moves whole datagrams and knows MAVLink only to read a packet's message id. On
the way to the client it can duplicate, reorder, drop, multiply chosen messages (a storm)
and hold everything (a stalled link) to release it later as one burst; ``cut`` drops both
ways. ``inject`` sends any bytes to the client from the relay's client-side address, which
is where the autopilot's messages come from: a spoofed packet, or another component's
message routed by the autopilot. Random choices come from a seeded generator.
"""

from __future__ import annotations

import asyncio
import random
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

MAVLINK2_MAGIC = 0xFD
Address = tuple[str, int]


def message_id(datagram: bytes) -> int | None:
    """The id of the first MAVLink 2 packet in a datagram (None if it does not start with one)."""
    if len(datagram) < 10 or datagram[0] != MAVLINK2_MAGIC:
        return None
    return datagram[7] | datagram[8] << 8 | datagram[9] << 16


@dataclass(slots=True)
class Faults:
    """What the relay does now; tests and the soak change it while the flight runs."""

    duplicate_p: float = 0.0  # send a datagram to the client twice
    reorder_p: float = 0.0  # hold a datagram back and send it after the next one
    drop_p: float = 0.0  # lose a datagram to the client
    storm: dict[int, int] = field(default_factory=dict)  # message id -> copies sent of each
    hold: bool = False  # keep everything for the client (stalled link); released as a burst
    cut: bool = False  # lose everything, both ways


class _Side(asyncio.DatagramProtocol):
    def __init__(self, relay: FaultRelay, plant_side: bool) -> None:
        self.relay = relay
        self.plant_side = plant_side
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        if self.plant_side:
            self.relay._to_client(data)
        else:
            self.relay._to_plant(data)

    def error_received(self, exc: Exception) -> None:
        self.relay.counters["send_errors"] += 1  # nobody listening yet: UDP goes on


class FaultRelay:
    """Relay between the plant at ``plant_addr`` and the client at ``client_addr``."""

    def __init__(self, plant_addr: Address, client_addr: Address, seed: int = 0) -> None:
        self.plant_addr = plant_addr
        self.client_addr = client_addr
        self.faults = Faults()
        self.counters: Counter[str] = Counter()
        self.rng = random.Random(seed)
        self.tap: Callable[[bytes], None] | None = None  # sees every datagram from the plant
        self.client_tap: Callable[[bytes], None] | None = None  # and from the client
        self._plant_side = _Side(self, True)
        self._client_side = _Side(self, False)
        self._held: list[bytes] = []
        self._reordered: bytes | None = None

    async def start(self, host: str = "127.0.0.1") -> None:
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self._plant_side, local_addr=(host, 0))
        await loop.create_datagram_endpoint(lambda: self._client_side, local_addr=(host, 0))

    @property
    def plant_side_port(self) -> int:
        """Give the plant this port as its ``out`` destination."""
        assert self._plant_side.transport is not None
        return int(self._plant_side.transport.get_extra_info("sockname")[1])

    @property
    def client_side_port(self) -> int:
        """The port the client sees the vehicle's messages come from."""
        assert self._client_side.transport is not None
        return int(self._client_side.transport.get_extra_info("sockname")[1])

    def release(self) -> None:
        """End a hold: everything held goes to the client back to back."""
        self.faults.hold = False
        held, self._held = self._held, []
        self.counters["burst_datagrams"] += len(held)
        for data in held:
            self._send_client(data)

    def inject(self, data: bytes) -> None:
        """Bytes to the client from the vehicle's address (see the module docstring)."""
        self.counters["injected"] += 1
        self._send_client(data)

    def close(self) -> None:
        for side in (self._plant_side, self._client_side):
            if side.transport is not None:
                side.transport.close()

    # --- the two directions --------------------------------------------------------------
    def _to_plant(self, data: bytes) -> None:
        if self.client_tap is not None:
            self.client_tap(data)
        if self.faults.cut:
            self.counters["cut"] += 1
            return
        assert self._plant_side.transport is not None
        self.counters["to_plant"] += 1
        self._plant_side.transport.sendto(data, self.plant_addr)

    def _to_client(self, data: bytes) -> None:
        if self.tap is not None:
            self.tap(data)
        f = self.faults
        if f.cut:
            self.counters["cut"] += 1
            return
        if f.hold:
            self._held.append(data)
            return
        if f.drop_p and self.rng.random() < f.drop_p:
            self.counters["dropped"] += 1
            return
        if f.reorder_p and self._reordered is None and self.rng.random() < f.reorder_p:
            self._reordered = data  # goes out after the next datagram
            self.counters["reordered"] += 1
            return
        msg_id = message_id(data)  # 0 is HEARTBEAT, so test for None, not falsiness
        copies = f.storm.get(msg_id, 1) if msg_id is not None else 1
        if f.duplicate_p and self.rng.random() < f.duplicate_p:
            copies += 1
            self.counters["duplicated"] += 1
        for _ in range(copies):
            self._send_client(data)
        if self._reordered is not None:
            late, self._reordered = self._reordered, None
            self._send_client(late)

    def _send_client(self, data: bytes) -> None:
        t = self._client_side.transport
        if t is None or t.is_closing():
            return
        self.counters["to_client"] += 1
        t.sendto(data, self.client_addr)
