"""Scenario files: the shipped ones load; a bad one is one line naming the key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_bridge.models.target import Segment, TargetModel
from sim_bridge.models.vehicle import AirframeLimits
from sim_bridge.scenario import ScenarioError, find_scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
GOOD = """
name = "t"
duration_s = 10.0
[target]
[[target.segment]]
duration_s = 10.0
speed = 5.0
"""


SHIPPED = sorted([*(ROOT / "scenarios").glob("*.toml"), *(ROOT / "sim_bridge" / "data").glob("*.toml")])


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_scenario_loads(path):
    s = load_scenario(path)
    assert s.name == path.stem
    assert s.duration_s > s.settle_s >= 0.0


def test_paper_case_2_is_a_straight_leg_then_a_30_deg_s_turn():
    s = load_scenario(find_scenario("sudden-turn"))
    assert [seg.yaw_rate for seg in s.target.segments] == [0.0, pytest.approx(math.radians(30))]
    assert (s.target.north, s.target.east, s.vehicle.alt, s.R) == (20.0, 0.0, 10.0, 10.0)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_a_minimal_scenario_gets_the_documented_defaults(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert (s.settle_s, s.seed, s.R, s.camera.source, s.camera.tilt_deg) == (0.0, 0, 10.0, "image", 45.0)
    # No [vehicle] limits: each flavour flies its recorded SITL airframe (docs/plant.md).
    assert s.vehicle.limits == AirframeLimits()
    assert AirframeLimits() == AirframeLimits(None, None, None, None)


def test_vehicle_limits_are_the_airframe_knob_and_tau_is_not_a_key_any_more(tmp_path):
    text = GOOD + "[vehicle]\nmax_speed = 18.0\nmax_accel = 3.0\nmax_yaw_rate_deg = 90\nmax_climb_rate = 2\n"
    lim = load_scenario(write(tmp_path, text)).vehicle.limits
    assert lim == AirframeLimits(18.0, 3.0, math.radians(90.0), 2.0)
    with pytest.raises(ScenarioError, match=r"vehicle\.tau_velocity_s: unknown key"):
        load_scenario(write(tmp_path, GOOD + "[vehicle]\ntau_velocity_s = 0.3\n"))


@pytest.mark.parametrize(
    ("text", "key"),
    [
        (GOOD + "colour = 'red'\n", "colour: unknown key"),
        (GOOD.replace("speed = 5.0", "speed = 5.0\nsped = 1"), "target.segment[0].sped: unknown key"),
        (GOOD + "[wind]\nspeed = 3\n", "wind: unknown key"),
        (GOOD.replace("speed = 5.0", "speed = 'fast'"), 'target.segment[0].speed: "fast" is not a number'),
        (GOOD.replace("duration_s = 10.0\n[target]", "duration_s = -1.0\n[target]"), "duration_s: -1.0"),
        (GOOD.replace('name = "t"', ""), "name: missing"),
        (GOOD + "[camera]\nsource = 'lidar'\n", 'camera.source: "lidar" is not one of image'),
        ("name = 't'\nduration_s = 1.0\n[target]\n", "target.segment: at least one"),
        (GOOD + "[[event]]\nat_s = 1.0\nkind = 'meteor'\n", 'event[0].kind: "meteor"'),
        (
            GOOD + "[[event]]\nat_s = 1.0\nkind = 'link_drop'\nforward_m = 5\n",
            'event[0]: forward_m and right_m are for kind = "target_jump" only',
        ),
        ("name = = 1", "not valid TOML"),
    ],
)
def test_a_bad_scenario_is_one_line_naming_the_key(tmp_path, text, key):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    message = str(info.value)
    assert key in message
    assert "\n" not in message


def test_a_missing_scenario_name_says_where_it_looked():
    with pytest.raises(ScenarioError, match="no-such-scenario"):
        find_scenario("no-such-scenario")


def test_a_target_jump_event_moves_the_target_along_and_across_its_course(tmp_path):
    event = "[[event]]\nat_s = 2.0\nkind = 'target_jump'\nforward_m = 20\nright_m = -3\n"
    s = load_scenario(write(tmp_path, GOOD + event))
    (jump,) = s.events
    assert (jump.kind, jump.at_s, jump.forward_m, jump.right_m) == ("target_jump", 2.0, 20.0, -3.0)
    target = TargetModel(0.0, 0.0, math.pi / 2, [Segment(10.0, 5.0)])  # eastbound
    moved = target.jump(jump.forward_m, jump.right_m)
    assert (moved.north, moved.east, moved.heading) == pytest.approx((3.0, 20.0, math.pi / 2))
    assert moved.speed == 5.0
