"""The tracker's parts, each on its own: the mode machine, the control step, the report, the
gimbal pointer and the detection intake (companion.tracking). Pure objects, no sockets."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion import events as ev
from companion.actions import (
    GimbalPoint,
    GimbalTake,
    NamedValues,
    Notice,
    ReadParams,
    RequestGimbalInformation,
    RequestMode,
    Setpoint,
)
from companion.config import Config
from companion.estimation.estimator import Estimate, EstimatorParams, TargetEstimator
from companion.mavlink.decode import Decoder
from companion.mavlink.wire import mavlink2
from companion.tracker import TOO_FAST_FOR_S, Tracker, make_estimator
from companion.tracking.control_step import ControlStep, Step
from companion.tracking.counters import TrackerCounters
from companion.tracking.gimbal import GIMBAL_ASK_PERIOD_S, GIMBAL_DISCOVERY_S, GIMBAL_PERIOD_S, GimbalPointer
from companion.tracking.intake import TERRAIN_MAX_AGE_S, DetectionIntake
from companion.tracking.limit_reading import PARAM_READ_S, LimitReading
from companion.tracking.modes import Mode, ModeMachine
from companion.tracking.report import StepReport
from companion.values import OwnMotion, TargetState, VehiclePose

CFG = Config()
OFFBOARD = ev.VehicleMode("px4", "OFFBOARD", is_offboard=True, armed=True)
HOLD = ev.VehicleMode("px4", "AUTO.LOITER", is_offboard=False, armed=True)
GUIDED = ev.VehicleMode("ardupilot", "GUIDED", is_offboard=True, armed=True)


def estimate(t_s: float, last_update_s: float, north: float = 20.0, lost: bool = False) -> Estimate:
    target = TargetState(north, 0.0, 0.0, 5.0, 0.0)
    return Estimate(t_s, target, np.eye(5) * 0.1, 1.0, lost, True, last_update_s, True)


def streaming(engage: bool = True, autopilot: str = "auto") -> ModeMachine:
    mm = ModeMachine(CFG.tracker, autopilot, engage)
    mm.on_heartbeat(ev.Heartbeat(HOLD), 0.0, have_state=False)
    mm.on_state(0.0, has_attitude=True)
    return mm


# ---- the mode machine ------------------------------------------------------------------


def test_the_mode_machine_learns_the_autopilot_from_its_first_heartbeat_and_waits_for_state() -> None:
    mm = ModeMachine(CFG.tracker, "auto", engage=False)
    out = mm.on_heartbeat(ev.Heartbeat(GUIDED), 0.0, have_state=False)
    assert mm.autopilot is not None and mm.autopilot.name == "ardupilot"
    assert Notice("autopilot is ardupilot") in out
    assert mm.mode == Mode.WAIT_VEHICLE
    mm.on_state(0.1, has_attitude=False)
    assert mm.mode == Mode.WAIT_VEHICLE  # no heading yet: the law cannot run
    mm.on_state(0.2, has_attitude=True)
    assert mm.mode == Mode.WAIT_TARGET


def test_the_mode_machine_goes_track_coast_hold_as_the_estimate_ages() -> None:
    mm = streaming()
    tc = CFG.tracker
    ages = [(0.0, Mode.TRACK), (tc.detection_timeout_s + 0.1, Mode.COAST), (tc.coast_s + 0.1, Mode.HOLD)]
    for age_s, want in ages:
        mode, _ = mm.target_mode(estimate(10.0 + age_s, 10.0), 10.0 + age_s)
        mm.on_target(mode, None, 10.0 + age_s)
        assert mm.mode == want
    assert mm.transitions[-3:] == [("WAIT_TARGET", "TRACK"), ("TRACK", "COAST"), ("COAST", "HOLD")]


def test_a_fixed_camera_holds_after_coast_unless_asked_to_search() -> None:
    """SEARCH sweeps a taken gimbal; a camera fixed to the airframe HOLDs (it kept more cars on
    the suite) unless search_fixed_camera."""
    for asked, want in ((False, Mode.HOLD), (True, Mode.SEARCH)):
        mm = ModeMachine(replace(CFG.tracker, search_s=5.0, search_fixed_camera=asked), "px4", engage=False)
        mm.on_heartbeat(ev.Heartbeat(HOLD), 0.0, have_state=True)
        mm.on_target(Mode.TRACK, estimate(1.0, 1.0), 1.0)
        assert mm.target_mode(None, 10.0)[0] == want


def test_the_mode_machine_searches_once_per_loss_when_search_s_is_set() -> None:
    mm = ModeMachine(replace(CFG.tracker, search_s=5.0), "px4", engage=False)
    mm.camera_moves = True
    mm.on_heartbeat(ev.Heartbeat(HOLD), 0.0, have_state=True)
    seen = estimate(1.0, 1.0)
    mm.on_target(Mode.TRACK, seen, 1.0)
    mode, est = mm.target_mode(None, 10.0)
    assert (mode, est) == (Mode.SEARCH, None)
    mm.on_target(mode, est, 10.0)
    s = mm.search()
    assert s is not None and s.seen is seen and s.start_t_s == 10.0
    mode, _ = mm.target_mode(None, 15.5)
    mm.on_target(mode, None, 15.5)
    assert mm.mode == Mode.HOLD
    assert mm.target_mode(None, 16.0)[0] == Mode.HOLD  # searched: HOLD until the car is seen


def test_engage_auto_asks_for_offboard_after_streaming_long_enough_and_only_once() -> None:
    mm = streaming(engage=True, autopilot="px4")
    mm.on_target(Mode.TRACK, estimate(0.0, 0.0), 0.0)
    mm.stream_start_t_s = 0.0
    assert mm.engage(0.5) == []  # PX4 wants setpoints streaming for about a second first
    assert mm.engage(1.0) == [RequestMode("offboard"), Notice("requesting OFFBOARD")]
    assert mm.engage(1.1) == []
    mm.on_heartbeat(ev.Heartbeat(OFFBOARD), 1.2, have_state=True)
    assert mm.engaged and mm.requested is None


def test_a_mode_the_pilot_chose_ends_our_command_and_a_refused_offboard_is_not_asked_again() -> None:
    mm = streaming(engage=True, autopilot="px4")
    mm.on_heartbeat(ev.Heartbeat(OFFBOARD), 1.0, have_state=True)
    assert mm.engaged
    out = mm.on_heartbeat(ev.Heartbeat(HOLD), 2.0, have_state=True)
    assert mm.mode == Mode.PILOT and not mm.engaged
    assert any(isinstance(a, Notice) and a.severity == 4 for a in out)
    mm2 = streaming(engage=True, autopilot="px4")
    mm2.on_command_failed(ev.CommandFailed("offboard", "DENIED"))
    mm2.on_target(Mode.TRACK, estimate(0.0, 0.0), 0.0)
    mm2.stream_start_t_s = 0.0
    assert mm2.engage(5.0) == []


def test_bring_up_holds_engagement_until_it_is_done_and_then_engages_in_guided() -> None:
    mm = ModeMachine(CFG.tracker, "ardupilot", engage=False)
    mm.on_bringup_started()
    mm.on_heartbeat(ev.Heartbeat(GUIDED), 0.0, have_state=True)
    assert mm.standby and not mm.engaged and not mm.streams()
    mm.on_bringup_done()
    assert mm.engage_auto and mm.requested == "offboard" and mm.streams()
    mm.on_heartbeat(ev.Heartbeat(GUIDED), 1.0, have_state=True)
    assert mm.engaged


def test_silence_past_the_link_timeout_is_link_lost_for_good() -> None:
    mm = streaming(autopilot="px4")
    mm.on_heartbeat(ev.Heartbeat(OFFBOARD), 1.0, have_state=True)
    assert mm.on_silence(1.0 + CFG.tracker.link_timeout_s) == []
    mm.on_silence(1.1 + CFG.tracker.link_timeout_s)
    assert mm.mode == Mode.LINK_LOST and not mm.engaged
    mm.on_heartbeat(ev.Heartbeat(OFFBOARD), 10.0, have_state=True)
    assert mm.mode == Mode.LINK_LOST and not mm.engaged


def test_a_state_after_a_silence_past_the_link_timeout_is_link_lost_without_a_timer() -> None:
    """On the vehicle's clock no timer fires while the autopilot is silent: the state that ends
    the silence is the first to show it."""
    mm = streaming(autopilot="px4")
    mm.on_heartbeat(ev.Heartbeat(OFFBOARD), 1.0, have_state=True)
    assert mm.on_state(1.0 + CFG.tracker.link_timeout_s, has_attitude=True) == []
    mm.on_state(1.1 + 2 * CFG.tracker.link_timeout_s, has_attitude=True)
    assert mm.mode == Mode.LINK_LOST and not mm.engaged and not mm.streams()


# ---- the control step ------------------------------------------------------------------


def state(t_s: float, vn: float = 0.0) -> ev.LocalPosition:
    return ev.LocalPosition(t_s, round(t_s * 1000), 0.0, 0.0, -10.0, vn, 0.0, 0.0)


POSE = VehiclePose(0.0, 0.0, -10.0, 0.0, 0.0, 0.0)


def test_the_control_step_flies_the_law_toward_a_far_car_within_the_limits_and_stamps_the_state() -> None:
    cs = ControlStep(CFG, "px4", TrackerCounters())
    est = estimate(1.0, 1.0, north=40.0)
    step, _ = cs.step(Mode.TRACK, est, None, state(1.0), POSE, 0.02, height_m=10.0)
    sp = step.setpoint
    assert sp.time_boot_ms == 1000
    assert 0.0 < sp.vx <= CFG.limits.max_speed_m_s  # toward the car, 40 m ahead, R = 10 m
    assert abs(sp.yaw_rate) <= CFG.limits.max_yaw_rate_rad_s
    assert step.target == est.target and step.look == est.target


def test_the_control_step_without_a_target_holds_still_and_keeps_the_height() -> None:
    cs = ControlStep(CFG, "px4", TrackerCounters())
    step, _ = cs.step(Mode.HOLD, None, None, state(1.0), POSE, 0.02, height_m=8.0)
    sp = step.setpoint
    assert (sp.vx, sp.vy, sp.yaw_rate) == (0.0, 0.0, 0.0)
    assert sp.vz == pytest.approx(-min(CFG.vehicle.altitude_gain_1_s * 2.0, CFG.vehicle.max_climb_m_s))
    assert step.target is None


@pytest.mark.parametrize(
    ("law", "velocity_valid", "speed"),
    [
        ("paper", True, 0.0),  # steers by the course: a stopped car
        ("paper-plus", True, 0.0),
        ("predictive", True, 3.0),  # the velocity is known: the car straight on at it
        ("predictive", False, 0.0),  # nor that: a stopped car
        ("px4-follow", False, 3.0),  # feeds the velocity forward as it is
        ("ardupilot-follow", False, 3.0),
    ],
)
def test_a_car_whose_course_is_not_trusted_is_flown_as_each_law_can_use_it(
    law: str, velocity_valid: bool, speed: float
) -> None:
    cs = ControlStep(replace(CFG, law_name=law), "px4", TrackerCounters())
    turning = TargetState(20.0, 0.0, 0.3, 3.0, 0.4)
    est = replace(estimate(1.0, 1.0), target=turning, heading_valid=False, velocity_valid=velocity_valid)
    step, _ = cs.step(Mode.TRACK, est, None, state(1.0), POSE, 0.02, height_m=10.0)
    assert step.target is not None and not step.course_known
    assert step.target.speed == speed
    assert step.target.heading == turning.heading
    assert step.target.yaw_rate == (turning.yaw_rate if law.endswith("follow") else 0.0)


def test_the_control_step_counts_a_law_that_refuses_its_input_and_flies_zero() -> None:
    counters = TrackerCounters()
    cs = ControlStep(CFG, "px4", counters)
    bad = replace(estimate(1.0, 1.0), target=TargetState(math.nan, 0.0, 0.0, 5.0, 0.0))
    step, _ = cs.step(Mode.TRACK, bad, None, state(1.0), POSE, 0.02, height_m=10.0)
    assert counters.law_errors == 1
    assert (step.setpoint.vx, step.setpoint.vy, step.setpoint.yaw_rate) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(("clock", "late"), [("wall", 1), ("vehicle", 0)])
def test_the_solver_guard_is_counted_on_the_wall_clock_and_off_on_the_vehicles(clock: str, late: int) -> None:
    """A solve OSQP's wall-clock guard stops (1 ns: every one) is a fall-back counted apart as
    law_solver_late; on the vehicle's clock the guard is off and the iterations decide."""
    cfg = replace(
        CFG,
        law_name="predictive",
        predictive=replace(CFG.predictive, solver_budget_ms=1e-6, max_iter=10000),
        tracker=replace(CFG.tracker, clock=clock),
    )
    counters = TrackerCounters()
    cs = ControlStep(cfg, "px4", counters)
    cs.step(Mode.TRACK, estimate(1.0, 1.0, north=12.0), None, state(1.0), POSE, 0.02, height_m=10.0)
    assert (counters.law_solver_late, counters.law_fallbacks) == (late, late)
    assert counters.shutdown_values()["law_solver_late"] == late


