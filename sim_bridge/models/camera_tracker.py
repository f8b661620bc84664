"""The camera's own tracker, as a MAVLink camera with one has it (camera protocol v2). Pure.

A scenario's ``[camera] tracker = "commanded"``: the camera reports nothing until it is told
what to track, as a gimbal camera or an onboard detector that tracks does. A ground station
or the app sends MAV_CMD_CAMERA_TRACK_POINT (a point and a radius, normalised image) or
MAV_CMD_CAMERA_TRACK_RECTANGLE (top-left and bottom-right corners); the tracker locks on the
car only if the car is seen there now, and then follows it until MAV_CMD_CAMERA_STOP_TRACKING
or until a frame no longer shows it (out of the frame, or hidden): it has lost the car and
stops; a real tracker then has to be told again. A dropped frame (the scenario's dropout) is
a frame without a report, not a loss. ``tracker = "always"`` (the default) has none of this:
the camera reports the car whenever it is in view, as if a tracker had always been locked.

Normalised image coordinates: x right, y down, 0..1 across the frame; a radius of 1 is the
image's width (MAVLink's MAV_CMD_CAMERA_TRACK_POINT, param 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TRACKER_MODES = ("always", "commanded")
# What a command to the tracker comes to; the server answers each with its MAV_RESULT.
ACCEPTED, INVALID, NOT_THERE = "accepted", "invalid", "not there"


@dataclass(frozen=True, slots=True)
class TrackerEvent:
    """One change of the tracker's state: ``what`` is "point", "rectangle" (locked on by that
    command), "refused" (nothing to lock on there), "stopped" (by command) or "lost"."""

    t_s: float
    what: str


def _normalised(*values: float) -> bool:
    return all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in values)


class CameraTracker:
    """Idle, or locked on the car (``mode`` "point" or "rectangle"); ``history`` keeps every change."""

    def __init__(self, width_px: int, height_px: int) -> None:
        self.width_px = width_px
        self.height_px = height_px
        self.mode: str | None = None
        self.history: list[TrackerEvent] = []

    @property
    def tracking(self) -> bool:
        return self.mode is not None

    def track_point(
        self, t_s: float, x: float, y: float, radius: float, car: tuple[float, float] | None
    ) -> str:
        """MAV_CMD_CAMERA_TRACK_POINT at (x, y) within radius; car: where the car is seen now."""
        if not _normalised(x, y, radius):
            return INVALID
        radius_px = max(radius * self.width_px, 1.0)  # radius 0 is one pixel
        there = car is not None and math.hypot(
            (car[0] - x) * self.width_px, (car[1] - y) * self.height_px
        ) <= radius_px
        return self._lock(t_s, "point", there)

    def track_rectangle(
        self, t_s: float, corners: tuple[float, float, float, float], car: tuple[float, float] | None
    ) -> str:
        """MAV_CMD_CAMERA_TRACK_RECTANGLE: corners (top-left x, y, bottom-right x, y)."""
        x0, y0, x1, y1 = corners
        if not _normalised(*corners) or x1 < x0 or y1 < y0:
            return INVALID
        there = car is not None and x0 <= car[0] <= x1 and y0 <= car[1] <= y1
        return self._lock(t_s, "rectangle", there)

    def _lock(self, t_s: float, mode: str, there: bool) -> str:
        if not there:
            self.history.append(TrackerEvent(t_s, "refused"))
            return NOT_THERE  # an earlier lock is kept: the command named nothing new to follow
        self.mode = mode
        self.history.append(TrackerEvent(t_s, mode))
        return ACCEPTED

    def stop(self, t_s: float) -> None:
        """MAV_CMD_CAMERA_STOP_TRACKING (accepted when idle too: nothing is left tracking)."""
        if self.mode is not None:
            self.mode = None
            self.history.append(TrackerEvent(t_s, "stopped"))

    def lose(self, t_s: float) -> None:
        """A frame that did not show the car: the track is gone."""
        self.mode = None
        self.history.append(TrackerEvent(t_s, "lost"))
