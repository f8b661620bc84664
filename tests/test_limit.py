"""The limit (companion.evaluation.limit, limit_flight, against_limit): what it holds on an easy
car, that it never leaves the envelope, that it names a car no airframe keeps, that no law
beats it, and the eval's rows and ratios around it."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.autopilot import AUTOPILOTS
from companion.config import load_config
from companion.control.inner_loop import inner_loop_for, simulate
from companion.control.limits import LimitParams
from companion.evaluation import harness as evaluation
from companion.evaluation.against_limit import (
    against_limit_markdown,
    beyond_airframe,
    limit_keeps,
    ratio,
)
from companion.evaluation.harness import LIMIT, RunSpec
from companion.evaluation.limit import DT_S, LimitProblem, LimitTrajectory, solve
from companion.evaluation.limit import State as X
from companion.evaluation.limit_flight import fly, fly_limit, problem_for
from companion.evaluation.runs import run_config, scenario_for
from companion.evaluation.summary import SummaryRow, summarize
from sim_bridge.models.camera import Camera
from sim_bridge.models.target import Segment, TargetModel, sample_track

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PAN_TILT = str(CONFIGS / "eval-gimbal-track.toml")
FIXED = str(CONFIGS / "eval-fixed-camera.toml")
TRACK_DT_S = 0.02

SHORT = """
name = "limit-short"
description = "test: 3 s straight, then a turn at 30 deg/s"
duration_s = 6.0
settle_s = 3.0
seed = 7

[vehicle]
max_speed = 12.0

[target]
north = 10.0
speed = 5.0

[[target.segment]]
duration_s = 3.0
speed = 5.0

[[target.segment]]
duration_s = 3.0
speed = 5.0
yaw_rate_deg = 30.0

[metrics]
R = 10.0
"""


def _problem(
    segments: list[Segment], duration_s: float, autopilot: str = "px4", camera_kind: str = "pan-tilt"
) -> LimitProblem:
    """A car 10 m north of the vehicle at 5 m/s, driven by segments; the vehicle at rest facing it."""
    car = TargetModel(10.0, 0.0, 0.0, segments, 5.0)
    limits = LimitParams(max_speed_m_s=12.0, max_accel_m_s2=5.0)
    return LimitProblem(
        track=sample_track(car, duration_s, TRACK_DT_S),
        dt_s=TRACK_DT_S,
        start_north_m=0.0,
        start_east_m=0.0,
        start_yaw_rad=0.0,
        height_m=10.0,
        R_m=10.0,
        R_max_m=5.0,
        loop=inner_loop_for(autopilot, limits.max_accel_m_s2),
        limits=limits,
        camera=Camera(),
        camera_kind=camera_kind,
    )


def _measured(prob: LimitProblem, traj: LimitTrajectory, settle_s: float) -> tuple[float, float, float]:
    """(d - R RMS m, in view fraction, max |e2| rad) after settle_s, from the plant's own report."""
    from companion.evaluation.limit_flight import limit_report

    report = limit_report(prob, traj, "test", "px4", settle_s)
    return (
        report["distance_m"]["rms_error"],
        report["in_view_fraction"],
        report["pointing_error_rad"]["max_abs"],
    )


