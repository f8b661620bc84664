"""The evaluation harness: the app's tracker on the models, models against the app over MAVLink,
feasibility, the target sources, determinism across --jobs and Dask, the suite, the CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from companion.commands import cli
from companion.config import load_config
from companion.evaluation import harness as evaluation
from companion.evaluation.harness import RunSpec
from companion.evaluation.model_plant import ModelPlant
from companion.evaluation.runs import feasibility
from companion.evaluation.sources import OracleEstimator, UngatedEstimator
from companion.tracker import make_estimator
from companion.values import Measurement
from sim_bridge.autopilot.timing import PX4_SIH
from sim_bridge.models.target import TargetTruth
from sim_bridge.report import Sample
from sim_bridge.scenario import load_scenario

SUITE = Path(__file__).resolve().parents[1] / "scenarios" / "suite"

SHORT = """
name = "short-turn"
description = "test: 4 s straight, then a turn at 30 deg/s"
duration_s = 12.0
settle_s = 4.0
seed = 7

[vehicle]
max_speed = 18.0

[target]
north = 10.0
speed = 5.0

[[target.segment]]
duration_s = 4.0
speed = 5.0

[[target.segment]]
duration_s = 8.0
speed = 5.0
yaw_rate_deg = 30.0

[camera]
dropout = 0.2
latency_s = 0.08

