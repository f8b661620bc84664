"""Only the right senders count: vehicle state only from the autopilot's sysid/compid,
detections only from the configured camera component(s), and a stray or hostile sender
writing to the app's udpin port gets nothing and diverts nothing.
"""

from __future__ import annotations

import asyncio
import os
from typing import Any

os.environ["MAVLINK20"] = "1"
from flights import (
    app_port,
    at_plant_time,
    autopilot_codec,
    expect_paper_bounds,
    fly_relayed,
    paper_config,
    short_turn,
)
from mavlink_peer import UdpSocket
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.app import App
from companion.evaluation.bounds import paper_bounds
from sim_bridge import Plant
from sim_bridge.faults import FaultRelay


class Stranger(UdpSocket):
    """A second MAVLink peer on its own UDP port; counts what it is sent."""

    def __init__(self, sysid: int, compid: int) -> None:
        super().__init__()
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def send(self, msg: Any, addr: tuple[str, int]) -> None:
        self.sock.sendto(msg.pack(self.mav), addr)


async def stray_traffic(
    stranger: Stranger, plant: Plant, app: App, heartbeats: list[Any], sent: list[int]
) -> None:
    """From t = 10 s, the stranger writes to the app's port at 50 Hz until the flight ends;
    ``sent`` counts the datagrams."""
    await at_plant_time(plant, 10.0)
    addr = ("127.0.0.1", app_port(app))
    m = stranger.mav
    while True:
        for hb in heartbeats:
            stranger.send(hb, addr)
        stranger.send(m.local_position_ned_encode(0, 300.0, 300.0, -50.0, 9.0, 9.0, 0.0), addr)
        stranger.send(m.camera_tracking_image_status_encode(1, 1, 1, 0.05, 0.05, 0, 0, 0, 0, 0), addr)
        sent.append(len(heartbeats) + 2)
        await asyncio.sleep(0.02)  # the stranger's own 50 Hz


async def test_a_second_sender_on_the_app_port_gets_nothing_and_the_autopilot_gets_every_setpoint() -> None:
    cfg = paper_config()
    gcs = Stranger(255, 190)
    hb = gcs.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)

    sent: list[int] = []

    async def hook(plant: Plant, app: App, relay: FaultRelay) -> None:
        await stray_traffic(gcs, plant, app, [hb], sent)

    try:
        f = await fly_relayed(short_turn(), cfg, hook)
        assert gcs.received() == 0
    finally:
        gcs.close()
    t = f.app.tracker
    assert sum(sent) > 30
    assert f.app.backend.counters()["rx_filtered_source"] >= sum(sent)  # and the plant's camera HBs
    # All reached the plant (but the answer to its very last state, sent after it stopped).
    assert f.report["setpoints_received"] >= t.counters.control_steps - 1
    assert t.mode.value == "TRACK" and t.engaged
    expect_paper_bounds(f.report, paper_bounds(cfg))


async def test_a_spoofed_autopilot_heartbeat_from_another_address_does_not_divert_the_setpoints() -> None:
    cfg = paper_config()
    spoof = Stranger(1, 1)  # claims to be the autopilot, from the wrong address
    hb = spoof.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4)

    sent: list[int] = []

    async def hook(plant: Plant, app: App, relay: FaultRelay) -> None:
        await stray_traffic(spoof, plant, app, [hb], sent)

    try:
        # A diverted stream would leave lockstep steps unanswered: keep their wait short.
        f = await fly_relayed(short_turn(), cfg, hook, answer_timeout_s=0.005)
        assert spoof.received() == 0
    finally:
        spoof.close()
    counters = f.app.backend.counters()
    assert counters["rx_wrong_address"] >= 2 * len(sent)  # its HEARTBEATs and its states
    assert f.app.tracker.mode.value == "TRACK"
    expect_paper_bounds(f.report, paper_bounds(cfg))


async def test_state_from_another_system_and_detections_from_other_components_are_ignored_and_counted() -> (
    None
):
    cfg = paper_config()
    other_vehicle = autopilot_codec(1)
    other_vehicle.srcSystem = 2
    autopilot_as_camera = autopilot_codec(1)  # the autopilot is not a configured camera
    peripheral = autopilot_codec(101)  # MAV_COMP_ID_CAMERA2, not in camera.compids
    injected: list[int] = []
    counted: list[int] = []

    async def hook(plant: Plant, app: App, relay: FaultRelay) -> None:
        await at_plant_time(plant, 10.0)
        before = app.backend.counters()["rx_filtered_source"]
        for k in range(200):
            ms = plant.clock.time_boot_ms
            relay.inject(
                other_vehicle.local_position_ned_encode(ms, 200.0, 0.0, -10.0, 0, 0, 0).pack(other_vehicle)
            )
            relay.inject(other_vehicle.attitude_encode(ms, 0, 0, 3.0, 0, 0, 0).pack(other_vehicle))
            det = autopilot_as_camera.camera_tracking_image_status_encode(1, 1, 1, 0.9, 0.1, 0, 0, 0, 0, 0)
            relay.inject(det.pack(autopilot_as_camera))
            relay.inject(det.pack(peripheral))
            injected.append(k)
            await plant.wait_until(lambda p, ms=ms: p.clock.time_boot_ms > ms, timeout_s=5.0)
        counted.append(app.backend.counters()["rx_filtered_source"] - before)

    f = await fly_relayed(short_turn(), cfg, hook)
    assert counted[0] >= 4 * len(injected)  # plus the plant's own camera/gimbal heartbeats
    assert f.app.tracker.est.counters["outlier"] == 0  # nothing of it reached the filter
    expect_paper_bounds(f.report, paper_bounds(cfg))
