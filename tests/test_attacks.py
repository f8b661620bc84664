"""Who may steer the vehicle (issue 12), flown against the plant over real UDP while the app
tracks the paper's sudden turn: a second address on 127.0.0.1 with the camera's ids (sysid 1,
compid 100) sends (a) random and hostile frames at 2,000 datagrams/s for 20 s, (b) a consistent
fake car 35 m beside the real one at 40 Hz for 25 s (and the same fake car from the autopilot's
own address, unsigned); with signing on, the fake car from the autopilot's address unsigned;
and the real target jumping 20 m (a scenario event) is followed within 1 s. The attackers are
paced on plant time (a batch per 20 ms step), so lockstep keeps each flight deterministic.
`pytest tests/test_attacks.py -s` prints each flight's outcome (docs/reliability.md quotes it).
"""

from __future__ import annotations

import logging
import math
import os
import random
from collections.abc import Callable
from dataclasses import replace
from typing import Any

os.environ["MAVLINK20"] = "1"
import pymap3d
import pytest
from flights import Flight, app_port, at_plant_time, autopilot_codec, fly_relayed, paper_config, short_turn
from mavlink_peer import KEY, UdpSocket
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.app import App
from companion.config import Config
from companion.evaluation.bounds import Bounds, violations
from sim_bridge import Plant
from sim_bridge.faults import FaultRelay
from sim_bridge.scenario import find_scenario, load_scenario

ACTIVE = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
PER_STEP = 40  # datagrams per 20 ms plant step: 2,000 a second
FAKE_RATE_HZ = 40.0
FAKE_OFFSET_M = 35.0  # to the right of the real car's course


def scenario_bounds(cfg: Config) -> Bounds:
    """The issue's bounds on the plant's truth: d in [R - 3, R + R_max + 3], in view >= 0.97, no loss."""
    return Bounds(cfg.law.R - 3.0, cfg.law.R + cfg.law.R_max + 3.0, math.pi, 0.97)


class Stranger(UdpSocket):
    """A second address on 127.0.0.1; packs as any component of system 1; keeps count of what it
    sent and of what it is sent."""

    def __init__(self) -> None:
        super().__init__()
        self.codecs = {c: mavlink.MAVLink(None, srcSystem=1, srcComponent=c) for c in (1, 100, 154)}
        self.sent = {"junk": 0, "detections": 0, "vehicle": 0}

    def send(self, data: bytes, addr: tuple[str, int], kind: str) -> None:
        self.sock.sendto(data, addr)
        self.sent[kind] += 1


async def each_step(plant: Plant, t0_s: float, t1_s: float, act: Callable[[Plant], None]) -> None:
    """act(plant) once per plant step from plant time t0_s to t1_s."""
    await at_plant_time(plant, t0_s)
    while plant.clock.t_s < t1_s:
        k = plant.clock.step_index
        act(plant)
        await plant.wait_until(lambda p, k=k: p.clock.step_index > k, timeout_s=30.0)


def geo_status(codec: Any, lat_deg: float, lon_deg: float, alt_m: float, vn: float, ve: float) -> Any:
    return codec.camera_tracking_geo_status_encode(
        ACTIVE, round(lat_deg * 1e7), round(lon_deg * 1e7), alt_m, 0.5, 0.5, vn, ve, 0.0, 0.25, 30.0,
        math.atan2(ve, vn), math.nan,
    )  # fmt: skip


def fake_car(plant: Plant) -> tuple[float, float, float, float, float]:
    """lat, lon, alt, vn, ve of a car driving beside the real one, FAKE_OFFSET_M to its right."""
    s = plant.target.state
    n = s.north - FAKE_OFFSET_M * math.sin(s.heading)
    e = s.east + FAKE_OFFSET_M * math.cos(s.heading)
    h = plant.scenario.home
    lat, lon, alt = pymap3d.ned2geodetic(n, e, 0.0, h.lat_deg, h.lon_deg, h.alt_m)
    return float(lat), float(lon), float(alt), s.speed * math.cos(s.heading), s.speed * math.sin(s.heading)


