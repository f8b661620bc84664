"""`companion demo` and `companion plot` from the command line: exit codes, report, figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from flights import expect_paper_bounds, paper_config

from companion.commands import cli
from companion.evaluation.bounds import paper_bounds
from sim_bridge.scenario import find_scenario

ROOT = Path(__file__).resolve().parents[1]
SCEN = Path(__file__).parent / "scenarios"
FIGURES = ("trajectory.png", "distance.png", "errors.png", "commands.png")


def test_demo_passes_the_paper_bounds_writes_report_figures_and_logs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    rc = cli.main(["demo", "--out", str(out), "--port", "0", "--plant-port", "0"])
    printed = capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    assert json.loads(printed) == report
    assert report["scenario"] == "sudden-turn" and report["autopilot"] == "px4"
    for name in FIGURES:
        assert (out / "figures" / name).stat().st_size > 10_000
    assert (out / "mavlink.tlog").stat().st_size > 100_000
    assert (out / "controller.csv").is_file() and (out / "trace.csv").is_file()
    assert rc == (1 if report["lost_events"] > 0 else 0)  # the exit code says whether it tracked
    expect_paper_bounds(report, paper_bounds(paper_config()))


def test_demo_strict_exits_1_when_the_vehicle_cannot_meet_the_bounds(tmp_path: Path) -> None:
    slow = tmp_path / "slow.toml"
    slow.write_text('[limits]\nmax_speed_m_s = 2.0\n[tracker]\ngimbal = "track"\n')
    rc = cli.main(["demo", "--scenario", str(SCEN / "turn-32s.toml"), "--config", str(slow), "--strict",
                   "--out", str(tmp_path / "o"), "--port", "0", "--plant-port", "0"])  # fmt: skip
    assert rc == 1
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["distance_m"]["max"] > 15.1


def test_plot_draws_the_figures_from_a_run_directory(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    # A whole run, whether the paper's bounds held (0) or not (1: issue 11's finding on a turn).
    assert cli.main(["demo", "--scenario", str(SCEN / "turn-32s.toml"), "--out", str(out),
                     "--port", "0", "--plant-port", "0"]) in (0, 1)  # fmt: skip
    figs = tmp_path / "figs"
    assert cli.main(["plot", str(out), "--out", str(figs)]) == 0
    for name in FIGURES:
        assert (figs / name).stat().st_size > 10_000


def test_plot_of_a_directory_without_a_run_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "no controller.csv" in capsys.readouterr().err


def test_scenarios_are_found_by_name_in_the_env_dirs_then_the_repo(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "mine.toml").write_text((SCEN / "turn-32s.toml").read_text())
    monkeypatch.setenv("COMPANION_SCENARIOS", str(tmp_path))
    assert find_scenario("mine") == tmp_path / "mine.toml"
    assert find_scenario("straight") == ROOT / "scenarios" / "straight.toml"
    assert cli.main(["demo", "--scenario", "no-such-scenario"]) == 2
    err = capsys.readouterr().err
    assert "no such file, nor a scenario of that name (names: " in err and err.count("\n") == 1, err
    assert "mine, " in err and "suite/zigzag" in err and "sudden-turn" in err, err


def test_a_scenario_one_folder_down_is_found_by_its_name_and_a_typo_gets_the_closest(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # issue 21: `--scenario zigzag` failed where `suite/zigzag` worked, and listed no names.
    assert (
        find_scenario("zigzag")
        == find_scenario("suite/zigzag")
        == ROOT / "scenarios" / "suite" / "zigzag.toml"
    )
    assert cli.main(["demo", "--scenario", "zigzg"]) == 2
    err = capsys.readouterr().err
    assert "did you mean `zigzag`?" in err and err.count("\n") == 1, err
