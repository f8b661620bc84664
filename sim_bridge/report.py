"""Ground truth of a plant run: the report (JSON) and the trace (CSV). Pure apart from writing files.

Errors follow docs/law.md from true positions: d the horizontal distance, e2 = line-of-sight bearing
minus yaw (pointing), e3 = target course minus bearing (alignment), all wrapped to (-pi, pi].
Everything except ``distance_m.min`` before the first sample is measured after settle_s. In
view means inside the camera's field of view (occlusion aside); a lost event
(``lost_events``, ``longest_loss_s``) is a stretch out of view longer than LOST_AFTER_S. Lateral
acceleration is the horizontal acceleration across the velocity (the centripetal load of a
turn); accel_rms the RMS of the horizontal acceleration (the control effort).

Losses and reacquisition (class LossLog), from the truth alone, after settle_s. The car is
*detectable* at a sample when it is in view and not occluded (``target.visible``); this is
what the camera could see, whatever the tracker does with it.

- ``losses``: stretches of more than LOST_AFTER_S in which the car is not detectable. A loss
  lasts until the car is reacquired: a glimpse shorter than REACQUIRE_S between two such
  stretches does not end it (both are one loss).
- ``losses_reacquired``: losses after which the car is detectable continuously for at least
  REACQUIRE_S before the run ends; the loss ends at the start of that stretch.
- ``reacquire_s``: per reacquired loss, in order, the time from when the car could be seen again
  in principle to the start of that stretch: from the end of the car's last occlusion within
  the loss if it was occluded in it (a car that comes out of a tunnel into view is reacquired
  at once: 0 s), else from the loss's start (out of frame only: the whole loss).
  ``reacquire_median_s``, ``reacquire_max_s``: their median and largest, None without one.
- ``loss_d_m``: per loss, the largest horizontal distance from its start to its end (the
  sample that starts the reacquisition included; the run's end for a loss never reacquired);
  ``loss_d_max_m`` the largest of them, None without a loss.
- ``ends_lost``: the run ended inside a loss (not reacquired, or in view for less than
  REACQUIRE_S at the end).
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from sim_bridge.models.target import TargetTruth
from sim_bridge.models.vehicle import VehicleState

LOST_AFTER_S = 1.0
REACQUIRE_S = 1.0  # detectable this long without a break after a loss: reacquired
TRACE_FIELDS = (
    "t_s", "mode", "armed", "offboard", "north", "east", "down", "vn", "ve", "vd", "roll", "pitch",
    "yaw", "yaw_rate", "target_north", "target_east", "target_heading", "target_speed",
    "target_visible", "distance_m", "e2_rad", "e3_rad", "in_view", "pan_rad", "tilt_rad",
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class Sample:
    """One plant step's truth, as the report and the trace see it."""

    t_s: float
    mode: str
    armed: bool
    offboard: bool
    vehicle: VehicleState
    target: TargetTruth
    in_view: bool
    pan_rad: float
    tilt_rad: float

    @property
    def distance_m(self) -> float:
        return math.hypot(self.target.north - self.vehicle.north, self.target.east - self.vehicle.east)

    @property
    def bearing_rad(self) -> float:
        return math.atan2(self.target.east - self.vehicle.east, self.target.north - self.vehicle.north)

    @property
    def e2_rad(self) -> float:
        return math.remainder(self.bearing_rad - self.vehicle.yaw, 2.0 * math.pi)

    @property
    def e3_rad(self) -> float:
        return math.remainder(self.target.heading - self.bearing_rad, 2.0 * math.pi)


def _r(x: float) -> float:
    """Rounded so that two identical runs print identical JSON and noise in the last bit does not show."""
    return round(float(x), 6)