# ---- the report and the gimbal ---------------------------------------------------------


def test_the_report_names_every_field_and_sends_named_values_at_their_rate() -> None:
    cs = ControlStep(CFG, "px4", TrackerCounters())
    rep = StepReport(CFG, cs.counters)
    step, _ = cs.step(Mode.TRACK, estimate(1.0, 1.0, north=25.0), None, state(1.0), POSE, 0.02, 10.0)
    out = rep.report(1.0, 1000, "TRACK", POSE, step, True, fallbacks=False)
    rec = rep.last_record
    assert rec is not None and out[0] is rec
    assert rec.mode == "TRACK" and rec.engaged and rec.target_north == 25.0
    assert rec.distance == pytest.approx(25.0, abs=0.1) and rec.e1 == pytest.approx(-15.0, abs=0.1)
    named = [a for a in out if isinstance(a, NamedValues)]
    assert [k for k, _ in named[0].values] == ["d", "e1", "e2"]
    again = rep.report(1.02, 1020, "TRACK", POSE, step, True, fallbacks=True)
    assert not any(isinstance(a, NamedValues) for a in again)  # 5 Hz: not due 20 ms later
    later = rep.report(1.2, 1200, "TRACK", POSE, step, True, fallbacks=True)
    assert [k for k, _ in next(a for a in later if isinstance(a, NamedValues)).values][-1] == "fallbacks"