@pytest.mark.parametrize("camera_kind", ["pan-tilt", "fixed"])
def test_on_a_straight_at_constant_speed_the_limit_holds_d_equal_R_in_view(camera_kind: str) -> None:
    """From rest the vehicle needs 6-9 s to close in (the fixed camera's pitch slows it); then
    d = R to OSQP's tolerance."""
    prob = _problem([Segment(14.0, 5.0)], 14.0, camera_kind=camera_kind)
    rms_m, in_view, e2_rad = _measured(prob, solve(prob), settle_s=10.0)
    assert rms_m < 0.03
    assert in_view == 1.0
    assert e2_rad < math.radians(0.5)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_limit_keeps_every_bound_at_every_node(autopilot: str) -> None:
    """A swerve that asks for more than the airframe has: the optimum rides the bounds, never past."""
    swerve = [Segment(0.5, 5.0), Segment(1.0, 10.0, accel=5.0), Segment(1.0, 10.0, math.radians(60.0))]
    prob = _problem([*swerve, Segment(1.0, 10.0, math.radians(-60.0))], 3.5, autopilot)
    traj = solve(prob)
    lp, loop = prob.limits, prob.loop
    u = np.vstack((np.zeros((1, 3)), traj.inputs))  # at rest before the first node
    tol = 1e-3  # OSQP's tolerance; the vector bounds have the polygon's 2 % on top
    assert np.hypot(u[:, 0], u[:, 1]).max() <= lp.max_speed_m_s + tol
    step = np.hypot(*np.diff(u[:, :2], axis=0).T) / DT_S
    assert step.max() <= lp.max_accel_m_s2 + tol / DT_S
    assert step.max() > 0.9 * lp.max_accel_m_s2  # the manoeuvre does ask for all of it
    assert np.abs(u[:, 2]).max() <= lp.max_yaw_rate_rad_s + tol
    assert np.abs(np.diff(u[:, 2])).max() <= lp.max_yaw_accel_rad_s2 * DT_S + tol
    c, d = loop.accel_row()
    s = traj.states[:-1]
    asked = np.column_stack(
        [s[:, axis : axis + 3] @ c + d * traj.inputs[:, i] for axis, i in ((X.PN, X.UN), (X.PE, X.UE))]
    )
    assert np.hypot(*asked.T).max() <= loop.max_accel_m_s2 + tol
    if math.isfinite(loop.max_jerk_m_s3):
        asked = np.vstack((np.zeros((1, 2)), asked))
        jerk = np.hypot(*np.diff(asked, axis=0).T) / DT_S
        assert jerk.max() <= loop.max_jerk_m_s3 + tol / DT_S


def test_the_flown_optimum_meets_the_nodes_of_the_optimisation() -> None:
    prob = _problem([Segment(2.0, 5.0), Segment(3.0, 5.0, math.radians(30.0))], 5.0, "ardupilot")
    traj = solve(prob)
    flown = fly(prob, traj)
    for k in range(0, prob.nodes + 1, 10):
        v = flown[k * prob.per_node]
        assert v.north == pytest.approx(traj.states[k, X.PN], abs=1e-3)  # OSQP's tolerance
        assert v.east == pytest.approx(traj.states[k, X.PE], abs=1e-3)
        assert v.vn == pytest.approx(traj.states[k, X.VN], abs=1e-3)


def test_the_limit_waits_at_rest_until_the_autopilot_takes_the_setpoints() -> None:
    """PX4 takes OFFBOARD behind a second of setpoints: the limit's own are zero till then (the
    vehicle in PX4's hold), and it flies after, its states the start's through node 10."""
    prob = replace(_problem([Segment(4.0, 5.0)], 4.0), engage_s=1.0)
    traj = solve(prob)
    held = round(1.0 / DT_S)
    assert prob.held_nodes == held
    assert np.abs(traj.inputs[:held]).max() < 1e-9  # OSQP meets an equality row to rounding
    assert np.abs(traj.states[: held + 1, [X.PN, X.PE, X.VN, X.VE]]).max() < 1e-6
    assert np.hypot(*traj.inputs[held, :2]) > 0.1
    unheld = solve(_problem([Segment(4.0, 5.0)], 4.0))
    assert np.hypot(*unheld.inputs[0, :2]) > 0.1


def test_the_flights_limit_waits_as_long_as_its_flavour_wants_setpoints_first(tmp_path: Path) -> None:
    spec = RunSpec(_scenario(tmp_path, SHORT), "paper", 5.0, 0, config=PAN_TILT)
    sc = scenario_for(spec)
    for autopilot in ("px4", "ardupilot"):
        prob = problem_for(sc, run_config(spec, sc), autopilot, TRACK_DT_S)
        assert prob.engage_s == AUTOPILOTS[autopilot].stream_before_engage_s
    waits = [AUTOPILOTS[a].stream_before_engage_s for a in ("px4", "ardupilot")]
    assert waits == [1.0, 0.0]