class LossLog:
    """Losses of the car and their reacquisition, sample by sample (the module docstring's
    definitions). ``record`` every sample after settle, in time order; ``summary`` at the end."""

    def __init__(self) -> None:
        self.last_t_s = 0.0
        self.gap_start_s: float | None = None  # the current stretch not detectable: its start
        self.gap_d_m = 0.0  # and its largest distance
        self.loss_start_s: float | None = None  # inside a loss (not yet reacquired): its start
        self.loss_d_m = 0.0  # its largest distance so far
        self.view_start_s: float | None = None  # inside a loss, detectable again since then
        self.view_d_m = 0.0  # the distance at view_start_s (the loss's end if it is confirmed)
        self.window_d_m = 0.0  # the largest distance since view_start_s
        self.last_occluded_s: float | None = None  # the last sample the car was occluded
        self.occlusion_end_s: float | None = None  # the first sample visible after it
        self.prev_visible: bool | None = None
        self.reacquire_s: list[float] = []
        self.loss_d: list[float] = []  # per loss closed so far, reacquired or not
        self.reacquired = 0

    def record(self, t_s: float, in_view: bool, visible: bool, d_m: float) -> None:
        self.last_t_s = t_s
        if not visible:
            self.last_occluded_s = t_s
        elif self.prev_visible is False:
            self.occlusion_end_s = t_s
        self.prev_visible = visible
        if not (in_view and visible):
            if self.view_start_s is not None:  # a glimpse inside a loss, too short to end it
                self.loss_d_m = max(self.loss_d_m, self.window_d_m)
                self.view_start_s = None
            if self.gap_start_s is None:
                self.gap_start_s, self.gap_d_m = t_s, d_m
            else:
                self.gap_d_m = max(self.gap_d_m, d_m)
            return
        if self.gap_start_s is not None:  # detectable again
            if self.loss_start_s is not None:
                self.loss_d_m = max(self.loss_d_m, self.gap_d_m)
            elif t_s - self.gap_start_s > LOST_AFTER_S:
                self.loss_start_s, self.loss_d_m = self.gap_start_s, self.gap_d_m
            self.gap_start_s = None
            if self.loss_start_s is not None:
                self.view_start_s, self.view_d_m, self.window_d_m = t_s, d_m, d_m
        elif self.view_start_s is not None:
            self.window_d_m = max(self.window_d_m, d_m)
        if self.view_start_s is not None and t_s - self.view_start_s >= REACQUIRE_S - 1e-9:
            self._reacquired(self.view_start_s)

    def _reacquired(self, at_s: float) -> None:
        start = self.loss_start_s
        assert start is not None
        occluded = self.last_occluded_s is not None and self.last_occluded_s >= start
        clock = self.occlusion_end_s if occluded and self.occlusion_end_s is not None else start
        self.reacquire_s.append(at_s - clock)
        self.loss_d.append(max(self.loss_d_m, self.view_d_m))
        self.reacquired += 1
        self.loss_start_s = self.view_start_s = None

    def summary(self) -> dict[str, Any]:
        """The report's loss keys; a loss still open at the last sample counts, never reacquired."""
        loss_d = list(self.loss_d)
        if self.loss_start_s is not None:
            d = self.loss_d_m
            if self.gap_start_s is not None:
                d = max(d, self.gap_d_m)
            if self.view_start_s is not None:
                d = max(d, self.window_d_m)
            loss_d.append(d)
        elif self.gap_start_s is not None and self.last_t_s - self.gap_start_s > LOST_AFTER_S:
            loss_d.append(self.gap_d_m)
        times = self.reacquire_s
        return {
            "losses": len(loss_d),
            "losses_reacquired": self.reacquired,
            "reacquire_s": [_r(x) for x in times],
            "reacquire_median_s": _r(statistics.median(times)) if times else None,
            "reacquire_max_s": _r(max(times)) if times else None,
            "loss_d_m": [_r(x) for x in loss_d],
            "loss_d_max_m": _r(max(loss_d)) if loss_d else None,
            "ends_lost": len(loss_d) > self.reacquired,
        }