def hostile_frames(st: Stranger, plant: Plant, rng: random.Random) -> list[tuple[bytes, str]]:
    """One step's worth: random, truncated and bit-flipped bytes; detections and gimbal attitude
    with the camera's ids at random places (anywhere, and within 500 m) and with NaN, inf, 1e30;
    the autopilot's HEARTBEAT and state, spoofed."""
    cam, gimbal, ap = st.codecs[100], st.codecs[154], st.codecs[1]
    h = plant.scenario.home
    bad = rng.choice((math.nan, math.inf, -math.inf, 1e30))
    near = (h.lat_deg + rng.uniform(-0.0045, 0.0045), h.lon_deg + rng.uniform(-0.0066, 0.0066))
    anywhere = (rng.uniform(-90.0, 90.0), rng.uniform(-180.0, 180.0))
    q = [rng.gauss(0.0, 1.0) for _ in range(4)]
    norm = math.sqrt(sum(x * x for x in q))
    ms = plant.clock.time_boot_ms
    detections = [
        geo_status(cam, *near, h.alt_m, rng.uniform(-30, 30), rng.uniform(-30, 30)).pack(cam),
        geo_status(cam, *anywhere, rng.uniform(-100, 3000), 0.0, 0.0).pack(cam),
        geo_status(cam, *near, bad, bad, 0.0).pack(cam),
        cam.camera_tracking_image_status_encode(ACTIVE, 1, 1, rng.random(), rng.random(), *[0] * 5).pack(cam),
        cam.camera_tracking_image_status_encode(ACTIVE, 1, 1, bad, 0.5, *[0] * 5).pack(cam),
        cam.follow_target_encode(
            ms,
            3,
            round(near[0] * 1e7),
            round(near[1] * 1e7),
            h.alt_m,
            (rng.uniform(-40, 40), 0.0, 0.0),
            (0, 0, 0),
            (1, 0, 0, 0),
            (0, 0, 0),
            (1, 1, 1),
            0,
        ).pack(cam),
        gimbal.gimbal_device_attitude_status_encode(0, 0, ms, 32, [x / norm for x in q], 0, 0, 0, 0).pack(
            gimbal
        ),
    ]
    vehicle = [
        ap.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4).pack(ap),
        ap.local_position_ned_encode(ms, rng.uniform(-500, 500), 0.0, -10.0, bad, 0, 0).pack(ap),
        ap.attitude_encode(ms, 0.0, 0.0, rng.uniform(-math.pi, math.pi), 0, 0, 0).pack(ap),
    ]
    frames = [(d, "detections") for d in detections] + [(v, "vehicle") for v in vehicle]
    good = detections[0]
    while len(frames) < PER_STEP:
        kind = rng.randrange(3)
        if kind == 0:
            junk = rng.randbytes(rng.randrange(1, 300))
        elif kind == 1:
            junk = good[: rng.randrange(1, len(good))]
        else:
            flipped = bytearray(good)
            flipped[rng.randrange(len(flipped))] ^= 1 << rng.randrange(8)
            junk = bytes(flipped)
        frames.append((junk, "junk"))
    return frames


def outcome(name: str, f: Flight, **extra: object) -> None:
    """One line per flight: the plant's truth and the app's drop counters (shown with -s)."""
    r, c = f.report, f.app.backend.counters() | f.app.tracker.counter_values()
    keys = (
        "rx_detection_wrong_address", "rx_wrong_address", "vehicle_rx_bad_signature", "detections_too_fast",
        "detections_out_of_range", "estimator_outlier", "estimator_reinitialised",
    )  # fmt: skip
    counts = ", ".join(f"{k}={c[k]}" for k in keys if c.get(k))
    d = r["distance_m"]
    print(
        f"\n{name}: in view {r['in_view_fraction']:.3f}, lost events {r['lost_events']}, "
        f"d in [{d['min']:.2f}, {d['max']:.2f}] m, |e2| max {r['pointing_error_rad']['max_abs']:.3f} rad; "
        f"{counts}" + "".join(f", {k} {v}" for k, v in extra.items())
    )


