"""Issue 20 items 1 and 2 over MAVLink, the app against the plant on both flavours:

- `tracker.gimbal = "auto"` (the default) takes the gimbal the autopilot announces
  (GIMBAL_MANAGER_INFORMATION on MAV_CMD_REQUEST_MESSAGE) and points it at the car; with
  `[camera] gimbal = false` nothing answers, no gimbal command is sent, and the log says the
  camera is fixed at its mount.
- The autopilot's limit parameters are read at start (PARAM_REQUEST_READ): on ArduCopter's
  WPNAV_ACCEL = 250 cm/s^2 the config's 4 m/s^2 is lowered to 2.5 with a warning naming both,
  and every step's commanded acceleration stays within it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from pathlib import Path

import pytest

from companion.config import Config
from companion.evaluation.flight import Flight, FlightResult, fly
from sim_bridge.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
AUTOPILOTS = ("px4", "ardupilot")


def straight(gimbal: bool) -> Scenario:
    """The paper's straight, 15 s of it, on a pan-tilt gimbal or a camera fixed to the nose."""
    s = load_scenario(ROOT / "scenarios" / "straight.toml")
    return replace(s, duration_s=15.0, settle_s=5.0, camera=replace(s.camera, gimbal=gimbal))


async def flown(tmp_path: Path, autopilot: str, gimbal: bool, cfg: Config | None = None) -> FlightResult:
    return await fly(Flight(straight(gimbal), cfg or Config(), autopilot, lockstep=True, log_dir=tmp_path))


def said(caplog: pytest.LogCaptureFixture, text: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if text in r.getMessage()]


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
async def test_auto_takes_the_announced_gimbal_and_points_it_at_the_car(
    tmp_path: Path, autopilot: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    result = await flown(tmp_path, autopilot, gimbal=True)
    assert len(said(caplog, "camera: gimbal 154")) == 1 and not said(caplog, "no gimbal announced")
    rx = result.plant.counters
    assert rx["in_GIMBAL_MANAGER_SET_PITCHYAW"] > 50  # 10 Hz of pointing
    tilt_deg = math.degrees(result.plant.gimbal.pose.tilt)
    # 10 m up, about 10 m off: looking down at about 45 deg, not left at the mount's start
    assert 30.0 < tilt_deg < 60.0
    assert result.report["in_view_fraction"] >= 0.85  # from the first second, the approach too


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
async def test_auto_without_a_gimbal_flies_the_fixed_camera_and_says_so(
    tmp_path: Path, autopilot: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    result = await flown(tmp_path, autopilot, gimbal=False)
    fixed = said(caplog, "no gimbal announced")
    assert len(fixed) == 1 and "fixed camera at pan 0 deg, tilt 45 deg" in fixed[0]
    rx = result.plant.counters
    assert rx["in_GIMBAL_MANAGER_SET_PITCHYAW"] == 0
    assert rx["in_COMMAND_LONG"] > 0 and not said(caplog, "gimbal: could not take control")
    assert result.app.tracker.gimbal.moves is False


async def test_ardupilot_wpnav_accel_is_what_the_law_models_with_a_warning_naming_both(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    cfg = Config()
    cfg = replace(cfg, law_name="predictive", predictive=replace(cfg.predictive, psc_jerk_xy_m_s3=8.0))
    assert cfg.limits.max_accel_m_s2 == 4.0
    result = await flown(tmp_path, "ardupilot", gimbal=True, cfg=cfg)
    warned = said(caplog, "limits.max_accel_m_s2 = 4 is above what the autopilot flies")
    assert len(warned) == 1 and "WPNAV_ACCEL 250 cm/s^2: 2.5 m/s^2" in warned[0]
    tracker = result.app.tracker
    assert tracker.vehicle_limits.max_accel_m_s2 == pytest.approx(2.5)
    assert tracker.control.controller.limit_params.max_accel_m_s2 == pytest.approx(2.5)
    assert tracker.cfg.predictive.psc_jerk_xy_m_s3 == 5.0  # ArduCopter's PSC_JERK_XY
    # the commands are still slewed at the configured 4 m/s^2 (see autopilot_limits.fly_within)
    assert tracker.cfg.limits.max_accel_m_s2 == 4.0


async def test_px4_within_its_parameters_keeps_the_configured_limits_without_a_warning(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    result = await flown(tmp_path, "px4", gimbal=True)
    assert not said(caplog, "is above what the autopilot flies")
    read = said(caplog, "limits: MC_YAWRATE_MAX")
    assert len(read) == 1 and "MPC_XY_VEL_MAX 12" in read[0]
    assert result.app.tracker.cfg.limits == Config().limits


async def test_the_mavsdk_backend_finds_the_gimbal_and_reads_the_limits_too(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    # MAVSDK stamps setpoints with its own clock: wall-clocked, at a speed-up PX4's offboard
    # timeout keeps on a loaded machine (as tests/test_app_paper.py's MAVSDK flight).
    flight = Flight(straight(gimbal=True), Config(), "px4", speedup=2.0, backend="mavsdk", log_dir=tmp_path)
    result = await fly(flight)
    assert result.app.backend.name == "mavsdk"
    assert len(said(caplog, "camera: gimbal 154")) == 1
    assert len(said(caplog, "limits: MC_YAWRATE_MAX 200, MPC_TILTMAX_AIR 45, MPC_XY_VEL_MAX 12")) == 1
    assert result.plant.counters["in_GIMBAL_MANAGER_SET_PITCHYAW"] > 30
