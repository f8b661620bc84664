"""The autopilot's limit parameters as bounds on what the app commands, and the config's
[limits] lowered to them with a warning naming both (companion.control.autopilot_limits)."""

from __future__ import annotations

import math

import pytest

from companion.control.autopilot_limits import AutopilotEnvelope, envelope, fly_within
from companion.control.limits import LimitParams
from companion.values import GRAVITY_M_S2


def test_px4_bounds_speed_by_mpc_xy_vel_max_accel_by_the_tilt_and_yaw_rate_by_mc_yawrate_max() -> None:
    env = envelope("px4", {"MPC_XY_VEL_MAX": 12.0, "MPC_TILTMAX_AIR": 45.0, "MC_YAWRATE_MAX": 200.0})
    assert env.max_speed_m_s is not None and env.max_speed_m_s.value == 12.0
    assert env.max_accel_m_s2 is not None and env.max_accel_m_s2.value == pytest.approx(GRAVITY_M_S2)
    assert env.max_yaw_rate_rad_s is not None and env.max_yaw_rate_rad_s.value == pytest.approx(
        math.radians(200)
    )
    assert env.jerk_xy_m_s3 is None


def test_ardupilot_bounds_accel_by_the_lower_of_wpnav_accel_and_angle_max_and_no_speed() -> None:
    env = envelope(
        "ardupilot", {"WPNAV_ACCEL": 250.0, "ANGLE_MAX": 3000.0, "PSC_JERK_XY": 5.0, "ATC_RATE_Y_MAX": 0.0}
    )
    assert env.max_accel_m_s2 is not None and env.max_accel_m_s2.value == pytest.approx(2.5)
    assert env.max_accel_m_s2.said_by == "WPNAV_ACCEL 250 cm/s^2"
    steep = envelope("ardupilot", {"WPNAV_ACCEL": 900.0, "ANGLE_MAX": 2000.0})
    assert steep.max_accel_m_s2 is not None
    assert steep.max_accel_m_s2.value == pytest.approx(GRAVITY_M_S2 * math.tan(math.radians(20.0)))
    assert env.max_speed_m_s is None  # GUIDED flies any commanded speed
    assert env.max_yaw_rate_rad_s is None  # ATC_RATE_Y_MAX 0: no bound
    assert env.jerk_xy_m_s3 is not None and env.jerk_xy_m_s3.value == 5.0


def test_an_unknown_flavour_or_no_parameters_bound_nothing() -> None:
    assert envelope("other", {"WPNAV_ACCEL": 250.0}) == AutopilotEnvelope()
    assert envelope("px4", {}) == AutopilotEnvelope()


def test_a_configured_accel_above_the_autopilots_is_what_the_vehicle_flies_with_a_warning_naming_both() -> (
    None
):
    mine = LimitParams(max_accel_m_s2=4.0, max_speed_m_s=12.0)
    commanded, flown, warnings = fly_within(mine, envelope("ardupilot", {"WPNAV_ACCEL": 250.0}))
    assert flown.max_accel_m_s2 == pytest.approx(2.5) and flown.max_speed_m_s == 12.0
    assert commanded == mine  # the autopilot shapes the acceleration itself: not slewed twice
    assert warnings == [
        "limits.max_accel_m_s2 = 4 is above what the autopilot flies (WPNAV_ACCEL 250 cm/s^2: 2.5 m/s^2);"
        " flying with 2.5 m/s^2"
    ]


def test_limits_within_the_autopilots_are_kept_as_configured() -> None:
    mine = LimitParams(max_accel_m_s2=4.0, max_speed_m_s=10.0, max_yaw_rate_rad_s=math.radians(60.0))
    env = envelope("px4", {"MPC_XY_VEL_MAX": 12.0, "MPC_TILTMAX_AIR": 45.0, "MC_YAWRATE_MAX": 30.0})
    commanded, flown, warnings = fly_within(mine, env)
    assert commanded == flown
    assert flown.max_speed_m_s == 10.0 and flown.max_accel_m_s2 == 4.0
    assert flown.max_yaw_rate_rad_s == pytest.approx(math.radians(30.0))
    assert len(warnings) == 1 and warnings[0].startswith("limits.max_yaw_rate_deg_s = 60 ")