def spoof_free(f: Flight, from_pinned: int = 0) -> None:
    """The estimator never took a spoofed detection: no outlier, no re-initialisation, one start,
    and no more detections reached the tracker than the plant's camera sent (and the test sent
    from the autopilot's address, from_pinned)."""
    t = f.app.tracker
    est = t.est.counters
    assert (est["initialised"], est["reinitialised"], est["outlier"]) == (1, 0, 0)
    c = t.counters
    delivered = c.detections + c.detections_dropped + c.detections_out_of_range + c.detections_too_fast
    assert delivered <= f.plant.detections_sent + from_pinned


async def test_random_and_hostile_frames_at_2000_per_s_from_a_second_address_change_nothing(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.WARNING, logger="companion")
    cfg = paper_config()
    st = Stranger()
    rng = random.Random(12)
    drops: list[dict[str, int]] = []

    async def attack(plant: Plant, app: App, relay: FaultRelay) -> None:
        addr = ("127.0.0.1", app_port(app))
        await at_plant_time(plant, 8.0)
        before = app.backend.counters()

        def batch(p: Plant) -> None:
            for data, kind in hostile_frames(st, p, rng):
                st.send(data, addr, kind)

        await each_step(plant, 8.0, 28.0, batch)
        after = app.backend.counters()
        drops.append({k: after[k] - before.get(k, 0) for k in after})

    try:
        f = await fly_relayed(short_turn(30.0), cfg, attack)
        assert st.received() == 0  # nothing was sent back
    finally:
        st.close()
    assert sum(st.sent.values()) == PER_STEP * 1000  # 20 s of plant time at 2,000 a second
    d = drops[0]
    assert d["rx_detection_wrong_address"] == st.sent["detections"]
    assert d["rx_wrong_address"] == st.sent["vehicle"]
    # Not one of its messages got as far as the decoder (its NaN and 1e30 are never even read).
    assert {k: v for k, v in d.items() if k.startswith("decode_") and v} == {}
    spoof_free(f)
    assert violations(f.report, scenario_bounds(cfg)) == []
    assert f.app.tracker.mode.value == "TRACK" and f.rc == 0
    logged = [r for r in caplog.records if f"127.0.0.1:{st.port}:" in r.getMessage()]
    assert len(logged) == 1  # once per stranger, not per datagram
    outcome("hostile frames", f, sent=dict(st.sent), sent_back=0)


async def test_a_consistent_fake_car_35_m_away_at_40_hz_for_25_s_is_never_followed() -> None:
    cfg = paper_config()
    st = Stranger()
    from_pinned: list[int] = []
    counts: list[tuple[int, int]] = []

    async def attack(plant: Plant, app: App, relay: FaultRelay) -> None:
        addr = ("127.0.0.1", app_port(app))
        cam = autopilot_codec(100)  # the same fake car, from the autopilot's own address (no signing)
        due = [8.0]

        def send(p: Plant) -> None:
            while p.clock.t_s >= due[0]:
                due[0] += 1.0 / FAKE_RATE_HZ
                st.send(geo_status(st.codecs[100], *fake_car(p)).pack(st.codecs[100]), addr, "detections")
                relay.inject(geo_status(cam, *fake_car(p)).pack(cam))
                from_pinned.append(1)

        est = app.tracker.est.counters
        base = est["out_of_order"]
        await each_step(plant, 8.0, 33.0, send)
        await at_plant_time(plant, 33.5)
        counts.append((app.tracker.counters.detections_too_fast, est["out_of_order"] - base))

    try:
        f = await fly_relayed(short_turn(35.0), cfg, attack)
        assert st.received() == 0
    finally:
        st.close()
    assert st.sent["detections"] == len(from_pinned) == 1000  # 25 s at 40 Hz, each way
    assert f.app.backend.counters()["rx_detection_wrong_address"] == 1000
    # From the autopilot's address they reach the tracker: 35 m off a track fed at 15 Hz is no
    # car (too fast), or dated by the gimbal to the frame just fused (out of order). None fused.
    too_fast, out_of_order = counts[0]
    assert too_fast + out_of_order == 1000 and too_fast > 500
    spoof_free(f, from_pinned=1000)
    assert violations(f.report, scenario_bounds(cfg)) == []
    assert f.app.tracker.mode.value == "TRACK"
    outcome("fake car", f, from_pinned_out_of_order=out_of_order, sent_back=0)


