"""docs/law.md's claims to reproduce, on sim_bridge's lagged, acceleration-limited plant models."""

from __future__ import annotations

import math

import pytest

from companion.commands import cli
from companion.evaluation import paper
from sim_bridge.scenario import find_scenario, load_scenario


@pytest.fixture(scope="module")
def straight():
    s = load_scenario(find_scenario("straight"))
    return s, paper.run(s)


@pytest.fixture(scope="module")
def turn():
    s = load_scenario(find_scenario("sudden-turn"))
    return s, paper.run(s)


def test_case_1_e1_and_e2_converge_to_zero_after_20_s(straight):
    _, trace = straight
    m = paper.metrics(trace, 20.0)
    assert m.e1_max_abs_m < 0.05
    assert m.e2_max_abs_rad < 0.01


def test_case_2_distance_stays_within_R_and_R_plus_R_max_after_the_approach(turn):
    s, trace = turn
    m = paper.metrics(trace, s.settle_s)
    assert m.distance_min_m >= 10.0 - 0.05
    assert m.distance_max_m <= 15.0


def test_case_2_pointing_error_stays_within_theta_max(turn):
    s, trace = turn
    assert paper.metrics(trace, s.settle_s).e2_max_abs_rad <= math.pi / 12


def test_case_2_vehicle_stays_behind_the_target_abs_e3_below_pi_over_2_throughout(turn):
    s, trace = turn
    assert paper.metrics(trace, s.settle_s).e3_max_abs_rad < math.pi / 2


def test_case_2_forward_speed_and_yaw_rate_drop_when_the_turn_starts(turn):
    _, trace = turn

    def at(series, t):
        return series[round(t / 0.02)]

    # Just before the turn (t = 20 s) the vehicle cruises at the target's 5 m/s and no yaw rate.
    assert at(trace.cmd_speed, 19.9) == pytest.approx(5.0, abs=0.05)
    during = [trace.cmd_speed[i] for i, t in enumerate(trace.t_s) if 20.5 <= t <= 22.0]
    assert min(during) < 4.0
    # The yaw rate rises toward omega_t, with a dip below it (f2 lets the nose lag).
    rates = [trace.cmd_yaw_rate[i] for i, t in enumerate(trace.t_s) if 20.0 <= t <= 25.0]
    assert max(rates) < math.radians(30.0)


def test_the_approach_needs_the_command_saturation_the_paper_leaves_out(turn):
    _, trace = turn
    assert max(trace.cmd_speed) == pytest.approx(12.0)  # LimitParams.max_speed_m_s, not 15 m/s


@pytest.mark.parametrize("case", ["straight", "turn", "sudden-turn"])  # the turn by its scenario's name too
def test_companion_paper_writes_four_figures_and_exits_0_when_the_claims_hold(case, tmp_path, capsys):
    assert cli.main(["paper", "--case", case, "--out", str(tmp_path)]) == 0
    assert "paper's claims      hold" in capsys.readouterr().out
    assert len(list(tmp_path.glob("*/*.png"))) == 4
