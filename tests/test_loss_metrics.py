"""Losses of the car and their reacquisition: the plant's ground truth (sim_bridge.report) on
hand-built samples, the eval's columns for them, its --search and --scenario options, and the
suite's scenarios that lose the car."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from companion.commands import cli
from companion.commands import eval as eval_command
from companion.config import load_config
from companion.evaluation import harness as evaluation
from companion.evaluation.harness import Feasibility, RunResult, RunSpec
from sim_bridge.models.target import TargetTruth, sample_track
from sim_bridge.models.vehicle import VehicleState
from sim_bridge.report import LOST_AFTER_S, REACQUIRE_S, GroundTruth, Sample, write_report
from sim_bridge.scenario import load_scenario

SUITE = Path(__file__).resolve().parents[1] / "scenarios" / "suite"
DT = 0.02


def run(steps: list[tuple[float, bool, bool, float]], settle_s: float = 0.0) -> dict:
    """The report of samples every DT from t = 0: each (duration, in view, visible, distance)."""
    gt = GroundTruth("x", "px4", R_m=10.0, settle_s=settle_s)
    k = 0
    for duration, in_view, visible, d in steps:
        for _ in range(round(duration / DT)):
            target = TargetTruth(k * DT, d, 0.0, 0.0, 5.0, 0.0, 0.0, visible)
            gt.record(Sample(k * DT, "OFFBOARD", True, True, VehicleState(), target, in_view, 0.0, 0.7))
            k += 1
    return gt.to_dict(0, {})


def test_out_of_frame_then_seen_for_a_second_is_a_loss_reacquired_after_all_of_it() -> None:
    r = run([(2.0, True, True, 10.0), (3.0, False, True, 30.0), (2.0, True, True, 12.0)])
    assert (r["losses"], r["losses_reacquired"], r["ends_lost"]) == (1, 1, False)
    assert r["reacquire_s"] == [pytest.approx(3.0)]  # never occluded: from the loss's start (2.0 s)
    assert r["reacquire_median_s"] == r["reacquire_max_s"] == pytest.approx(3.0)
    assert r["loss_d_m"] == [30.0] and r["loss_d_max_m"] == 30.0
    assert r["lost_events"] == 1  # the old key, unchanged: out of view for more than 1 s


def test_an_occlusion_counts_from_its_end_and_is_not_a_lost_event() -> None:
    """Hidden in view for 3 s: reacquired at once when it comes out (0 s); lost_events only
    counts the view, as before."""
    r = run([(1.0, True, True, 10.0), (3.0, True, False, 11.0), (2.0, True, True, 25.0)])
    assert (r["losses"], r["losses_reacquired"], r["reacquire_s"]) == (1, 1, [0.0])
    assert r["loss_d_m"] == [25.0]  # the distance at the loss's end (the reacquisition) counts
    assert r["lost_events"] == 0 and r["in_view_fraction"] == 1.0
    # Out of the tunnel but out of the frame too: the clock starts when it came out (4.0 s).
    r = run(
        [(1.0, True, True, 10.0), (3.0, True, False, 11.0), (1.5, False, True, 40.0), (2.0, True, True, 20.0)]
    )
    assert r["reacquire_s"] == [pytest.approx(1.5)] and r["loss_d_max_m"] == 40.0


def test_a_glimpse_shorter_than_the_confirmation_does_not_end_a_loss() -> None:
    glimpse = REACQUIRE_S / 2.0
    r = run([(1.0, True, True, 10.0), (2.0, False, True, 20.0), (glimpse, True, True, 50.0),
             (2.0, False, True, 30.0), (1.5, True, True, 12.0)])  # fmt: skip
    assert (r["losses"], r["losses_reacquired"]) == (1, 1)
    assert r["reacquire_s"] == [pytest.approx(4.0 + glimpse)] and r["loss_d_m"] == [50.0]
    assert r["lost_events"] == 2  # the old key counts both stretches out of view


def test_short_gaps_are_not_losses_and_the_settle_time_is_left_out() -> None:
    r = run([(3.0, False, False, 99.0), (1.0, True, True, 10.0), (LOST_AFTER_S - 0.1, False, True, 15.0),
             (1.0, True, True, 10.0)], settle_s=3.0)  # fmt: skip
    assert (r["losses"], r["losses_reacquired"], r["ends_lost"], r["loss_d_max_m"]) == (0, 0, False, None)
    assert r["reacquire_s"] == [] and r["reacquire_median_s"] is None and r["reacquire_max_s"] is None


def test_a_run_that_ends_in_a_loss_ends_lost(tmp_path: Path) -> None:
    r = run([(1.0, True, True, 10.0), (2.0, False, True, 20.0), (1.5, True, True, 11.0),
             (3.0, False, False, 80.0)])  # fmt: skip
    assert (r["losses"], r["losses_reacquired"], r["ends_lost"]) == (2, 1, True)
    assert r["loss_d_m"] == [20.0, 80.0] and r["reacquire_s"] == [pytest.approx(2.0)]
    # Seen again at the end, but for less than the confirmation: still lost.
    r = run([(1.0, True, True, 10.0), (2.0, False, True, 20.0), (REACQUIRE_S / 2.0, True, True, 11.0)])
    assert (r["losses"], r["losses_reacquired"], r["ends_lost"], r["loss_d_max_m"]) == (1, 0, True, 20.0)
    write_report(r, tmp_path / "r.json")  # None, never NaN: the report stays strict JSON
    assert json.loads((tmp_path / "r.json").read_text())["reacquire_median_s"] is None


def test_median_and_worst_over_several_losses() -> None:
    seen, lost = (
        (1.5, True, True, 10.0),
        [(2.0, False, True, 20.0), (5.0, False, True, 60.0), (3.0, True, False, 15.0)],
    )
    r = run([seen, lost[0], seen, lost[1], seen, lost[2], seen])
    assert r["reacquire_s"] == [pytest.approx(2.0), pytest.approx(5.0), 0.0]
    assert (r["reacquire_median_s"], r["reacquire_max_s"], r["loss_d_max_m"]) == (2.0, 5.0, 60.0)


# --- the eval's columns ---------------------------------------------------------------------------


def result(scenario: str, losses: int, times: tuple[float, ...], d: float | None, ends_lost: bool,
           search: bool = True, seed: int = 0) -> RunResult:  # fmt: skip
    spec = RunSpec(f"{scenario}.toml", "paper", 5.0, seed, search=search)
    return RunResult(spec, scenario, 1.0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, Feasibility(5.0, 0.0, 18.0),
                     losses, len(times), times, d, ends_lost)  # fmt: skip


def test_summaries_pool_the_losses_and_keep_search_apart() -> None:
    runs = [
        result("a", 2, (1.0,), 40.0, True),
        result("a", 1, (3.0,), 20.0, False, seed=1),
        result("b", 0, (), None, False),
        result("b", 1, (), 90.0, True, search=False),
    ]
    rows = evaluation.summarize(runs)
    a, b_on = (r for r in rows if r.search)
    assert a.values["losses"] == 1.5 and a.values["reacquired_fraction"] == pytest.approx(2.0 / 3.0)
    worst = (a.values["reacquire_median_s"], a.values["reacquire_max_s"], a.values["loss_d_max_m"])
    assert worst == (2.0, 3.0, 40.0)
    assert a.values["ends_lost_fraction"] == 0.5
    assert math.isnan(b_on.values["reacquired_fraction"]) and math.isnan(b_on.values["loss_d_max_m"])
    off, on = evaluation.overall(rows)  # sorted: off first
    assert (on.search, off.search, on.runs, off.runs) == (True, False, 3, 1)
    assert on.values["losses"] == 0.75 and on.values["reacquired_fraction"] == pytest.approx(2.0 / 3.0)
    assert on.values["reacquire_median_s"] == 2.0 and on.values["loss_d_max_m"] == 40.0
    assert off.values["reacquired_fraction"] == 0.0 and off.values["ends_lost_fraction"] == 1.0
    md = evaluation.to_markdown(rows)
    assert "reacquired (%) | reacquire median (s) | reacquire worst (s) | d max in a loss (m)" in md
    assert "| 1.50 | 66.7 | 2.00 | 3.00 | 40.00 | 50.0 | px4 | models | on |" in md
    assert "| 0.00 | - | - | - | - | 0.0 | px4 | models | on |" in md
    assert "| px4 | models | off |" in md
    head = evaluation.to_csv(rows).splitlines()[0]
    assert head.endswith(
        "ends_lost_fraction,autopilot,plant,search,target_speed_max_m_s,"
        "target_lateral_accel_max_m_s2,airframe_speed_max_m_s,feasible"
    )


def test_without_search_the_tracker_goes_from_coast_to_hold() -> None:
    spec = RunSpec(str(SUITE / "tunnel-at-speed.toml"), "paper", 5.0, 0, search=True)
    sc = evaluation.scenario_for(spec)
    on = evaluation.run_config(spec, sc).tracker
    off = evaluation.run_config(RunSpec(spec.scenario_path, "paper", 5.0, 0), sc).tracker
    assert load_config(None).tracker.search_s == 20.0  # configs/default.toml's: on
    assert on.search_s == evaluation.SEARCH_ON_S and off.search_s == 0.0
    assert dataclasses.replace(off, search_s=evaluation.SEARCH_ON_S) == on  # nothing else differs
    specs = evaluation.make_specs([SUITE / "tunnel-at-speed.toml"], ["paper"], 1, [5.0],
                                  searches=evaluation.SEARCHES["both"])  # fmt: skip
    assert [s.search for s in specs] == [False, True]


# --- the suite's scenarios that lose the car --------------------------------------------------------

LOSING = ("occlusion-hard-turn", "swerve-out-of-frame", "stop-under-cover", "tunnel-at-speed")


def hidden(name: str) -> tuple[list[TargetTruth], list[TargetTruth]]:
    sc = load_scenario(SUITE / f"{name}.toml")
    track = sample_track(sc.make_target(), sc.duration_s, DT)
    assert 35.0 <= sc.duration_s <= 50.0 and max(t.speed for t in track) <= sc.vehicle.limits.max_speed
    return track, [t for t in track if not t.visible]


def test_the_scenarios_that_lose_the_car_are_what_they_say() -> None:
    track, out = hidden("occlusion-hard-turn")  # 4 s hidden, turning at 40 deg/s all along
    assert len(out) * DT == pytest.approx(4.0)
    assert all(t.yaw_rate == pytest.approx(math.radians(40.0)) for t in out[1:])
    track, out = hidden("stop-under-cover")  # stops hidden, comes out driving the other way
    assert min(t.speed for t in out) == 0.0 and out[0].speed == 8.0
    before, after = out[0], next(t for t in track if t.t_s > out[-1].t_s)
    assert abs(math.remainder(after.heading - before.heading, 2 * math.pi)) == pytest.approx(
        math.pi, abs=0.05
    )
    assert after.north < before.north
    track, out = hidden("tunnel-at-speed")  # 5 s at 14 m/s, in a gentle curve
    assert len(out) * DT == pytest.approx(5.0)
    assert all(t.speed == 14.0 and abs(t.yaw_rate) <= math.radians(10.0) for t in out)
    track, out = hidden("swerve-out-of-frame")  # never hidden: it swerves out of the frame, and back
    assert out == [] and max(abs(t.heading) for t in track) == pytest.approx(math.pi / 2, abs=0.05)
    assert track[-1].east == pytest.approx(0.0, abs=0.5) and max(t.east for t in track) > 30.0
    for name in LOSING:
        cam = load_scenario(SUITE / f"{name}.toml").camera  # the suite's camera
        assert (cam.source, cam.rate_hz, cam.dropout, cam.hfov_deg, cam.tilt_deg) == (
            "image",
            15.0,
            0.1,
            80.0,
            45.0,
        )


def test_eval_flies_one_scenario_with_and_without_search(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--scenario FILE, --search both: the 4 s occlusion (cut short after it) is a loss whatever
    the tracker does, and both rows have it."""
    text = (SUITE / "occlusion-hard-turn.toml").read_text(encoding="utf-8")
    cut = tmp_path / "occlusion-hard-turn.toml"
    cut.write_text(text.replace("duration_s = 40.0", "duration_s = 22.0", 1), encoding="utf-8")
    out = tmp_path / "out"
    argv = ["eval", "--scenario", str(cut), "--search", "both", "--laws", "paper", "--airframes", "5"]
    assert cli.main([*argv, "--seeds", "1", "--jobs", "1", "--out", str(out), "--quiet", "--no-figures"]) == 0
    doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
    runs = sorted(doc["runs"], key=lambda r: r["spec"]["search"])
    assert [r["spec"]["search"] for r in runs] == [False, True]
    for r in runs:
        assert r["scenario"] == "occlusion-hard-turn" and r["losses"] >= 1
        assert len(r["reacquire_s"]) == r["losses_reacquired"] <= r["losses"]
        assert r["ends_lost"] == (r["losses_reacquired"] < r["losses"])
    printed = capsys.readouterr().out
    assert "| 5 | all | paper |" in printed and "| px4 | models | off |" in printed and "| on |" in printed


