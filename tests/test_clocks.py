"""The shell's clocks (companion.clocks): the vehicle's clock wakes its sleepers and ends its
waits on vehicle time only, in deadline order, and never goes back."""

from __future__ import annotations

import asyncio

import pytest

from companion.clocks import VehicleClock, WallClock, make_clock
from sim_bridge.clock import give_passes


async def test_a_vehicle_clock_sleeper_wakes_once_vehicle_time_reaches_its_deadline() -> None:
    clock = VehicleClock()
    clock.saw_vehicle_time(1.0)
    sleeper = asyncio.ensure_future(clock.sleep(0.5))
    await give_passes(1)  # the sleep starts: its deadline is 1.5
    clock.saw_vehicle_time(1.4)
    await give_passes(3)
    assert not sleeper.done()  # 0.4 s of vehicle time, however long the host took
    clock.saw_vehicle_time(1.5)
    await give_passes(3)
    assert sleeper.done()


async def test_equal_deadlines_wake_in_the_order_they_were_set() -> None:
    clock = VehicleClock()
    woke: list[str] = []

    async def sleep_then_say(name: str, duration_s: float) -> None:
        await clock.sleep(duration_s)
        woke.append(name)

    tasks = [asyncio.ensure_future(sleep_then_say(n, d)) for n, d in (("b", 0.2), ("a", 0.1), ("c", 0.2))]
    await give_passes(1)
    clock.saw_vehicle_time(0.3)
    await asyncio.gather(*tasks)
    assert woke == ["a", "b", "c"]


async def test_vehicle_time_never_goes_back() -> None:
    clock = VehicleClock()
    assert clock.now_s() == 0.0  # before any state
    clock.saw_vehicle_time(2.0)
    clock.saw_vehicle_time(1.0)
    assert clock.now_s() == 2.0


async def test_a_vehicle_clock_wait_gives_the_result_that_came_in_time() -> None:
    clock = VehicleClock()
    answer: asyncio.Future[str] = asyncio.get_running_loop().create_future()
    waiting = asyncio.ensure_future(clock.wait_for(answer, 1.0))
    clock.saw_vehicle_time(0.9)
    answer.set_result("ACK")
    assert await waiting == "ACK"


async def test_a_vehicle_clock_wait_times_out_on_vehicle_time_and_cancels_what_it_waited_for() -> None:
    clock = VehicleClock()
    never: asyncio.Future[str] = asyncio.get_running_loop().create_future()
    waiting = asyncio.ensure_future(clock.wait_for(never, 1.0))
    await give_passes(3)
    clock.saw_vehicle_time(0.99)
    await give_passes(3)
    assert not waiting.done()
    clock.saw_vehicle_time(1.0)
    with pytest.raises(TimeoutError):
        await waiting
    assert never.cancelled()


async def test_a_zero_sleep_on_the_vehicle_clock_does_not_wait_for_the_vehicle() -> None:
    await VehicleClock().sleep(0.0)


def test_the_configured_name_picks_the_clock() -> None:
    assert isinstance(make_clock("vehicle"), VehicleClock)
    assert isinstance(make_clock("wall"), WallClock)
