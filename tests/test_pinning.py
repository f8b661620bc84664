"""Who is heard, over real UDP sockets (no plant): detections and gimbal attitude on the vehicle
link only from the autopilot's pinned address, a --detections link only from its one sender
(configured or first), strangers counted by reason, logged once and sent nothing; both
backends, the mavsdk one through its raw:// connection behind the app's own link. And a
refused command is reported when its last refusal arrives, not one back-off later."""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import time
from dataclasses import replace
from typing import Any

os.environ["MAVLINK20"] = "1"
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion import events as ev
from companion.assembly import make_backend
from companion.commands import cli
from companion.config import Config
from companion.mavlink.backend import LinkBackend
from companion.mavlink.flavours import flavour_named

PX4, ARDUPILOT = 12, 3  # MAV_AUTOPILOT_*
BACKENDS = ("pymavlink", "mavsdk")


class Peer:
    """A UDP socket on 127.0.0.1 packing as sysid/compid; keeps what it was sent."""

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])
        self.parser = mavlink.MAVLink(None)
        self.got: list[Any] = []

    def send(self, msg: Any, port: int, compid: int | None = None) -> None:
        if compid is not None:
            self.mav.srcComponent = compid
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", port))

    def drain(self) -> list[Any]:
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return self.got
            self.got += self.parser.parse_buffer(data) or []

    async def receive(self, timeout_s: float = 10.0) -> Any:
        """The next message sent to it."""
        loop = asyncio.get_running_loop()
        while not self.drain():
            data = await asyncio.wait_for(loop.sock_recv(self.sock, 65536), timeout_s)
            self.got += self.parser.parse_buffer(data) or []
        return self.got.pop(0)

    def close(self) -> None:
        self.sock.close()


def image_status(mav: Any, x: float = 0.5) -> Any:
    return mav.camera_tracking_image_status_encode(1, 1, 1, x, 0.5, 0, 0, 0, 0, 0)


def gimbal_status(mav: Any) -> Any:
    return mav.gimbal_device_attitude_status_encode(0, 0, 1000, 32, (1.0, 0.0, 0.0, 0.0), 0, 0, 0, 0)


def heartbeat(mav: Any, autopilot: int = PX4) -> Any:
    return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, autopilot, 0, 0, 4)


class Collected:
    def __init__(self) -> None:
        self.events: list[ev.Event] = []
        self.changed = asyncio.Event()

    def __call__(self, e: ev.Event, wall_s: float) -> None:
        self.events.append(e)
        self.changed.set()

    async def until(self, kind: type, n: int = 1, timeout_s: float = 20.0) -> None:
        async def wait() -> None:
            while sum(isinstance(e, kind) for e in self.events) < n:
                self.changed.clear()
                await self.changed.wait()

        await asyncio.wait_for(wait(), timeout_s)


async def started(cfg: Config, backend: str, detections: str | None = None) -> tuple[LinkBackend, Collected]:
    cfg = replace(cfg, vehicle=replace(cfg.vehicle, connect="udpin://127.0.0.1:0"))
    b = make_backend(cfg, backend, cfg.vehicle.connect, detections, None)
    assert isinstance(b, LinkBackend)
    got = Collected()
    await b.start(got)
    return b, got


def port_of(link: Any) -> int:
    return int(link.transport.local_address[1])


@pytest.mark.parametrize("backend", BACKENDS)
async def test_detections_from_another_address_with_the_camera_ids_are_dropped_and_logged_once(
    backend: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, logger="companion")
    b, got = await started(Config(), backend)
    autopilot, stranger = Peer(1, 1), Peer(1, 100)
    port = port_of(b.vehicle)
    try:
        autopilot.send(heartbeat(autopilot.mav), port)
        await got.until(ev.Heartbeat)
        for _ in range(5):
            stranger.send(image_status(stranger.mav), port, compid=100)
            stranger.send(gimbal_status(stranger.mav), port, compid=154)
            stranger.send(heartbeat(stranger.mav), port, compid=1)  # claims the autopilot, too
        autopilot.send(image_status(autopilot.mav, 0.25), port, compid=100)  # routed by the autopilot
        await got.until(ev.ImageDetection)
        autopilot.send(heartbeat(autopilot.mav), port, compid=1)
        await autopilot.receive()  # the app talks to the autopilot...
        counters = b.counters()
    finally:
        await b.close()
        autopilot.close()
    assert stranger.drain() == []  # ...and to nobody else
    stranger.close()
    dets = [e for e in got.events if isinstance(e, ev.ImageDetection)]
    assert [d.point_x for d in dets] == [0.25]
    assert not any(isinstance(e, ev.GimbalAttitude) for e in got.events)
    assert counters["rx_detection_wrong_address"] == 10
    assert counters["rx_wrong_address"] == 5  # its HEARTBEATs
    logged = [r.getMessage() for r in caplog.records if f":{stranger.port}" in r.getMessage()]
    assert len(logged) == 1 and "not the autopilot's address" in logged[0]


