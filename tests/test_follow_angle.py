"""The follow angle (companion.control.follow_angle): the velocity along the circle round the
car that holds the vehicle at an angle from the car's course, and the yaw rate that goes with it."""

from __future__ import annotations

import math

import pytest

from companion.control.follow_angle import ALONG_SPEED_MAX_M_S, FollowAngleParams, change
from companion.values import TargetState

NORTH_AT_5 = TargetState(0.0, 0.0, 0.0, 5.0, 0.0)  # at the origin, driving north at 5 m/s
RIGHT = FollowAngleParams(math.pi / 2, 0.5)


def test_off_with_the_gain_zero_or_a_car_without_a_course() -> None:
    off = FollowAngleParams(math.pi / 2, 0.0)
    assert change(0.0, 10.0, 0.0, 0.0, NORTH_AT_5, off, 0.5, 15.0) == (0.0, 0.0, 0.0)
    stopped = TargetState(0.0, 0.0, 0.0, 0.2, 0.0)
    assert change(0.0, 10.0, 0.0, 0.0, stopped, RIGHT, 0.5, 15.0) == (0.0, 0.0, 0.0)
    assert change(0.0, 0.0, 0.0, 0.0, NORTH_AT_5, RIGHT, 0.5, 15.0) == (0.0, 0.0, 0.0)  # on top of it
    assert change(0.0, 16.0, 0.0, 0.0, NORTH_AT_5, RIGHT, 0.5, 15.0) == (0.0, 0.0, 0.0)  # beyond the band


def test_at_the_angle_the_vehicle_moves_with_the_car_and_the_line_of_sight_stops_turning() -> None:
    # 10 m to the car's right: the angle held, a vehicle the law keeps still must go north at the
    # car's 5 m/s, and the line of sight the law expected to turn (5 m/s across 10 m) does not.
    dn, de, dyaw = change(0.0, 10.0, 0.0, 0.0, NORTH_AT_5, RIGHT, 0.5, 15.0)
    assert (dn, de) == pytest.approx((5.0, 0.0))
    assert dyaw == pytest.approx(-0.5)
    # a law already moving along the circle keeps what it had: only the difference is added
    dn, de, _ = change(0.0, 10.0, 3.0, 1.0, NORTH_AT_5, RIGHT, 0.5, 15.0)
    assert (dn, de) == pytest.approx((2.0, 0.0))


def test_off_the_angle_it_moves_round_the_car_toward_it_at_most_the_cap() -> None:
    # behind the car (180 deg), the angle 90 deg: east, round it toward its right side, at the
    # cap (0.5 x 10 m x 90 deg would be 7.9 m/s); the car's motion is along the line of sight
    dn, de, _ = change(-10.0, 0.0, 0.0, 0.0, NORTH_AT_5, RIGHT, 0.5, 15.0)
    assert dn == pytest.approx(0.0, abs=1e-12)
    assert de == pytest.approx(ALONG_SPEED_MAX_M_S)
    # ahead and to its left (-30 deg): the short way round is ahead of the car (beta grows)
    north, east = 10.0 * math.cos(math.radians(-30.0)), 10.0 * math.sin(math.radians(-30.0))
    dn, de, dyaw = change(north, east, 0.0, 0.0, NORTH_AT_5, RIGHT, 0.5, 15.0)
    car_along = 5.0 * math.sin(math.radians(30.0))  # the car's motion along the tangent
    tn, te = -east / 10.0, north / 10.0
    assert dn * tn + de * te == pytest.approx(car_along + ALONG_SPEED_MAX_M_S)
    assert dyaw == pytest.approx((car_along + ALONG_SPEED_MAX_M_S) / 10.0)
