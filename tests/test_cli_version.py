"""`companion --version` and `sim-bridge --version` (issue 21: missing): the installed
distribution's version, the one pyproject.toml declares, on stdout, exit 0."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("command", ["companion", "sim-bridge"])
def test_version_is_the_projects_and_exits_0(command: str) -> None:
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
    done = subprocess.run(
        [str(Path(sys.executable).parent / command), "--version"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"{command} {declared}\n", done.stdout
