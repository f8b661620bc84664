"""The config is strict: defaults documented in configs/default.toml, bad input = one line, exit 2."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from companion.commands import cli
from companion.config import Config, load_config, parse_config
from companion.errors import UsageError

ROOT = Path(__file__).resolve().parents[1]


def test_default_toml_documents_exactly_the_defaults() -> None:
    assert load_config(ROOT / "configs" / "default.toml") == Config()


@pytest.mark.parametrize("name", ["default", "px4-sitl", "ardupilot-sitl"])  # paper: by name, below
def test_shipped_configs_load(name: str) -> None:
    load_config(ROOT / "configs" / f"{name}.toml")


def test_sitl_configs_pick_their_flavour_and_link() -> None:
    px4 = load_config(ROOT / "configs" / "px4-sitl.toml").vehicle
    ap = load_config(ROOT / "configs" / "ardupilot-sitl.toml").vehicle
    assert (px4.autopilot, px4.connect) == ("px4", "udpin://0.0.0.0:14540")
    assert (ap.autopilot, ap.connect) == ("ardupilot", "tcp://127.0.0.1:5760")


def test_degrees_are_converted_to_radians() -> None:
    cfg = parse_config({"law": {"theta_max_deg": 30.0}, "limits": {"max_yaw_rate_deg_s": 90}})
    assert cfg.law.theta_max == pytest.approx(math.pi / 6)
    assert cfg.limits.max_yaw_rate_rad_s == pytest.approx(math.pi / 2)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (
            {"tracker": {"setpoint_hz": 50}},
            "tracker.setpoint_hz = 50: no such key; did you mean `setpoint_rate_hz`?",
        ),
        (
            {"tracker": {"setpoint_rate_hz": 1.0}},
            "setpoint_rate_hz = 1.0: expected a number in [2, 500]",
        ),
        ({"tracker": {"setpoint_rate_hz": "fast"}}, 'tracker.setpoint_rate_hz = "fast"'),
        ({"tracker": {"gimbal": "on"}}, 'expected one of "auto", "fixed", "track"'),
        ({"vehicle": {"sysid": 0}}, "vehicle.sysid = 0: expected an integer in [1, 255]"),
        ({"vehicle": {"sysid": True}}, "vehicle.sysid = true: expected an integer"),
        ({"law": {"R": math.nan}}, "law.R = nan"),
        ({"law": {"theta_max_rad": 0.2, "theta_max_deg": 10}}, "only one of theta_max_rad and theta_max_deg"),
        ({"camera": {"compids": []}}, "camera.compids = []: expected a list of integers"),
        ({"cameras": {}}, "[cameras]: unknown section; did you mean `camera`?"),
        ({"camera": {"hfov_rad": 1.0}}, "camera.hfov_rad = 1.0: no such key; did you mean `hfov_deg`?"),
        ({"tracker": 3}, "[tracker] must be a table"),
        ({"detections": {"peer": "localhost"}}, 'detections.peer = "localhost": expected "" or'),
        ({"detections": {"peer": "10.0.0.2:0"}}, 'detections.peer = "10.0.0.2:0"'),
        ({"detections": {"max_target_speed_m_s": 0.5}}, "max_target_speed_m_s = 0.5: expected a number in"),
        ({"detections": {"max_range_m": -1}}, "detections.max_range_m = -1.0"),
    ],
)
def test_bad_values_name_key_value_and_what_is_allowed(data: dict, needle: str) -> None:
    with pytest.raises(UsageError) as info:
        parse_config(data, "x.toml")
    msg = str(info.value)
    assert needle in msg
    assert msg.startswith("x.toml: ")
    assert "\n" not in msg


def test_cli_reports_a_bad_config_in_one_line_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[limits]\nmax_speed_m_s = -1.0\n")
    rc = cli.main(["run", "--config", str(bad), "--connect", "udpin://127.0.0.1:1"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1
    assert "limits.max_speed_m_s = -1.0: expected a number in [0.1, 50]" in err


def test_cli_reports_unreadable_and_invalid_toml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", "--config", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read config" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text("[vehicle\n")
    assert cli.main(["run", "--config", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


@pytest.mark.parametrize("url", ["udpin:/x", "bogus://1.2.3.4:5", "tcp://host:99999", "serial://tty:abc"])
def test_cli_rejects_bad_connection_urls_with_exit_2(url: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", "--connect", url]) == 2
    err = capsys.readouterr().err
    assert url in err and err.count("\n") == 1


def test_a_config_that_ships_with_the_app_is_found_by_name() -> None:
    """`--config paper`: the demo's configuration, from an install without the repo too."""
    paper = load_config("paper")
    assert paper == load_config(ROOT / "companion/data/paper.toml")
    assert paper.tracker.gimbal == "track" and paper.law.R == 10.0
    with pytest.raises(UsageError, match="cannot read config"):
        load_config("no-such-config")


def test_the_predictive_laws_view_keys_can_be_set() -> None:
    data = {"view_weight": 50.0, "view_accel_room_m_s2": 2.0, "view_band_floor_m": 1.5}
    p = parse_config({"predictive": data}).predictive
    assert (p.view_weight, p.view_accel_room_m_s2, p.view_band_floor_m) == (50.0, 2.0, 1.5)


def test_psc_jerk_xy_is_keyed_by_its_field_name_with_the_unit() -> None:
    assert parse_config({"predictive": {"psc_jerk_xy_m_s3": 8.0}}).predictive.psc_jerk_xy_m_s3 == 8.0
    with pytest.raises(
        UsageError, match=r"predictive\.psc_jerk_xy = 8\.0: no such key; did you mean `psc_jerk_xy_m_s3`\?"
    ):
        parse_config({"predictive": {"psc_jerk_xy": 8.0}})
