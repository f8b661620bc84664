"""The controller interface, the ArduPilot/PX4 follow baselines and paper-plus."""

from __future__ import annotations

import itertools
import math

import pytest

from companion.control import NAMES, law, limits, make_controller
from companion.control import ardupilot_follow as ap
from companion.control import paper_plus as pp
from companion.control import px4_follow as px4
from companion.control.controller import Controller, PaperController
from companion.control.tracking_qp import PredictiveParams
from companion.values import OwnMotion, TargetState
from sim_bridge.models.ideal_multirotor import FirstOrderVelocityLoop
from sim_bridge.models.target import Segment, TargetModel
from sim_bridge.models.vehicle import AirframeLimits, Vehicle, VehicleState

DT = 0.02


def fly_truth(
    ctrl: Controller, target: TargetModel, duration_s: float, accel_m_s2: float = 5.0
) -> FirstOrderVelocityLoop:
    """The controller on the plant models with perfect target knowledge, through the limits layer."""
    lp = limits.LimitParams(max_speed_m_s=15.0, max_accel_m_s2=accel_m_s2)
    vehicle = FirstOrderVelocityLoop(Vehicle(VehicleState(), AirframeLimits(max_accel=accel_m_s2)))
    prev: limits.Command | None = None
    prev_yaw = 0.0
    for _ in range(round(duration_s / DT)):
        v, t = vehicle.state, target.state
        out = ctrl.step(
            OwnMotion(v.north, v.east, v.yaw, v.vn, v.ve),
            TargetState(t.north, t.east, t.heading, t.speed, t.yaw_rate),
            DT,
        )
        cmd = limits.apply(
            limits.Command(out.vx, out.vy, out.yaw_rate),
            prev,
            DT,
            law.wrap_pi(v.yaw - prev_yaw),
            out.bearing_body_rad,
            out.distance_m,
            lp,
        )
        vehicle.set_velocity_body(cmd.vx, cmd.vy, 0.0, cmd.yaw_rate)
        prev, prev_yaw = cmd, v.yaw
        vehicle.step(DT)
        target.step(DT)
    return vehicle


def straight_target() -> TargetModel:
    return TargetModel(10.0, 0.0, math.radians(30.0), [Segment(60.0, 5.0)])


def test_registry_builds_every_name_and_refuses_others() -> None:
    for name in NAMES:
        assert make_controller(name, law.LawParams()).name == name
    with pytest.raises(ValueError, match="paper, ardupilot-follow, px4-follow, paper-plus"):
        make_controller("careless", law.LawParams())


def test_paper_controller_is_the_law_itself() -> None:
    own = OwnMotion(1.0, -2.0, 0.3, 4.0, 1.0)
    tgt = TargetState(15.0, 5.0, 0.5, 6.0, 0.2)
    out = PaperController(law.LawParams()).step(own, tgt, DT)
    ref = law.compute(own.pose, tgt, law.LawParams())
    assert (out.vx, out.vy, out.yaw_rate, out.distance_m, out.bearing_body_rad) == (
        ref.vx,
        ref.vy,
        ref.yaw_rate,
        ref.distance,
        ref.e2,
    )


@pytest.mark.parametrize("name", NAMES)
def test_every_law_refuses_non_finite_input(name: str) -> None:
    ctrl = make_controller(name, law.LawParams())
    with pytest.raises(ValueError):
        ctrl.step(OwnMotion(0.0, 0.0, 0.0), TargetState(10.0, math.nan, 0.0, 5.0, 0.0), DT)
    with pytest.raises(ValueError):
        ctrl.step(OwnMotion(0.0, 0.0, 0.0), TargetState(10.0, 0.0, 0.0, 5.0, 0.0), 0.0)


