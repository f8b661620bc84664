"""Flavour handling against what real PX4 and ArduPilot SITLs sent (tests/data/*.tlog)."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import math
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from companion import events as ev
from companion.actions import Setpoint
from companion.config import Config
from companion.estimation.estimator import EstimatorParams, TargetEstimator
from companion.mavlink.decode import Decoder
from companion.mavlink.flavours import ArduPilot, Px4
from companion.tracker import Tracker
from companion.tracking.modes import Mode

DATA = Path(__file__).parent / "data"
PX4_TLOG = DATA / "px4-sitl-v1.14-offboard.tlog"
AP_TLOG = DATA / "arducopter-sitl-4.7dev-guided.tlog"


def replay(path: Path) -> list[tuple[float, Any]]:
    """(seconds since the first message, message) from the autopilot (sysid 1, compid 1)."""
    conn = mavutil.mavlink_connection(str(path))
    out = []
    t0 = None
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() == "BAD_DATA" or (msg.get_srcSystem(), msg.get_srcComponent()) != (1, 1):
            continue
        t0 = msg._timestamp if t0 is None else t0
        out.append((msg._timestamp - t0, msg))
    return out


def decoded(path: Path) -> tuple[list[tuple[float, ev.Event]], Decoder]:
    d = Decoder()
    out = [(t, e) for t, m in replay(path) if (e := d.decode(m)) is not None]
    return out, d


def mode_sequence(events: list[tuple[float, ev.Event]]) -> list[tuple[str, bool]]:
    seq: list[tuple[str, bool]] = []
    for _, e in events:
        if isinstance(e, ev.Heartbeat):
            item = (e.mode.name, e.mode.armed)
            if not seq or seq[-1] != item:
                seq.append(item)
    return seq


def first_ready_s(events: list[tuple[float, ev.Event]], flavour: Px4 | ArduPilot) -> float | None:
    r = ev.ArmReadiness()
    for t, e in events:
        if isinstance(e, ev.ArmReadiness):
            r = r.merged(e)
            if flavour.arm_blocker(r) is None:
                return t
    return None


def test_px4_is_detected_and_its_modes_decode_as_the_flight_went() -> None:
    events, _ = decoded(PX4_TLOG)
    hb = next(e for _, e in events if isinstance(e, ev.Heartbeat))
    assert hb.mode.flavour == "px4"
    assert mode_sequence(events) == [
        ("AUTO.LOITER", False),
        ("AUTO.TAKEOFF", True),
        ("AUTO.LOITER", True),
        ("OFFBOARD", True),
        ("AUTO.LAND", True),
        ("OFFBOARD", False),
    ]


def test_ardupilot_is_detected_and_its_modes_decode_as_the_flight_went() -> None:
    events, _ = decoded(AP_TLOG)
    hb = next(e for _, e in events if isinstance(e, ev.Heartbeat))
    assert hb.mode.flavour == "ardupilot"
    assert mode_sequence(events) == [
        ("STABILIZE", False),
        ("GUIDED", False),
        ("GUIDED", True),
        ("LAND", True),
        ("LAND", False),
    ]


def test_px4_becomes_armable_when_its_prearm_health_bit_sets() -> None:
    events, _ = decoded(PX4_TLOG)
    t = first_ready_s(events, Px4())
    assert t is not None and 5.0 < t < 10.0  # SIH: about 7 s after the recording started
    arm_t = next(t for t, e in events if isinstance(e, ev.Heartbeat) and e.mode.armed)
    assert t < arm_t


def test_ardupilot_becomes_armable_only_with_ekf_absolute_position_and_3d_fix() -> None:
    events, _ = decoded(AP_TLOG)
    t = first_ready_s(events, ArduPilot())
    assert t is not None and t > 15.0  # the EKF needs 16-42 s after boot
    arm_t = next(t for t, e in events if isinstance(e, ev.Heartbeat) and e.mode.armed)
    assert t < arm_t


def test_real_recordings_decode_without_a_single_dropped_message() -> None:
    for path in (PX4_TLOG, AP_TLOG):
        events, d = decoded(path)
        assert sum(v for k, v in d.counters.items() if k.startswith("invalid")) == 0
        pos = [e for _, e in events if isinstance(e, ev.LocalPosition)]
        assert len(pos) > 500
        assert all(math.isfinite(p.north_m) for p in pos)


def test_command_acks_and_statustext_come_through() -> None:
    px4, _ = decoded(PX4_TLOG)
    acks = [(e.command, e.result) for _, e in px4 if isinstance(e, ev.CommandAck)]
    assert (176, 0) in acks and (400, 0) in acks and (22, 0) in acks
    texts = [e.text for _, e in px4 if isinstance(e, ev.StatusText)]
    assert "Armed by external command" in texts


@pytest.mark.parametrize("path", [PX4_TLOG, AP_TLOG])
def test_tracker_engages_when_offboard_appears_and_yields_to_the_pilot_when_it_ends(path: Path) -> None:
    """The tracker streams (no target: zero velocity), engages on the recording's own switch to
    OFFBOARD/GUIDED, and goes to PILOT on the switch to LAND, which it did not ask for."""
    events, _ = decoded(path)
    tracker = Tracker(Config(), TargetEstimator(EstimatorParams()))
    engaged_at = pilot_at = None
    setpoints_after_pilot = 0
    for t, e in events:
        if isinstance(e, ev.Heartbeat):
            actions = tracker.on_heartbeat(e, t)
        elif isinstance(e, ev.Attitude):
            actions = tracker.on_attitude(e)
        elif isinstance(e, ev.LocalPosition):
            actions = tracker.on_local_position(e, t)
        else:
            continue
        if tracker.engaged and engaged_at is None:
            engaged_at = t
        if tracker.mode == Mode.PILOT and pilot_at is None:
            pilot_at = t
        if pilot_at is not None:
            setpoints_after_pilot += sum(isinstance(a, Setpoint) for a in actions)
    assert engaged_at is not None and pilot_at is not None and engaged_at < pilot_at
    assert setpoints_after_pilot == 0
    assert ("WAIT_TARGET", "HOLD") not in tracker.transitions
    assert tracker.transitions[-1] == ("WAIT_TARGET", "PILOT")
