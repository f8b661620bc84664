"""The law of companion.control.law against the paper's closed-loop identities (docs/law.md, eq. 17)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control.law import LawOutput, LawParams, compute, f1, f2, g_turn, wrap_pi
from companion.values import OwnState, TargetState

P = LawParams()

coord = st.floats(-200.0, 200.0)
angle = st.floats(-math.pi, math.pi)
speed = st.floats(0.5, 20.0)
turn = st.floats(-1.0, 1.0)


def errors(n: float, e: float, yaw: float, tn: float, te: float, R: float) -> tuple[float, float]:
    """e1 = R - d and e2 = theta_d - psi (eq. 5)."""
    return R - math.hypot(tn - n, te - e), wrap_pi(math.atan2(te - e, tn - n) - yaw)


def propagate(own: OwnState, tgt: TargetState, out: LawOutput, h: float) -> tuple[float, float]:
    """(e1, e2) after h seconds of eq. (3) with the law's input and eq. (4) for the target."""
    # Eq. (3) with omega held: integrate heading exactly, position by the midpoint rule.
    psi_mid = own.yaw + 0.5 * out.yaw_rate * h
    n = own.north + h * (out.vx * math.cos(psi_mid) - out.vy * math.sin(psi_mid))
    e = own.east + h * (out.vx * math.sin(psi_mid) + out.vy * math.cos(psi_mid))
    yaw = own.yaw + out.yaw_rate * h
    chi_mid = tgt.heading + 0.5 * tgt.yaw_rate * h
    tn = tgt.north + h * tgt.speed * math.cos(chi_mid)
    te = tgt.east + h * tgt.speed * math.sin(chi_mid)
    return errors(n, e, yaw, tn, te, P.R)


@settings(max_examples=300, deadline=None)
@given(coord, coord, angle, coord, coord, angle, speed, turn)
def test_closed_loop_e1_dot_is_minus_k1_e1_plus_f1_and_e2_dot_is_minus_k2_e2_plus_f2(
    n, e, yaw, tn, te, chi, v, w
):
    own = OwnState(n, e, yaw)
    tgt = TargetState(tn, te, chi, v, w)
    if math.hypot(tn - n, te - e) < 2.0:
        return
    out = compute(own, tgt, P)
    h = 1e-5
    e1p, e2p = propagate(own, tgt, out, h)
    e1m, e2m = propagate(own, tgt, out, -h)
    e1_dot = (e1p - e1m) / (2 * h)
    e2_dot = wrap_pi(e2p - e2m) / (2 * h)
    scale = 1.0 + abs(out.vx) + abs(out.vy) + abs(out.yaw_rate) * out.distance
    assert e1_dot == pytest.approx(-P.k1 * (out.e1 + out.f1), abs=1e-5 * scale)
    assert e2_dot == pytest.approx(-P.k2 * (out.e2 + out.f2), abs=1e-5 * scale)


@given(st.floats(-1e6, 1e6))
def test_f1_lies_in_0_to_R_max_and_f2_inside_theta_max(gamma):
    assert 0.0 <= f1(gamma, P.R_max, P.a1, P.b1) <= P.R_max + 1e-12
    assert abs(f2(gamma, P.theta_max, P.a2, P.b2)) < P.theta_max + 1e-15


def test_f1_f2_are_zero_at_gamma_zero_and_saturate_at_large_gamma():
    assert f1(0.0, P.R_max, P.a1, P.b1) == pytest.approx(0.0, abs=1e-15)
    assert f2(0.0, P.theta_max, P.a2, P.b2) == pytest.approx(0.0, abs=1e-15)
    assert f1(50.0, P.R_max, P.a1, P.b1) == pytest.approx(P.R_max, rel=1e-9)
    assert f2(50.0, P.theta_max, P.a2, P.b2) == pytest.approx(P.theta_max, rel=1e-9)
    assert f2(-50.0, P.theta_max, P.a2, P.b2) == pytest.approx(-P.theta_max, rel=1e-9)


@given(coord, coord, angle, coord, coord, angle, speed)
def test_g_is_zero_for_a_straight_target(n, e, yaw, tn, te, chi, v):
    if math.hypot(tn - n, te - e) < 0.1:
        return
    assert compute(OwnState(n, e, yaw), TargetState(tn, te, chi, v, 0.0), P).g == 0.0


@given(speed, st.floats(0.1, 200.0))
def test_g_has_no_blow_up_as_the_turn_rate_goes_to_zero(v, d):
    values = [g_turn(v, w, d) for w in (1e-3, 1e-6, 1e-9, 1e-12, -1e-12, -1e-6)]
    assert all(math.isfinite(x) and abs(x) <= 1e-3 for x in values)


def test_g_matches_eq_13_in_its_printed_form():
    v, w, d = 5.0, math.pi / 6, 14.0
    R_t = v / w
    printed = v / (2 * R_t * d) * ((d - abs(R_t)) + abs(d - abs(R_t)))
    assert g_turn(v, w, d) == pytest.approx(printed, rel=1e-12)


def test_a_target_ahead_and_to_the_right_gives_a_positive_yaw_rate():
    out = compute(OwnState(0.0, 0.0, 0.0), TargetState(20.0, 5.0, 0.0, 5.0, 0.0), P)
    assert out.e2 > 0.0
    assert out.yaw_rate > 0.0


def test_a_far_target_straight_ahead_gives_forward_speed_and_no_sideways_speed():
    out = compute(OwnState(0.0, 0.0, 0.0), TargetState(20.0, 0.0, 0.0, 5.0, 0.0), P)
    assert out.vx == pytest.approx(P.k1 * 10.0 + 5.0)
    assert out.vy == pytest.approx(0.0, abs=1e-12)
    assert out.yaw_rate == pytest.approx(0.0, abs=1e-12)
    assert (out.e1, out.e2, out.e3, out.distance) == pytest.approx((-10.0, 0.0, 0.0, 20.0))


def test_a_target_to_the_east_seen_from_a_north_facing_vehicle_is_at_e2_plus_pi_over_2():
    out = compute(OwnState(0.0, 0.0, 0.0), TargetState(0.0, 10.0, 0.0, 1.0, 0.0), P)
    assert out.e2 == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_compute_raises_value_error_on_non_finite_input(bad):
    with pytest.raises(ValueError):
        compute(OwnState(0.0, bad, 0.0), TargetState(20.0, 0.0, 0.0, 5.0, 0.0), P)
    with pytest.raises(ValueError):
        compute(OwnState(0.0, 0.0, 0.0), TargetState(20.0, 0.0, 0.0, 5.0, bad), P)


def test_compute_raises_value_error_at_zero_distance():
    with pytest.raises(ValueError, match="d = 0"):
        compute(OwnState(3.0, 4.0, 0.0), TargetState(3.0, 4.0, 0.0, 5.0, 0.0), P)


def test_law_params_refuse_non_positive_gains():
    with pytest.raises(ValueError, match="k1"):
        LawParams(k1=0.0)


def test_wrap_pi_maps_to_minus_pi_exclusive_pi_inclusive():
    assert wrap_pi(math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
