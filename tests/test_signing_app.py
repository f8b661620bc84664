"""MAVLink 2 signing between the app and the plant: signed flights track; unsigned, wrongly
signed and replayed input is dropped and counted; and one forged packet with a newer timestamp,
which locks stock pymavlink out of the autopilot's stream, leaves the app tracking."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
import pytest
from flights import at_plant_time, expect_paper_bounds, fly_relayed, paper_config, short_turn
from mavlink_peer import KEY, OTHER_KEY, forge_newer
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.app import App
from companion.commands import cli
from companion.config import Config
from companion.evaluation.bounds import paper_bounds
from companion.mavlink import signing
from sim_bridge import Plant
from sim_bridge.faults import FaultRelay

AUTOPILOT_STREAM = (0, 1, 1)  # link id, sysid, compid of the plant's autopilot


def signed_config(key: bytes | None) -> Config:
    cfg = paper_config()
    return replace(cfg, vehicle=replace(cfg.vehicle, signing_key=key))


def autopilot_datagram(data: bytes, msg_id: int) -> bool:
    return len(data) > 12 and data[0] == 0xFD and data[5:8] == bytes((1, 1, msg_id))


async def test_signed_app_and_plant_track_and_nothing_is_rejected_either_way() -> None:
    f = await fly_relayed(short_turn(), signed_config(KEY), signing_key=KEY)
    counters = f.app.backend.counters()
    assert f.plant.counters["signature_rejected"] == 0 and counters["vehicle_rx_bad_signature"] == 0
    assert f.report["setpoints_received"] > 1000  # the plant took the app's signed setpoints
    expect_paper_bounds(f.report, paper_bounds(paper_config()))


@pytest.mark.parametrize("plant_key", [None, OTHER_KEY], ids=["unsigned", "other-key"])
async def test_a_signing_app_drops_an_unsigned_or_wrongly_signed_vehicle(plant_key: bytes | None) -> None:
    sc = replace(short_turn(), duration_s=3.0)
    # No lockstep: the app never answers such a vehicle.
    f = await fly_relayed(sc, signed_config(KEY), lockstep=False, speedup=5.0, signing_key=plant_key)
    counters = f.app.backend.counters()
    assert counters["vehicle_rx_messages"] == 0
    assert counters["vehicle_rx_bad_signature"] > 100
    assert f.app.tracker.mode.value == "WAIT_VEHICLE" and f.report["setpoints_received"] == 0


async def test_replayed_vehicle_state_is_dropped_and_counted() -> None:
    captured: list[bytes] = []
    replays: list[int] = []

    async def replay(plant: Plant, app: App, relay: FaultRelay) -> None:
        relay.tap = lambda d: captured.append(d) if autopilot_datagram(d, 32) and len(captured) < 50 else None
        await at_plant_time(plant, 12.0)
        before = app.backend.counters()["vehicle_rx_bad_signature"]
        for d in captured:  # LOCAL_POSITION_NED (id 32) from a few seconds ago, as sent
            relay.inject(d)
        await at_plant_time(plant, 13.0)
        replays.append(app.backend.counters()["vehicle_rx_bad_signature"] - before)

    f = await fly_relayed(short_turn(), signed_config(KEY), replay, signing_key=KEY)
    assert len(captured) == 50 and replays == [50]
    assert f.app.tracker.counters.stale_states == 0  # none got as far as the tracker
    expect_paper_bounds(f.report, paper_bounds(paper_config()))


@pytest.mark.parametrize("defended", [True, False], ids=["signature-first", "stock-pymavlink"])
async def test_one_forged_newer_timestamp_locks_out_stock_pymavlink_but_not_the_app(
    defended: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    if not defended:
        monkeypatch.setattr(signing, "check_signature", mavlink.MAVLink.check_signature)
    genuine: list[bytes] = []

    async def forge(plant: Plant, app: App, relay: FaultRelay) -> None:
        relay.tap = lambda d: genuine.append(d) if autopilot_datagram(d, 0) else None  # HEARTBEAT
        await at_plant_time(plant, 10.0)
        relay.inject(forge_newer(genuine[-1]))  # no key needed: a copy with a later timestamp

    sc = replace(short_turn(), duration_s=20.0)
    # A locked-out app answers no state: the plant waits answer_timeout_s per step, so the 10 s
    # after the forgery last 5 s of wall time, more than link_timeout_s (3 s).
    f = await fly_relayed(sc, signed_config(KEY), forge, signing_key=KEY, answer_timeout_s=0.01)
    t = f.app.tracker
    if defended:
        assert t.mode.value == "TRACK" and t.engaged
        assert f.app.backend.counters()["vehicle_rx_bad_signature"] == 1
    else:
        # Every genuine autopilot message after the forgery is refused: the link is lost.
        assert t.mode.value == "LINK_LOST"
        assert f.app.backend.counters()["vehicle_rx_bad_signature"] > 100


def test_signing_key_in_config_hex_file_or_one_line_error(tmp_path: Path, capsys: Any) -> None:
    from companion.config import parse_config

    keyfile = tmp_path / "vehicle.key"
    keyfile.write_text(KEY.hex() + "\n")
    assert parse_config({"vehicle": {"signing_key": KEY.hex()}}).vehicle.signing_key == KEY
    assert parse_config({"vehicle": {"signing_key": str(keyfile)}}).vehicle.signing_key == KEY
    assert parse_config({}).vehicle.signing_key is None
    bad = tmp_path / "bad.toml"
    bad.write_text('[vehicle]\nsigning_key = "0011"\n')
    assert cli.main(["run", "--config", str(bad), "--connect", "udpin://127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "vehicle.signing_key" in err and "64 hex digits or a key file" in err
    good = tmp_path / "good.toml"
    good.write_text(f'[vehicle]\nsigning_key = "{keyfile}"\n')
    assert cli.main(["run", "--config", str(good), "--backend", "mavsdk"]) == 2
    assert "mavsdk backend does not sign" in capsys.readouterr().err
