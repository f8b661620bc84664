"""The tracker's mode machine as a pure object: events in, actions out, no sockets."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion import events as ev
from companion.actions import CameraStopTracking, CameraTrackPoint, GimbalPoint, Notice, RequestMode, Setpoint
from companion.config import Config
from companion.estimation.estimator import EstimatorParams, TargetEstimator
from companion.tracker import Tracker
from companion.tracking.modes import Mode
from companion.values import Measurement

PX4_HOLD = ev.VehicleMode("px4", "AUTO.LOITER", is_offboard=False, armed=True)
PX4_OFFBOARD = ev.VehicleMode("px4", "OFFBOARD", is_offboard=True, armed=True)
PX4_POSCTL = ev.VehicleMode("px4", "POSCTL", is_offboard=False, armed=True)


def make(engage: bool = True, **tracker: object) -> Tracker:
    cfg = Config()
    cfg = replace(cfg, tracker=replace(cfg.tracker, **tracker))
    return Tracker(cfg, TargetEstimator(EstimatorParams()), engage=engage)


def hb(mode: ev.VehicleMode) -> ev.Heartbeat:
    return ev.Heartbeat(mode)


def state(t_s: float, north: float = 0.0) -> ev.LocalPosition:
    return ev.LocalPosition(t_s, round(t_s * 1000), north, 0.0, -10.0, 0.0, 0.0, 0.0)


def see_target(tr: Tracker, t_s: float, north: float) -> None:
    tr.est.update(Measurement(t_s, north, 0.0, cov_pos=np.eye(2) * 0.01))


def fly(tr: Tracker, t0: float, t1: float, target_speed: float | None = 5.0, wall0: float = 0.0) -> list:
    """50 Hz of vehicle state from t0 to t1 (a heartbeat each second); target seen at 15 Hz."""
    out: list = []
    k = 0
    t = t0
    while t < t1 - 1e-9:
        if k % 50 == 0:
            out += tr.on_heartbeat(hb(tr.vehicle_mode or PX4_HOLD), wall0 + t)
        out += tr.on_attitude(ev.Attitude(t, 0.0, 0.0, 0.0))
        if target_speed is not None and k % 3 == 0:
            see_target(tr, t, 20.0 + target_speed * t)
        out += tr.on_local_position(state(t), wall0 + t)
        k += 1
        t = t0 + k * 0.02
    return out


def test_streams_first_then_asks_for_offboard_after_one_second_of_tracking() -> None:
    tr = make()
    actions = fly(tr, 0.0, 0.98)
    assert tr.mode == Mode.TRACK
    assert not any(isinstance(a, RequestMode) for a in actions)
    assert sum(isinstance(a, Setpoint) for a in actions) >= 45
    actions = fly(tr, 0.98, 1.3)
    assert RequestMode("offboard") in actions


def test_the_setpoint_is_a_steps_last_action_so_a_lockstep_plant_has_the_rest_before_it_steps() -> None:
    """A lockstep plant steps once the setpoint that answers its state is in: the gimbal's point
    of the same step must be on the wire before it (the models point it before the step)."""
    tr = make(gimbal="track")
    answers = []
    for k in range(100):
        t = k * 0.02
        if k % 50 == 0:
            tr.on_heartbeat(hb(PX4_HOLD), t)
        tr.on_attitude(ev.Attitude(t, 0.0, 0.0, 0.0))
        if k % 3 == 0:
            see_target(tr, t, 20.0 + 5.0 * t)
        answers.append(tr.on_local_position(state(t), t))
    steps = [a for a in answers if any(isinstance(x, Setpoint) for x in a)]
    assert len(steps) == 100 and any(isinstance(x, GimbalPoint) for a in steps for x in a)
    assert all(isinstance(a[-1], Setpoint) and sum(isinstance(x, Setpoint) for x in a) == 1 for a in steps)


def test_setpoints_carry_the_state_stamp_and_stay_finite_and_in_limits() -> None:
    tr = make()
    sps = [a for a in fly(tr, 0.0, 5.0) if isinstance(a, Setpoint)]
    lim = tr.cfg.limits
    stamps = {round(k * 20) for k in range(250)}
    for sp in sps:
        assert sp.time_boot_ms in stamps
        assert all(math.isfinite(v) for v in (sp.vx, sp.vy, sp.vz, sp.yaw_rate))
        assert math.hypot(sp.vx, sp.vy) <= lim.max_speed_m_s + 1e-9
        assert abs(sp.yaw_rate) <= lim.max_yaw_rate_rad_s + 1e-12


def test_pilot_mode_change_stops_commanding_and_retake_is_off_by_default() -> None:
    tr = make()
    fly(tr, 0.0, 2.0)
    tr.on_heartbeat(hb(PX4_OFFBOARD), 2.0)
    assert tr.engaged
    actions = tr.on_heartbeat(hb(PX4_POSCTL), 2.1)
    assert tr.mode == Mode.PILOT and not tr.engaged
    assert any(isinstance(a, Notice) and "PILOT" in a.text for a in actions)
    after = fly(tr, 2.1, 6.0)
    assert not any(isinstance(a, Setpoint | RequestMode) for a in after)
    assert not any(isinstance(a, Setpoint) for a in tr.on_timer(7.0))


def test_our_own_hold_request_is_not_a_pilot_takeover() -> None:
    tr = make()
    fly(tr, 0.0, 2.0)
    tr.on_heartbeat(hb(PX4_OFFBOARD), 2.0)
    actions = tr.shutdown()
    assert Setpoint(0.0, 0.0, 0.0, 0.0, tr.last_setpoint.time_boot_ms) in actions  # type: ignore[union-attr]
    assert RequestMode("hold") in actions
    tr.on_heartbeat(hb(PX4_HOLD), 2.1)
    assert tr.mode != Mode.PILOT


def test_state_without_heartbeats_keeps_the_link() -> None:
    """A lockstep plant on a loaded machine sends its 1 Hz HEARTBEAT seconds of wall time apart
    but its state every step: the link is not lost while state comes."""
    tr = make(link_timeout_s=1.0)
    fly(tr, 0.0, 2.0)
    for k in range(150):  # 3 s of state, no heartbeat
        t = 2.0 + 0.02 * k
        tr.on_attitude(ev.Attitude(t, 0.0, 0.0, 0.0))
        if k % 3 == 0:
            see_target(tr, t, 20.0 + 5.0 * t)
        tr.on_local_position(state(t), t)
        tr.on_timer(t + 0.01)
    assert tr.mode == Mode.TRACK


def test_shutdown_without_control_sends_zero_but_no_mode_change() -> None:
    tr = make(engage=False)
    fly(tr, 0.0, 2.0)
    actions = tr.shutdown()
    assert any(isinstance(a, Setpoint) and a.vx == a.vy == a.yaw_rate == 0.0 for a in actions)
    assert not any(isinstance(a, RequestMode) for a in actions)


def test_nothing_from_the_autopilot_for_link_timeout_is_link_lost_for_good() -> None:
    tr = make(link_timeout_s=1.0)
    fly(tr, 0.0, 2.0)  # heartbeats at wall 0 and 1 s, the last state at 1.98 s
    tr.on_timer(2.95)
    assert tr.mode != Mode.LINK_LOST
    actions = tr.on_timer(3.05)
    assert tr.mode == Mode.LINK_LOST
    assert any(isinstance(a, Notice) and "LINK_LOST" in a.text for a in actions)
    later = fly(tr, 4.0, 8.0, wall0=0.0)  # heartbeats and state again
    assert tr.mode == Mode.LINK_LOST
    assert not any(isinstance(a, Setpoint | RequestMode) for a in later)


def test_watchdog_resends_the_last_setpoint_with_its_old_stamp_then_zero_when_state_stops() -> None:
    tr = make(state_timeout_s=0.5)
    fly(tr, 0.0, 2.0)
    last = tr.last_setpoint
    assert last is not None
    wall = 1.98
    assert tr.on_timer(wall + 0.03) == []  # states come up to 24 ms apart (PX4): not a stall yet
    resent = tr.on_timer(wall + 0.05)
    assert resent == [last]  # same command, same time_boot_ms
    stale = tr.on_timer(wall + 0.6)
    assert stale == [replace(last, vx=0.0, vy=0.0, vz=0.0, yaw_rate=0.0)]


def test_detection_gap_coasts_then_holds_then_tracks_on_reacquisition() -> None:
    tr = make(detection_timeout_s=0.3, coast_s=1.0, search_s=0.0)
    fly(tr, 0.0, 3.0)
    assert tr.mode == Mode.TRACK
    fly(tr, 3.0, 3.5, target_speed=None)
    assert tr.mode == Mode.COAST
    actions = fly(tr, 3.5, 8.0, target_speed=None)
    assert tr.mode == Mode.HOLD
    hold = [a for a in actions if isinstance(a, Setpoint)][-50:]
    assert all(a.vx == a.vy == a.yaw_rate == 0.0 for a in hold)  # stopped, yaw kept
    fly(tr, 8.0, 8.5)
    assert tr.mode == Mode.TRACK
    assert tr.transitions[-3:] == [("TRACK", "COAST"), ("COAST", "HOLD"), ("HOLD", "TRACK")]


def test_a_refused_offboard_request_is_reported_and_not_repeated() -> None:
    tr = make()
    fly(tr, 0.0, 1.5)
    actions = tr.on_command_failed("offboard", "DENIED (no offboard signal)")
    assert any(isinstance(a, Notice) and "DENIED" in a.text and a.severity == 3 for a in actions)
    assert not any(isinstance(a, RequestMode) for a in fly(tr, 1.5, 4.0))


def test_retake_control_streams_in_pilot_so_the_pilot_can_hand_control_back() -> None:
    tr = make(retake_control=True)
    fly(tr, 0.0, 2.0)
    tr.on_heartbeat(hb(PX4_OFFBOARD), 2.0)
    tr.on_heartbeat(hb(PX4_POSCTL), 2.1)
    assert tr.mode == Mode.PILOT and not tr.engaged
    during = fly(tr, 2.1, 5.0)
    assert tr.mode == Mode.PILOT
    assert any(isinstance(a, Setpoint) for a in during)  # PX4 needs the stream to re-enter
    assert not any(isinstance(a, RequestMode) for a in during)  # ... but we never ask
    tr.on_heartbeat(hb(PX4_OFFBOARD), 5.0)
    assert tr.engaged
    fly(tr, 5.0, 5.5)
    assert tr.transitions[-2:] == [("PILOT", "WAIT_TARGET"), ("WAIT_TARGET", "TRACK")]


def test_shutdown_right_after_asking_for_offboard_still_asks_for_hold() -> None:
    """The autopilot may have switched (ACK in) before the HEARTBEAT that would show it."""
    tr = make()
    actions = fly(tr, 0.0, 1.3)
    assert RequestMode("offboard") in actions and not tr.engaged
    assert RequestMode("hold") in tr.shutdown()


def recorded_px4_states() -> list[tuple[int, float]]:
    """(time_boot_ms, host arrival s) of every LOCAL_POSITION_NED of the real PX4 v1.14 SIH
    body-steps flight: stamps 16 and 24 ms apart, a clock at 0.981 of the host's."""
    from pymavlink import mavutil

    path = Path(__file__).parent / "data" / "px4-sih-v1.14-body-steps.tlog"
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while (m := conn.recv_match(type="LOCAL_POSITION_NED")) is not None:
        out.append((m.time_boot_ms, m._timestamp))
    return out


