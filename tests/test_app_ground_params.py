"""Settings from the ground station (issue 21), over real UDP against the app flown on the plant:
a GCS (sysid 255, pymavlink's own param_request_list_send / param_set_send) behind the
autopilot's address, as ArduPilot's routing or mavlink-router would deliver it (a FaultRelay
injects its bytes on the vehicle link and taps what the app sends back).

- PARAM_REQUEST_LIST to the app's component (and to component 0) is answered with every
  parameter at its configured value; one for the autopilot's component is not the app's;
- PARAM_SET out of range and NaN are refused: PARAM_VALUE of the old value and a STATUSTEXT;
- PARAM_SET TRK_R within range moves the distance the vehicle flies at to the new R.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from flights import ROOT, at_plant_time, fly_relayed, paper_config
from pymavlink.dialects.v20 import ardupilotmega as mavlink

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


async def test_a_gcs_lists_and_sets_the_apps_parameters_and_the_flown_distance_follows() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "straight.toml")
    scenario = replace(scenario, duration_s=40.0, settle_s=10.0)
    cfg = paper_config()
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
        g.param_set_send(*OWN, b"TRK_R", 15.0, mavlink.MAV_PARAM_TYPE_REAL32)
        await at_plant_time(plant, 17.0)
        at["d_slewing"] = plant.truth.distance_m
        samples = []
        for t in range(32, 40):
            await at_plant_time(plant, float(t))
            samples.append(plant.truth.distance_m)
        at["d_after_min"], at["d_after_max"] = min(samples), max(samples)

    flight = await fly_relayed(scenario, cfg, gcs)
    assert flight.rc == 0
    pv = param_values()
    # the list: every parameter once, at its configured value, REAL32, with index and count
    listed = pv[: at["listed"]]
    assert [(m.param_id, m.param_index, m.param_count, m.param_type) for m in listed] == [
        (p.name, i, len(PARAMS), 9) for i, p in enumerate(PARAMS)
    ]
    assert {m.param_id: m.param_value for m in listed} == {"TRK_R": 10.0, "TRK_R_MAX": 5.0, "TRK_ALT": 10.0}
    assert at["read"] == 2 * len(PARAMS) + 1  # the broadcast list again, then the read
    assert flight.app.backend.counters()["rx_param_other_component"] == 1  # the autopilot's list
    # refused: the old value echoed, and why
    assert values("TRK_R")[:4] == [10.0, 10.0, 10.0, 10.0]  # two lists, then the two refusals
    assert "TRK_R=5000 refused: range 0.5..1000 m" in texts()
    assert "TRK_R=nan refused: not a number" in texts()
    # accepted: echoed with the new value, and flown there
    assert values("TRK_R")[-1] == 15.0 and "TRK_R 10 -> 15 m at 1 m/s" in texts()
    assert flight.app.tracker.cfg.law.R == 15.0
    assert abs(at["d_before"] - 10.0) < 0.5, at
    assert 10.3 < at["d_slewing"] < 13.5, at  # on its way, not stepped
    assert at["d_after_min"] > 14.5 and at["d_after_max"] < 15.5, at