[metrics]
R = 10.0
"""


@pytest.fixture
def short_suite(tmp_path: Path) -> Path:
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "short-turn.toml").write_text(SHORT, encoding="utf-8")
    (suite / "short-straight.toml").write_text(
        SHORT.replace("short-turn", "short-straight").replace("yaw_rate_deg = 30.0", "yaw_rate_deg = 0.0"),
        encoding="utf-8",
    )
    return suite


def test_a_run_is_a_pure_function_of_its_spec(short_suite: Path) -> None:
    spec = RunSpec(str(short_suite / "short-turn.toml"), "paper", 3.0, 0, "oracle")
    assert evaluation.fly(spec) == evaluation.fly(spec)
    assert evaluation.fly(spec) != evaluation.fly(dataclasses.replace(spec, seed=1))


def test_metrics_follow_the_flight(short_suite: Path) -> None:
    """A straight road at 5 m/s is followed at R with the target in view; every metric says so."""
    trace = evaluation.Trace()
    r = evaluation.fly(RunSpec(str(short_suite / "short-straight.toml"), "paper", 5.0, 0, "oracle"), trace)
    assert r.in_view_fraction == 1.0 and r.lost_events == 0 and r.hold_fraction == 0.0
    settled = [d for t, d in zip(trace.t_s, trace.distance, strict=True) if t >= 4.0]
    assert r.distance_error_max_m == pytest.approx(max(abs(d - 10.0) for d in settled), abs=1e-5)
    assert r.lateral_accel_max_m_s2 <= 5.0 + 1e-9
    assert 0.0 < r.control_effort_rms_m_s2 <= 5.0
    assert r.feasibility == evaluation.Feasibility(5.0, 0.0, 18.0) and r.feasibility.feasible


def test_feasibility_is_what_the_flavours_airframe_flies(short_suite: Path) -> None:
    """ArduCopter's stock ANGLE_MAX (30 deg) holds the SITL quad's drag to 10.1 m/s: a 16 m/s car
    is beyond it there, where PX4's SIH (drag 0.2 v, the 5 m/s^2 tilt) flies the scenario's 18."""
    fast = SHORT.replace("speed = 5.0", "speed = 16.0").replace("short-turn", "fast")
    path = short_suite / "fast.toml"
    path.write_text(fast, encoding="utf-8")
    spec = RunSpec(str(path), "paper", 5.0, 0)
    px4 = feasibility(evaluation.scenario_for(spec), "px4")
    ardupilot = feasibility(evaluation.scenario_for(spec), "ardupilot")
    assert px4.feasible and px4.airframe_speed_max_m_s == 18.0
    assert not ardupilot.feasible and ardupilot.airframe_speed_max_m_s == pytest.approx(10.08, abs=0.01)


def test_the_models_fly_the_apps_tracker_with_its_engage_and_coast_rules(short_suite: Path) -> None:
    """The tracker asks for OFFBOARD after 1 s of setpoints and PX4 takes it when it reads the
    request (offboardCheck.cpp: a recent setpoint is all it needs); the app coasts up to coast_s before
    it holds."""
    path = str(short_suite / "short-straight.toml")
    sc = evaluation.scenario_for(RunSpec(path, "paper", 5.0, 0))
    samples: list[Sample] = []
    plant = ModelPlant(sc, evaluation.run_config(RunSpec(path, "paper", 5.0, 0), sc), "px4",
                       lambda truth_at: make_estimator(load_config(None)), samples.append)  # fmt: skip
    report = plant.run()
    offboard_at = next(s.t_s for s in samples if s.offboard)
    # Asked at the 1.0 s state (k = 50), read by the plant with the next state (the backend sends
    # it after the answer), flown from the one after, stamped on PX4's 8 ms grid.
    assert offboard_at == pytest.approx(PX4_SIH.state_time_s(52), abs=1e-9)
    assert report["tracker"]["transitions"][:2] == ["WAIT_VEHICLE->WAIT_TARGET", "WAIT_TARGET->TRACK"]
    assert report["setpoints_received"] == 601 and plant.tracker.engaged


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_models_plant_streams_terrain_reports_as_the_server_does(
    short_suite: Path, autopilot: str
) -> None:
    path = str(short_suite / "short-straight.toml")
    spec = RunSpec(path, "paper", 5.0, 0, autopilot=autopilot)
    sc = evaluation.scenario_for(spec)
    cfg = evaluation.run_config(spec, sc)
    plant = ModelPlant(sc, cfg, autopilot, lambda truth_at: make_estimator(load_config(None)))
    plant.run()
    terrain = plant.tracker.intake.terrain
    if autopilot == "ardupilot":  # asked at the first state, then every second to the end
        assert terrain is not None and terrain.t_s > sc.duration_s - 1.1, (terrain, sc.duration_s)
        assert terrain.down_m == pytest.approx(0.0, abs=1e-3)  # the pose is a step older
    else:
        assert terrain is None and plant.tracker.intake.terrain_asked_t_s == []


def test_a_car_faster_than_the_airframe_is_lost_held_and_marked_infeasible(short_suite: Path) -> None:
    fast = SHORT.replace("speed = 5.0", "speed = 16.0").replace("short-turn", "fast")
    fast = fast.replace("max_speed = 18.0", "max_speed = 12.0").replace(
        "duration_s = 12.0", "duration_s = 16.0"
    )
    fast = fast.replace("[camera]\n", "[camera]\ngimbal = false\n")  # the nose camera loses it at once
    path = short_suite / "fast.toml"
    path.write_text(fast, encoding="utf-8")
    r = evaluation.fly(RunSpec(str(path), "paper", 3.0, 0, "oracle", search=False))  # COAST -> HOLD
    assert r.lost_events >= 1 and r.in_view_fraction < 0.5 and r.hold_fraction > 0.3
    assert r.losses == 1 and r.ends_lost and r.loss_d_max_m > 50.0  # the car drives off for good
    f = r.feasibility
    assert not f.feasible and (f.target_speed_max_m_s, f.airframe_speed_max_m_s) == (16.0, 12.0)
    assert f.target_lateral_accel_max_m_s2 == pytest.approx(16.0 * math.radians(30.0))
    ok = evaluation.fly(RunSpec(str(short_suite / "short-turn.toml"), "paper", 3.0, 0, "oracle"))
    rows = evaluation.summarize([r, ok])
    assert [row.feasible for row in rows] == [False, True]
    (total,) = evaluation.overall(rows)  # the impossible case is left out of the mean
    assert total.values["in_view_fraction"] == ok.in_view_fraction and total.runs == 1
    assert "fast (infeasible)" in evaluation.to_markdown(rows)
    assert (
        "| fast | 3 | px4 | 16.00 | 12.00 | 8.38 | no: the car is faster |"
        in evaluation.feasibility_markdown([r])
    )


def test_the_estimator_closes_the_loop(short_suite: Path) -> None:
    """The estimator as the target source follows the straight road nearly as the oracle does.

    Measured on the calibrated PX4: in view 0.958 against the oracle's 1.0, d-R RMS 1.29 m
    against 0.76 m (the course gate hands the law a stopped car until the heading is valid; the
    catch-up pitches the nose camera off the car for a moment)."""
    path = str(short_suite / "short-straight.toml")
    r = evaluation.fly(RunSpec(path, "paper", 5.0, 0, "estimator"))
    best = evaluation.fly(RunSpec(path, "paper", 5.0, 0, "oracle"))
    assert r.lost_events == 0 and r.in_view_fraction >= best.in_view_fraction - 0.05
    assert r.distance_error_rms_m < best.distance_error_rms_m + 1.0


def test_the_oracle_knows_the_course_and_the_ungated_estimator_always_flags_it() -> None:
    """Both stand behind the estimator's interface; the oracle predicts on the CTRV arc and is
    lost by the estimator's rule (no detection for lost_after_s, 3 s in the app)."""
    params = make_estimator(load_config(None)).params
    turning = TargetTruth(2.0, 0.0, 0.0, 0.0, 5.0, 0.5, 0.0, True)  # north at 5 m/s, radius 10 m
    oracle = OracleEstimator(params, lambda t_s: turning)
    assert oracle.estimate(2.0) is None
    assert oracle.update(Measurement(2.0, 1.0, 2.0, np.eye(2) * 0.25)) == "initialised"
    assert oracle.update(Measurement(1.9, 1.0, 2.0, np.eye(2) * 0.25)) == "out_of_order"
    e = oracle.estimate(3.0)
    assert e is not None and not e.is_lost and e.heading_valid and e.last_update_s == 2.0
    expected = (1.0 + 10.0 * math.sin(0.5), 2.0 + 10.0 * (1.0 - math.cos(0.5)), 0.5, 5.0, 0.5)
    assert (
        e.target.north,
        e.target.east,
        e.target.heading,
        e.target.speed,
        e.target.yaw_rate,
    ) == pytest.approx(expected)
    lost = oracle.estimate(2.0 + params.lost_after_s + 0.02)
    assert lost is not None and lost.is_lost and not lost.heading_valid
    ungated = UngatedEstimator(params)
    ungated.update(Measurement(0.0, 0.0, 0.0, np.eye(2) * 0.25))
    fresh = ungated.estimate(0.0)
    assert fresh is not None and fresh.heading_valid  # a new track's course is unknown, yet flagged
    app = make_estimator(load_config(None))
    app.update(Measurement(0.0, 0.0, 0.0, np.eye(2) * 0.25))
    assert not app.estimate(0.0).heading_valid  # type: ignore[union-attr]


