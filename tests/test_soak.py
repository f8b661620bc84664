"""The soak (bench/soak.py) in short: 150 s simulated with random manoeuvres and a fault every
20-50 s, the app in its own process. `make soak` runs the 30-minute one."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/ is not a package: load the script as a module (registered, for its dataclasses).
_spec = importlib.util.spec_from_file_location("bench_soak", ROOT / "bench" / "soak.py")
assert _spec is not None and _spec.loader is not None
soak = sys.modules["bench_soak"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(soak)


async def test_short_soak_no_crash_no_link_loss_no_setpoint_gap_and_faults_injected(tmp_path: Path) -> None:
    r = await soak.soak(150.0, tmp_path, seed=2)
    assert soak.failures(r) == []
    assert sum(r["faults_injected"].values()) >= 3
    assert r["plant"]["setpoints_received"] >= 0.95 * 150.0 * 50
    assert r["plant"]["offboard_fraction"] > 0.9
