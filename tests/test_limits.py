"""The limits layer (companion.control.limits): envelope, rate limits, minimum distance, stopped target."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.control.law import LawParams
from companion.control.limits import (
    APPROACH_ENTER_S,
    ApproachGate,
    Command,
    LimitParams,
    apply,
    stationary_target,
)
from companion.values import TargetState

P = LimitParams()
FAR = 20.0


def test_speed_is_scaled_as_a_vector_so_the_direction_is_kept():
    out = apply(Command(30.0, 40.0, 0.0), None, 0.02, 0.0, 0.0, FAR, P)
    assert math.hypot(out.vx, out.vy) == pytest.approx(P.max_speed_m_s)
    assert math.atan2(out.vy, out.vx) == pytest.approx(math.atan2(40.0, 30.0))


def test_yaw_rate_is_clamped_to_its_maximum():
    out = apply(Command(0.0, 0.0, -5.0), None, 0.02, 0.0, 0.0, FAR, P)
    assert out.yaw_rate == pytest.approx(-P.max_yaw_rate_rad_s)


def test_horizontal_acceleration_is_limited_against_the_previous_command():
    dt = 0.02
    out = apply(Command(10.0, 0.0, 0.0), Command(0.0, 0.0, 0.0), dt, 0.0, 0.0, FAR, P)
    assert out.vx == pytest.approx(P.max_accel_m_s2 * dt)


def test_acceleration_limit_compares_in_ned_so_a_yaw_alone_costs_no_acceleration():
    # Same NED velocity (2 m/s north) before and after a 90 deg right yaw: 2 m/s to the left now.
    prev = Command(2.0, 0.0, 0.0)
    out = apply(Command(0.0, -2.0, 0.0), prev, 0.02, math.pi / 2, 0.0, FAR, P)
    assert (out.vx, out.vy) == pytest.approx((0.0, -2.0), abs=1e-12)


def test_yaw_acceleration_is_limited_against_the_previous_command():
    dt = 0.02
    out = apply(Command(0.0, 0.0, 1.0), Command(0.0, 0.0, 0.0), dt, 0.0, 0.0, FAR, P)
    assert out.yaw_rate == pytest.approx(P.max_yaw_accel_rad_s2 * dt)


def test_below_min_distance_the_vehicle_never_moves_toward_the_target():
    # Target dead ahead at 2 m, law asks to go forward and right: only the sideways part is left.
    out = apply(Command(3.0, 1.0, 0.0), None, 0.02, 0.0, 0.0, 2.0, P)
    assert out.vx == pytest.approx(0.0, abs=1e-12)
    assert out.vy == pytest.approx(1.0)


def test_below_min_distance_moving_away_is_allowed():
    out = apply(Command(-3.0, 0.0, 0.0), None, 0.02, 0.0, 0.0, 2.0, P)
    assert out.vx == pytest.approx(-3.0)


def test_a_stopped_target_gets_no_speed_and_no_turn_so_its_course_is_unused():
    slow = TargetState(10.0, 0.0, 1.234, 0.2, 0.5)
    held = stationary_target(slow, P)
    assert (held.speed, held.yaw_rate) == (0.0, 0.0)
    moving = TargetState(10.0, 0.0, 1.234, 3.0, 0.5)
    assert stationary_target(moving, P) is moving


def test_non_finite_command_falls_back_to_previous_then_zero():
    prev = Command(1.0, 0.5, 0.1)
    assert apply(Command(math.nan, 0.0, 0.0), prev, 0.02, 0.0, 0.0, FAR, P) == prev
    assert apply(Command(math.inf, 0.0, 0.0), None, 0.02, 0.0, 0.0, FAR, P) == Command(0, 0, 0)


def test_limit_params_refuse_non_positive_values():
    with pytest.raises(ValueError, match="max_speed_m_s"):
        LimitParams(max_speed_m_s=-1.0)


any_float = st.floats(allow_nan=True, allow_infinity=True)


@given(
    any_float,
    any_float,
    any_float,
    any_float,
    any_float,
    any_float,
    any_float,
    any_float,
    st.floats(1e-4, 1.0),
)
def test_output_is_always_finite_and_inside_every_limit(
    vx, vy, r, pvx, pvy, yaw_change, bearing, distance, dt
):
    prev = apply(Command(pvx, pvy, 0.0), None, dt, 0.0, 0.0, FAR, P)
    out = apply(Command(vx, vy, r), prev, dt, yaw_change, bearing, distance, P)
    assert all(math.isfinite(v) for v in (out.vx, out.vy, out.yaw_rate))
    assert math.hypot(out.vx, out.vy) <= P.max_speed_m_s * (1 + 1e-9)
    assert abs(out.yaw_rate) <= P.max_yaw_rate_rad_s * (1 + 1e-9)


def test_the_approach_gate_brakes_a_track_that_starts_far_until_it_is_in_the_band() -> None:
    lp, law_p = LimitParams(), LawParams()  # band [10, 15] m; enter beyond 15 m + 1 s at full speed
    gate = ApproachGate(law_p, lp)
    car = TargetState(0.0, 0.0, 0.0, 5.0, 0.0)  # heading north, 5 m/s
    far_m = law_p.R + law_p.R_max + APPROACH_ENTER_S * lp.max_speed_m_s + 1.0
    env = gate.envelope(-far_m, 0.0, car)  # the vehicle south of the car: the car drives away
    assert env is not None and env.stop_m == law_p.R and env.target_away_m_s == pytest.approx(5.0)
    assert gate.envelope(-20.0, 0.0, car) is not None  # still closing from far
    assert gate.envelope(-14.0, 0.0, car) is None  # in the band: dropped
    assert gate.envelope(-far_m, 0.0, car) is None  # a car that slips away while tracked is chased
    gate.restart()  # reacquired far
    assert gate.envelope(-far_m, 0.0, car) is not None
    near = ApproachGate(law_p, lp)
    assert near.envelope(-20.0, 0.0, car) is None  # a track that starts near the band: the law brakes
