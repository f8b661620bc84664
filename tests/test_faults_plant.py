"""The plant's side of issue 7: the PX4 flavour's readiness as real PX4 SITL reports it, and
the refused-modes switch the fault tests use."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
from mavlink_peer import TLOG_PX4, MavClient, px4_plant
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


def recorded_prearm_onset_s() -> float:
    """Seconds from the recording's first SYS_STATUS to the first with PREARM_CHECK healthy."""
    log = mavutil.mavlink_connection(str(TLOG_PX4))
    t0 = None
    while (m := log.recv_match(type="SYS_STATUS")) is not None:
        t0 = m._timestamp if t0 is None else t0
        if m.onboard_control_sensors_health & PREARM:
            return m._timestamp - t0
    raise AssertionError("the recording never reports PREARM_CHECK")


async def test_px4_flavour_reports_prearm_check_healthy_from_7_s_like_the_recording() -> None:
    client = await MavClient.udp()
    plant = await px4_plant(client.port, speedup=20.0, duration_s=9.0)
    try:
        await plant.run_until_done()
        await client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms == 9000)
    finally:
        await plant.stop()
        client.close()
    status = [m for m in client.log if m.get_type() == "SYS_STATUS"]
    stamps = [m.time_boot_ms for m in client.log if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(status) >= 8 and stamps[-1] == 9000
    healthy = [bool(m.onboard_control_sensors_health & PREARM) for m in status]
    assert healthy[:7] == [False] * 7 and healthy[-1]
    assert not any(m.onboard_control_sensors_present & PREARM for m in status)  # as PX4: health only
    assert abs(recorded_prearm_onset_s() - 7.0) < 0.5


async def test_a_refused_mode_is_denied_with_a_statustext_and_the_mode_unchanged() -> None:
    client = await MavClient.udp()
    plant = await px4_plant(client.port, start_airborne=True)
    assert plant.bound_port is not None
    client._remote = ("127.0.0.1", plant.bound_port)
    plant.autopilot.refused_modes = {"AUTO.RTL"}
    try:
        client.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        assert await client.ack(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mavlink.MAV_RESULT_DENIED
    finally:
        await plant.stop()
        client.close()
    assert plant.autopilot.mode == "AUTO.LOITER"
    assert "AUTO.RTL refused" in [text for _, text in plant.autopilot.texts]