@pytest.mark.parametrize("name", NAMES)
def test_reset_returns_a_law_to_its_just_built_behaviour(name: str) -> None:
    # No wall-clock guard on the predictive law's solver (OSQP's time_limit), or a loaded
    # machine makes one of the two fall back where the other did not.
    unhurried = PredictiveParams(solver_budget_ms=0.0)
    used, fresh = (make_controller(name, law.LawParams(), predictive=unhurried) for _ in range(2))
    for k in range(50):
        used.step(OwnMotion(0.1 * k, 0.0, 0.0, 2.0, 0.0), TargetState(12.0 + k, 3.0, 0.4, 6.0, 0.3), DT)
    used.reset()
    own, tgt = OwnMotion(0.0, 0.0, 0.1, 1.0, 0.0), TargetState(10.0, 1.0, 0.0, 5.0, 0.0)
    for _ in range(5):
        assert used.step(own, tgt, DT) == fresh.step(own, tgt, DT)


@pytest.mark.parametrize(("name", "distance_m"), [("ardupilot-follow", 10.0), ("px4-follow", 10.0)])
def test_follow_baselines_settle_R_behind_a_straight_target_facing_it(name: str, distance_m: float) -> None:
    target = straight_target()
    vehicle = fly_truth(make_controller(name, law.LawParams(R=distance_m)), target, 40.0)
    t, v = target.state, vehicle.state
    behind_n = t.north - distance_m * math.cos(t.heading)
    behind_e = t.east - distance_m * math.sin(t.heading)
    assert math.hypot(v.north - behind_n, v.east - behind_e) < 0.3
    assert abs(law.wrap_pi(math.atan2(t.east - v.east, t.north - v.north) - v.yaw)) < math.radians(2.0)


def test_sqrt_controller_is_continuous_and_never_overshoots_in_one_step() -> None:
    p, lim = 2.0, 3.0
    edge = lim / p**2
    assert ap.sqrt_controller(edge - 1e-9, p, lim, 0.0) == pytest.approx(
        ap.sqrt_controller(edge + 1e-9, p, lim, 0.0)
    )
    for error in (-50.0, -0.3, 0.01, 0.5, 80.0):
        rate = ap.sqrt_controller(error, p, lim, DT)
        assert math.copysign(1.0, rate) == math.copysign(1.0, error)
        assert abs(rate) * DT <= abs(error) + 1e-12


def test_ardupilot_shaping_respects_its_acceleration_and_jerk_limits() -> None:
    pos, vel, acc = (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)
    accel_max, jerk_max = 2.5, 5.0
    for _ in range(500):
        pos, vel = ap.update_pos_vel_accel_xy(pos, vel, acc, DT)
        new = ap.shape_pos_vel_accel_xy(
            (30.0, -20.0), (4.0, 0.0), (0.0, 0.0), pos, vel, acc, 0.0, accel_max, jerk_max, DT, True
        )
        assert math.hypot(new[0] - acc[0], new[1] - acc[1]) <= jerk_max * DT + 1e-9
        assert math.hypot(*new) <= accel_max + 1e-9
        acc = new


def test_ardupilot_offset_point_velocity_is_the_derivative_of_its_position() -> None:
    """ArduPilot PR #33038: v = w x r and a = alpha x r + w x (w x r) for the rotating offset."""
    ctrl = ap.ArduPilotFollow(ap.ArduPilotFollowParams(offset_behind_m=10.0))
    ctrl._valid = True
    ctrl._est_pos, ctrl._est_vel, ctrl._est_acc = (5.0, 2.0), (1.0, 2.0), (0.0, 0.0)
    ctrl._est_heading, ctrl._est_heading_rate, ctrl._est_heading_accel = 0.7, 0.5, 0.2
    pos0, vel0, acc0 = ctrl._offset_point()
    h = 1e-5
    ctrl._est_pos = (5.0 + 1.0 * h, 2.0 + 2.0 * h)
    ctrl._est_heading, ctrl._est_heading_rate = 0.7 + 0.5 * h, 0.5 + 0.2 * h
    pos1, vel1, _ = ctrl._offset_point()
    assert vel0 == pytest.approx(((pos1[0] - pos0[0]) / h, (pos1[1] - pos0[1]) / h), rel=1e-4)
    assert acc0 == pytest.approx(((vel1[0] - vel0[0]) / h, (vel1[1] - vel0[1]) / h), rel=1e-3)


