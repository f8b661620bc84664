"""The autopilots' calibrated inner loops, pure: each asserts a measured fact of its SITL recording
(tests/data/*-body-steps.facts.json, README there). The whole recorded profile over MAVLink is
tests/test_plant_conformance.py."""

from __future__ import annotations

import math

import pytest

from sim_bridge.autopilot.timing import ARDUPILOT_SITL, PX4_SIH, StreamTiming
from sim_bridge.models.ardupilot_multirotor import ArduCopterMultirotor
from sim_bridge.models.px4_multirotor import SIH_KDV, SIH_MASS, Px4Multirotor
from sim_bridge.models.vehicle import (
    GRAVITY_M_S2,
    AirframeLimits,
    InnerLoop,
    Rotation,
    Vehicle,
    VehicleState,
    VelocityDemand,
)


def fly(loop: InnerLoop, timing: StreamTiming, seconds: float, demand: VelocityDemand, k0: int = 0) -> list:
    """Steps on the flavour's state schedule; one row (t, speed, accel, state copy) per step."""
    rows = []
    st = loop.vehicle.state
    k = k0
    t = timing.state_time_s(k)
    while t < timing.state_time_s(k0) + seconds - 1e-9:
        v0 = (st.vn, st.ve)
        dt = timing.step_s(k)
        loop.step(demand, dt)
        k += 1
        t = timing.state_time_s(k)
        accel = math.hypot(st.vn - v0[0], st.ve - v0[1]) / dt
        rows.append(
            (t, math.hypot(st.vn, st.ve), accel, VehicleState(**{f: getattr(st, f) for f in st.__slots__}))
        )
    return rows


def px4(limits: AirframeLimits | None = None, seed: int = 0) -> Px4Multirotor:
    return Px4Multirotor(Vehicle(VehicleState(), limits, seed))


def arducopter(limits: AirframeLimits | None = None) -> ArduCopterMultirotor:
    return ArduCopterMultirotor(Vehicle(VehicleState(), limits))


def test_the_rotation_turns_thrust_and_rates_as_zyx_euler_angles_do() -> None:
    roll, pitch, yaw = math.radians(10.0), math.radians(-20.0), math.radians(30.0)
    rot = Rotation(roll, pitch, yaw)
    # Pitched nose down and rolled right, facing 30 deg: thrust (along -z) points forward-right.
    zx, zy, zz = rot.z_axis()
    fwd = -(math.cos(yaw) * zx + math.sin(yaw) * zy)
    right = -(-math.sin(yaw) * zx + math.cos(yaw) * zy)
    assert fwd / zz == pytest.approx(math.tan(-pitch)) and right > 0.0
    assert rot.to_body(*rot.z_axis()) == pytest.approx((0.0, 0.0, 1.0))
    assert Rotation(0.0, 0.0, math.pi / 2).to_body(1.0, 0.0, 0.0) == pytest.approx((0.0, -1.0, 0.0))
    assert Rotation(0.0, 0.0, 1.0).euler_rates(0.1, 0.2, 0.3) == pytest.approx((0.1, 0.2, 0.3))
    # Banked 30 deg in a level turn: a body z rate r turns the heading at r / cos(roll).
    assert Rotation(math.radians(30.0), 0.0, 0.0).euler_rates(0.0, 0.5, 0.866)[2] == pytest.approx(
        1.0, abs=1e-3
    )


def test_px4_offboard_velocity_step_is_unshaped_and_tilt_limited() -> None:
    # Recorded: peak 8.64 m/s^2 at pitch 47.8 deg, t90 1.49 s (host time; x 0.981 on PX4's).
    rows = fly(px4(), PX4_SIH, 4.0, VelocityDemand(vn=8.0))
    peak = max(a for _, _, a, _ in rows)
    assert 7.5 < peak < GRAVITY_M_S2 * math.tan(math.radians(45.0))
    assert 44.0 < max(-math.degrees(s.pitch) for *_, s in rows) < 50.0
    t90 = next(t for t, v, _, _ in rows if v >= 7.2)
    assert t90 == pytest.approx(1.49 * 0.981, abs=0.15)


def test_px4_cruise_pitch_balances_the_sih_drag() -> None:
    rows = fly(px4(), PX4_SIH, 8.0, VelocityDemand(vn=8.0))
    st = rows[-1][3]
    assert st.vn == pytest.approx(8.0, abs=0.05)
    assert -st.pitch == pytest.approx(
        math.atan(SIH_KDV / SIH_MASS * 8.0 / GRAVITY_M_S2), abs=math.radians(0.5)
    )


def test_px4_speed_is_bounded_by_mpc_xy_vel_max_and_max_accel_sets_the_tilt_limit() -> None:
    rows = fly(px4(), PX4_SIH, 8.0, VelocityDemand(vn=15.0))
    assert 11.7 < rows[-1][1] <= 12.0  # recorded 11.85 in the 12 m/s probe (MPC_XY_VEL_MAX 12)
    rows = fly(px4(AirframeLimits(max_accel=3.0)), PX4_SIH, 4.0, VelocityDemand(vn=8.0))
    assert max(-math.degrees(s.pitch) for *_, s in rows) < math.degrees(math.atan(3.0 / GRAVITY_M_S2)) + 2.0
    assert 2.5 < max(a for _, _, a, _ in rows) < 3.3


