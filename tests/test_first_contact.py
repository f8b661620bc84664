"""What a new user sees when nothing useful arrives (issue 21), `companion run` as its own
process over real UDP: MAVLink 1 input is said once, at the first packet; and after a few
seconds without the autopilot's HEARTBEAT the app says what it heard and what to check."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import socket
import sys
from pathlib import Path

import pytest
from mavlink_peer import free_udp_port
from processes import Proc
from pymavlink.dialects.v10 import ardupilotmega as mavlink1

from companion.app import SILENCE_HINT_S

BIN = Path(sys.executable).parent


async def test_mavlink1_is_said_once_and_silence_gets_a_hint_naming_it() -> None:
    port = free_udp_port()
    app = await Proc.start(
        str(BIN / "companion"), "run", "--connect", f"udpin://127.0.0.1:{port}", "--no-record"
    )
    mav = mavlink1.MAVLink(None, srcSystem=1, srcComponent=1)  # a pymavlink script without MAVLINK20=1
    hb = mav.heartbeat_encode(mavlink1.MAV_TYPE_QUADROTOR, 12, 0, 0, 4).pack(mav)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    async def send() -> None:
        while True:
            with contextlib.suppress(OSError):  # refused until the app listens
                sock.sendto(hb, ("127.0.0.1", port))
            await asyncio.sleep(0.1)  # the sender's 10 Hz, not a wait for anything

    sending = asyncio.get_running_loop().create_task(send())
    try:
        await app.wait_line("MAVLink 1 HEARTBEAT from 127.0.0.1:")
        await app.wait_line("no HEARTBEAT from the autopilot", timeout_s=SILENCE_HINT_S + 30.0)
        app.proc.send_signal(signal.SIGINT)
        rc, _, err = await app.finish(20.0)
    finally:
        sending.cancel()
        sock.close()
        await app.kill()
    assert rc == 0, err
    assert err.count("MAVLink 1") >= 2 and err.count("dropped: the app reads MAVLink 2 only") == 1, err
    hint = next(line for line in err.splitlines() if "no HEARTBEAT from the autopilot" in line)
    assert f"(sysid 1, compid 1) on udpin://127.0.0.1:{port} after 5 s" in hint, hint
    assert "of them MAVLink 1 (dropped)" in hint and "the port (PX4 SITL sends to 14540" in hint, hint


async def test_verbose_says_each_kind_of_message_as_it_first_arrives(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # issue 21: `-v` added nothing while nothing was tracked.
    from flights import paper_config, short_turn

    from companion.evaluation.flight import Flight, fly

    with caplog.at_level(logging.DEBUG, logger="companion"):
        result = await fly(Flight(short_turn(2.0), paper_config(), "px4", lockstep=True))
    port = result.plant.bound_port
    firsts = [r.getMessage() for r in caplog.records if r.getMessage().startswith("vehicle link: first ")]
    assert f"vehicle link: first HEARTBEAT from 127.0.0.1:{port} (sysid 1, compid 1)" in firsts, firsts
    assert f"vehicle link: first LOCAL_POSITION_NED from 127.0.0.1:{port} (sysid 1, compid 1)" in firsts
    assert len(firsts) == len(set(firsts)) < 60, firsts
