"""Settings from the ground station (issue 21), over real UDP against the app flown on the plant:
a GCS (sysid 255, pymavlink's own param_request_list_send / param_set_send) behind the
autopilot's address, as ArduPilot's routing or mavlink-router would deliver it (a FaultRelay
injects its bytes on the vehicle link and taps what the app sends back).

- PARAM_REQUEST_LIST to the app's component (and to component 0) is answered with every
  parameter at its configured value; one for the autopilot's component is not the app's;
- PARAM_SET out of range and NaN are refused: PARAM_VALUE of the old value and a STATUSTEXT;
- PARAM_SET TRK_R within range moves the distance the vehicle flies at to the new R (slewed),
  and TRK_ALT the height it holds.

And on the backends alone (both; no plant): who is answered. Only requests from the
autopilot's address addressed to the app, never from another address or the detections link;
the PARAM_VALUE goes out from the app's component.
"""

from __future__ import annotations

import asyncio
import math
import socket
from dataclasses import replace
from typing import Any

import pytest
from flights import ROOT, at_plant_time, fly_relayed, paper_config
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion import events as ev
from companion.actions import SendParam
from companion.assembly import make_backend
from companion.config import Config
from companion.mavlink.backend import LinkBackend
from companion.tracking.ground_params import PARAMS
from sim_bridge import Plant
from sim_bridge.faults import FaultRelay
from sim_bridge.scenario import load_scenario

OWN = (1, 191)


class Injector:
    """pymavlink writes the packed message here: into the app's vehicle link, from the relay."""

    def __init__(self, relay: FaultRelay) -> None:
        self.relay = relay

    def write(self, buf: bytes) -> None:
        self.relay.inject(bytes(buf))


@pytest.mark.parametrize(
    ("law", "autopilot"), [("paper", "px4"), ("predictive", "px4"), ("paper", "ardupilot")]
)
async def test_a_gcs_lists_and_sets_the_apps_parameters_and_the_flown_distance_follows(
    law: str, autopilot: str
) -> None:
    scenario = load_scenario(ROOT / "scenarios" / "straight.toml")
    scenario = replace(scenario, duration_s=40.0, settle_s=10.0)
    cfg = replace(paper_config(), law_name=law)
    # In lockstep on the vehicle's clock: on the wall clock a loaded host's slow solves met the
    # predictive law's solver_budget_ms guard and flew other steps (d 9.63 m at 15 s in make test)
    cfg = replace(cfg, tracker=replace(cfg.tracker, clock="vehicle"))
    assert cfg.law.R == 10.0
    got: list[Any] = []  # PARAM_VALUE and STATUSTEXT from the app's component
    at: dict[str, float] = {}  # the true distance at a few plant times
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True

    def from_app(data: bytes) -> None:
        for m in parser.parse_buffer(data) or []:
            if m.get_type() in ("PARAM_VALUE", "STATUSTEXT") and m.get_srcComponent() == OWN[1]:
                got.append(m)

    def param_values() -> list[Any]:
        return [m for m in got if m.get_type() == "PARAM_VALUE"]

    def values(name: str) -> list[float]:
        return [m.param_value for m in param_values() if m.param_id == name]

    def texts() -> list[str]:
        return [m.text for m in got if m.get_type() == "STATUSTEXT"]

    async def gcs(plant: Plant, app: Any, relay: FaultRelay) -> None:
        relay.client_tap = from_app
        g = mavlink.MAVLink(Injector(relay), srcSystem=255, srcComponent=190)
        await at_plant_time(plant, 12.0)
        g.param_request_list_send(1, 1)  # the autopilot's: not the app's to answer
        g.param_request_list_send(*OWN)
        await at_plant_time(plant, 12.5)
        at["listed"] = len(param_values())
        g.param_request_list_send(1, 0)  # every component of system 1 (QGC's way)
        g.param_request_read_send(*OWN, b"TRK_ALT", -1)
        await at_plant_time(plant, 13.0)
        at["read"] = len(param_values())
        g.param_set_send(*OWN, b"TRK_R", 5000.0, mavlink.MAV_PARAM_TYPE_REAL32)
        g.param_set_send(*OWN, b"TRK_R", math.nan, mavlink.MAV_PARAM_TYPE_REAL32)
        await at_plant_time(plant, 15.0)
        at["d_before"] = plant.truth.distance_m
        at["h_before"] = -plant.truth.vehicle.down
        g.param_set_send(*OWN, b"TRK_R", 15.0, mavlink.MAV_PARAM_TYPE_REAL32)
        g.param_set_send(*OWN, b"TRK_ALT", 14.0, mavlink.MAV_PARAM_TYPE_REAL32)
        await at_plant_time(plant, 17.0)
        at["d_slewing"] = plant.truth.distance_m
        samples = []
        for t in range(32, 40):
            await at_plant_time(plant, float(t))
            samples.append(plant.truth.distance_m)
        at["d_after_min"], at["d_after_max"] = min(samples), max(samples)
        at["h_after"] = -plant.truth.vehicle.down

    flight = await fly_relayed(scenario, cfg, gcs, autopilot=autopilot)
    print(f"{law} on {autopilot}: " + ", ".join(f"{k} {v:.2f}" for k, v in at.items()))  # docs/app.md's
    assert flight.rc == 0
    pv = param_values()
    # the list: every parameter once, at its configured value, REAL32, with index and count
    listed = pv[: at["listed"]]
    assert [(m.param_id, m.param_index, m.param_count, m.param_type) for m in listed] == [
        (p.name, i, len(PARAMS), 9) for i, p in enumerate(PARAMS)
    ]
    assert {m.param_id: m.param_value for m in listed} == {
        "TRK_R": 10.0, "TRK_R_MAX": 5.0, "TRK_ALT": 10.0, "TRK_FA": 180.0, "TRK_FA_K": 0.0
    }  # fmt: skip
    assert at["read"] == 2 * len(PARAMS) + 1  # the broadcast list again, then the read
    assert flight.app.backend.counters()["rx_param_other_component"] == 1  # the autopilot's list
    # refused: the old value echoed, and why
    assert values("TRK_R")[:4] == [10.0, 10.0, 10.0, 10.0]  # two lists, then the two refusals
    assert "TRK_R=5000 refused: range 0.5..1000 m" in texts()
    assert "TRK_R=nan refused: not a number" in texts()
    # accepted: echoed with the new value, and flown there
    assert values("TRK_R")[-1] == 15.0 and "TRK_R 10 -> 15 m at 1 m/s" in texts()
    assert flight.app.tracker.cfg.law.R == 15.0
    # the distance flown moves by the 5 m asked (the predictive law holds a little inside the
    # band, above R), slewed: 2 s after the set it is on its way, not there
    d0 = at["d_before"]
    assert 10.0 - 0.1 < d0 < 10.0 + 1.0, at
    assert d0 + 0.3 < at["d_slewing"] < d0 + 3.5, at
    assert d0 + 4.5 < at["d_after_min"] and at["d_after_max"] < d0 + 5.5, at
    # the height: at once, the climb bounded by the altitude hold as before
    assert abs(at["h_before"] - 10.0) < 0.3 and abs(at["h_after"] - 14.0) < 0.3, at
    assert flight.app.tracker.cfg.vehicle.altitude_m == 14.0