class GroundTruth:
    """Accumulates the report's numbers step by step (no time series kept)."""

    def __init__(self, scenario_name: str, autopilot: str, R_m: float, settle_s: float) -> None:
        self.scenario_name = scenario_name
        self.autopilot = autopilot
        self.R_m = R_m
        self.settle_s = settle_s
        self.n = 0
        self.last_t_s = 0.0
        self.d_min = math.inf
        self.d_max = 0.0
        self.d_sum = 0.0
        self.e1_sq = 0.0
        self.e2_max = 0.0
        self.e2_sq = 0.0
        self.e3_max = 0.0
        self.in_view_n = 0
        self.offboard_n = 0
        self.lost_events = 0
        self.out_since_s: float | None = None
        self.longest_loss_s = 0.0
        self.max_speed = 0.0
        self.max_lat_acc = 0.0
        self.max_yaw_rate = 0.0
        self.accel_sq = 0.0
        self.modes: list[str] = []
        self.loss_log = LossLog()

    def record(self, s: Sample) -> None:
        if not self.modes or self.modes[-1] != s.mode:
            self.modes.append(s.mode)
        self.last_t_s = s.t_s
        if s.t_s < self.settle_s:
            return
        self.n += 1
        d = s.distance_m
        self.d_min, self.d_max, self.d_sum = min(self.d_min, d), max(self.d_max, d), self.d_sum + d
        self.e1_sq += (d - self.R_m) ** 2
        e2 = s.e2_rad
        self.e2_max, self.e2_sq = max(self.e2_max, abs(e2)), self.e2_sq + e2 * e2
        self.e3_max = max(self.e3_max, abs(s.e3_rad))
        self.loss_log.record(s.t_s, s.in_view, s.target.visible, d)
        self.offboard_n += s.offboard
        if s.in_view:
            self.in_view_n += 1
            self._end_loss(s.t_s)
        elif self.out_since_s is None:
            self.out_since_s = s.t_s
        v = s.vehicle
        speed = math.hypot(v.vn, v.ve)
        self.max_speed = max(self.max_speed, speed)
        if speed > 0.1:
            self.max_lat_acc = max(self.max_lat_acc, abs(v.vn * v.ae - v.ve * v.an) / speed)
        self.max_yaw_rate = max(self.max_yaw_rate, abs(v.yaw_rate))
        self.accel_sq += v.an * v.an + v.ae * v.ae

    def _end_loss(self, t_s: float) -> None:
        if self.out_since_s is None:
            return
        length = t_s - self.out_since_s
        self.longest_loss_s = max(self.longest_loss_s, length)
        self.lost_events += length > LOST_AFTER_S
        self.out_since_s = None

    def to_dict(self, setpoints_received: int, extra: dict[str, Any]) -> dict[str, Any]:
        """The report; ``extra`` (counters, wall-clock figures) is appended as is."""
        self._end_loss(self.last_t_s)
        n = max(self.n, 1)
        duration = self.last_t_s
        report: dict[str, Any] = {
            "scenario": self.scenario_name,
            "autopilot": self.autopilot,
            "duration_s": _r(duration),
            "settle_s": _r(self.settle_s),
            "samples": self.n,
            "distance_m": {
                "min": _r(self.d_min) if self.n else None,
                "max": _r(self.d_max),
                "mean": _r(self.d_sum / n),
                "rms_error": _r(math.sqrt(self.e1_sq / n)),
            },
            "pointing_error_rad": {"max_abs": _r(self.e2_max), "rms": _r(math.sqrt(self.e2_sq / n))},
            "alignment_error_rad": {"max_abs": _r(self.e3_max)},
            "in_view_fraction": _r(self.in_view_n / n),
            "lost_events": self.lost_events,
            "longest_loss_s": _r(self.longest_loss_s),
            **self.loss_log.summary(),
            "vehicle": {
                "max_speed": _r(self.max_speed),
                "max_lateral_accel": _r(self.max_lat_acc),
                "max_yaw_rate": _r(self.max_yaw_rate),
                "accel_rms": _r(math.sqrt(self.accel_sq / n)),
            },
            "offboard_fraction": _r(self.offboard_n / n),
            "setpoints_received": setpoints_received,
            "setpoint_rate_hz": _r(setpoints_received / duration if duration > 0 else 0.0),
            "modes": list(self.modes),
        }
        report.update(extra)
        return report


def write_report(report: dict[str, Any], path: str | Path) -> None:
    Path(path).write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")


# One trace row as csv.writer writes it (no field of it ever needs quoting), in one format
# operation: csv's per-field path cost twice as much, every step.
_TRACE_ROW = (
    ",".join(
        ("%.3f", "%s", "%d", "%d")  # t_s, mode, armed, offboard
        + ("%.4f",) * 6  # north .. vd
        + ("%.5f",) * 4  # roll .. yaw_rate
        + ("%.4f", "%.4f", "%.5f", "%.3f", "%d")  # the target
        + ("%.4f", "%.5f", "%.5f", "%d", "%.5f", "%.5f")  # distance, e2, e3, in view, pan, tilt
    )
    + "\r\n"
)


class TraceWriter:
    """The time series, one CSV row per plant step."""

    def __init__(self, path: str | Path) -> None:
        # Closed by close(): the file stays open for the whole run.
        self._file: TextIO = Path(path).open("w", newline="", encoding="utf-8")  # noqa: SIM115
        csv.writer(self._file).writerow(TRACE_FIELDS)

    def write(self, s: Sample) -> None:
        v, t = s.vehicle, s.target
        self._file.write(
            _TRACE_ROW
            % (
                s.t_s, s.mode, s.armed, s.offboard,
                v.north, v.east, v.down, v.vn, v.ve, v.vd, v.roll, v.pitch, v.yaw, v.yaw_rate,
                t.north, t.east, t.heading, t.speed, t.visible,
                s.distance_m, s.e2_rad, s.e3_rad, s.in_view, s.pan_rad, s.tilt_rad,
            )
        )  # fmt: skip

    def close(self) -> None:
        self._file.close()