def test_px4_yaw_rate_settles_short_of_its_setpoint() -> None:
    rows = fly(px4(), PX4_SIH, 4.0, VelocityDemand(yaw_rate=math.radians(45.0)))
    steady = [math.degrees(s.yaw_rate) for t, _, _, s in rows if t > 2.0]
    assert 40.5 < sum(steady) / len(steady) < 44.5  # recorded 42.4 of 45 deg/s
    assert max(math.degrees(s.yaw_rate) for *_, s in rows) < 46.0  # no overshoot (44.2)


def test_px4_with_vz_zero_does_not_hold_altitude_while_its_reported_vz_stays_near_zero() -> None:
    # Recorded: 9.6 -> 14.6 m in 70 s with vz = 0, the reported vz near 0 (GPS and baro climbed too).
    drift = []
    for seed in (1, 1, 2):
        loop = px4(seed=seed)
        fly(loop, PX4_SIH, 30.0, VelocityDemand())
        st = loop.vehicle.state
        drift.append(st.down + 10.0)
        assert abs(st.vd + loop.vd_error_m_s) < 0.05  # what it reports, and holds at 0
    assert drift[0] == drift[1] != drift[2]  # seeded
    assert max(abs(d) for d in drift) > 0.3


def test_ardupilot_guided_velocity_is_jerk_and_acceleration_limited() -> None:
    # Recorded: t63 2.37 s, t90 3.32 s, peak 2.79 m/s^2 (WPNAV_ACCEL 2.5 plus the PID's share).
    rows = fly(arducopter(), ARDUPILOT_SITL, 6.0, VelocityDemand(vn=8.0))
    assert 2.4 < max(a for _, _, a, _ in rows) < 3.0
    assert max(a for t, _, a, _ in rows if t <= 0.2) < 0.2 * 5.0 + 0.1  # PSC_JERK_XY 5 m/s^3
    assert next(t for t, v, _, _ in rows if v >= 0.63 * 8.0) == pytest.approx(2.37, abs=0.15)
    assert next(t for t, v, _, _ in rows if v >= 0.9 * 8.0) == pytest.approx(3.32, abs=0.15)


def test_ardupilot_top_speed_is_set_by_the_lean_angle_and_altitude_is_held() -> None:
    rows = fly(arducopter(), ARDUPILOT_SITL, 8.0, VelocityDemand(vn=12.0))
    assert 9.5 < rows[-1][1] < 10.3  # recorded 9.9 m/s at ANGLE_MAX 30 deg
    assert max(-math.degrees(s.pitch) for *_, s in rows) < 31.0
    assert max(abs(s.down + 10.0) for *_, s in rows) < 0.05  # recorded: within 3 cm


def test_ardupilot_yaw_rate_step_overshoots_then_settles() -> None:
    rows = fly(arducopter(), ARDUPILOT_SITL, 4.0, VelocityDemand(yaw_rate=math.radians(45.0)))
    rates = [math.degrees(s.yaw_rate) for *_, s in rows]
    assert 50.0 < max(rates) < 58.0  # recorded peak 54.5
    steady = [r for (t, *_), r in zip(rows, rates, strict=True) if t > 2.0]
    assert sum(steady) / len(steady) == pytest.approx(45.0, abs=1.0)  # recorded 45.3


def test_ardupilot_weave_barely_moves_sideways_and_stays_on_the_first_side() -> None:
    loop = arducopter()
    rows: list = []
    k = 0
    for i in range(8):  # vx 6 with vy +5 / -5 alternating every second, +5 first (yaw 0: vy is east)
        rows += fly(loop, ARDUPILOT_SITL, 1.0, VelocityDemand(vn=6.0, ve=5.0 if i % 2 == 0 else -5.0), k)
        k += 50
    east = [s.ve for *_, s in rows]
    # Commanded +-5 m/s; recorded between -0.21 and +1.58 m/s, positive on average.
    assert min(east) > -0.5 and max(east) < 1.8
    assert sum(east) / len(east) > 0.3


def test_ardupilot_max_accel_sets_the_path_acceleration() -> None:
    rows = fly(arducopter(AirframeLimits(max_accel=5.0)), ARDUPILOT_SITL, 5.0, VelocityDemand(vn=8.0))
    assert 4.6 < max(a for _, _, a, _ in rows) < 5.7


@pytest.mark.parametrize(
    ("make", "timing", "limits"),
    [
        (arducopter, ARDUPILOT_SITL, None),  # stock ANGLE_MAX 30 deg: the probe's 9.9 m/s
        (px4, PX4_SIH, AirframeLimits(max_speed=30.0, max_accel=2.0)),  # the tilt, not the speed bound
    ],
)
def test_the_fastest_level_flight_is_where_the_drag_takes_all_the_lean(make, timing, limits) -> None:
    """speed_max_m_s, which the eval's feasibility reads, is the speed the loop really settles
    at when asked for more than it can fly."""
    loop = make(limits)
    rows = fly(loop, timing, 40.0, VelocityDemand(25.0, 0.0, 0.0, 0.0))
    settled = rows[-1][1]
    assert settled == pytest.approx(loop.speed_max_m_s(), rel=0.03)
    assert loop.speed_max_m_s() < 25.0
