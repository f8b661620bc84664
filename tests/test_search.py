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


def test_the_set_is_about_where_the_car_was_seen_and_grows_at_its_speed() -> None:
    cov = np.diag([1.0, 1.0, 0.01, 0.25, 0.01])
    goals = [search.search_goal(CAR, cov, tau) for tau in (0.0, 1.0, 3.0, 6.0)]
    assert all((g.centre.north, g.centre.east, g.centre.speed) == (0.0, 0.0, 0.0) for g in goals)
    # sigma_0 when last seen, then the speed and its 1-sigma (0.5 m/s) for tau
    assert [g.radius_m for g in goals] == pytest.approx([1.0 + 10.5 * tau for tau in (0.0, 1.0, 3.0, 6.0)])


def test_a_stopped_car_stays_where_it_was_seen() -> None:
    goal = search.search_goal(TargetState(5.0, -3.0, 1.0, 0.0, 0.0), None, 8.0)
    assert (goal.centre.north, goal.centre.east, goal.radius_m) == (5.0, -3.0, 0.0)


def sweep(goal: search.SearchGoal, north_m: float, seconds: float) -> np.ndarray:
    t = np.arange(0.0, seconds, 0.02)
    return np.unwrap([search.sweep_bearing(goal, north_m, 0.0, HFOV, MAX_YAW_RATE, ts) for ts in t])


def test_a_set_inside_the_frame_is_not_swept() -> None:
    narrow = search.search_goal(CAR, None, 0.2)  # 2 m about a point 20 m north: inside the frame
    assert sweep(narrow, -20.0, 9.0) == pytest.approx(0.0)


def test_a_set_seen_from_outside_is_swept_both_ways_across_it_within_the_yaw_limit() -> None:
    wide = search.search_goal(CAR, None, 5.0)  # 50 m about a point 60 m north
    bearings = sweep(wide, -60.0, 30.0)
    amplitude = math.asin(50.0 / 60.0) - 0.5 * HFOV  # the disc's half-angle, less half the frame
    assert bearings.max() == pytest.approx(amplitude, abs=0.01)
    assert bearings.min() == pytest.approx(-amplitude, abs=0.01)
    assert np.abs(np.diff(bearings)).max() / 0.02 <= search.SWEEP_YAW_RATE_SHARE * MAX_YAW_RATE * 1.01


def test_inside_the_set_the_camera_turns_round_and_round_at_the_sweep_rate() -> None:
    around = search.search_goal(CAR, None, 3.0)  # 30 m about a point 10 m north: inside it
    bearings = sweep(around, -10.0, 20.0)
    rate = np.diff(bearings) / 0.02
    assert rate == pytest.approx(search.SWEEP_YAW_RATE_SHARE * MAX_YAW_RATE)
    assert bearings[-1] - bearings[0] > 2.0 * math.pi  # every bearing, more than once
