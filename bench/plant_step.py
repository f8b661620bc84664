"""The plant's own CPU per 20 ms step, no sockets and no app: the demo's scenario on PX4 in
OFFBOARD, each step's output packed (into a sink, not a socket), one setpoint datagram read and
handled, the physics, camera, truth and trace stepped (issue 22 item 3); and the lockstep
handshake's own cost on the event loop (the state sent, its answer, the wait woken).

What `bench/profile_step.py`'s split calls the plant, less the sockets and the event loop: the
part a change to the plant's Python shows in, on a loaded machine too (CPU time).

Run: `.venv/bin/python bench/plant_step.py [--steps 3000]`.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.commands.demo import DEFAULT_SCENARIO
from sim_bridge import Plant, PlantConfig, load_scenario
from sim_bridge.autopilot.timing import PX4_SIH
from sim_bridge.clock import PlantClock
from sim_bridge.report import TraceWriter
from sim_bridge.scenario import find_scenario

PEER = ("udp", 0, ("127.0.0.1", 14540))  # the key a UDP datagram arrives under


class _Sink:
    """Stands in for the plant's UDP link: counts the frames it would send."""

    def __init__(self) -> None:
        self.frames = 0

    def send(self, buf: bytes) -> None:
        self.frames += 1


def _setpoint_frame() -> bytes:
    """A body-frame velocity and yaw-rate setpoint, as the app sends one per state."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    ignore_all_but_velocity_and_yaw_rate = 0b0000_0101_1100_0111
    msg = mav.set_position_target_local_ned_encode(
        0, 1, 1, mavlink.MAV_FRAME_BODY_NED, ignore_all_but_velocity_and_yaw_rate,
        0, 0, 0, 2.0, 0.5, 0, 0, 0, 0, 0, 0.2,
    )  # fmt: skip
    return bytes(msg.pack(mav))


async def _handshake_us(steps: int) -> float:
    """CPU per step of PlantClock's lockstep wait with an answer that comes one loop pass later."""
    clock = PlantClock(PX4_SIH)
    loop = asyncio.get_running_loop()
    t0 = time.process_time()
    for k in range(steps):
        clock.state_sent(k)
        loop.call_soon(clock.setpoint_stamp, k)
        await clock.wait_answer(1.0)
        clock.advance()
    return 1e6 * (time.process_time() - t0) / steps


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000)
    args = p.parse_args(argv)
    plant = Plant(load_scenario(find_scenario(DEFAULT_SCENARIO)), PlantConfig("px4", start_airborne=True))
    sink = _Sink()
    plant._udp.append(sink)  # type: ignore[arg-type]
    frame = _setpoint_frame()
    with tempfile.TemporaryDirectory() as work:
        plant._trace = TraceWriter(Path(work) / "trace.csv")
        plant._on_bytes(PEER, frame)
        plant.autopilot.request_mode("OFFBOARD", plant.clock.t_s)
        t0 = time.process_time()
        for _ in range(args.steps):
            plant._emit(plant.clock.t_s)
            plant._on_bytes(PEER, frame)
            plant._step()
        cpu_s = time.process_time() - t0
        plant._trace.close()
    print(
        f"plant, no sockets: {1e6 * cpu_s / args.steps:.0f} us CPU per step "
        f"({1e3 * cpu_s / plant.clock.t_s:.1f} ms per simulated second), "
        f"{sink.frames / args.steps:.2f} frames a step, mode {plant.autopilot.mode}"
    )
    print(f"lockstep handshake: {asyncio.run(_handshake_us(10 * args.steps)):.1f} us CPU per step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
