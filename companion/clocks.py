"""The shell's clock: what "now" is for the tracker's timeouts, the stream's watchdog and the
commands' waits (``[tracker] clock``).

- ``WallClock`` ("wall", a real flight): time.monotonic(); waits are asyncio's. The autopilot
  runs on the same time, so a silent link or a late ACK is measured as it happens.
- ``VehicleClock`` ("vehicle", a lockstep simulation): the vehicle's own time, the time_boot_ms
  of its last state (never going back). A lockstep plant stands still while it waits for the
  app, so on a loaded host the flight takes longer but stays the same flight: every time the
  app acts on comes from the plant. A wait ends once the vehicle's time has moved past it, so
  while the vehicle is silent no wait ends: a link's silence shows when its next state arrives
  (companion.tracking.modes.ModeMachine.on_state), and a plant that never comes back leaves
  the app waiting until it is stopped. For simulations only.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import time
from collections.abc import Awaitable
from typing import Protocol, TypeVar

T = TypeVar("T")


class Clock(Protocol):
    def now_s(self) -> float:
        """The current time (s) on this clock's timeline."""
        ...

    def saw_vehicle_time(self, t_s: float) -> None:
        """A vehicle state stamped t_s (time_boot_ms, s) arrived."""
        ...

    async def sleep(self, duration_s: float) -> None:
        """Until duration_s of this clock's time has passed."""
        ...

    async def wait_for(self, aw: Awaitable[T], timeout_s: float) -> T:
        """aw's result, or TimeoutError once timeout_s of this clock's time has passed."""
        ...


class WallClock:
    """The host's monotonic clock (see the module docstring)."""

    def now_s(self) -> float:
        return time.monotonic()

    def saw_vehicle_time(self, t_s: float) -> None:
        """The wall clock does not follow the vehicle."""

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(duration_s)

    async def wait_for(self, aw: Awaitable[T], timeout_s: float) -> T:
        return await asyncio.wait_for(aw, timeout_s)


class VehicleClock:
    """The vehicle's time_boot_ms as the clock (see the module docstring); 0 before any state."""

    def __init__(self) -> None:
        self.t_s = 0.0
        self._order = itertools.count()  # equal deadlines wake in the order they were set
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []

    def now_s(self) -> float:
        return self.t_s

    def saw_vehicle_time(self, t_s: float) -> None:
        self.t_s = max(self.t_s, t_s)
        while self._sleepers and self._sleepers[0][0] <= self.t_s:
            _, _, fut = heapq.heappop(self._sleepers)
            if not fut.done():
                fut.set_result(None)

    async def sleep(self, duration_s: float) -> None:
        await self._until(self.t_s + duration_s)

    async def _until(self, deadline_s: float) -> None:
        if deadline_s <= self.t_s:
            await asyncio.sleep(0)  # as asyncio.sleep(0): let the others run, then go on
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (deadline_s, next(self._order), fut))
        await fut

    async def wait_for(self, aw: Awaitable[T], timeout_s: float) -> T:
        task = asyncio.ensure_future(aw)
        # the deadline from now, not from when the timer's task first runs
        timer = asyncio.ensure_future(self._until(self.t_s + timeout_s))
        try:
            await asyncio.wait({task, timer}, return_when=asyncio.FIRST_COMPLETED)
        except asyncio.CancelledError:
            task.cancel()
            raise
        finally:
            timer.cancel()
        if task.done():
            return task.result()
        task.cancel()
        raise TimeoutError


def make_clock(name: str) -> Clock:
    """The clock ``[tracker] clock`` names (companion.config.CLOCKS)."""
    return VehicleClock() if name == "vehicle" else WallClock()