@pytest.mark.parametrize("configured", [True, False], ids=["peer-configured", "first-sender"])
async def test_a_detections_link_takes_one_sender_only_and_sends_nothing_to_the_others(
    configured: bool, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, logger="companion")
    camera, stranger = Peer(1, 100), Peer(1, 100)
    cfg = Config()
    if configured:
        cfg = replace(cfg, detections=replace(cfg.detections, peer=f"127.0.0.1:{camera.port}"))
    b, got = await started(cfg, "pymavlink", "udpin://127.0.0.1:0")
    assert b.det_link is not None
    port = port_of(b.det_link)
    try:
        if configured:
            for _ in range(3):  # it writes first: with a configured peer that does not matter
                stranger.send(image_status(stranger.mav, 0.9), port)
        camera.send(image_status(camera.mav, 0.1), port)
        await got.until(ev.ImageDetection)
        for _ in range(3):
            stranger.send(image_status(stranger.mav, 0.9), port)
        camera.send(image_status(camera.mav, 0.2), port)
        await got.until(ev.ImageDetection, 2)
        assert (await camera.receive()).get_type() == "HEARTBEAT"  # the app's 1 Hz HEARTBEAT
        counters = b.counters()
    finally:
        await b.close()
        camera.close()
    assert stranger.drain() == []
    stranger.close()
    assert [e.point_x for e in got.events if isinstance(e, ev.ImageDetection)] == pytest.approx([0.1, 0.2])
    assert counters["detections_rx_wrong_address"] == (6 if configured else 3)
    assert len([r for r in caplog.records if f":{stranger.port}" in r.getMessage()]) == 1


