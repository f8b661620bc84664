"""Issue 18 item 1, on the models: every law closes any distance.

Every suite and demo run started the vehicle near the car, so nothing engaged far from it until a
real ArduCopter flew the predictive law away from a car 25 m off (to 160 m in 12 s). Here each law
is flown from random far starts on both flavours' autopilot models (tests/far_starts.py: the car's
truth given to the law, the app's limits after it, the flavour's loops and airframe after them),
and the issue's rule is checked as far_starts.Rule states it: from a grace time on (the vehicle's
own speed and the car's cancelled) the distance to the band [R, R + R_max] never grows by more
than 0.5 m over 1 s in which the vehicle itself moves away from it; the vehicle is in the band
by a bound from d0 and the closing speed v_top - v_car (the car at most 0.8 of the airframe's
top speed, so that it can be caught); it settles there (3 s without a break, within 20 s).

A dip under the band on arrival and PX4 Follow Target's passing a car that comes on are not
held here (NOT_HELD); bench/bench_far_starts.py measures them over many more starts.
"""

from __future__ import annotations

import math

import pytest
from far_starts import (
    AUTOPILOTS,
    CAR_SPEED_SHARE,
    D0_MAX_M,
    DT_S,
    LAWS,
    Start,
    approach_gate,
    fly,
    law_config,
    make_law,
    top_speed,
)
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from companion.control import law, limits
from companion.values import OwnMotion, TargetState

ANGLES = st.floats(-math.pi, math.pi)

# What the rule does not hold a law to. Every law may dip under the band on arrival ("left": the
# issue asks that none leaves it for good, and "unsettled" is that): ArduCopter's GUIDED loop lags
# the approach envelope's braking, 1-2 m under R (bench/bench_far_starts.py tabulates how deep).
# PX4 Follow Target, flown as PX4 flies it, goes to the point R behind the car: a car coming on is
# met and passed, and the vehicle runs on past it before it turns ("away", 2 of 30 starts on
# ArduCopter's loop in the bench). The app's own laws are held to the rest.
NOT_HELD = {"px4-follow": {"left", "away"}}
NOT_HELD_DEFAULT = {"left"}
# The predictive law's QP costs ~3 ms a step near the band, and far from it, where the paper's law
# flies, each step rebuilds its OSQP solver (another ~2 ms): fewer of its starts fit the budget.
EXAMPLES = {"predictive": 6}
EXAMPLES_DEFAULT = 10


@st.composite
def far_starts(draw: st.DrawFn) -> Start:
    """Either flavour; d0 0.5-300 m, any bearing and heading; the car still or at up to 0.8 of the
    airframe's top speed on any straight course; the vehicle hovering or at up to its top speed."""
    autopilot = draw(st.sampled_from(AUTOPILOTS))
    v_top = top_speed(autopilot)
    car = draw(st.one_of(st.just(0.0), st.floats(0.0, CAR_SPEED_SHARE * v_top)))
    own = draw(st.one_of(st.just(0.0), st.floats(0.0, v_top)))
    d0, bearing, yaw, car_course, course = (
        draw(x) for x in (st.floats(0.5, D0_MAX_M), ANGLES, ANGLES, ANGLES, ANGLES)
    )
    return Start(autopilot, d0, bearing, yaw, car, car_course, own, course)


@pytest.mark.parametrize("name", LAWS)
def test_every_law_closes_from_far_starts_and_stays_in_the_band(name: str) -> None:
    # No shrinking: a failing start is reported as drawn (shrinking would fly dozens more);
    # derandomized: the same starts on every machine (the bench flies many more).
    @settings(
        max_examples=EXAMPLES.get(name, EXAMPLES_DEFAULT),
        deadline=None,
        derandomize=True,
        phases=(Phase.explicit, Phase.generate),
        suppress_health_check=[HealthCheck.too_slow],
    )
    @given(start=far_starts())
    def flown(start: Start) -> None:
        f = fly(start, name)
        assert f.judge.broken() <= NOT_HELD.get(name, NOT_HELD_DEFAULT), str(f)

    flown()


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
@pytest.mark.parametrize("name", LAWS)
@settings(max_examples=25, deadline=None)
@given(
    far=st.floats(0.0, 1.0),
    bearing=ANGLES,
    yaw=ANGLES,
    car=st.one_of(st.just(0.0), st.floats(0.0, CAR_SPEED_SHARE)),
    course=ANGLES,
)
def test_one_step_from_far_commands_toward_the_car(
    name: str, autopilot: str, far: float, bearing: float, yaw: float, car: float, course: float
) -> None:
    """A fresh law, a hovering vehicle and the car far (more than 2 s at full speed beyond the band:
    39-300 m with the defaults; the real flight engaged at 25 m, the plant's at 78-116 m), still
    or at up to 0.8 of the airframe's top speed on any course. The law's first command has a
    positive component along the line of sight; through the app's limits (with the tracker's
    approach envelope, which lets a car coming on close part of the gap itself) it still does,
    or, for a car coming on, it backs off slower than the car comes.
    (A vehicle already moving is the closed-loop test's: ArduCopter FOLLOW shapes its command
    from the present velocity, jerk-limited, and cannot turn it in one step.)"""
    cfg = law_config(autopilot)
    p, lp = cfg.law, cfg.limits
    far_m = p.R + p.R_max + 2.0 * lp.max_speed_m_s
    d = far_m + far * (D0_MAX_M - far_m)
    v_car = car * top_speed(autopilot)
    car_state = TargetState(d * math.cos(bearing), d * math.sin(bearing), course, v_car, 0.0)
    own = OwnMotion(0.0, 0.0, yaw)
    out = make_law(name, cfg).step(own, car_state, DT_S)
    e2 = law.wrap_pi(bearing - yaw)
    toward = out.vx * math.cos(e2) + out.vy * math.sin(e2)
    where = f"{name} on {autopilot}, car {d:.1f} m off, {v_car:.1f} m/s"
    assert toward > 0.0, (
        f"{where}: body command ({out.vx:.2f}, {out.vy:.2f}) m/s, {toward:.2f} m/s toward the car "
        f"(fall-back: {out.fallback!r})"
    )
    envelope = approach_gate(autopilot).envelope(0.0, 0.0, car_state)
    cmd = limits.apply(limits.Command(out.vx, out.vy, out.yaw_rate), None, DT_S, 0.0, out.bearing_body_rad,
                       out.distance_m, lp, envelope)  # fmt: skip
    toward_limited = cmd.vx * math.cos(e2) + cmd.vy * math.sin(e2)
    car_away = v_car * math.cos(course - bearing)
    assert toward_limited > min(0.0, car_away), (
        f"{where}: limited command ({cmd.vx:.2f}, {cmd.vy:.2f}) m/s, {toward_limited:.2f} m/s toward "
        f"the car, which comes on at {-car_away:.2f} m/s"
    )