def test_the_gimbal_is_taken_once_and_pointed_down_at_the_look_point_at_10_hz() -> None:
    g = GimbalPointer("track", CFG.camera)
    look = TargetState(10.0, 10.0, 0.0, 0.0, 0.0)
    first = g.point(0.0, POSE, look, height_m=10.0)
    assert isinstance(first[0], GimbalTake) and isinstance(first[1], GimbalPoint)
    assert first[1].pitch_rad == pytest.approx(-math.atan2(10.0, math.hypot(10.0, 10.0)))
    assert first[1].yaw_rad == pytest.approx(math.pi / 4)
    assert g.point(GIMBAL_PERIOD_S / 2, POSE, look, 10.0) == []
    assert [type(a) for a in g.point(GIMBAL_PERIOD_S, POSE, look, 10.0)] == [GimbalPoint]


MANAGER = ev.GimbalManager(154, math.radians(-90.0), math.radians(30.0), -math.pi, math.pi)


def test_auto_asks_for_a_gimbal_manager_each_second_and_takes_the_one_that_answers() -> None:
    g = GimbalPointer("auto", CFG.camera)
    assert not g.moves and g.point(0.0, POSE, TargetState(10.0, 0.0, 0.0, 0.0, 0.0), 10.0) == []
    asks = [t for t in np.arange(0.0, 2.0, 0.02) if g.on_state(float(t))]
    assert asks == pytest.approx([0.0, GIMBAL_ASK_PERIOD_S])
    said = g.on_manager(MANAGER)
    assert g.moves and "taking it" in said[0].text
    assert g.on_state(2.5) == [] and g.on_manager(MANAGER) == []  # found: no more asking, said once
    look = TargetState(10.0, 0.0, 0.0, 0.0, 0.0)
    first = g.point(3.0, POSE, look, height_m=100.0)
    assert isinstance(first[0], GimbalTake)
    assert first[1].pitch_rad == pytest.approx(-math.atan2(100.0, 10.0))