def test_px4_reference_model_tracks_a_ramp_with_its_rate_within_one_sample() -> None:
    """With rate feed-forward a ramp is followed with no growing lag: the filter integrates up to
    the previous sample (PX4 stores the samples for the next step), so it trails by < one step."""
    f = px4.SecondOrderReferenceModel2(1.0, 0.7071)
    f.reset((0.0, 0.0), (0.0, 0.0))
    for k in range(1, 1500):
        f.update(DT, (3.0 * k * DT, -1.0 * k * DT), (3.0, -1.0))
    t = 1499 * DT
    assert 3.0 * (t - DT) <= f.state[0] <= 3.0 * t
    assert -1.0 * t <= f.state[1] <= -1.0 * (t - DT)
    assert f.rate == pytest.approx((3.0, -1.0), abs=1e-4)


def test_px4_velocity_smoothing_reaches_the_setpoint_within_its_jerk_and_accel() -> None:
    traj = px4.VelocitySmoothing()
    traj.max_jerk, traj.max_accel, traj.max_vel = 4.0, 2.0, 5.0
    prev_a = 0.0
    for _ in range(400):
        traj.update_durations(3.0)
        traj.update_traj(DT)
        assert abs(traj.a) <= 2.0 + 1e-6
        assert abs(traj.a - prev_a) <= 4.0 * DT + 1e-6
        prev_a = traj.a
    assert traj.v == pytest.approx(3.0, abs=1e-3)
    assert traj.a == pytest.approx(0.0, abs=1e-3)


def test_px4_max_speed_from_distance_stops_in_time() -> None:
    jerk, accel = 4.0, 2.0
    v = px4.compute_max_speed_from_distance(jerk, accel, 10.0, 0.0)
    # vel^2 = 2 a (x - v * 2 a / j): the braking profile with its jerk delay fits exactly.
    assert v * v == pytest.approx(2.0 * accel * (10.0 - v * 2.0 * accel / jerk))


def test_paper_plus_is_the_paper_law_on_a_straight_road() -> None:
    plus, paper = make_controller("paper-plus", law.LawParams()), make_controller("paper", law.LawParams())
    own, tgt = OwnMotion(0.0, 0.0, 0.2, 3.0, 1.0), TargetState(9.0, 4.0, 0.3, 7.0, 0.0)
    for _ in range(20):
        a, b = plus.step(own, tgt, DT), paper.step(own, tgt, DT)
        assert (a.vx, a.vy, a.yaw_rate) == (b.vx, b.vy, b.yaw_rate)


def test_relieved_distance_is_the_widest_flyable_circle_for_turns_tighter_than_R() -> None:
    R, R_min, a = 10.0, 4.0, 2.0
    assert pp.relieved_distance(5.0, 0.0, R, R_min, a) == R
    assert pp.relieved_distance(5.0, 0.05, R, R_min, a) == R  # gentle turn: nothing to relieve
    assert pp.relieved_distance(6.0, 0.42, R, R_min, a) == R  # R_t = 14 m > R: trail on its path
    r_eff = pp.relieved_distance(2.0, 0.5, R, R_min, a)  # R_t = 4 m
    assert 4.0 < r_eff < R
    assert 0.5**2 * math.hypot(2.0 / 0.5, r_eff) == pytest.approx(a)
    assert pp.relieved_distance(5.0, 1.0, R, R_min, a) == 5.0  # too tight even there: down to R_t
    assert pp.relieved_distance(2.0, 1.0, R, R_min, a) == R_min  # R_t = 2 m < R_min


def test_paper_plus_lowers_its_distance_demand_at_a_bounded_rate() -> None:
    ctrl = pp.PaperPlus(law.LawParams(), limits.LimitParams(max_accel_m_s2=2.0))
    own, tight = OwnMotion(0.0, 0.0, 0.0), TargetState(10.0, 0.0, math.pi / 2, 5.0, math.radians(60.0))
    values = [ctrl.step(own, tight, DT).diagnostics["R_eff"] for _ in range(200)]
    steps = [a - b for a, b in itertools.pairwise(values)]
    assert max(steps) <= pp.PaperPlusParams().R_rate_m_s * DT + 1e-12
    assert values[-1] == pytest.approx(5.0 / math.radians(60.0))  # R_t: the car's own circle