def test_the_app_steps_at_50_hz_on_px4s_recorded_16_24_ms_state_stamps_with_no_watchdog_duplicates() -> None:
    states = recorded_px4_states()
    tr = make()
    host0 = states[0][1]
    answers: list[Setpoint] = []
    next_tick = 0.0
    for k, (ms, host) in enumerate(states):
        wall = host - host0
        while next_tick < wall:  # the app's wall-clock watchdog, every period
            answers += [a for a in tr.on_timer(next_tick) if isinstance(a, Setpoint)]
            next_tick += tr.period_s
        t = ms / 1000.0
        if k % 50 == 0:
            tr.on_heartbeat(hb(PX4_OFFBOARD), wall)
        tr.on_attitude(ev.Attitude(t, 0.0, 0.0, 0.0))
        out = [a for a in tr.on_local_position(ev.LocalPosition(t, ms, 0.0, 0.0, -10.0, 0, 0, 0), wall)
               if isinstance(a, Setpoint)]  # fmt: skip
        assert all(a.time_boot_ms == ms for a in out)  # lockstep: stamped with the state it answers
        answers += out
    span_s = (states[-1][0] - states[50][0]) / 1000.0
    stepped = tr.counters.setpoints
    assert stepped / span_s == pytest.approx(50.0, rel=0.03)  # the old rule gave 27 Hz
    # The watchdog speaks only in the recording's real stalls (host gaps over two periods).
    stalls = sum(1 for a, b in itertools.pairwise(states) if b[1] - a[1] > 2 * tr.period_s)
    assert tr.counters.watchdog_setpoints <= stalls


