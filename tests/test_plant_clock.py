"""The plant's lockstep wait (sim_bridge.clock): a plant stopped while it waits for the app's
answer stops, whenever the stop comes (issue 21: Ctrl-C during `companion demo` left the
lockstep plant flying out the scenario, each step waiting out its answer timeout)."""

from __future__ import annotations

import asyncio

import pytest

from sim_bridge.autopilot.timing import PX4_SIH
from sim_bridge.clock import PlantClock


@pytest.mark.parametrize("passes", [0, 1, 2, 3])
async def test_a_lockstep_wait_cancelled_as_its_answer_arrives_is_cancelled(passes: int) -> None:
    clock = PlantClock(PX4_SIH, answer_timeout_s=5.0)
    clock.state_sent(20)
    waiting = asyncio.get_running_loop().create_task(clock.wait_answer(5.0))
    await asyncio.sleep(0)  # one loop pass: the task is now waiting
    clock.setpoint_stamp(20)  # the answer comes ...
    for _ in range(passes):
        await asyncio.sleep(0)  # ... and the loop wakes the waiting task this far
    if not waiting.cancel():  # the stop: too late, the wait had already returned
        assert waiting.result() is True
        return
    # asyncio.wait_for (Python 3.11) returned the answer and dropped the cancellation when both
    # were pending at once; the plant then stepped on.
    with pytest.raises(asyncio.CancelledError):
        await waiting


async def test_a_lockstep_wait_times_out_or_returns_its_answer() -> None:
    clock = PlantClock(PX4_SIH)
    clock.state_sent(20)
    assert not await clock.wait_answer(0.001)
    clock.setpoint_stamp(20)
    assert await clock.wait_answer(0.001)
