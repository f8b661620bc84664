"""The plant's clock: one physics step per state message, paced by the wall or by the client.

Step k is at plant time t_k = timing.state_time_s(k) (sim_bridge.autopilot.timing: the stamps
the flavour's autopilot puts on its state, e.g. PX4's 16/24 ms) and every MAVLink time field
(time_boot_ms, time_usec) is plant time: the plant "boots" at its start. Pacing:

- real time (speedup 1) or ``speedup`` N: step k is due at wall start +
  timing.send_wall_s(k, N) (PX4 SIH's clock runs at 0.981 of the wall; ArduPilot SITL's sends
  jitter on the host); a plant that fell behind (a freeze, a slow machine) runs the missed
  steps back to back;
- ``lockstep``: after sending the state of step k (time_boot_ms T_k) the plant waits until a
  setpoint stamped time_boot_ms >= T_k arrives (the client's answer), or answer_timeout_s of
  wall time, then steps. Until the first answer ever arrives the wait is repeated (the state
  re-sent each time) for up to start_timeout_s, so a client that starts late sees the same run.
"""

from __future__ import annotations

import asyncio
import time

from sim_bridge.autopilot.timing import StreamTiming

RECENT_STATES = 100  # states whose answer can still be timed (2 s at 50 Hz)


async def give_passes(passes: int) -> None:
    """Let the event loop run ``passes`` times (at least once) without waiting."""
    for _ in range(max(1, passes)):
        await asyncio.sleep(0)


class PlantClock:
    """Plant time and the wall-clock pacing of steps."""

    def __init__(
        self,
        timing: StreamTiming,
        speedup: float = 1.0,
        answer_timeout_s: float = 0.05,
        start_timeout_s: float = 30.0,
    ) -> None:
        if not timing.send_period_s > 0.0 or not speedup > 0.0:
            raise ValueError("the send period and speedup must be positive")
        self.timing = timing
        self.speedup = speedup
        self.answer_timeout_s = answer_timeout_s
        self.start_timeout_s = start_timeout_s
        self.step_index = 0
        self._t_s = timing.state_time_s(0)  # read some 16 times a step: worked out once per step
        self.wall_start_s = time.monotonic()
        self._answered = False  # the awaited state's answer has come
        self._waiter: asyncio.Future[bool] | None = None  # wait_answer's, while it waits
        self._awaited_ms = 0
        self.answered_once = False
        self.timeouts = 0
        self.latencies_s: list[float] = []  # wall time from a state to its answer, any pacing
        self._sent_wall_s: dict[int, float] = {}  # recent states' send times by time_boot_ms

    @property
    def t_s(self) -> float:
        return self._t_s

    @property
    def dt_s(self) -> float:
        """The physics step from now to the next state, s."""
        return self.timing.step_s(self.step_index)

    @property
    def time_boot_ms(self) -> int:
        return round(self.t_s * 1000.0)

    @property
    def attitude_time_boot_ms(self) -> int:
        return round(self.timing.attitude_time_s(self.step_index) * 1000.0)

    def start(self) -> None:
        self.wall_start_s = time.monotonic()

    def advance(self) -> None:
        self.step_index += 1
        self._t_s = self.timing.state_time_s(self.step_index)

    def wall_elapsed_s(self) -> float:
        return time.monotonic() - self.wall_start_s

    # --- speed-up pacing -----------------------------------------------------------------
    async def pace(self, passes: int = 1) -> None:
        """Wait for the wall time of the next step; behind schedule, give the loop ``passes`` turns.

        asyncio reads one datagram per socket per loop pass, so a plant catching up must leave a
        pass per datagram it sent, or an in-process client (tests, `companion demo`) overflows.
        """
        due = self.wall_start_s + self.timing.send_wall_s(self.step_index + 1, self.speedup)
        wait_s = due - time.monotonic()
        if wait_s > 0.0:
            await asyncio.sleep(wait_s)
        else:
            await give_passes(passes)

    # --- lockstep ------------------------------------------------------------------------
    def state_sent(self, time_boot_ms: int) -> None:
        """The state stamped time_boot_ms went out; its answer is awaited from now."""
        self._awaited_ms = time_boot_ms
        self._answered = False
        if len(self._sent_wall_s) > RECENT_STATES:
            del self._sent_wall_s[next(iter(self._sent_wall_s))]
        self._sent_wall_s.setdefault(time_boot_ms, time.monotonic())

    def setpoint_stamp(self, time_boot_ms: int) -> None:
        """A setpoint arrived stamped time_boot_ms: the answer if it is not older than the state."""
        sent = self._sent_wall_s.pop(time_boot_ms, None)
        if sent is not None:
            self.latencies_s.append(time.monotonic() - sent)
        if time_boot_ms >= self._awaited_ms and not self._answered:
            self.answered_once = self._answered = True
            if self._waiter is not None and not self._waiter.done():
                self._waiter.set_result(True)

    async def wait_answer(self, timeout_s: float) -> bool:
        """True if the answer came within timeout_s of wall time.

        One future, resolved by the answer or by a timer: an asyncio.Event and asyncio.timeout
        cost twice as much, once a step. Not asyncio.wait_for either: on Python 3.11 it returns
        the answer and drops a cancellation that comes as the answer does, and the cancelled
        plant stepped on; a task cancelled while it awaits a plain future always raises."""
        if self._answered:
            return True
        loop = asyncio.get_running_loop()
        waiter = self._waiter = loop.create_future()
        timer = loop.call_later(timeout_s, _expire, waiter)
        try:
            return await waiter
        finally:
            timer.cancel()
            self._waiter = None


def _expire(waiter: asyncio.Future[bool]) -> None:
    """wait_answer's timer: no answer in time."""
    if not waiter.done():
        waiter.set_result(False)