def test_at_speed_px4s_tilt_limit_leaves_less_to_accelerate_with() -> None:
    """The tilt limit caps the velocity loop's demand with the drag it holds off: from 15 m/s on
    SIH's 0.2 1/s drag, a 5 m/s^2 airframe accelerates at 5 - 3 = 2 m/s^2 at most."""
    loop = inner_loop_for("px4", 5.0)
    u = np.tile([30.0, 0.0], (100, 1))  # far above: the cap decides
    v = simulate(loop, u, (15.0, 0.0), 0.02)
    accel = np.diff(v[:, 0]) / 0.02
    assert accel.max() <= 5.0 - loop.drag_linear_1_s * 15.0 + 1e-6
    assert accel[50:].max() > 0.95 * (5.0 - loop.drag_linear_1_s * v[50:, 0].max())
    c, d = loop.accel_row()
    assert c @ np.array([0.0, 15.0, 0.0]) + d * 15.0 == pytest.approx(loop.drag_linear_1_s * 15.0)


def _scenario(tmp_path: Path, text: str) -> str:
    path = tmp_path / "limit-short.toml"
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_a_car_faster_than_the_airframe_is_beyond_it(tmp_path: Path) -> None:
    fast = SHORT.replace("speed = 5.0", "speed = 16.0")  # every leg: the airframe's 12 m/s cannot follow
    fast = fast.replace("duration_s = 6.0", "duration_s = 4.0").replace("settle_s = 3.0", "settle_s = 2.0")
    spec = RunSpec(_scenario(tmp_path, fast), "paper", 5.0, 0, config=FIXED)
    result = fly_limit(spec)  # a camera fixed to the nose
    assert result.spec.law == LIMIT
    assert result.in_view_fraction < 0.5  # it falls behind and the car leaves the frame
    rows = summarize([result])
    assert not limit_keeps(rows[0])
    assert beyond_airframe(rows) == rows


def test_no_law_beats_the_limit_on_its_scenario(tmp_path: Path) -> None:
    """Judged on the turn, after both have caught up with the car from rest (both held for
    PX4's second of setpoints first: there the limit's linear loop, without PX4's integrator,
    is a little slower than the plant)."""
    later = SHORT.replace("duration_s = 6.0", "duration_s = 9.0").replace("settle_s = 3.0", "settle_s = 6.0")
    turn = "\nspeed = 5.0\nyaw_rate"
    later = later.replace("duration_s = 3.0" + turn, "duration_s = 6.0" + turn)
    assert later.count("duration_s = 6.0") == 1 and "yaw_rate_deg = 30.0" in later
    spec = RunSpec(_scenario(tmp_path, later), "paper", 5.0, 0, "oracle", config=PAN_TILT)
    law, limit = evaluation.fly_spec(spec), evaluation.fly_spec(replace(spec, law=LIMIT))
    assert limit.in_view_fraction == 1.0
    assert limit.distance_error_rms_m < 0.5 * law.distance_error_rms_m
    assert limit.e2_max_abs_deg <= law.e2_max_abs_deg


def test_make_specs_adds_one_limit_per_scenario_airframe_plant_autopilot() -> None:
    specs = evaluation.make_specs(
        ["a.toml", "b.toml"],
        ["paper", "predictive"],
        3,
        [3.0, 5.0],
        autopilots=["px4", "ardupilot"],
        limit=True,
    )
    limits = [s for s in specs if s.law == LIMIT]
    assert len(limits) == 2 * 2 * 2
    assert {s.seed for s in limits} == {0}
    assert len(specs) - len(limits) == 2 * 2 * 3 * 2 * 2
    assert not any(s.law == LIMIT for s in evaluation.make_specs(["a.toml"], ["paper"], 1))


