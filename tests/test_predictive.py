"""The predictive law (companion.control.predictive), pure: its plan inside the limits, a stopped
car held at R, the paper's command when the solver gives up, the same output for the same input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import law, limits
from companion.control.controller import PaperController
from companion.control.inner_loop import inner_loop_for
from companion.control.predictive import (
    FAR_ENTER_S,
    OPENING_MARGIN_M,
    CameraView,
    PredictiveController,
    PredictiveParams,
)
from companion.control.tracking_qp import SOLVER_LATE
from companion.values import OwnMotion, TargetState

DT_S = 0.02
LAW = law.LawParams()
LIMITS = limits.LimitParams(max_accel_m_s2=5.0)
# Within its budget of 100 iterations OSQP leaves a constraint a little over: measured over 150
# random states (3 steps each), speed 0.017 m/s, yaw rate and yaw acceleration 0.002 rad/s, but
# the acceleration between later nodes up to 22 % (1.1 m/s^2 on 5). The setpoint that leaves
# the app passes the limits layer, which makes it exact; docs/predictive.md says so.
TOL = 0.05  # m/s or rad/s
REL = 1.05
REL_ACCEL = 1.5  # later nodes' acceleration: measured 1.22
VIEW = CameraView(math.radians(45.0), math.radians(50.0), 10.0)


def controller(autopilot: str, **pp: float) -> PredictiveController:
    """The law with no wall-clock guard (the iterations decide): a busy test machine must not
    turn a plan into a fall-back; the guard's own test sets it."""
    pp.setdefault("solver_budget_ms", 0.0)
    return PredictiveController(LAW, LIMITS, PredictiveParams(**pp), autopilot, VIEW)


@settings(max_examples=25, deadline=None)
@given(
    autopilot=st.sampled_from(["px4", "ardupilot"]),
    # within the plan's reach: farther out the paper's law flies (FAR_ENTER_S; test_far_starts.py)
    d=st.floats(3.5, LAW.R + LAW.R_max + FAR_ENTER_S * LIMITS.max_speed_m_s - 0.1),
    bearing=st.floats(-math.pi, math.pi),
    yaw=st.floats(-math.pi, math.pi),
    v_n=st.floats(-12.0, 12.0),
    v_e=st.floats(-12.0, 12.0),
    heading=st.floats(-math.pi, math.pi),
    speed=st.floats(0.0, 15.0),
    yaw_rate=st.floats(-1.0, 1.0),
)
def test_plan_respects_every_limit_at_random_states(
    autopilot: str,
    d: float,
    bearing: float,
    yaw: float,
    v_n: float,
    v_e: float,
    heading: float,
    speed: float,
    yaw_rate: float,
) -> None:
    ctl = controller(autopilot)
    own = OwnMotion(0.0, 0.0, yaw, v_n, v_e)
    car = TargetState(d * math.cos(bearing), d * math.sin(bearing), heading, speed, yaw_rate)
    lp = LIMITS
    r_prev = 0.0
    for _ in range(3):  # the first step and two against its command
        out = ctl.step(own, car, DT_S)
        if out.fallback:  # only the guard against a plan that lets the gap to the band grow, as
            # where the car drives off faster than the vehicle may fly, or a stopped car 4 m
            # ahead with the vehicle closing at 3 m/s (the linearised plan overflies it); the
            # paper's law then flies that step, within the limits layer after it
            assert out.fallback.startswith("plan opens the distance")
            assert abs(d - LAW.R - 0.5 * LAW.R_max) > 0.5 * LAW.R_max + OPENING_MARGIN_M
            r_prev = min(max(out.yaw_rate, -lp.max_yaw_rate_rad_s), lp.max_yaw_rate_rad_s)
            continue
        plan = ctl.plan
        assert plan is not None
        u, r = plan.inputs[:, :2], plan.inputs[:, 2]
        assert np.all(np.hypot(u[:, 0], u[:, 1]) <= lp.max_speed_m_s + TOL)
        assert np.all(np.abs(r) <= lp.max_yaw_rate_rad_s + TOL)
        dt_plan = ctl.qp.dt_s
        steps = np.hypot(*np.diff(u, axis=0).T)
        assert np.all(steps <= REL_ACCEL * lp.max_accel_m_s2 * dt_plan + TOL)
        assert np.all(np.abs(np.diff(r)) <= REL * lp.max_yaw_accel_rad_s2 * dt_plan + TOL)
        # The first setpoint against the last command: the yaw rate holds; the velocity step
        # may be left over by the solver's budget in hard cases (measured 0.17 m/s for a 0.1 m/s
        # step, a car 4 m ahead driving off at 7 m/s): the limits layer after the law cuts it.
        assert abs(r[0] - r_prev) <= REL * lp.max_yaw_accel_rad_s2 * DT_S + TOL
        assert math.hypot(out.vx, out.vy) <= lp.max_speed_m_s + TOL
        r_prev = float(r[0])


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_stopped_car_is_held_at_R_nose_on(autopilot: str) -> None:
    """A car at rest 16 m off the nose's left: the vehicle, flown through the law's own model of
    the autopilot's loop, comes to rest inside the band with the nose on it."""
    ctl = controller(autopilot)
    loop = inner_loop_for(autopilot, LIMITS.max_accel_m_s2)
    Ad, Bd = loop.discrete(DT_S)
    Ady, Bdy = loop.yaw_discrete(DT_S)
    xn, xe, xy = np.zeros(3), np.zeros(3), np.zeros(2)
    if autopilot == "ardupilot":
        xn[2] = xe[2] = 0.0  # shaped target velocity at rest
    car = TargetState(8.0, -14.0, 0.0, 0.0, 0.0)
    for _ in range(int(25.0 / DT_S)):
        own = OwnMotion(xn[0], xe[0], xy[0], xn[1], xe[1])
        out = ctl.step(own, car, DT_S)
        assert not out.fallback
        c, s = math.cos(xy[0]), math.sin(xy[0])
        un, ue = c * out.vx - s * out.vy, s * out.vx + c * out.vy
        xn, xe = Ad @ xn + Bd * un, Ad @ xe + Bd * ue
        xy = Ady @ xy + Bdy * out.yaw_rate
    assert LAW.R - 0.2 <= out.distance_m <= LAW.R + LAW.R_max
    assert abs(out.bearing_body_rad) < 0.02
    assert math.hypot(xn[1], xe[1]) < 0.1


