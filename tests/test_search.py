"""SEARCH's reachable set and sweep (companion.control.search): pure functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control import search
from companion.values import TargetState

CAR = TargetState(north=0.0, east=0.0, heading=0.0, speed=10.0, yaw_rate=0.0)
HFOV = math.radians(80.0)
MAX_YAW_RATE = math.radians(60.0)


def test_the_set_is_centred_on_the_car_rolled_forward_and_grows_with_time() -> None:
    cov = np.diag([1.0, 1.0, 0.01, 0.25, 0.01])
    goals = [search.search_goal(CAR, cov, tau) for tau in (0.0, 1.0, 3.0, 6.0)]
    assert goals[0].radius_m == pytest.approx(1.0)  # sigma_0 when last seen
    assert [g.centre.north for g in goals] == pytest.approx([0.0, 10.0, 30.0, 60.0])  # driven on
    assert [g.centre.speed for g in goals] == pytest.approx([10.0] * 4)
    radii = [g.radius_m for g in goals]
    assert radii == sorted(radii)
    # the way back (it may have stopped at once), and a 30 deg/s turn held for 6 s: v tau sideways
    assert goals[-1].radius_m == pytest.approx(1.0 + 0.5 * 6.0 + 60.0 + 10.0 * 6.0)


def test_a_stopped_car_stays_where_it_was_seen() -> None:
    goal = search.search_goal(TargetState(5.0, -3.0, 1.0, 0.0, 0.0), None, 8.0)
    assert (goal.centre.north, goal.centre.east, goal.radius_m) == (5.0, -3.0, 0.0)


def test_a_set_inside_the_frame_is_not_swept_a_wider_one_is_both_ways_within_the_yaw_limit() -> None:
    narrow = search.search_goal(CAR, None, 1.0)  # 2.6 m across at 20 m: inside the frame
    bearings = [search.sweep_bearing(narrow, -10.0, 0.0, HFOV, MAX_YAW_RATE, t) for t in np.arange(0, 9, 0.1)]
    assert bearings == pytest.approx([0.0] * len(bearings))
    wide = search.search_goal(CAR, None, 6.0)  # 120 m radius around 60 m north, seen from 20 m south of it
    t = np.arange(0.0, 30.0, 0.02)
    sweep = np.unwrap([search.sweep_bearing(wide, 40.0, 0.0, HFOV, MAX_YAW_RATE, ts) for ts in t])
    half_set = math.atan2(wide.radius_m, 20.0) if wide.radius_m < 20.0 else math.pi
    amplitude = min(half_set - 0.5 * HFOV, search.SWEEP_MAX_RAD)
    assert sweep.max() == pytest.approx(amplitude, abs=0.01)
    assert sweep.min() == pytest.approx(-amplitude, abs=0.01)
    rate = np.abs(np.diff(sweep)) / 0.02
    assert rate.max() <= search.SWEEP_YAW_RATE_SHARE * MAX_YAW_RATE * 1.01