def _row(
    law: str, scenario: str, in_view: float, rms_m: float, e2_deg: float, lost: float = 0.0
) -> SummaryRow:
    values = {key: math.nan for key, *_ in evaluation.METRICS}
    values.update(
        in_view_fraction=in_view, distance_error_rms_m=rms_m, e2_max_abs_deg=e2_deg, lost_events=lost
    )
    return SummaryRow(scenario, law, 5.0, 1, values)


def test_each_law_is_shown_against_the_limit_of_its_scenario() -> None:
    rows = [
        _row(LIMIT, "swerve", 1.0, 0.5, 4.0),
        _row("paper", "swerve", 0.9, 2.0, 20.0),
        _row(LIMIT, "straight", 1.0, 0.01, 0.2),
        _row("paper", "straight", 1.0, 0.05, 0.7),
        _row(LIMIT, "u-turn", 0.8, 3.0, 10.0, lost=1.0),
        _row("paper", "u-turn", 0.5, 6.0, 30.0, lost=2.0),
    ]
    md = against_limit_markdown(rows)
    lines = md.splitlines()[2:]
    assert len(lines) == 3  # one per law's row; the limit is not against itself
    swerve = next(line for line in lines if "swerve" in line)
    assert "2.00 / 0.50 | 4.00" in swerve
    assert "90.0% / 100.0% | 0.90" in swerve
    assert "20.0 / 4.0 | 5.00" in swerve
    straight = next(line for line in lines if "straight" in line)
    assert "0.05 / 0.01 | -" in straight  # below the floor: no ratio
    assert "u-turn (beyond the airframe)" in md
    assert [r.scenario for r in beyond_airframe(rows)] == ["u-turn"]


def test_ratio_is_law_over_limit_and_none_below_the_floor() -> None:
    assert ratio(3.0, 1.5) == 2.0
    assert math.isnan(ratio(3.0, 0.05, floor=0.1))
    assert math.isnan(ratio(3.0, 0.0))
    assert math.isnan(ratio(math.nan, 1.0))


def test_the_limits_camera_is_the_one_the_app_finds(tmp_path: Path) -> None:
    """The default ("auto") takes the scenario's gimbal, so the limit's camera is the pan-tilt
    mount; on a scenario without one, and with `gimbal = "fixed"`, a fixed camera."""
    spec = RunSpec(_scenario(tmp_path, SHORT), "paper", 5.0, 0)
    sc = scenario_for(spec)
    assert problem_for(sc, run_config(spec, sc), "px4", TRACK_DT_S).camera_kind == "pan-tilt"
    bare = replace(sc, camera=replace(sc.camera, gimbal=False))
    assert problem_for(bare, run_config(spec, bare), "px4", TRACK_DT_S).camera_kind == "fixed"
    fixed = replace(spec, config=FIXED)
    assert load_config(FIXED).tracker.gimbal == "fixed"
    assert problem_for(sc, run_config(fixed, sc), "px4", TRACK_DT_S).camera_kind == "fixed"


def test_eval_command_with_limit_writes_its_row_and_the_ratios(tmp_path: Path) -> None:
    from companion.commands import cli

    (tmp_path / "suite").mkdir()
    (tmp_path / "suite" / "limit-short.toml").write_text(SHORT, encoding="utf-8")
    out = tmp_path / "out"
    argv = ["eval", "--suite", str(tmp_path / "suite"), "--laws", "paper", "--airframes", "5", "--limit"]
    argv += ["--seeds", "2", "--jobs", "1", "--source", "oracle", "--config", PAN_TILT, "--no-figures"]
    assert cli.main([*argv, "--out", str(out), "--quiet"]) == 0
    md = (out / "results.md").read_text(encoding="utf-8")
    assert "| 5 | limit-short | limit | 100.0 |" in md
    assert "## Against the limit, per scenario" in md
    assert "| 5 | limit-short | paper |" in md.split("## Against the limit, per scenario")[1]
    assert "The limit keeps the car on every scenario." in md
