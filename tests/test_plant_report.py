"""The ground-truth report from known geometry, and the CLI that writes it."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from mavlink_peer import SCENARIO, free_udp_port

from sim_bridge.models.target import TargetTruth
from sim_bridge.models.vehicle import VehicleState
from sim_bridge.report import GroundTruth, Sample


def sample(t: float, vehicle: VehicleState, tn: float, te: float, course: float, in_view: bool) -> Sample:
    target = TargetTruth(t, tn, te, course, 5.0, 0.0, 0.0, True)
    return Sample(t, "OFFBOARD", True, True, vehicle, target, in_view, 0.0, 0.7)


def test_report_numbers_follow_the_law_definitions_after_settle() -> None:
    gt = GroundTruth("x", "px4", R_m=10.0, settle_s=1.0)
    v = VehicleState(north=0.0, east=0.0, yaw=0.0, vn=3.0, ve=4.0, an=0.0, ae=0.0, yaw_rate=-0.4)
    gt.record(sample(0.0, VehicleState(), 100.0, 0.0, 0.0, False))  # before settle: not counted
    # Target 12 m away at bearing 30 deg, driving 45 deg: e2 = 30 deg, e3 = 15 deg.
    bearing = math.radians(30.0)
    for k in range(100):
        t = 1.0 + 0.02 * k
        gt.record(
            sample(t, v, 12 * math.cos(bearing), 12 * math.sin(bearing), math.radians(45.0), k < 20 or k > 90)
        )
    r = gt.to_dict(setpoints_received=150, extra={})
    assert r["samples"] == 100
    assert r["distance_m"] == {"min": 12.0, "max": 12.0, "mean": 12.0, "rms_error": 2.0}
    assert r["pointing_error_rad"]["max_abs"] == pytest.approx(math.radians(30.0), abs=1e-6)
    assert r["alignment_error_rad"]["max_abs"] == pytest.approx(math.radians(15.0), abs=1e-6)
    assert r["in_view_fraction"] == pytest.approx(0.29)
    assert r["lost_events"] == 1 and r["longest_loss_s"] == pytest.approx(1.42)  # out 1.40 .. 2.82 s
    assert r["vehicle"] == {"max_speed": 5.0, "max_lateral_accel": 0.0, "max_yaw_rate": 0.4, "accel_rms": 0.0}
    assert r["offboard_fraction"] == 1.0 and r["setpoint_rate_hz"] == pytest.approx(150 / 2.98, abs=1e-5)


def test_lateral_acceleration_is_the_part_across_the_velocity_and_effort_the_rms_of_all() -> None:
    gt = GroundTruth("x", "px4", R_m=10.0, settle_s=0.0)
    turning = VehicleState(vn=5.0, ve=0.0, an=1.0, ae=2.5)  # 1 along, 2.5 across
    gt.record(sample(0.0, turning, 10.0, 0.0, 0.0, True))
    gt.record(sample(0.02, VehicleState(vn=5.0), 10.0, 0.0, 0.0, True))  # then none
    vehicle = gt.to_dict(0, {})["vehicle"]
    assert vehicle["max_lateral_accel"] == pytest.approx(2.5)
    assert vehicle["accel_rms"] == pytest.approx(math.sqrt((1.0 + 2.5**2) / 2.0), abs=1e-6)


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", *args], capture_output=True, text=True, timeout=60
    )


def test_cli_bad_scenario_and_bad_options_are_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration_s = 5.0\n[target]\nnorth = 1.0\nsped = 3\n')
    for args in (("--scenario", str(bad)), ("--scenario", str(tmp_path / "none.toml")),
                 ("--scenario", str(SCENARIO), "--listen", "serial:/dev/ttyS0"),
                 ("--scenario", str(SCENARIO), "--speedup", "inf"),
                 ("--scenario", str(SCENARIO), "--duration", "inf"),
                 ("--scenario", str(SCENARIO), "--answer-timeout", "nan")):  # fmt: skip
        res = cli(*args)
        assert res.returncode == 2, args
        assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_cli_port_in_use_is_one_line_and_exit_1() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        res = cli(
            "--scenario",
            str(SCENARIO),
            "--listen",
            f"udp:127.0.0.1:{s.getsockname()[1]}",
            "--out",
            "127.0.0.1:9",
        )
    assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_cli_runs_the_scenario_and_writes_report_and_trace(tmp_path: Path) -> None:
    report, trace = tmp_path / "r.json", tmp_path / "t.csv"
    out = f"127.0.0.1:{free_udp_port()}"
    res = cli("--scenario", str(SCENARIO), "--listen", "udp:127.0.0.1:0", "--out", out, "--speedup", "50",
              "--duration", "2", "--airborne", "--report", str(report), "--trace", str(trace))  # fmt: skip
    assert res.returncode == 0, res.stderr
    r = json.loads(report.read_text())
    assert r["scenario"] == "sudden-turn" and r["autopilot"] == "px4" and r["duration_s"] == 2.0
    assert r["modes"] == ["AUTO.LOITER"] and r["setpoints_received"] == 0
    rows = trace.read_text().splitlines()
    assert len(rows) == 1 + 101 and rows[0].startswith("t_s,mode,armed")


def test_listen_and_out_take_the_apps_url_spelling_too() -> None:
    # issue 21: `sim-bridge --listen udp:HOST:PORT` against `companion --connect udpin://HOST:PORT`.
    from sim_bridge.server import parse_listen, parse_out

    assert (
        parse_listen("udpin://127.0.0.1:14580")
        == parse_listen("udp:127.0.0.1:14580")
        == ("udp", "127.0.0.1", 14580)
    )
    assert parse_listen("tcp://0.0.0.0:5760") == ("tcp", "0.0.0.0", 5760)
    assert parse_out("udpout://127.0.0.1:14540") == parse_out("127.0.0.1:14540") == ("127.0.0.1", 14540)
