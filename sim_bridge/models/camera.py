"""The camera and the target beacon: what a detector would report, when, and how wrong. Pure.

A pinhole camera (the scenario's [camera] resolution and field of view) on the pan-tilt mount
(sim_bridge.models.gimbal). Each capture (at rate_hz, on plant time) that sees the target inside the
field of view and not occluded makes one Detection, with the scenario's noise, dropouts and
false hits drawn from the plant's seeded generator; it is released latency_s later and carries
its capture time. Sources:

- ``image``: a normalised image point (CAMERA_TRACKING_IMAGE_STATUS, 0..1, x right, y down);
- ``geo``: a geodetic fix of the target (CAMERA_TRACKING_GEO_STATUS), noise_m per axis;
- ``follow_target``: a phone's GPS on the target (FOLLOW_TARGET). A beacon does not need the
  camera: field of view and occlusion do not stop it, dropouts and noise do.

With ``tracker = "commanded"`` an image or geo camera reports only while its own tracker
(sim_bridge.models.camera_tracker) is locked on the car; the frame that loses it makes one
report with ``lost`` set instead of a point.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_bridge.models.camera_tracker import CameraTracker
from sim_bridge.models.gimbal import GimbalPose, ned_to_camera
from sim_bridge.models.target import TargetTruth
from sim_bridge.models.vehicle import VehicleState

FALSE_HIT_MIN_M = 15.0  # a false geo/beacon hit lands this far or more from the truth
FALSE_HIT_MAX_M = 40.0
VELOCITY_NOISE_PER_M = 0.5  # (m/s) of velocity noise per m of position noise
CAMERA_SOURCES = ("image", "geo", "follow_target")


@dataclass(frozen=True, slots=True)
class Camera:
    """The scenario's [camera]: the detector's source, rate, delay and errors, and the pinhole."""

    source: str = "image"
    rate_hz: float = 15.0
    latency_s: float = 0.05
    noise_px: float = 2.0
    noise_m: float = 0.5
    dropout: float = 0.0
    false_rate: float = 0.0
    width_px: int = 1280
    height_px: int = 720
    hfov_deg: float = 80.0
    vfov_deg: float = 50.0
    pan_deg: float = 0.0
    tilt_deg: float = 45.0  # down from the horizon
    gimbal: bool = True  # on a pan-tilt gimbal the autopilot manages; False: fixed at pan/tilt
    tracker: str = "always"  # "commanded": a MAVLink camera's tracker, started by command


@dataclass(frozen=True, slots=True)
class Detection:
    """One report. Image: point_x/point_y, normalised. Geo and beacon: NED position m, velocity m/s.

    ``capture_t_s`` is when the scene was seen; ``roll``, ``pitch``, ``yaw`` (rad) and ``pan``,
    ``tilt`` (rad) are the airframe and mount at that instant; ``sigma`` is the noise's standard
    deviation (px for image, m for geo and beacon); ``false_hit`` is ground truth for tests;
    ``lost``: the camera's tracker lost the car in this frame (no point, no position).
    """

    capture_t_s: float
    source: str
    point_x: float = math.nan
    point_y: float = math.nan
    north: float = math.nan
    east: float = math.nan
    down: float = math.nan
    vn: float = math.nan
    ve: float = math.nan
    vd: float = math.nan
    sigma: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    pan: float = 0.0
    tilt: float = 0.0
    false_hit: bool = False
    lost: bool = False


def project(
    cam: Camera, vehicle: VehicleState, pose: GimbalPose, north: float, east: float, down: float
) -> tuple[float, float] | None:
    """Normalised image point (x right, y down, 0..1 inside) of a NED point; None if behind."""
    xc, yc, zc = ned_to_camera(
        vehicle.roll, vehicle.pitch, vehicle.yaw, pose.pan, pose.tilt,
        north - vehicle.north, east - vehicle.east, down - vehicle.down,
    )  # fmt: skip
    if xc <= 1e-6:
        return None
    u = 0.5 + 0.5 * (yc / xc) / math.tan(math.radians(cam.hfov_deg) / 2.0)
    v = 0.5 + 0.5 * (zc / xc) / math.tan(math.radians(cam.vfov_deg) / 2.0)
    return u, v


def in_view(
    cam: Camera, vehicle: VehicleState, pose: GimbalPose, target: TargetTruth, ground_down_m: float
) -> bool:
    """The target's ground point is inside the field of view (occlusion not considered)."""
    p = project(cam, vehicle, pose, target.north, target.east, ground_down_m)
    return p is not None and 0.0 <= p[0] <= 1.0 and 0.0 <= p[1] <= 1.0


def seen_at(
    cam: Camera, vehicle: VehicleState, pose: GimbalPose, target: TargetTruth, ground_down_m: float
) -> tuple[float, float] | None:
    """Where in the image the target is seen now (in view and not hidden), noise-free; else None."""
    if not (target.visible and in_view(cam, vehicle, pose, target, ground_down_m)):
        return None
    return project(cam, vehicle, pose, target.north, target.east, ground_down_m)