def test_solver_giving_up_gives_the_papers_command_and_says_why() -> None:
    """A solve the wall-clock guard stops (OSQP's time limit) is the paper's law's command."""
    ctl = controller("px4", solver_budget_ms=1e-6, max_iter=10000)
    paper = PaperController(LAW, LIMITS)
    own = OwnMotion(0.0, 0.0, 0.3, 2.0, 1.0)
    car = TargetState(12.0, 3.0, 0.2, 6.0, 0.3)
    out = ctl.step(own, car, DT_S)
    ref = paper.step(own, car, DT_S)
    assert out.fallback.startswith(SOLVER_LATE)
    assert out.diagnostics["solver_late"] == 1.0  # for the tracker to count apart
    assert (out.vx, out.vy, out.yaw_rate) == (ref.vx, ref.vy, ref.yaw_rate)
    assert ctl.plan is None


def test_same_state_gives_the_same_setpoints() -> None:
    def run() -> list[tuple[float, float, float]]:
        ctl = controller("ardupilot")
        out = []
        for k in range(50):
            own = OwnMotion(0.1 * k, 0.02 * k, 0.01 * k, 5.0, 1.0)
            car = TargetState(12.0 + 0.15 * k, 2.0, 0.1, 7.5, 0.4)
            o = ctl.step(own, car, DT_S)
            out.append((o.vx, o.vy, o.yaw_rate))
        return out

    assert run() == run()


def test_non_finite_covariance_is_refused() -> None:
    ctl = controller("px4")
    with pytest.raises(ValueError, match="non-finite"):
        ctl.step(OwnMotion(0.0, 0.0, 0.0), TargetState(10.0, 0.0, 0.0, 5.0, 0.0), DT_S,
                 np.full((5, 5), math.nan))  # fmt: skip


def test_fixed_camera_band_slides_below_R_when_drag_pitches_the_nose_down() -> None:
    """ArduCopter leans 23 deg into its drag at 8 m/s (recorded): a 45 deg camera then sees a car
    behind which it sits at R near its frame's top edge, so the band moves closer; PX4 (9 deg)
    keeps R."""
    car_fast = TargetState(10.0, 0.0, 0.0, 8.0, 0.0)
    ends = {}
    for autopilot in ("px4", "ardupilot"):
        ctl = controller(autopilot)
        ctl.step(OwnMotion(0.0, 0.0, 0.0, 8.0, 0.0), car_fast, DT_S)
        los = np.tile([1.0, 0.0], (ctl.qp.N, 1))
        from companion.control.car_prediction import predict_car

        pred = predict_car(replace(car_fast, north=10.0), None, ctl.qp.t_nodes_s)
        lo, hi, _ = ctl.qp._view_band(pred, los)
        ends[autopilot] = (float(lo[0]), float(hi[0]))
    assert ends["px4"][0] == LAW.R
    assert ends["ardupilot"][1] < LAW.R
    assert ends["ardupilot"][0] >= LAW.R - PredictiveParams().view_band_floor_m