def test_a_detections_peer_without_a_udpin_detections_link_is_one_line_and_exit_2(
    tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    conf = tmp_path / "c.toml"
    conf.write_text('[detections]\npeer = "127.0.0.1:14601"\n')
    assert cli.main(["run", "--config", str(conf), "--connect", "udpin://127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "detections.peer" in err and "no --detections link" in err
    detections = ["--detections", "udpout://127.0.0.1:14601"]
    assert cli.main(["run", "--config", str(conf), "--connect", "udpin://127.0.0.1:0", *detections]) == 2
    assert "only for a udpin --detections link" in capsys.readouterr().err
    conf.write_text('[detections]\npeer = "14601"\n')
    assert cli.main(["run", "--config", str(conf), "--connect", "udpin://127.0.0.1:0"]) == 2
    assert 'expected "" or "host:port"' in capsys.readouterr().err


@pytest.mark.parametrize(
    ("backend", "autopilot"), [("pymavlink", "px4"), ("pymavlink", "ardupilot"), ("mavsdk", "ardupilot")]
)
async def test_a_refused_mode_is_reported_when_the_last_refusal_arrives_not_a_back_off_later(
    backend: str, autopilot: str
) -> None:
    timeout_s = 2.0
    cfg = Config()
    cfg = replace(cfg, tracker=replace(cfg.tracker, command_retries=1, command_timeout_s=timeout_s))
    b, got = await started(cfg, backend)
    ap = Peer(1, 1)
    port = port_of(b.vehicle)
    mav_autopilot = PX4 if autopilot == "px4" else ARDUPILOT
    refusals: list[float] = []

    async def autopilot_side() -> None:
        """HEARTBEAT at 1 Hz; DENIED to every DO_SET_MODE, the moment it arrives."""
        last_hb = -1.0
        while True:
            if time.monotonic() - last_hb >= 1.0:
                ap.send(heartbeat(ap.mav, mav_autopilot), port)
                last_hb = time.monotonic()
            try:
                msg = await asyncio.wait_for(ap.receive(), 1.0)
            except TimeoutError:
                continue
            if msg.get_type() == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                ap.send(ap.mav.command_ack_encode(msg.command, mavlink.MAV_RESULT_DENIED, 0, 0, 1, 191), port)
                refusals.append(time.monotonic())

    side = asyncio.get_running_loop().create_task(autopilot_side())
    try:
        await got.until(ev.Heartbeat)
        ok, reason = await b.set_mode(flavour_named(autopilot), "offboard")
        reported = time.monotonic()
    finally:
        side.cancel()
        await b.close()
        ap.close()
    assert not ok and "DENIED" in reason
    assert len(refusals) == 2  # the first try and its one retry
    assert refusals[1] - refusals[0] >= timeout_s  # the back-off before the retry is kept
    assert reported - refusals[1] < 0.5 * timeout_s  # was: one more back-off after the last


async def test_the_mavsdk_backend_gives_a_stranger_claiming_the_autopilot_nothing() -> None:
    """MAVSDK's own udpin server sends to every sender with the vehicle's sysid (tried: 11
    datagrams to one in 4 s); behind the app's link it sends only to the autopilot's address."""
    b, got = await started(Config(), "mavsdk")
    autopilot, stranger = Peer(1, 1), Peer(1, 1)
    port = port_of(b.vehicle)
    try:
        autopilot.send(heartbeat(autopilot.mav), port)
        await got.until(ev.Heartbeat)
        for k in range(3):
            stranger.send(heartbeat(stranger.mav), port, compid=1)
            stranger.send(image_status(stranger.mav), port, compid=100)
            stranger.send(heartbeat(stranger.mav), port, compid=1)
            autopilot.send(heartbeat(autopilot.mav), port)
            await got.until(ev.Heartbeat, k + 2)  # the autopilot's: what came before it is read
        await autopilot.receive()  # MAVSDK talks to the autopilot...
        counters = b.counters()
    finally:
        await b.close()
        autopilot.close()
    assert stranger.drain() == []  # ...and to nobody else
    stranger.close()
    assert counters["rx_wrong_address"] == 6 and counters["rx_detection_wrong_address"] == 3
    assert not any(isinstance(e, ev.ImageDetection) for e in got.events)


@pytest.mark.parametrize("backend", BACKENDS)
async def test_a_pinned_autopilot_address_is_the_only_one_even_when_a_stranger_speaks_first(
    backend: str,
) -> None:
    # issue 21: `companion demo` beside a PX4 SITL took the SITL (it spoke first on 14540).
    plant, sitl = Peer(), Peer()
    try:
        cfg = replace(Config(), vehicle=replace(Config().vehicle, connect="udpin://127.0.0.1:0"))
        b = make_backend(cfg, backend, cfg.vehicle.connect, None, None)
        assert isinstance(b, LinkBackend)
        b.pin_vehicle_peer(("127.0.0.1", plant.port))
        got = Collected()
        await b.start(got)
        try:
            port = port_of(b.vehicle)
            sitl.send(heartbeat(sitl.mav), port)  # first, and then the pinned one
            plant.send(heartbeat(plant.mav), port)
            await got.until(ev.Heartbeat)
            assert b.vehicle.peer == ("127.0.0.1", plant.port)
            assert b.drops["rx_wrong_address"] == 1
            assert sum(isinstance(e, ev.Heartbeat) for e in got.events) == 1
        finally:
            await b.close()
    finally:
        plant.close()
        sitl.close()


async def test_a_flight_is_never_taken_by_a_vehicle_already_sending_to_the_apps_port(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from flights import paper_config, short_turn
    from mavlink_peer import free_udp_port

    from companion.evaluation.flight import Flight, fly
    from sim_bridge import Plant

    app_port = free_udp_port()
    sitl = Peer()
    plant_start = Plant.start

    async def start_after_the_sitl(plant: Plant, *args: Any, **kw: Any) -> None:
        # A PX4 SITL on the app's port speaks first: its HEARTBEAT is in the app's socket
        # before anything the plant sends (one queue), the order a SITL already running gives.
        sitl.send(heartbeat(sitl.mav), app_port)
        await plant_start(plant, *args, **kw)

    monkeypatch.setattr(Plant, "start", start_after_the_sitl)
    try:
        flight = Flight(short_turn(12.0), paper_config(), "px4", lockstep=True, app_port=app_port)
        result = await fly(flight)
    finally:
        sitl.close()
    b = result.app.backend
    assert b.vehicle.peer == ("127.0.0.1", result.plant.bound_port)
    assert b.drops["rx_wrong_address"] >= 1
    assert result.report["offboard_fraction"] > 0.9, result.report
