"""MAVLink 2 signing: pymavlink's forged-timestamp flaw reproduced, the defence, the plant's use.

The flaw (pymavlink 2.4.50, MAVLink.check_signature): the stream's timestamp is stored before
the signature is compared. A forged packet needs no key: take any genuine signed packet, raise
the timestamp in its signature block and send it on; its CRC (which does not cover the
signature block) still holds. After it, genuine packets of that stream look like replays.
"""

from __future__ import annotations

import os
from typing import Any

os.environ["MAVLINK20"] = "1"
import pytest
from mavlink_peer import KEY, OTHER_KEY, MavClient, forge_newer, px4_plant
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge import Plant, signing


def signed_codec(key: bytes, sysid: int = 1, compid: int = 1, link_id: int = 0) -> Any:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing.timestamp_now()
    return mav


def stock_receiver(key: bytes) -> Any:
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    mav.signing.secret_key = key
    mav.signing.timestamp = signing.timestamp_now()
    return mav


def heartbeat(mav: Any) -> bytes:
    return mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)


async def plant_and_client(**kw: Any) -> tuple[Plant, MavClient]:
    client = await MavClient.udp()
    plant = await px4_plant(client.port, **kw)
    assert plant.bound_port is not None
    client._remote = ("127.0.0.1", plant.bound_port)
    return plant, client


def types_of(parser: Any, buf: bytes) -> list[str]:
    return [m.get_type() for m in parser.parse_buffer(buf) or []]


def test_stock_pymavlink_rejects_the_next_genuine_packet_after_one_forged_newer_timestamp() -> None:
    sender, rx = signed_codec(KEY), stock_receiver(KEY)
    first = heartbeat(sender)
    forged = forge_newer(heartbeat(sender))
    genuine = heartbeat(sender)
    assert types_of(rx, first) == ["HEARTBEAT"]
    assert types_of(rx, forged) == ["BAD_DATA"]  # the forgery itself is refused...
    # ...but it moved the stream's timestamp an hour ahead: the genuine sender is now locked out.
    assert types_of(rx, genuine) == ["BAD_DATA"]
    assert rx.signing.badsig_count == 2


def test_signature_checked_first_keeps_the_genuine_stream_after_a_forgery() -> None:
    sender = signed_codec(KEY)
    rx = stock_receiver(KEY)
    signing.setup(rx, KEY, sign_outgoing=False)
    assert types_of(rx, heartbeat(sender)) == ["HEARTBEAT"]
    for _ in range(5):
        assert types_of(rx, forge_newer(heartbeat(sender))) == ["BAD_DATA"]
    assert types_of(rx, heartbeat(sender)) == ["HEARTBEAT"]
    assert rx.signing.goodsig_count == 2 and rx.signing.badsig_count == 5


def test_replayed_unsigned_and_wrongly_signed_packets_are_rejected_radio_status_allowed() -> None:
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    signing.setup(rx, KEY, sign_outgoing=False)
    sender = signed_codec(KEY)
    genuine = heartbeat(sender)
    assert types_of(rx, genuine) == ["HEARTBEAT"]
    assert types_of(rx, genuine) == ["BAD_DATA"]  # replay: same timestamp
    unsigned = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    assert types_of(rx, heartbeat(unsigned)) == ["BAD_DATA"]
    assert types_of(rx, heartbeat(signed_codec(OTHER_KEY, link_id=3))) == ["BAD_DATA"]
    radio = unsigned.radio_status_encode(200, 190, 80, 10, 5, 0, 0).pack(unsigned)
    assert types_of(rx, radio) == ["RADIO_STATUS"]


def test_a_stream_more_than_a_minute_old_is_refused_at_first_sight() -> None:
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    signing.setup(rx, KEY, sign_outgoing=False)
    old = signed_codec(KEY)
    old.signing.timestamp -= 2 * signing.NEW_STREAM_SLACK
    assert types_of(rx, heartbeat(old)) == ["BAD_DATA"]


@pytest.mark.parametrize(
    ("text", "ok"),
    [(KEY.hex(), True), (KEY.hex().upper(), True), ("abc", False), ("zz" * 32, False)],
)
def test_load_key_takes_64_hex_digits(text: str, ok: bool) -> None:
    if ok:
        assert signing.load_key(text) == KEY
    else:
        with pytest.raises(ValueError, match="signing key"):
            signing.load_key(text)


def test_load_key_reads_hex_or_raw_key_files(tmp_path: Any) -> None:
    (tmp_path / "hex.key").write_text(KEY.hex() + "\n")
    (tmp_path / "raw.key").write_bytes(KEY)
    (tmp_path / "bad.key").write_text("not a key")
    assert signing.load_key(str(tmp_path / "hex.key")) == KEY
    assert signing.load_key(str(tmp_path / "raw.key")) == KEY
    with pytest.raises(ValueError, match=r"bad\.key: expected 64 hex digits or 32 bytes"):
        signing.load_key(str(tmp_path / "bad.key"))


async def test_signed_plant_obeys_signed_commands_drops_the_rest_and_signs_its_output() -> None:
    plant, client = await plant_and_client(signing_key=KEY)
    signing.setup(client.mav, KEY, link_id=1)
    cmd = mavlink.MAV_CMD_REQUEST_MESSAGE
    version = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    stranger = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    wrong = signed_codec(OTHER_KEY, 245, 190)
    try:
        client.command(cmd, version)
        assert await client.ack(cmd) == mavlink.MAV_RESULT_ACCEPTED
        genuine = client.mav.command_long_encode(1, 1, cmd, 0, version, 0, 0, 0, 0, 0, 0).pack(client.mav)
        for buf in (
            stranger.command_long_encode(1, 1, cmd, 0, version, 0, 0, 0, 0, 0, 0).pack(stranger),
            wrong.command_long_encode(1, 1, cmd, 0, version, 0, 0, 0, 0, 0, 0).pack(wrong),
            genuine,
            genuine,  # replayed
            forge_newer(genuine),
        ):
            client.send_raw(buf)
        await plant.wait_until(lambda p: p.counters["signature_rejected"] >= 4, timeout_s=5.0)
        # The forged newer timestamp must not have locked the genuine client out.
        start = len(client.log)
        client.command(cmd, version)
        assert await client.ack(cmd, start=start) == mavlink.MAV_RESULT_ACCEPTED
    finally:
        await plant.stop()
        client.close()
    assert plant.counters["signature_rejected"] == 4
    assert plant.counters["in_COMMAND_LONG"] == 3  # the first, the genuine one, the last
    assert client.log and all(m.get_type() != "BAD_DATA" and m.get_signed() for m in client.log)
