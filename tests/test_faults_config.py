"""Configuration errors as a user meets them: `companion run --config FILE` in a subprocess
exits 2 with one line that names the key and what is allowed, and no traceback.
One test per kind: bad TOML, unknown key, value out of range, wrong type."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def run_with(tmp_path: Path, text: str) -> tuple[int, str]:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text, encoding="utf-8")
    # Port 0: if the config were accepted the app would open a free port, not a SITL one.
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "companion.commands.cli",
            "run",
            "--config",
            str(cfg),
            "--connect",
            "udpin://127.0.0.1:0",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    return proc.returncode, proc.stderr


def assert_one_line(err: str, *needles: str) -> None:
    assert "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith("companion: error: ")
    for n in needles:
        assert n in err, (n, err)


def test_bad_toml_is_exit_2_with_the_file_and_the_line(tmp_path: Path) -> None:
    rc, err = run_with(tmp_path, "[tracker]\nsetpoint_rate_hz = = 50\n")
    assert rc == 2
    assert_one_line(err, "bad.toml: not valid TOML", "line 2")


def test_unknown_key_is_exit_2_naming_it_and_the_keys_allowed(tmp_path: Path) -> None:
    rc, err = run_with(tmp_path, "[tracker]\nsetpoint_hz = 50\n")
    assert rc == 2
    assert_one_line(err, "tracker.setpoint_hz", "setpoint_rate_hz", "coast_s")


def test_value_out_of_range_is_exit_2_naming_the_key_and_the_range(tmp_path: Path) -> None:
    rc, err = run_with(tmp_path, "[limits]\nmax_speed_m_s = 500.0\n")
    assert rc == 2
    assert_one_line(err, "limits.max_speed_m_s = 500.0", "a number in [0.1, 50]")


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ('[vehicle]\nsysid = "one"\n', ('vehicle.sysid = "one"', "an integer in [1, 255]")),
        ("[tracker]\ngimbal = 3\n", ("tracker.gimbal = 3", 'one of "auto", "fixed", "track"')),
        ("[tracker]\nretake_control = 1\n", ("tracker.retake_control = 1", "true or false")),
        ("tracker = 5\n", ("[tracker] must be a table",)),
    ],
)
def test_wrong_type_is_exit_2_naming_the_key_and_the_type_allowed(
    tmp_path: Path, text: str, needles: tuple[str, ...]
) -> None:
    rc, err = run_with(tmp_path, text)
    assert rc == 2
    assert_one_line(err, *needles)


def test_companion_run_starts_without_the_plant_or_matplotlib() -> None:
    """`companion run` on a companion computer imports only what it flies with: the built-in
    plant and the figures are for demo, eval and plot (seconds of import on a Raspberry Pi)."""
    code = (
        "import sys; from companion.commands import cli; cli.build_parser(only='run'); "
        "print(sorted(m for m in ('matplotlib', 'sim_bridge.server') if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
