"""A detector's bounding boxes to the app, as a MAVLink camera's tracker reports them.

A detector (a Jetson running a network on the camera's frames, say) finds the car as a box in
pixels. The app takes a tracked image point as CAMERA_TRACKING_IMAGE_STATUS (MAVLink 2 only, id
275; docs/mavlink-interface.md, detections). This adapter turns each box into one such message,
sent to the app's ``--detections`` address (``companion run --detections udpin://0.0.0.0:14600``)::

    my_detector | python examples/detector_to_mavlink.py --to 127.0.0.1:14600 --width 1280 --height 720

Input: one JSON object per line on stdin, a box in pixels of the frame (x right, y down):
``{"t": 12.34, "x0": 600, "y0": 320, "x1": 680, "y1": 400}``. ``t`` (the capture time, s) is
optional and not sent: the message has no time field, so the app dates a detection by its
arrival minus ``[camera] latency_s`` (set it to the detector's delay), or by the gimbal's
attitude report just before it. A line without a box (``{"t": 12.40}``) is a frame in which
nothing was found: nothing is sent, and the app's ``tracker.detection_timeout_s`` sees the gap.

Output: tracking_status ACTIVE, tracking_mode RECTANGLE, target_data IN_STATUS, the box
normalised (0..1) as the rectangle and its centre as point_x/point_y: the point the app
projects onto the ground. Seen from 45 deg above, the centre of a car's box lies about half the
car's height beyond its middle on the ground, nearer than the box's bottom edge (its near
bumper) lies short of it. From sysid 1 (the vehicle's) and component 100
(MAV_COMP_ID_CAMERA), with a HEARTBEAT (MAV_TYPE_CAMERA) each second: the same ids pass the
app's filter on the vehicle link too (``[camera] compids``), if the adapter sends through
mavlink-router instead. In a program of your own, use ``BoxSender`` directly.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass

os.environ["MAVLINK20"] = "1"  # before pymavlink loads: its default dialect packs MAVLink 1
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

HEARTBEAT_PERIOD_S = 1.0


@dataclass(frozen=True, slots=True)
class Box:
    """A detection's box in pixels: top-left (x0, y0), bottom-right (x1, y1)."""

    x0: float
    y0: float
    x1: float
    y1: float


def normalised(box: Box, width_px: int, height_px: int) -> tuple[float, float, float, float]:
    """The box as fractions of the frame, clipped to it (a detector's box may overhang)."""

    def clip(v: float) -> float:
        return min(max(v, 0.0), 1.0)

    w, h = width_px, height_px
    return clip(box.x0 / w), clip(box.y0 / h), clip(box.x1 / w), clip(box.y1 / h)


def status_message(box: Box, width_px: int, height_px: int) -> mavlink.MAVLink_message:
    """CAMERA_TRACKING_IMAGE_STATUS for one box: the rectangle and its centre."""
    x0, y0, x1, y1 = normalised(box, width_px, height_px)
    return mavlink.MAVLink_camera_tracking_image_status_message(
        mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE,
        mavlink.CAMERA_TRACKING_MODE_RECTANGLE,
        mavlink.CAMERA_TRACKING_TARGET_DATA_IN_STATUS,
        0.5 * (x0 + x1),
        0.5 * (y0 + y1),
        math.nan,  # radius: a rectangle has none
        x0,
        y0,
        x1,
        y1,
    )


class BoxSender:
    """Sends boxes as a camera component would, with its HEARTBEAT once a second."""

    def __init__(self, to: str, width_px: int, height_px: int, sysid: int = 1, compid: int = 100) -> None:
        self.link = mavutil.mavlink_connection(f"udpout:{to}", source_system=sysid, source_component=compid)
        self.width_px = width_px
        self.height_px = height_px
        self.last_heartbeat_s = -math.inf

    def send(self, box: Box | None) -> None:
        """One frame's result: a box, or None (nothing found: only the heartbeat, if due)."""
        now = time.monotonic()
        if now - self.last_heartbeat_s >= HEARTBEAT_PERIOD_S:
            self.last_heartbeat_s = now
            self.link.mav.heartbeat_send(
                mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        if box is not None:
            self.link.mav.send(status_message(box, self.width_px, self.height_px))

    def close(self) -> None:
        self.link.close()


def box_of(line: str) -> Box | None:
    """A JSON line's box; None for a frame without one. ValueError for a line that is not JSON
    or has part of a box, or a box that is not finite or is upside down."""
    data = json.loads(line)
    if not isinstance(data, dict):
        raise ValueError("not a JSON object")
    corners = [data.get(k) for k in ("x0", "y0", "x1", "y1")]
    if all(c is None for c in corners):
        return None
    if not all(isinstance(c, int | float) and math.isfinite(c) for c in corners):
        raise ValueError("x0, y0, x1, y1 must all be finite numbers")
    box = Box(*(float(c) for c in corners))  # type: ignore[arg-type]
    if box.x1 < box.x0 or box.y1 < box.y0:
        raise ValueError("the box's bottom-right corner is above or left of its top-left")
    return box


def run(lines: Iterable[str], sender: BoxSender) -> tuple[int, int]:
    """Each line to one frame's message; a bad line is said on stderr and skipped.
    Returns (boxes sent, lines skipped)."""
    sent = skipped = 0
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            box = box_of(line)
        except ValueError as exc:  # json.JSONDecodeError is one
            skipped += 1
            print(f"line {n}: skipped: {exc}", file=sys.stderr)
            continue
        sender.send(box)
        sent += box is not None
    return sent, skipped


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--to", required=True, help="the app's --detections address, HOST:PORT")
    ap.add_argument("--width", type=int, required=True, help="the detector's image width, px")
    ap.add_argument("--height", type=int, required=True, help="the detector's image height, px")
    ap.add_argument("--sysid", type=int, default=1, help="the vehicle's system id (default 1)")
    ap.add_argument("--compid", type=int, default=100, help="the camera's component id (default 100)")
    args = ap.parse_args(argv)
    sender = BoxSender(args.to, args.width, args.height, args.sysid, args.compid)
    try:
        sent, skipped = run(sys.stdin, sender)
    finally:
        sender.close()
    print(f"end of input: {sent} box(es) sent, {skipped} line(s) skipped", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