def test_a_lost_car_is_searched_for_where_it_can_be_then_held_and_said_so() -> None:
    """COAST -> SEARCH past coast_s, a gimbal taken: the vehicle flies to where the car was last
    seen (35 m north of it), the camera swept across the set the car can have reached since,
    and climbs by search_climb_m; after search_s, HOLD, each step said in a Notice. The vehicle
    never moves here (its state is fixed), and the setpoints show it."""
    tr = make(detection_timeout_s=0.3, coast_s=1.0, search_s=6.0, search_climb_m=5.0, gimbal="track")
    fly(tr, 0.0, 3.0)
    acts = fly(tr, 3.0, 4.5, target_speed=None)
    assert tr.mode == Mode.SEARCH
    searching = fly(tr, 4.5, 9.5, target_speed=None)
    sps = [a for a in searching if isinstance(a, Setpoint)]
    assert tr.mode == Mode.SEARCH
    assert min(a.vx for a in sps[-100:]) > 3.0  # toward where it was seen, not stopped
    assert all(abs(a.yaw_rate) < 0.05 for a in sps[:50])  # the set, dead ahead, fits the 80-deg frame
    assert max(abs(a.yaw_rate) for a in sps[-50:]) > 0.1  # grown past it (r 31 m at 36 m): swept
    assert all(a.vz < 0.0 for a in sps[:25])  # climbing toward altitude + search_climb_m
    acts += searching + fly(tr, 9.5, 12.0, target_speed=None)
    assert tr.mode == Mode.HOLD
    assert tr.transitions[-3:] == [("TRACK", "COAST"), ("COAST", "SEARCH"), ("SEARCH", "HOLD")]
    said = [a.text for a in acts if isinstance(a, Notice)]
    assert any(t.startswith("COAST -> SEARCH: not seen for") for t in said)
    assert any(t.startswith("SEARCH -> HOLD: searched 6 s, not found") for t in said)