class CameraModel:
    """Captures at rate_hz and releases each detection latency_s later (a FIFO on plant time)."""

    def __init__(self, cam: Camera, rng: np.random.Generator, ground_down_m: float = 0.0) -> None:
        self.cam = cam
        self.rng = rng
        self.ground_down_m = ground_down_m
        self.period_s = 1.0 / cam.rate_hz
        self.next_capture_t_s = 0.0
        self.queue: deque[Detection] = deque()
        self.captures = 0
        self.dropped = 0
        self.false_hits = 0
        self.tracker = CameraTracker(cam.width_px, cam.height_px) if cam.tracker == "commanded" else None

    def capture(
        self,
        t_s: float,
        vehicle: VehicleState,
        pose: GimbalPose,
        target: TargetTruth,
        view: bool | None = None,
    ) -> None:
        """Called every plant step; captures when a frame is due. ``view``: in_view() of this
        step if the caller has it already (the plant's truth needs it every step)."""
        if t_s + 1e-9 < self.next_capture_t_s:
            return
        self.next_capture_t_s += self.period_s * max(
            1, math.floor((t_s - self.next_capture_t_s) / self.period_s) + 1
        )
        cam = self.cam
        if view is None and cam.source != "follow_target":
            view = in_view(cam, vehicle, pose, target, self.ground_down_m)
        seen = cam.source == "follow_target" or (target.visible and bool(view))
        if self.tracker is not None and not self._still_tracked(t_s, seen):
            return
        if not seen:
            return
        self.captures += 1
        if self.rng.random() < cam.dropout:
            self.dropped += 1
            return
        false_hit = self.rng.random() < cam.false_rate
        self.false_hits += false_hit
        at = {
            "capture_t_s": t_s,
            "source": cam.source,
            "roll": vehicle.roll,
            "pitch": vehicle.pitch,
            "yaw": vehicle.yaw,
            "pan": pose.pan,
            "tilt": pose.tilt,
            "false_hit": false_hit,
        }
        if cam.source == "image":
            det = self._image(vehicle, pose, target, false_hit, at)
        else:
            det = self._geo(target, false_hit, at)
        self.queue.append(det)

    def _still_tracked(self, t_s: float, seen: bool) -> bool:
        """The camera's tracker is locked on and this frame shows the car; a frame that does not
        loses it, said by one report with ``lost`` set."""
        tracker = self.tracker
        assert tracker is not None
        if not tracker.tracking:
            return False
        if not seen:
            tracker.lose(t_s)
            self.queue.append(Detection(capture_t_s=t_s, source=self.cam.source, lost=True))
        return seen

    def _image(
        self,
        vehicle: VehicleState,
        pose: GimbalPose,
        target: TargetTruth,
        false_hit: bool,
        at: dict[str, Any],
    ) -> Detection:
        cam = self.cam
        if false_hit:
            u, v = (float(x) for x in self.rng.random(2))
        else:
            p = project(cam, vehicle, pose, target.north, target.east, self.ground_down_m)
            assert p is not None  # in view was checked by the caller
            du, dv = self.rng.normal(0.0, cam.noise_px, 2) if cam.noise_px > 0 else (0.0, 0.0)
            u = min(max(p[0] + du / cam.width_px, 0.0), 1.0)
            v = min(max(p[1] + dv / cam.height_px, 0.0), 1.0)
        return Detection(point_x=u, point_y=v, sigma=cam.noise_px, **at)

    def _geo(self, target: TargetTruth, false_hit: bool, at: dict[str, Any]) -> Detection:
        cam = self.cam
        sig = cam.noise_m
        n = target.north + (self.rng.normal(0.0, sig) if sig > 0 else 0.0)
        e = target.east + (self.rng.normal(0.0, sig) if sig > 0 else 0.0)
        d = self.ground_down_m + (self.rng.normal(0.0, sig) if sig > 0 else 0.0)
        vsig = VELOCITY_NOISE_PER_M * sig
        vn = target.speed * math.cos(target.heading) + (self.rng.normal(0.0, vsig) if vsig > 0 else 0.0)
        ve = target.speed * math.sin(target.heading) + (self.rng.normal(0.0, vsig) if vsig > 0 else 0.0)
        if false_hit:
            rng_m = self.rng.uniform(FALSE_HIT_MIN_M, FALSE_HIT_MAX_M)
            bearing = self.rng.uniform(-math.pi, math.pi)
            n, e = n + rng_m * math.cos(bearing), e + rng_m * math.sin(bearing)
        return Detection(north=n, east=e, down=d, vn=vn, ve=ve, vd=0.0, sigma=sig, **at)

    def due(self, t_s: float) -> list[Detection]:
        """Detections whose latency has passed by t_s, oldest first."""
        out = []
        while self.queue and self.queue[0].capture_t_s + self.cam.latency_s <= t_s + 1e-9:
            out.append(self.queue.popleft())
        return out
