"""A FOLLOW_TARGET beacon whose clock is not the vehicle's (issue 21), flown against the plant
over real UDP: a detector powered up with the autopilot (its boot clock a few seconds behind the
vehicle's), one hours off, and one stamping Unix time, each sent at 10 Hz of plant time from a
second address to the app's `--detections` link, from the autopilot's camera ids and from
QGroundControl's (sysid 255, compid 190). Each must be tracked from its first second.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

os.environ["MAVLINK20"] = "1"
import pymap3d
import pytest
from flights import at_plant_time, paper_config
from mavlink_peer import MavClient

from companion.app import App
from companion.evaluation.flight import Flight, fly
from companion.tracking.modes import Mode
from sim_bridge import Plant, load_scenario

SCENARIO = Path(__file__).parent / "scenarios" / "beacon-only.toml"
BEACON_START_S = 4.0  # plant time of the first beacon (a detector that booted 4 s after the autopilot)
BEACON_PERIOD_S = 0.1
UNIX_MS = 1_766_140_000_000  # 2025-12-19, an epoch stamp as phones send

# The sender's clock (ms) as a function of the vehicle's (plant) time, s.
CLOCKS: dict[str, Callable[[float], int]] = {
    "own boot, 4 s behind": lambda t_s: round((t_s - BEACON_START_S) * 1000.0),
    "own boot, 2 h ahead": lambda t_s: round((t_s + 7200.0) * 1000.0),
    "unix time": lambda t_s: UNIX_MS + round(t_s * 1000.0),
}


def beacon(client: MavClient, plant: Plant, clock: Callable[[float], int]) -> bytes:
    s = plant.target.state
    h = plant.scenario.home
    lat, lon, alt = pymap3d.ned2geodetic(s.north, s.east, 0.0, h.lat_deg, h.lon_deg, h.alt_m)
    vn, ve = s.speed * math.cos(s.heading), s.speed * math.sin(s.heading)
    msg = client.mav.follow_target_encode(
        clock(plant.clock.t_s), 0b11, round(lat * 1e7), round(lon * 1e7), alt, (vn, ve, 0.0),
        (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0.25, 0.25, 0.25), 0,
    )  # fmt: skip
    return msg.pack(client.mav)


@pytest.mark.parametrize("ids", [(1, 100), (255, 190)], ids=["camera ids", "QGC ids"])
@pytest.mark.parametrize("clock", list(CLOCKS), ids=list(CLOCKS))
async def test_a_beacon_on_its_own_clock_is_tracked_from_its_first_second(
    clock: str, ids: tuple[int, int]
) -> None:
    tracked_at_s: list[float] = []

    async def send_beacon(plant: Plant, app: App) -> None:
        det_port = app.backend.det_link.transport.local_address[1]  # type: ignore[attr-defined]
        client = await MavClient.udp(remote=("127.0.0.1", det_port), sysid=ids[0], compid=ids[1])
        try:
            t_s = BEACON_START_S
            while True:
                await at_plant_time(plant, t_s)
                client.send_raw(beacon(client, plant, CLOCKS[clock]))
                if app.tracker.mode == Mode.TRACK and not tracked_at_s:
                    tracked_at_s.append(plant.clock.t_s)
                t_s += BEACON_PERIOD_S
        finally:
            client.close()

    cfg = paper_config()
    flight = Flight(load_scenario(SCENARIO), cfg, "px4", lockstep=True, detections="udpin://127.0.0.1:0")
    result = await fly(flight, send_beacon)
    tracker = result.app.tracker
    assert tracked_at_s, f"never tracked: {tracker.transitions}; {tracker.summary()}"
    assert tracked_at_s[0] - BEACON_START_S <= 1.0, tracker.transitions
    assert tracker.mode == Mode.TRACK, tracker.transitions
    assert tracker.engaged
    assert [to for _, to in tracker.transitions].count("COAST") == 0, tracker.transitions