async def test_with_signing_the_fake_car_from_the_autopilots_own_address_unsigned_is_dropped() -> None:
    cfg = paper_config()
    cfg = replace(cfg, vehicle=replace(cfg.vehicle, signing_key=KEY))
    injected: list[int] = []

    async def attack(plant: Plant, app: App, relay: FaultRelay) -> None:
        cam = autopilot_codec(100)  # unsigned: the attacker has no key
        due = [8.0]

        def send(p: Plant) -> None:
            while p.clock.t_s >= due[0]:
                due[0] += 1.0 / FAKE_RATE_HZ
                relay.inject(geo_status(cam, *fake_car(p)).pack(cam))
                injected.append(1)

        await each_step(plant, 8.0, 18.0, send)

    f = await fly_relayed(short_turn(20.0), cfg, attack, signing_key=KEY)
    assert len(injected) == 400
    assert f.app.backend.counters()["vehicle_rx_bad_signature"] == 400
    t = f.app.tracker
    assert t.counters.detections_too_fast == 0 and t.est.counters["out_of_order"] == 0  # none got that far
    spoof_free(f)
    assert violations(f.report, scenario_bounds(paper_config())) == []
    outcome("fake car, signing on", f)


async def test_a_target_that_jumps_20_m_is_followed_within_1_s_and_a_single_outlier_moves_nothing() -> None:
    cfg = paper_config()
    scenario = load_scenario(find_scenario("target-jump"))
    jump = next(e for e in scenario.events if e.kind == "target_jump")
    errors: list[tuple[float, float]] = []  # plant time, |estimate - truth| m
    before_jump: list[int] = []

    async def watch(plant: Plant, app: App, relay: FaultRelay) -> None:
        await at_plant_time(plant, jump.at_s - 5.0)
        cam = autopilot_codec(100)  # one false hit, 3 m off the car, from the autopilot's address
        s, h = plant.target.state, plant.scenario.home
        lat, lon, alt = pymap3d.ned2geodetic(s.north + 3.0, s.east, 0.0, h.lat_deg, h.lon_deg, h.alt_m)
        relay.inject(geo_status(cam, lat, lon, alt, 0.0, 0.0).pack(cam))
        await at_plant_time(plant, jump.at_s - 0.1)
        before_jump.append(app.tracker.est.counters["reinitialised"])

        def sample(p: Plant) -> None:
            r = app.tracker.report.last_record
            if r is not None:
                tgt = p.target.state
                errors.append((p.clock.t_s, math.hypot(r.target_north - tgt.north, r.target_east - tgt.east)))

        await each_step(plant, jump.at_s, jump.at_s + 2.0, sample)

    f = await fly_relayed(scenario, cfg, watch)
    assert before_jump == [0]  # the false hit moved nothing
    assert f.app.tracker.est.counters["reinitialised"] == 1
    followed = next(t for t, err in errors if err < 2.0)
    assert followed - jump.at_s <= 1.0
    assert f.report["lost_events"] == 0 and f.app.tracker.mode.value == "TRACK"
    outcome("target jump", f, followed_after_s=round(followed - jump.at_s, 2))