def test_jobs_give_the_same_table_as_one_process(short_suite: Path) -> None:
    specs = evaluation.make_specs(
        evaluation.suite_files(short_suite), ["paper", "px4-follow"], 1, [3.0], "oracle"
    )
    assert evaluation.run_all(specs, jobs=2) == evaluation.run_all(specs, jobs=1)


def test_a_local_dask_cluster_gives_the_same_table_as_jobs(short_suite: Path) -> None:
    distributed = pytest.importorskip("distributed", reason="Dask not installed (pip install '.[cluster]')")
    specs = evaluation.make_specs(
        evaluation.suite_files(short_suite), ["paper", "ardupilot-follow"], 1, [2.0], "oracle"
    )
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as lc:
        on_cluster = evaluation.run_all(specs, cluster=lc.scheduler_address)
    assert evaluation.to_csv(evaluation.summarize(on_cluster)) == evaluation.to_csv(
        evaluation.summarize(evaluation.run_all(specs, jobs=2))
    )


def test_the_suite_has_every_manoeuvre_with_a_real_trackers_camera() -> None:
    names = {load_scenario(p).name for p in evaluation.suite_files(SUITE)}
    for wanted in ("paper-straight", "paper-turn", "zigzag", "u-turn", "figure-eight", "tight-circle"):
        assert wanted in names
    for wanted in ("stop-and-go", "accelerate", "swerve", "random-1", "random-2", "random-3"):
        assert wanted in names
    for wanted in ("occlusion-hard-turn", "swerve-out-of-frame", "stop-under-cover", "tunnel-at-speed"):
        assert wanted in names  # issue 18: the car is lost (tests/test_loss_metrics.py)
    for path in evaluation.suite_files(SUITE):
        cam = load_scenario(path).camera
        assert cam.noise_m > 0.0 and cam.noise_px > 0.0 and cam.latency_s > 0.0 and cam.dropout > 0.0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_scenarios_are_the_generators_output(seed: int) -> None:
    committed = (SUITE / f"random-{seed}.toml").read_text(encoding="utf-8")
    assert committed == evaluation.random_manoeuvres_toml(seed)


