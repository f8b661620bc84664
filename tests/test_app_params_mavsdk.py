"""MAVSDK's param plugin (mavsdk 4.x, a real MAVLink client) against the running app: pointed
at the app's component (select_component(191)), it reads every parameter, sets TRK_R within
range, and is refused an out-of-range one (the app echoes the value kept; MAVSDK, seeing the
old value, sends the set 5 times more and reports TIMEOUT, as it does against an autopilot). Between them, a
small router plays the vehicle: it sends the autopilot's HEARTBEAT (sysid 1, compid 1) to both
and forwards each side's datagrams to the other from one address, as mavlink-router does."""

from __future__ import annotations

import asyncio
import logging
import socket
from dataclasses import replace
from typing import Any

import pytest
from mavlink_peer import free_udp_port, mavsdk_ground_station
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.plugins.param import ParamError, ParamResult, ProtocolVersion
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.assembly import make_app
from companion.config import Config


class Router:
    """The vehicle's side: the autopilot's HEARTBEAT at 2 Hz, and datagrams passed both ways."""

    def __init__(self, app_port: int, gcs_port: int) -> None:
        self.app, self.gcs = ("127.0.0.1", app_port), ("127.0.0.1", gcs_port)
        self.to_app = self._socket()  # what the app sees: the autopilot's one address
        self.to_gcs = self._socket()
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    @staticmethod
    def _socket() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        return s

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        loop.add_reader(self.to_app.fileno(), self._pass, self.to_app, self.to_gcs, self.gcs)
        loop.add_reader(self.to_gcs.fileno(), self._pass, self.to_gcs, self.to_app, self.app)
        try:
            while True:
                hb = self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, 12, 0, 0, 4).pack(self.mav)
                self.to_app.sendto(hb, self.app)
                self.to_gcs.sendto(hb, self.gcs)
                await asyncio.sleep(0.5)
        finally:
            loop.remove_reader(self.to_app.fileno())
            loop.remove_reader(self.to_gcs.fileno())
            self.to_app.close()
            self.to_gcs.close()

    @staticmethod
    def _pass(src: socket.socket, dst: socket.socket, to: Any) -> None:
        try:
            while True:
                dst.sendto(src.recv(65536), to)
        except (BlockingIOError, ConnectionRefusedError):
            pass


async def test_mavsdk_param_plugin_reads_and_sets_the_apps_parameters(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="companion")
    cfg = Config()
    cfg = replace(cfg, vehicle=replace(cfg.vehicle, connect="udpin://127.0.0.1:0", altitude_m=12.0))
    app = make_app(cfg, live=False)
    app_task = asyncio.create_task(app.run())
    await asyncio.wait_for(app.started.wait(), 10.0)
    gcs_port = free_udp_port()
    router = Router(app.backend.vehicle.transport.local_address[1], gcs_port)  # type: ignore[attr-defined]
    router_task = asyncio.create_task(router.run())
    try:
        async with mavsdk_ground_station(gcs_port) as system:
            param = ParamAsync(system)
            # MAVSDK's ParamImpl::select_component sets the component, then returns
            # Result::Unknown whatever happens (MAVSDK's source): that one is not a failure.
            try:
                await param.select_component(191, ProtocolVersion.V1)
            except ParamError as exc:
                assert exc.result == ParamResult.UNKNOWN, exc
            everything = await asyncio.wait_for(param.get_all_params(), 30.0)
            floats = {p.name: p.value for p in everything.float_params}
            want = {"TRK_R": 10.0, "TRK_R_MAX": 5.0, "TRK_ALT": 12.0, "TRK_FA": 180.0, "TRK_FA_K": 0.0}
            assert floats == want
            assert await param.get_param_float("TRK_ALT") == 12.0
            await param.set_param_float("TRK_R", 14.0)
            assert await param.get_param_float("TRK_R") == 14.0
            with pytest.raises(ParamError) as refused:
                await param.set_param_float("TRK_R", 5000.0)
            # The value kept, echoed: MAVSDK sends the set again 5 times, then gives up (TIMEOUT)
            assert refused.value.result == ParamResult.TIMEOUT
            assert await param.get_param_float("TRK_R") == 14.0
    finally:
        router_task.cancel()
        app.stop.set()
        await asyncio.wait_for(app_task, 10.0)
    assert app.tracker.ground_params.wanted["TRK_R"] == 14.0
    said = [r.getMessage() for r in caplog.records]
    assert "TRK_R 10 -> 14 m at 1 m/s" in said and "TRK_R=5000 refused: range 0.5..1000 m" in said
