"""The plant's gimbal manager and parameters, as PX4 and ArduCopter offer them: the gimbal
announced on request (GIMBAL_MANAGER_INFORMATION) only when the scenario's camera is on one,
and the autopilot's parameters read with PARAM_REQUEST_READ / _LIST (pymavlink, and MAVSDK's
param plugin as an independent client)."""

from __future__ import annotations

import asyncio
import math
from dataclasses import replace
from typing import Any

import pytest
from mavlink_peer import SCENARIO, MavClient, mavlink, mavsdk_on_plant, of
from mavsdk.asyncio.plugins.param import ParamAsync

from sim_bridge import Plant, PlantConfig, load_scenario
from sim_bridge.scenario import Scenario

GIMBAL_MANAGER_INFORMATION = 280


def scenario(gimbal: bool = True, max_accel: float | None = None) -> Scenario:
    sc = load_scenario(SCENARIO)
    sc = replace(sc, camera=replace(sc.camera, gimbal=gimbal))
    if max_accel is not None:
        limits = replace(sc.vehicle.limits, max_accel=max_accel)
        sc = replace(sc, vehicle=replace(sc.vehicle, limits=limits))
    return sc


async def started(sc: Scenario, autopilot: str) -> tuple[Plant, MavClient, asyncio.Task[Any]]:
    client = await MavClient.udp()
    cfg = PlantConfig(
        autopilot=autopilot, listen="udp:127.0.0.1:0", out=(f"127.0.0.1:{client.port}",), speedup=8.0
    )
    plant = Plant(sc, cfg)
    await plant.start()
    client._remote = ("127.0.0.1", plant.bound_port)
    run = asyncio.create_task(plant.run_until_done())
    await client.wait_for(of("HEARTBEAT", 1))
    return plant, client, run


async def stop(plant: Plant, client: MavClient, run: asyncio.Task[Any]) -> None:
    run.cancel()
    await plant.stop()
    client.close()


def param_request(client: MavClient, name: str, index: int = -1) -> None:
    client.send(client.mav.param_request_read_encode(1, 1, name.encode(), index))


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_a_camera_on_a_gimbal_is_announced_by_the_autopilots_gimbal_manager(autopilot: str) -> None:
    plant, client, run = await started(scenario(gimbal=True), autopilot)
    try:
        mark = len(client.log)
        client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, GIMBAL_MANAGER_INFORMATION)
        assert await client.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, mark) == mavlink.MAV_RESULT_ACCEPTED
        info = await client.wait_for(of("GIMBAL_MANAGER_INFORMATION", 1), start=mark)
        assert info.gimbal_device_id == mavlink.MAV_COMP_ID_GIMBAL
        assert info.cap_flags & mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
        assert info.pitch_min < -math.radians(80.0) and info.pitch_max > 0.0
        await client.wait_for(of("GIMBAL_DEVICE_ATTITUDE_STATUS", mavlink.MAV_COMP_ID_GIMBAL), start=mark)
        client.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 245, 190, -1, -1)
        ack = await client.ack(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, mark)
        assert ack == mavlink.MAV_RESULT_ACCEPTED
    finally:
        await stop(plant, client, run)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_a_fixed_camera_has_no_gimbal_on_the_link_and_gimbal_commands_are_refused(
    autopilot: str,
) -> None:
    plant, client, run = await started(scenario(gimbal=False), autopilot)
    try:
        mark = len(client.log)
        client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, GIMBAL_MANAGER_INFORMATION)
        assert await client.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, mark) == mavlink.MAV_RESULT_UNSUPPORTED
        client.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 245, 190, -1, -1)
        ack = await client.ack(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, mark)
        assert ack == mavlink.MAV_RESULT_UNSUPPORTED
        pan0 = plant.gimbal.pose.pan
        client.send(client.mav.gimbal_manager_set_pitchyaw_encode(1, 1, 0, 0, -0.5, 1.0, math.nan, math.nan))
        # two seconds of heartbeats later: none from a gimbal, no gimbal attitude, the mount as it was
        t0 = plant.clock.t_s
        await plant.wait_until(lambda p: p.clock.t_s > t0 + 2.0, 10)
        since = client.log[mark:]
        assert not [m for m in since if m.get_srcComponent() == mavlink.MAV_COMP_ID_GIMBAL]
        assert not [m for m in since if m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS"]
        assert plant.gimbal.pose.pan == pan0
    finally:
        await stop(plant, client, run)


@pytest.mark.parametrize(
    ("autopilot", "name", "value"),
    [("px4", "MPC_TILTMAX_AIR", math.degrees(math.atan2(3.0, 9.80665))), ("ardupilot", "WPNAV_ACCEL", 300.0)],
)
async def test_parameters_are_read_by_name_and_by_index_and_an_unknown_name_gets_no_answer(
    autopilot: str, name: str, value: float
) -> None:
    plant, client, run = await started(scenario(max_accel=3.0), autopilot)
    try:
        mark = len(client.log)
        param_request(client, "NO_SUCH_PARAM")
        param_request(client, name)
        got = await client.wait_for(of("PARAM_VALUE", 1), start=mark)
        assert got.param_id == name and got.param_value == pytest.approx(value, rel=1e-6)
        assert got.param_type == mavlink.MAV_PARAM_TYPE_REAL32 and got.param_count == len(plant.params)
        mark = len(client.log)
        param_request(client, "", got.param_index)
        again = await client.wait_for(of("PARAM_VALUE", 1), start=mark)
        assert again.param_id == name
        mark = len(client.log)
        client.send(client.mav.param_request_list_encode(1, 1))
        values: list = []  # wait_for scans each message once, in order: the answers counted

        def last_value(m: object) -> bool:
            return of("PARAM_VALUE", 1)(m) and (values.append(m) or len(values) == got.param_count)

        await client.wait_for(last_value, start=mark)
        listed = {m.param_id: m.param_value for m in client.log[mark:] if m.get_type() == "PARAM_VALUE"}
        assert listed == pytest.approx(plant.params)
    finally:
        await stop(plant, client, run)


async def test_mavsdks_param_plugin_reads_the_px4_plants_limits() -> None:
    async with mavsdk_on_plant(scenario(max_accel=3.0), autopilot="px4", speedup=4.0) as (plant, system):
        param = ParamAsync(system)
        assert await param.get_param_float("MPC_XY_VEL_MAX") == pytest.approx(plant.params["MPC_XY_VEL_MAX"])
        tilt = await param.get_param_float("MPC_TILTMAX_AIR")
        assert math.tan(math.radians(tilt)) * 9.80665 == pytest.approx(3.0, rel=1e-5)
