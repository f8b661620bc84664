"""Detections into the estimator: dated, placed against the vehicle as it was, checked. Pure.

An image point needs the camera's attitude, the vehicle's pose at the frame's capture time
and the ground's height (flat ground: detections.ground_height_m above home, or the terrain
under the vehicle while TERRAIN_REPORT says where it is); a geodetic fix needs home. Each
detection becomes a Measurement (companion.estimation.detections), is checked for range and
speed (companion.estimation.plausibility), and what passes goes to the estimator; each drop
is counted by its reason.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

from companion import events as ev
from companion.actions import Action, RequestTerrainReports
from companion.config import Config
from companion.estimation import detections, plausibility
from companion.estimation.estimator import TargetSource
from companion.tracking.counters import TrackerCounters
from companion.values import Measurement, VehiclePose

POSE_HISTORY_S = 2.0  # vehicle poses kept to look up the pose at a detection's capture time
GIMBAL_TIME_MAX_AGE_S = 0.5  # a gimbal attitude older than this does not date a detection
GIMBAL_TIME_AHEAD_S = 0.1  # a frame may be stamped a step before the state that follows it
# TERRAIN_REPORT is asked for at TERRAIN_REPORT_HZ (ArduPilot; PX4 has none), at the first
# vehicle state and each TERRAIN_ASK_PERIOD_S after, TERRAIN_ASKS times in all unless one comes (a lost
# command is not retried by anyone else). A report TERRAIN_MAX_AGE_S old means the stream
# stopped, and it is no longer the ground under a vehicle that moved on.
TERRAIN_REPORT_HZ = 1.0
TERRAIN_ASKS = 3
TERRAIN_ASK_PERIOD_S = 1.0
TERRAIN_MAX_AGE_S = 5.0

Detection = ev.ImageDetection | ev.GeoDetection | ev.FollowTarget


@dataclass(slots=True)
class _Pose:
    t_s: float
    pose: VehiclePose


@dataclass(frozen=True, slots=True)
class _Terrain:
    t_s: float  # vehicle time of the pose it was placed by
    down_m: float  # the ground under the vehicle, local NED


def _time_of(p: _Pose) -> float:
    return p.t_s


class DetectionIntake:
    """The vehicle's recent poses, the gimbal's attitude and home: what a detection is read against."""

    def __init__(self, cfg: Config, est: TargetSource, counters: TrackerCounters) -> None:
        self.cfg = cfg
        self.est = est
        self.counters = counters
        self.poses: deque[_Pose] = deque()
        self._in_order = True  # the poses' times never decrease (add_pose keeps it known)
        self.gimbal: ev.GimbalAttitude | None = None
        self.gimbal_moves = cfg.tracker.gimbal == "track"  # a gimbal we point (the tracker says)
        self.home: ev.HomePosition | None = None
        self.geo_home: detections.Home | None = None  # the same home, as geo detections take it
        self.beacon_clock = detections.SenderClock()  # FOLLOW_TARGET's sender's clock, to the vehicle's
        self.terrain: _Terrain | None = None
        self.terrain_asked_t_s: list[float] = []  # vehicle times TERRAIN_REPORT was asked for

    def home_down_m(self) -> float:
        return self.home.down_m if self.home is not None else 0.0

    def ask_terrain(self, t_s: float) -> list[Action]:
        """At a vehicle state of an autopilot that reports terrain: ask for TERRAIN_REPORT if
        none came yet and an ask is due (see TERRAIN_ASKS)."""
        asked = self.terrain_asked_t_s
        if self.terrain is not None or len(asked) >= TERRAIN_ASKS:
            return []
        if asked and t_s - asked[-1] < TERRAIN_ASK_PERIOD_S:
            return []
        asked.append(t_s)
        return [RequestTerrainReports(TERRAIN_REPORT_HZ)]

    def set_terrain(self, t: ev.TerrainHeight) -> bool:
        """The ground under the vehicle from TERRAIN_REPORT, placed in the local frame by the
        latest pose (the report has no time); False without a pose to place it by."""
        if not self.poses:
            return False
        latest = self.poses[-1]
        self.terrain = _Terrain(latest.t_s, latest.pose.down_m + t.height_m)
        return True

    def ground_down_m(self, t_s: float) -> float:
        """Where image rays meet the ground (NED down, m) at vehicle time t_s: the terrain from
        a TERRAIN_REPORT at most TERRAIN_MAX_AGE_S old, else detections.ground_height_m above home."""
        terrain = self.terrain
        if terrain is not None and abs(t_s - terrain.t_s) <= TERRAIN_MAX_AGE_S:
            return terrain.down_m
        return self.home_down_m() - self.cfg.detections.ground_height_m

    def set_home(self, h: ev.HomePosition) -> None:
        self.home = h
        self.geo_home = detections.Home(h.lat_deg, h.lon_deg, h.alt_m, h.north_m, h.east_m, h.down_m)

    def add_pose(self, t_s: float, pose: VehiclePose) -> None:
        poses = self.poses
        if not poses:
            self._in_order = True
        elif t_s < poses[-1].t_s:
            self._in_order = False  # a reordered state: _pose_at looks at them all
        poses.append(_Pose(t_s, pose))
        while poses and poses[0].t_s < t_s - POSE_HISTORY_S:
            poses.popleft()

    def _pose_at(self, t_s: float) -> VehiclePose | None:
        """The pose nearest in time (the earliest of equals), by bisection while the poses are
        in time order (the usual case: 100 of them, a detection's at most a few back)."""
        poses = self.poses
        if not poses:
            return None
        if not self._in_order:
            return min(poses, key=lambda p: abs(p.t_s - t_s)).pose
        i = bisect.bisect_left(poses, t_s, key=_time_of)
        if i == len(poses) or (i > 0 and t_s - poses[i - 1].t_s <= poses[i].t_s - t_s):
            i = bisect.bisect_left(poses, poses[i - 1].t_s, key=_time_of)  # the earliest of equals
        return poses[i].pose

    def _capture_time(self, vehicle_t_s: float) -> float:
        """CAMERA_TRACKING_* have no time field: the gimbal attitude sent with the frame has
        (GIMBAL_DEVICE_ATTITUDE_STATUS.time_boot_ms); without a recent one, vehicle time
        minus the configured latency."""
        g = self.gimbal
        if g is not None and -GIMBAL_TIME_AHEAD_S <= vehicle_t_s - g.t_s <= GIMBAL_TIME_MAX_AGE_S:
            return g.t_s
        return vehicle_t_s - self.cfg.camera.latency_s

    def on_detection(self, det: Detection, vehicle_t_s: float | None) -> None:
        """A detection from an allowed camera/vision component: to a measurement, to the filter."""
        if vehicle_t_s is None:
            self.counters.detections_dropped += 1
            return
        m, pose = self._measure(det, vehicle_t_s)
        if m is not None and pose is None:  # a geodetic detection: the vehicle where it was then
            pose = self._pose_at(m.t_s)
        if m is None or pose is None:  # nothing measured, or no vehicle position to range it from
            self.counters.detections_dropped += 1
            return
        # A copy or an older detection is the estimator's to drop (out_of_order): no prediction
        # for it (a storm of copies would cost one each).
        track_s = self.est.track_time_s
        track = self.est.estimate(m.t_s) if track_s is not None and m.t_s > track_s else None
        max_range_m = self._max_range_m(pose, m.t_s, image=isinstance(det, ev.ImageDetection))
        max_speed = self.cfg.detections.max_target_speed_m_s
        why = plausibility.implausible(m, (pose.north_m, pose.east_m), max_range_m, track, max_speed)
        if why == plausibility.OUT_OF_RANGE:
            self.counters.detections_out_of_range += 1
        elif why == plausibility.TOO_FAST:
            self.counters.detections_too_fast += 1
        else:
            self.counters.detections += 1
            result = self.est.update(m)
            self.counters.estimator[result] = self.counters.estimator.get(result, 0) + 1

    def _measure(self, det: Detection, vehicle_t_s: float) -> tuple[Measurement | None, VehiclePose | None]:
        """The detection as a measurement, and for an image the pose it was taken from."""
        cam = self.cfg.camera
        if isinstance(det, ev.ImageDetection):
            t_s = self._capture_time(vehicle_t_s)
            pose = self._pose_at(t_s)
            if pose is None:
                return None, None
            if self.gimbal is not None:
                r = detections.camera_to_ned_gimbal(
                    self.gimbal.q, self.gimbal.yaw_in_earth_frame, pose.yaw_rad
                )
            else:
                r = detections.camera_to_ned_fixed(pose, cam)
            m = detections.image_point_to_measurement(
                t_s, det.point_x, det.point_y, r, pose, cam, self.ground_down_m(t_s)
            )
            return m, pose
        home = self.geo_home
        if home is None:
            return None, None
        if isinstance(det, ev.GeoDetection):
            m = detections.geo_to_measurement(
                self._capture_time(vehicle_t_s), det.lat_e7, det.lon_e7, det.alt_m, det.h_acc_m,
                det.vel_ned_m_s, det.vel_acc_m_s, home, cam,
            )  # fmt: skip
            return m, None
        t_s = self.beacon_clock.capture_time(det.timestamp_ms * 1e-3, vehicle_t_s, cam.latency_s)
        m = detections.follow_target_to_measurement(
            t_s, det.lat_e7, det.lon_e7, det.alt_m, det.vel_ned_m_s, det.position_cov, home, cam
        )
        return m, None

    def _max_range_m(self, pose: VehiclePose, t_s: float, image: bool) -> float:
        """detections.max_range_m, or for an image detection from the camera model at the height
        flown (at least the configured altitude; a gimbal that moves, ours or one that reports
        its attitude, can look up to plausibility.MIN_DEPRESSION_DEG below the horizon). A geo
        or FOLLOW_TARGET fix has no camera range: its own accuracy and the target's possible
        speed check it (plausibility.TOO_FAST), so a far vehicle can find the car again."""
        cfg = self.cfg
        if cfg.detections.max_range_m > 0.0:
            return cfg.detections.max_range_m
        if not image:
            return math.inf
        height_m = max(cfg.vehicle.altitude_m, self.ground_down_m(t_s) - pose.down_m)
        moves = self.gimbal_moves or self.gimbal is not None
        return plausibility.default_max_range_m(cfg.camera, height_m, moves, cfg.limits.max_accel_m_s2)