def test_auto_without_an_answer_settles_on_the_fixed_mount_and_says_so() -> None:
    g = GimbalPointer("auto", CFG.camera)
    out = [a for t in np.arange(0.0, GIMBAL_DISCOVERY_S + 0.1, 0.02) for a in g.on_state(float(t))]
    notices = [a for a in out if isinstance(a, Notice)]
    assert sum(isinstance(a, RequestGimbalInformation) for a in out) == 3
    assert len(notices) == 1 and "fixed camera at pan 0 deg, tilt 45 deg" in notices[0].text
    assert not g.moves and g.on_state(10.0) == []


@pytest.mark.parametrize("setting", ["fixed", "track"])
def test_a_set_gimbal_setting_asks_nothing_and_ignores_a_manager(setting: str) -> None:
    g = GimbalPointer(setting, CFG.camera)
    assert g.on_state(0.0) == [] and g.on_manager(MANAGER) == []
    assert g.moves is (setting == "track")


def test_the_limit_reading_asks_again_for_the_missing_and_settles_with_what_came() -> None:
    r = LimitReading(enabled=True)
    assert r.on_state(0.0, None) == []  # the flavour not yet known: nothing to ask for
    first = r.on_state(0.0, "ardupilot")
    assert first == [ReadParams(("WPNAV_ACCEL", "ANGLE_MAX", "PSC_JERK_XY", "ATC_RATE_Y_MAX"))]
    assert not r.on_param(ev.ParamValue("WPNAV_ACCEL", 250.0))
    assert not r.on_param(ev.ParamValue("SOMETHING_ELSE", 1.0))
    assert r.on_state(1.0, "ardupilot") == [ReadParams(("ANGLE_MAX", "PSC_JERK_XY", "ATC_RATE_Y_MAX"))]
    late = r.on_state(PARAM_READ_S, "ardupilot")
    assert r.done and "did not answer ANGLE_MAX, PSC_JERK_XY, ATC_RATE_Y_MAX" in late[0].text
    env = r.envelope()
    assert env.max_accel_m_s2 is not None and env.max_accel_m_s2.value == pytest.approx(2.5)


