"""Lockstep: with a seed and a deterministic client, two runs give the same report."""

from __future__ import annotations

import asyncio
import dataclasses
import math
from typing import Any

from mavlink_peer import BODY_VEL_YAWRATE, SCENARIO, MavClient, free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge import Plant, PlantConfig, load_scenario


class ChaseClient:
    """Steers on the image point it last saw; answers each state at once, stamped with it."""

    def __init__(self, client: MavClient) -> None:
        self.client = client
        self.point: tuple[float, float] | None = None
        self.asked_offboard = False
        client.on_message = self.on_message

    def on_message(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "CAMERA_TRACKING_IMAGE_STATUS":
            self.point = (msg.point_x, msg.point_y)
        elif mtype == "LOCAL_POSITION_NED":
            c = self.client
            if msg.time_boot_ms >= 1500 and not self.asked_offboard:
                self.asked_offboard = True
                c.send(c.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
            vx, r = 0.0, 0.0
            if self.point is not None:
                r = 2.0 * (self.point[0] - 0.5)
                vx = min(max(20.0 * (0.55 - self.point[1]), -3.0), 10.0)
            c.send(
                c.mav.set_position_target_local_ned_encode(
                    msg.time_boot_ms,
                    1,
                    1,
                    mavlink.MAV_FRAME_BODY_NED,
                    BODY_VEL_YAWRATE,
                    0,
                    0,
                    0,
                    vx,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    r,
                )
            )


async def lockstep_run(seed: int, late_client: bool = False) -> dict[str, Any]:
    scenario = dataclasses.replace(load_scenario(SCENARIO), seed=seed, duration_s=12.0, settle_s=3.0)
    port = free_udp_port()
    cfg = PlantConfig(
        autopilot="px4",
        listen="udp:127.0.0.1:0",
        out=(f"127.0.0.1:{port}",),
        lockstep=True,
        answer_timeout_s=2.0 if not late_client else 0.3,  # a timeout would depend on the machine
        start_airborne=True,
    )
    plant = Plant(scenario, cfg)
    await plant.start()
    run = asyncio.create_task(plant.run_until_done())
    client = None
    try:
        if late_client:
            await plant.wait_until(lambda p: p.counters["lockstep_resends"] >= 2, 10)
        client = await MavClient.udp(port)
        ChaseClient(client)
        return await run
    finally:
        run.cancel()
        await plant.stop()
        if client is not None:
            client.close()


def reproducible(report: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in report.items() if k not in ("link", "wall")}


async def test_two_lockstep_runs_with_the_same_seed_give_identical_reports() -> None:
    a = await lockstep_run(seed=1)
    b = await lockstep_run(seed=1)
    assert a["wall"]["lockstep_timeouts"] == 0 and b["wall"]["lockstep_timeouts"] == 0
    assert a["modes"] == ["AUTO.LOITER", "OFFBOARD"] and a["offboard_fraction"] == 1.0
    assert a["detections"]["sent"] > 30 and a["setpoints_received"] == 600
    assert reproducible(a) == reproducible(b)
    # Not identical by construction: another seed draws other pixel noise, and the chase follows it.
    c = await lockstep_run(seed=2)
    assert reproducible(c)["distance_m"] != reproducible(a)["distance_m"]
    lat = a["wall"]["latency_ms"]
    assert lat["n"] == 600 and 0.0 < lat["p50"] <= lat["p99"] and math.isfinite(lat["p99"])


async def test_a_client_that_starts_late_sees_the_same_run() -> None:
    late = await lockstep_run(seed=1, late_client=True)
    assert late["link"]["lockstep_resends"] >= 2 and late["wall"]["lockstep_timeouts"] == 0
    assert reproducible(late) == reproducible(await lockstep_run(seed=1))