def test_a_car_seen_again_during_the_search_is_tracked() -> None:
    tr = make(detection_timeout_s=0.3, coast_s=1.0, search_s=10.0, gimbal="track")
    fly(tr, 0.0, 3.0)
    fly(tr, 3.0, 5.0, target_speed=None)
    assert tr.mode == Mode.SEARCH
    fly(tr, 5.0, 6.0)
    assert tr.mode == Mode.TRACK
    assert tr.transitions[-2:] == [("COAST", "SEARCH"), ("SEARCH", "TRACK")]


def with_camera_tracker(**tracker: object) -> Tracker:
    cfg = Config()
    cam = replace(cfg.camera, start_tracker="on_engage", tracker_radius=0.2)
    cfg = replace(cfg, camera=cam, tracker=replace(cfg.tracker, **tracker))
    return Tracker(cfg, TargetEstimator(EstimatorParams()), engage=False)


def test_the_cameras_tracker_is_started_each_time_we_take_command_and_stopped_at_the_safe_stop() -> None:
    tr = with_camera_tracker(retake_control=True)
    fly(tr, 0.0, 1.0, target_speed=None)  # streaming, nothing seen: the camera reports only once told
    assert tr.mode == Mode.WAIT_TARGET
    assert CameraTrackPoint(0.5, 0.5, 0.2) in tr.on_heartbeat(hb(PX4_OFFBOARD), 1.0)  # the pilot's switch
    assert not any(isinstance(a, CameraTrackPoint) for a in tr.on_heartbeat(hb(PX4_OFFBOARD), 2.0))
    said = tr.handle(ev.CameraCommandDone("track_point", False, "FAILED"), 2.0)
    assert said == [Notice("camera: no track at the centre: FAILED", 4)]
    tr.on_heartbeat(hb(PX4_POSCTL), 3.0)
    assert CameraTrackPoint(0.5, 0.5, 0.2) in tr.on_heartbeat(hb(PX4_OFFBOARD), 4.0)  # handed back
    tr.handle(ev.CameraCommandDone("track_point", True, ""), 4.0)
    assert CameraStopTracking() in tr.shutdown()


def test_a_track_the_camera_refused_is_not_stopped_and_with_start_tracker_off_none_is_asked() -> None:
    tr = with_camera_tracker()
    fly(tr, 0.0, 1.0, target_speed=None)
    tr.on_heartbeat(hb(PX4_OFFBOARD), 1.0)
    tr.handle(ev.CameraCommandDone("track_point", False, "no COMMAND_ACK"), 2.0)
    assert not any(isinstance(a, CameraStopTracking) for a in tr.shutdown())
    tr = make()
    actions = fly(tr, 0.0, 2.0) + tr.on_heartbeat(hb(PX4_OFFBOARD), 2.0) + tr.shutdown()
    assert not any(isinstance(a, CameraTrackPoint | CameraStopTracking) for a in actions)