def test_the_limit_reading_is_done_when_every_parameter_answered() -> None:
    r = LimitReading(enabled=True)
    r.on_state(0.0, "px4")
    done = [r.on_param(ev.ParamValue(n, v)) for n, v in [("MPC_XY_VEL_MAX", 12.0), ("MPC_TILTMAX_AIR", 45.0),
                                                          ("MC_YAWRATE_MAX", 200.0)]]  # fmt: skip
    assert done == [False, False, True] and r.on_state(0.5, "px4") == []
    assert LimitReading(enabled=False).on_state(0.0, "px4") == []


# ---- the detection intake --------------------------------------------------------------


def follow_target(caps: int) -> ev.FollowTarget | None:
    msg = mavlink2.MAVLink_follow_target_message(
        1000, caps, 473977420, 85455940, 488.0, [3.0, 4.0, 0.0], [0.0] * 3, [1.0, 0.0, 0.0, 0.0],
        [0.0] * 3, [1.0, 1.0, 1.0], 0,
    )  # fmt: skip
    e = Decoder().decode(msg)
    assert e is None or isinstance(e, ev.FollowTarget)
    return e


def test_the_intake_drops_what_it_cannot_place_and_passes_a_placed_fix_to_the_estimator() -> None:
    counters = TrackerCounters()
    est = TargetEstimator(EstimatorParams())
    intake = DetectionIntake(CFG, est, counters)
    fix = follow_target(0b11)
    assert fix is not None and follow_target(0) is None  # no position estimate: the decoder drops it
    intake.on_detection(fix, None)  # no vehicle time yet
    intake.on_detection(fix, 1.0)  # no home yet
    assert counters.detections_dropped == 2
    intake.set_home(ev.HomePosition(47.397742, 8.545594, 488.0, 0.0, 0.0, 0.0))
    intake.add_pose(1.0, POSE)
    intake.on_detection(fix, 1.0)
    assert counters.detections == 1 and est.track_time_s is not None


def test_image_rays_meet_the_terrain_while_it_is_reported_else_the_configured_ground() -> None:
    cfg = replace(CFG, detections=replace(CFG.detections, ground_height_m=2.0))
    intake = DetectionIntake(cfg, TargetEstimator(EstimatorParams()), TrackerCounters())
    assert intake.ground_down_m(1.0) == -2.0  # no home yet: home at the local origin
    intake.set_home(ev.HomePosition(47.397742, 8.545594, 488.0, 0.0, 0.0, 1.0))
    assert intake.ground_down_m(1.0) == -1.0  # 2 m above a home 1 m below the origin
    assert not intake.set_terrain(ev.TerrainHeight(7.0))  # no pose to place it by
    intake.add_pose(1.0, replace(POSE, down_m=-10.0))
    assert intake.set_terrain(ev.TerrainHeight(7.0))
    assert intake.ground_down_m(1.0) == -3.0  # 7 m below the vehicle at 10 m
    assert intake.ground_down_m(1.0 + TERRAIN_MAX_AGE_S) == -3.0
    assert intake.ground_down_m(1.1 + TERRAIN_MAX_AGE_S) == -1.0  # reports stopped: the config again


def test_a_target_faster_than_the_vehicle_for_two_seconds_is_said_infeasible_once() -> None:
    tracker = Tracker(CFG, make_estimator(CFG))
    own = OwnMotion(0.0, 0.0, 0.0, 0.0, 0.0)
    max_speed = CFG.limits.max_speed_m_s

    def step(speed: float) -> Step:
        return Step(Setpoint(0.0, 0.0, 0.0, 0.0, 0), own, TargetState(20.0, 0.0, 0.0, speed, 0.0), None)

    assert tracker._too_fast(0.0, step(max_speed + 5.0)) == []
    assert tracker._too_fast(1.0, step(max_speed - 1.0)) == []  # one noisy estimate: not said
    assert tracker._too_fast(1.5, step(max_speed + 5.0)) == []
    said = tracker._too_fast(1.5 + TOO_FAST_FOR_S, step(max_speed + 5.0))
    assert len(said) == 1 and "infeasible" in said[0].text and said[0].severity == 4
    assert tracker._too_fast(10.0, step(max_speed + 5.0)) == []  # once