class Peer:
    """A UDP socket on 127.0.0.1 packing as sysid/compid; parses what it is sent."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.parser = mavlink.MAVLink(None)

    def send(self, msg: Any, port: int, sysid: int | None = None, compid: int | None = None) -> None:
        self.mav.srcSystem = sysid if sysid is not None else self.mav.srcSystem
        self.mav.srcComponent = compid if compid is not None else self.mav.srcComponent
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", port))

    async def param_value(self, timeout_s: float = 10.0) -> Any:
        loop = asyncio.get_running_loop()
        async with asyncio.timeout(timeout_s):
            while True:
                data = await loop.sock_recv(self.sock, 65536)
                for m in self.parser.parse_buffer(data) or []:
                    if m.get_type() == "PARAM_VALUE":
                        return m


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
async def test_only_requests_for_the_app_from_the_autopilots_address_are_delivered(backend: str) -> None:
    cfg = Config()
    cfg = replace(cfg, vehicle=replace(cfg.vehicle, connect="udpin://127.0.0.1:0"))
    b = make_backend(cfg, backend, cfg.vehicle.connect, "udpin://127.0.0.1:0", None)
    assert isinstance(b, LinkBackend) and b.det_link is not None
    got: list[ev.Event] = []
    await b.start(lambda e, _t: got.append(e))
    autopilot, stranger, camera = Peer(1, 1), Peer(255, 190), Peer(1, 100)
    port, det_port = b.vehicle.transport.local_address[1], b.det_link.transport.local_address[1]  # type: ignore[attr-defined]
    lst = mavlink.MAVLink_param_request_list_message
    try:
        for _ in range(50):  # until the app has the autopilot (MAVSDK: until it discovered it)
            autopilot.send(autopilot.mav.heartbeat_encode(2, 12, 0, 0, 4), port, 1, 1)
            await asyncio.sleep(0.1)
            if any(isinstance(e, ev.Heartbeat) for e in got) and getattr(b, "_direct_now", True):
                break
        autopilot.send(lst(*OWN), port, 255, 190)  # a GCS routed by the autopilot: delivered
        autopilot.send(lst(1, 0), port, 255, 190)  # every component: delivered
        autopilot.send(lst(1, 1), port, 255, 190)  # the autopilot's: not the app's
        autopilot.send(lst(2, 191), port, 255, 190)  # another system's
        stranger.send(lst(*OWN), port)  # from another address
        camera.send(lst(*OWN), det_port)  # on the detections link
        name = b"TRK_R"
        autopilot.send(mavlink.MAVLink_param_set_message(*OWN, name, math.nan, 9), port, 255, 190)
        for _ in range(50):
            await asyncio.sleep(0.05)
            if sum(isinstance(e, ev.ParamSet) for e in got):
                break
        b.param_value(SendParam("TRK_R", 12.5, 0, 3))
        pv = await autopilot.param_value()
        counters = b.counters()
    finally:
        await b.close()
        for peer in (autopilot, stranger, camera):
            peer.sock.close()
    asked = [e for e in got if isinstance(e, ev.ParamRequestList | ev.ParamSet)]
    assert asked == [ev.ParamRequestList(), ev.ParamRequestList(), ev.ParamSet("TRK_R", None, True)]
    assert counters["rx_param_other_component"] == 2
    assert (pv.get_srcSystem(), pv.get_srcComponent()) == OWN
    assert (pv.param_id, pv.param_value, pv.param_type, pv.param_count, pv.param_index) == (
        "TRK_R",
        12.5,
        9,
        3,
        0,
    )


def follow_angle_deg(plant: Plant) -> float:
    """Where the vehicle sits round the car, from the car's course (PX4's FLW_TGT_FA sense)."""
    v, car = plant.truth.vehicle, plant.truth.target
    beta = math.atan2(v.east - car.east, v.north - car.north)
    return math.degrees(math.remainder(beta - car.heading, 2.0 * math.pi))


@pytest.mark.parametrize(
    ("law", "autopilot"),
    [("paper", "px4"), ("predictive", "px4"), ("paper-plus", "px4"), ("predictive", "ardupilot")],
)
async def test_a_gcs_sets_the_follow_angle_and_the_vehicle_moves_round_the_car(
    law: str, autopilot: str
) -> None:
    """TRK_FA_K 0 -> 0.5 and TRK_FA 180 -> 90 on the straight: from where the law left it
    (behind the car, or behind and to its left) to its right, at the distance, the car in view."""
    scenario = replace(load_scenario(ROOT / "scenarios" / "straight.toml"), duration_s=40.0, settle_s=10.0)
    at: dict[str, list[float]] = {"before": [], "after": [], "d": []}
    in_view: list[bool] = []

    async def gcs(plant: Plant, app: Any, relay: FaultRelay) -> None:
        g = mavlink.MAVLink(Injector(relay), srcSystem=255, srcComponent=190)
        for t in (10.0, 11.0, 12.0):
            await at_plant_time(plant, t)
            at["before"].append(follow_angle_deg(plant))
        g.param_set_send(*OWN, b"TRK_FA", 90.0, mavlink.MAV_PARAM_TYPE_REAL32)
        g.param_set_send(*OWN, b"TRK_FA_K", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
        t = 12.5
        while True:
            await at_plant_time(plant, t)
            in_view.append(plant.truth.in_view)
            if t >= 28.0:
                at["after"].append(follow_angle_deg(plant))
                at["d"].append(plant.truth.distance_m)
            t += 0.5

    cfg = replace(paper_config(), law_name=law)
    cfg = replace(cfg, tracker=replace(cfg.tracker, clock="vehicle"))  # as above: no solver guard
    flight = await fly_relayed(scenario, cfg, gcs, autopilot=autopilot)
    print(f"{law} on {autopilot}: " + ", ".join(f"{k} {min(v):.1f}..{max(v):.1f}" for k, v in at.items()))
    assert flight.rc == 0
    assert all(abs(a - 90.0) > 45.0 for a in at["before"]), at  # the bearing left free: elsewhere
    assert all(abs(a - 90.0) < 10.0 for a in at["after"]), at
    assert all(abs(d - 10.0) < 1.5 for d in at["d"]), at
    assert all(in_view), in_view.index(False) * 0.5 + 12.5