def test_eval_command_writes_tables_and_figures(short_suite: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    argv = ["eval", "--suite", str(short_suite), "--laws", "paper,paper-plus", "--airframes", "3"]
    rc = cli.main([*argv, "--seeds", "1", "--jobs", "1", "--source", "oracle", "--out", str(out), "--quiet"])
    assert rc == 0
    doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert len(doc["runs"]) == 4 and len(doc["summary"]) == 4
    csv_rows = (out / "results.csv").read_text(encoding="utf-8").splitlines()
    assert csv_rows[0].startswith("max_accel_m_s2,scenario,law,runs,in_view_fraction") and len(csv_rows) == 5
    md = (out / "results.md").read_text(encoding="utf-8")
    assert "| 3 | short-turn | paper-plus |" in md and "| px4 | models |" in md
    assert "| short-turn | 3 | px4 | 5.00 | 15.00 | 2.62 | yes |" in md  # SIH drag at the 3 m/s^2 tilt
    for name in ("in_view_fraction.png", "distance_error_rms_m.png", "lost_events.png"):
        assert (out / name).stat().st_size > 1000


@pytest.mark.parametrize("cfg_speed", [None, 7.5], ids=["default config", "own config"])
def test_eval_on_a_scenario_without_airframe_limits_flies_the_configs_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], cfg_speed: float | None
) -> None:
    # issue 21: a [vehicle] without max_speed / max_accel (sim-bridge and the demo take it)
    # crashed eval in limits.py with a TypeError.
    text = (Path(__file__).parents[1] / "scenarios" / "straight.toml").read_text(encoding="utf-8")
    mine = tmp_path / "mine.toml"
    mine.write_text(re.sub(r"(?m)^max_(speed|accel) = .*\n", "", text), encoding="utf-8")
    assert load_scenario(mine).vehicle.limits.max_speed is None
    argv = ["eval", "--scenario", str(mine), "--laws", "paper", "--airframes", "3", "--seeds", "1"]
    argv += ["--jobs", "1", "--source", "oracle", "--out", str(tmp_path / "out"), "--quiet", "--no-figures"]
    if cfg_speed is not None:
        cfg = tmp_path / "cfg.toml"
        cfg.write_text(f"[limits]\nmax_speed_m_s = {cfg_speed}\n", encoding="utf-8")
        argv += ["--config", str(cfg)]
    assert cli.main(argv) == 0
    speed = cfg_speed if cfg_speed is not None else load_config(None).limits.max_speed_m_s
    err = capsys.readouterr().err
    assert (
        f"eval: mine.toml: airframe top speed {speed:g} m/s from the configuration's limits.max_speed_m_s"
        in err
    ), err
    md = (tmp_path / "out" / "results.md").read_text(encoding="utf-8")
    assert f"| straight | 3 | px4 | 5.00 | {speed:.2f} |" in md, md


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--laws", "paper,careless"], "--laws"),
        (["--airframes", "fast"], "--airframes"),
        (["--seeds", "0"], "--seeds"),
        (["--suite", "/no/such/folder"], "--suite"),
        (["--autopilots", "px4,inav"], "--autopilots"),
        (["--plant", "both", "--source", "oracle"], "--plant mavlink"),
    ],
)
def test_eval_command_refuses_bad_arguments_in_one_line(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["eval", *args, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("companion: error: " + message) and "\n" not in err


# Three suite scenarios cut short (the hardest first), each on one flavour: models and app agree.
AGREEMENT_CASES = (("tight-circle", "px4", 25.0), ("swerve", "ardupilot", 26.0), ("zigzag", "px4", 25.0))


def test_the_models_predict_the_app_flown_over_mavlink(tmp_path: Path) -> None:
    """--plant models against --plant mavlink (the app over UDP on the lockstep plant): within
    1 % (or 0.01 m / 0.1 deg / 0.1 point) on d-R RMS, in view and max |e2|, as issue 22 asks of
    every law."""
    specs = []
    for name, autopilot, duration_s in AGREEMENT_CASES:
        text = (SUITE / f"{name}.toml").read_text(encoding="utf-8")
        cut = tmp_path / f"{name}.toml"
        cut.write_text(re.sub(r"(?m)^duration_s = .*$", f"duration_s = {duration_s}", text, count=1))
        for plant in evaluation.PLANTS:
            specs.append(RunSpec(str(cut), "paper", 5.0, 0, "estimator", plant, autopilot))
    results = evaluation.run_all(specs, jobs=2)
    paired = evaluation.agreement(results)
    assert [(a.scenario, a.spec.autopilot) for a in paired] == sorted((n, ap) for n, ap, _ in AGREEMENT_CASES)
    for a in paired:
        assert a.agrees, a
    evaluation.write_outputs(results, tmp_path / "out", figures=False)  # --plant both writes the table
    table = (tmp_path / "out" / "agreement.md").read_text(encoding="utf-8")
    assert table.count("| yes |") == 3 and "| px4 | tight-circle | paper | 5 | 0 |" in table
    md = (tmp_path / "out" / "results.md").read_text(encoding="utf-8")
    assert "| ardupilot | models |" in md and "| ardupilot | mavlink |" in md


EVASIVE = SUITE.parent / "evasive"


def test_the_predictive_law_flies_the_same_on_both_plants(tmp_path: Path) -> None:
    """The held-out swerve at 8 m/s on ArduCopter, to just past the swerve, with the predictive
    law: the models and the app over MAVLink within the agreement bound. Its plans hang on
    every bit of their inputs (the wire's float32 fields, the gimbal's point and the mode
    request in the step they reach the plant), so a difference in what either plant carries
    out shows here first (5 % on d-R RMS before the models kept the wire's order)."""
    text = (EVASIVE / "swerve-8ms.toml").read_text(encoding="utf-8")
    cut = tmp_path / "swerve-8ms.toml"
    cut.write_text(re.sub(r"(?m)^duration_s = .*$", "duration_s = 20.0", text, count=1), encoding="utf-8")
    specs = [
        RunSpec(str(cut), "predictive", 5.0, 0, "estimator", plant, "ardupilot")
        for plant in evaluation.PLANTS
    ]
    (a,) = evaluation.agreement(evaluation.run_all(specs, jobs=1))
    assert a.agrees, a
