"""examples/detector_to_mavlink.py as its own process: a detector's boxes on stdin become
CAMERA_TRACKING_IMAGE_STATUS on UDP that the app's decoder takes as image detections."""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path

import pytest
from mavlink_peer import MavClient, of
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion import events as ev
from companion.mavlink.decode import Decoder, SourceFilter

ADAPTER = Path(__file__).resolve().parents[1] / "examples" / "detector_to_mavlink.py"
BOXES = [
    {"t": 0.0, "x0": 600, "y0": 320, "x1": 680, "y1": 400},  # about the centre
    {"t": 0.1},  # nothing found in this frame: nothing sent
    {"t": 0.2, "x0": 1200, "y0": 650, "x1": 1400, "y1": 760},  # overhangs the frame: clipped
]


async def test_boxes_become_tracking_statuses_the_app_takes_as_image_detections() -> None:
    receiver = await MavClient.udp()
    lines = [json.dumps(b) for b in BOXES] + ["not json", '{"x0": 1}']
    proc = await asyncio.create_subprocess_exec(
        sys.executable, str(ADAPTER), "--to", f"127.0.0.1:{receiver.port}",
        "--width", "1280", "--height", "720", stdin=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        _, err = await asyncio.wait_for(proc.communicate("\n".join(lines).encode()), 60.0)
        assert proc.returncode == 0
        said = err.decode()
        assert "line 4: skipped" in said and "line 5: skipped" in said
        assert "2 box(es) sent, 2 line(s) skipped" in said  # none for the frame without a box
        statuses: list = []

        def two_statuses(m: object) -> bool:
            statuses.extend([m] if of("CAMERA_TRACKING_IMAGE_STATUS")(m) else [])
            return len(statuses) == 2

        await receiver.wait_for(two_statuses)
    finally:
        receiver.close()
    heartbeat = next(m for m in receiver.log if of("HEARTBEAT")(m))
    ids = (heartbeat.get_srcSystem(), heartbeat.get_srcComponent())
    assert ids == (1, 100) and heartbeat.type == mavlink.MAV_TYPE_CAMERA
    first, second = statuses
    assert (first.get_srcSystem(), first.get_srcComponent()) == (1, 100)
    assert first.get_header().mlen > 0 and first.get_msgbuf()[0] == 0xFD  # MAVLink 2
    assert (first.rec_top_x, first.rec_bottom_y) == (pytest.approx(600 / 1280), pytest.approx(400 / 720))
    assert second.rec_bottom_x == 1.0 and second.rec_bottom_y == 1.0
    # What the app makes of them: the box centres, through the vehicle link's source filter too.
    assert SourceFilter(1, 1, (100,)).detection_allowed(first.get_type(), 1, 100)
    decoded = [Decoder().decode(m) for m in statuses]
    assert decoded[0] == ev.ImageDetection(pytest.approx(0.5), pytest.approx(0.5))
    centre = ((1200 / 1280 + 1.0) / 2, (650 / 720 + 1.0) / 2)
    assert decoded[1] == ev.ImageDetection(pytest.approx(centre[0]), pytest.approx(centre[1]))