def test_eval_finds_a_scenario_by_name_in_the_suite_or_says_so_in_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    tunnel = SUITE / "tunnel-at-speed.toml"
    assert eval_command._scenario_files(["tunnel-at-speed", "suite/tunnel-at-speed"], SUITE) == [tunnel]
    assert eval_command._scenario_files([str(tunnel)], Path("/no/such/folder")) == [tunnel]
    assert cli.main(["eval", "--scenario", "no-such-drive", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("companion: error: --scenario 'no-such-drive'") and "\n" not in err


@pytest.mark.parametrize(("plant", "autopilot"), [("models", "ardupilot"), ("mavlink", "px4")])
def test_a_car_that_stops_under_cover_and_drives_back_is_found_by_search_and_lost_by_hold(
    plant: str, autopilot: str
) -> None:
    """The default configuration (the plant's gimbal found and taken, SEARCH 20 s), the
    predictive law: the car hides 8 s, stops and drives back past where it was lost. Searching
    from where it was seen, the camera turned round, finds it within a few seconds; a vehicle
    that holds after COAST, 24 m on with its nose ahead, never sees it again. Over MAVLink the
    app itself flies it."""
    path = str(SUITE / "stop-under-cover.toml")
    specs = [
        RunSpec(path, "predictive", 5.0, 0, "estimator", plant, autopilot, search=s) for s in (True, False)
    ]
    held, searched = sorted(evaluation.run_all(specs, jobs=2), key=lambda r: r.spec.search)
    assert searched.losses == searched.losses_reacquired == 1 and not searched.ends_lost
    assert max(searched.reacquire_s) < 3.0 and searched.loss_d_max_m < 40.0
    assert held.losses == 1 and held.losses_reacquired == 0 and held.ends_lost and held.loss_d_max_m > 150.0
