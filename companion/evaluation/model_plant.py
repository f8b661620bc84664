"""``--plant models``: the app's Tracker flown on sim_bridge's World, the MAVLink wire left out.

What `companion demo` does over UDP in lockstep, without sockets or codecs, to the last bit.
The Tracker is the app's (the configuration given, the estimator `make_estimator` builds or a
substitute behind its interface, engage on). Each plant step k at t_k it gets what the app's
backend would decode from what sim_bridge.server sends, in the server's order: the detections
due (an image or geo detection after the GIMBAL_DEVICE_ATTITUDE_STATUS that dates it), then
the streams due at the rates the app asks for (HEARTBEAT, HOME_POSITION, the gimbal status,
ATTITUDE, LOCAL_POSITION_NED last, which the tracker answers), every float field rounded to
float32 as the wire carries it. Its actions are carried out on the World as the server carries
out the messages, at t_k (lockstep: the answer arrives before the plant steps): Setpoint ->
``offer_setpoint`` of a BODY_NED 0x05C7 setpoint; GimbalPoint -> the gimbal; RequestMode ->
the flavour's DO_SET_MODE, read by the plant one step later (the backend sends it from a task,
after the answer), a refusal retried after command_timeout_s as the backend does. Then the
World steps. The tracker's clock is the vehicle's, as the app's in lockstep: the stamp of the
last state. A run is a pure function of its inputs. Scenario events (link drops, takeovers,
freezes) are the MAVLink plant's alone.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from companion import actions as act
from companion import events as ev
from companion.config import Config
from companion.estimation.estimator import TargetSource
from companion.mavlink.decode import gimbal_yaw_in_earth_frame
from companion.mavlink.flavours import flavour_named, vehicle_mode
from companion.mavlink.pymavlink_backend import stream_intervals
from companion.mavlink.wire import (
    GIMBAL_POINT_FLAGS,
    MAV_FRAME_BODY_NED,
    RESULT_NAMES,
    TYPE_MASK_VEL_YAWRATE,
    float32,
    mavlink2,
)
from companion.tracker import Tracker
from companion.tracking.modes import Mode
from sim_bridge.autopilot import FLAVOURS, SetpointIn
from sim_bridge.autopilot.base import mavlink
from sim_bridge.autopilot.timing import StreamTiming
from sim_bridge.models.camera import Detection
from sim_bridge.models.gimbal import MANAGER_RANGES_RAD, vehicle_frame_quaternion
from sim_bridge.models.target import TargetTruth
from sim_bridge.report import Sample
from sim_bridge.scenario import Scenario
from sim_bridge.server import COMPID_GIMBAL, DEFAULT_STREAMS_S, STATE_MESSAGE
from sim_bridge.world import World

TRACKED_STREAMS = ("HEARTBEAT", "HOME_POSITION", "GIMBAL_DEVICE_ATTITUDE_STATUS", "ATTITUDE", STATE_MESSAGE)
TRUTH_HISTORY_S = 2.0  # target truth kept for a source that looks up a detection's capture time
# As the plant's gimbal status has its flags, decoded as the backend decodes them.
_GIMBAL_YAW_IN_EARTH_FRAME = gimbal_yaw_in_earth_frame(mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)


@dataclass(frozen=True, slots=True)
class StreamSchedule:
    """The flavour's state stream (its send period and stamps, sim_bridge.autopilot.timing) and,
    per tracked stream, every how many sends it goes out, as the server schedules them: at its
    default interval, or at the rate the app's backend asks for at the autopilot's first
    HEARTBEAT (SET_MESSAGE_INTERVAL, pymavlink_backend.stream_intervals; HOME_POSITION at 1 Hz
    instead of the plant's 0.5). The request is answered within the first steps, before any
    of these streams is due again, so it holds from step 0."""

    timing: StreamTiming
    every_steps: tuple[tuple[str, int], ...]  # in the server's send order, the state last

    @classmethod
    def of_plant(cls, autopilot: str, cfg: Config) -> StreamSchedule:
        timing = FLAVOURS[autopilot].stream_timing
        period = timing.send_period_s
        interval_s = dict(DEFAULT_STREAMS_S)
        for msg_id, rate_hz in stream_intervals(cfg).items():
            interval_s[mavlink2.mavlink_map[msg_id].msgname] = 1.0 / rate_hz
        every = tuple((name, max(1, round(interval_s[name] / period))) for name in TRACKED_STREAMS)
        return cls(timing, every)

    def due(self, k: int) -> list[str]:
        """The streams step k sends (every stream goes out at step 0)."""
        return [name for name, n in self.every_steps if k % n == 0]


@dataclass(slots=True)
class _Retry:
    t_s: float
    kind: str
    attempt: int


class ModelPlant:
    """One scenario flown by the app's Tracker on a World; see the module docstring."""

    def __init__(
        self,
        scenario: Scenario,
        cfg: Config,
        autopilot: str,
        make_source: Callable[[Callable[[float], TargetTruth]], TargetSource],
        on_sample: Callable[[Sample], None] | None = None,
    ) -> None:
        if scenario.events:
            raise ValueError(f"{scenario.name}: scenario events are flown by --plant mavlink only")
        self.scenario = scenario
        self.cfg = cfg
        self.world = World(scenario, autopilot, start_airborne=True)
        self.schedule = StreamSchedule.of_plant(autopilot, cfg)
        self.tracker = Tracker(cfg, make_source(self.target_at), engage=True)
        self.flavour = flavour_named(autopilot)  # the plant's, as the backend's decoder finds it
        self.on_sample = on_sample
        self.setpoints = 0
        self.refused: dict[str, int] = {}
        self.hold_steps = 0
        # The app's clock in lockstep (companion.clocks.VehicleClock): the stamp of the last
        # state, so what comes before a step's state is read at the previous state's time.
        self.vehicle_s = 0.0
        self._truths: deque[TargetTruth] = deque([self.world.target.state])
        self._retries: list[_Retry] = []
        self._k = 0  # the step being emitted (a stream asked for starts at the next)
        self._terrain_next_k: int | None = None  # TERRAIN_REPORT's next step, once asked for
        self._terrain_every = 0
        # DO_SET_MODE sent, not yet read by the plant: the backend sends a command from a task,
        # after the setpoint that answers the state, so a lockstep plant has stepped when it
        # reads it; it is carried out at the next state, before that state's answer.
        self._commands: list[tuple[str, int]] = []

    def target_at(self, t_s: float) -> TargetTruth:
        """The target's truth at the plant step nearest t_s (within the last TRUTH_HISTORY_S)."""
        return min(self._truths, key=lambda tt: abs(tt.t_s - t_s))

    def run(self) -> dict[str, Any]:
        """Fly the scenario to its end; the plant's ground-truth report, with the tracker's part."""
        w, timing = self.world, self.schedule.timing
        end_k = round(self.scenario.duration_s / timing.send_period_s)  # as the server ends
        k = 0
        while True:
            t = timing.state_time_s(k)  # the server's plant time: 16/24 ms steps on PX4
            self._emit(k, t)
            if k >= end_k:
                break
            w.step(t, timing.step_s(k))
            k += 1
            sample = w.observe(timing.state_time_s(k))
            self._truths.append(w.target.state)
            while self._truths[0].t_s < sample.t_s - TRUTH_HISTORY_S:
                self._truths.popleft()
            if sample.t_s >= self.scenario.settle_s:
                self.hold_steps += self.tracker.mode == Mode.HOLD
            if self.on_sample is not None:
                self.on_sample(sample)
        gt = w.ground_truth
        tc = self.tracker.counters
        extra = {
            "seed": self.scenario.seed,
            "refused_setpoints": dict(sorted(self.refused.items())),
            "detections": {"captures": w.camera.captures, "dropped": w.camera.dropped},
            "tracker": {
                "hold_fraction": self.hold_steps / max(gt.n, 1),
                "law_errors": tc.law_errors,
                "estimator": dict(sorted(tc.estimator.items())),
                "transitions": [f"{a}->{b}" for a, b in self.tracker.transitions],
            },
        }
        return gt.to_dict(self.setpoints, extra)

    # ---- what the app's backend would decode ---------------------------------------

    def _emit(self, k: int, t: float) -> None:
        w, tr = self.world, self.tracker
        ms = round(t * 1000.0)
        for det in w.camera.due(t):
            self._detection(det, t)
        w.autopilot.texts.clear()  # STATUSTEXT: the app only logs it
        ap, st, pose = w.autopilot, w.vehicle.state, w.gimbal.pose
        self._k = k
        if self._terrain_next_k is not None and k >= self._terrain_next_k:
            self._terrain_next_k = k + self._terrain_every
            self._execute(tr.on_terrain(ev.TerrainHeight(*float32(ap.ground_down_m - st.down))), t)
        for name in self.schedule.due(k):
            if name == "HEARTBEAT":
                armed = bool(ap.base_mode() & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                hb = ev.Heartbeat(vehicle_mode(self.flavour, ap.custom_mode(), armed))
                self._execute(tr.on_heartbeat(hb, self.vehicle_s), t)
            elif name == "HOME_POSITION":
                hn, he = ap.home_ne
                lat, lon, alt = w.geodetic(hn, he, 0.0)
                lat, lon, alt = round(lat * 1e7) * 1e-7, round(lon * 1e7) * 1e-7, round(alt * 1000.0) * 1e-3
                home = ev.HomePosition(lat, lon, alt, *float32(hn, he, 0.0))
                self._execute(tr.on_home(home), t)
            elif name == "GIMBAL_DEVICE_ATTITUDE_STATUS" and self.scenario.camera.gimbal:
                q = float32(*vehicle_frame_quaternion(st.roll, st.pitch, pose.pan, pose.tilt))
                self._execute(tr.on_gimbal(ev.GimbalAttitude(ms * 1e-3, q, _GIMBAL_YAW_IN_EARTH_FRAME)), t)
            elif name == "ATTITUDE":
                att_s = round(self.schedule.timing.attitude_time_s(k) * 1000.0) * 1e-3
                self._execute(tr.on_attitude(ev.Attitude(att_s, *float32(st.roll, st.pitch, st.yaw))), t)
            else:
                vd = ap.reported_vd_m_s  # what the autopilot believes, as LOCAL_POSITION_NED says
                lp = ev.LocalPosition(ms * 1e-3, ms, *float32(st.north, st.east, st.down, st.vn, st.ve, vd))
                self.vehicle_s = max(self.vehicle_s, lp.t_s)
                answer = tr.on_local_position(lp, self.vehicle_s)
                sent, self._commands = self._commands, []
                for kind, attempt in sent:
                    self._request_mode(kind, attempt, t)
                self._execute(answer, t)
        for retry in [r for r in self._retries if r.t_s <= self.vehicle_s + 1e-9]:
            self._retries.remove(retry)
            self._commands.append((retry.kind, retry.attempt))
        self._execute(tr.on_timer(self.vehicle_s), t)

    def _detection(self, det: Detection, t: float) -> None:
        w, tr = self.world, self.tracker
        ms = round(det.capture_t_s * 1000.0)
        e: ev.ImageDetection | ev.GeoDetection | ev.FollowTarget
        if det.source == "follow_target":
            lat, lon, alt = w.geodetic(det.north, det.east, det.down)
            alt, *vel_cov = float32(alt, det.vn, det.ve, det.vd, *(det.sigma**2,) * 3)
            vel, cov = (vel_cov[0], vel_cov[1], vel_cov[2]), (vel_cov[3], vel_cov[4], vel_cov[5])
            e = ev.FollowTarget(ms, round(lat * 1e7), round(lon * 1e7), alt, vel, cov)
        else:
            if self.scenario.camera.gimbal:  # the gimbal status sent just before the capture
                q = float32(*vehicle_frame_quaternion(det.roll, det.pitch, det.pan, det.tilt))
                self._execute(tr.on_gimbal(ev.GimbalAttitude(ms * 1e-3, q, _GIMBAL_YAW_IN_EARTH_FRAME)), t)
            if det.source == "image":
                e = ev.ImageDetection(*float32(det.point_x, det.point_y))
            else:
                lat, lon, alt = w.geodetic(det.north, det.east, det.down)
                alt, sigma, vn, ve, vd, vel_acc = float32(
                    alt, det.sigma, det.vn, det.ve, det.vd, 0.5 * det.sigma
                )
                e = ev.GeoDetection(round(lat * 1e7), round(lon * 1e7), alt, sigma, (vn, ve, vd), vel_acc)
        self._execute(tr.on_detection(e), t)

    # ---- what the server does with the app's messages ------------------------------

    def _execute(self, actions: list[act.Action], t: float) -> None:
        for a in actions:
            if isinstance(a, act.Setpoint):
                self.setpoints += 1
                # The fields the backend sends (pymavlink_backend.send_setpoint).
                vx, vy, vz, yaw_rate = float32(a.vx, a.vy, a.vz, a.yaw_rate)
                frame, mask = MAV_FRAME_BODY_NED, TYPE_MASK_VEL_YAWRATE
                sp = SetpointIn(frame, mask, 0.0, 0.0, 0.0, vx, vy, vz, 0.0, yaw_rate)
                refused = self.world.autopilot.offer_setpoint(sp, t)
                if refused is not None:
                    self.refused[refused] = self.refused.get(refused, 0) + 1
            elif isinstance(a, act.RequestMode):
                self._commands.append((a.kind, 0))
            elif isinstance(a, act.ReadParams):
                self._answer_params(a.names, t)
            elif isinstance(a, act.RequestGimbalInformation) and self.scenario.camera.gimbal:
                manager = ev.GimbalManager(COMPID_GIMBAL, *float32(*MANAGER_RANGES_RAD))
                self._execute(self.tracker.on_gimbal_manager(manager), t)
            elif isinstance(a, act.RequestTerrainReports):
                self._stream_terrain(a.rate_hz)
            elif isinstance(a, act.GimbalPoint) and self.scenario.camera.gimbal:
                pitch, yaw = float32(a.pitch_rad, a.yaw_rad)
                self.world.gimbal.command(pitch, yaw, math.nan, math.nan, GIMBAL_POINT_FLAGS)

    def _stream_terrain(self, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL for TERRAIN_REPORT, as the server takes it: a flavour that has the
        stream sends it from the next step on (asked again, in the same phase), others refuse."""
        if "TERRAIN_REPORT" not in self.world.autopilot.optional_streams:
            return
        period_s = self.schedule.timing.send_period_s
        self._terrain_every = max(1, round(1.0 / rate_hz / period_s))
        if self._terrain_next_k is None:
            self._terrain_next_k = self._k + 1

    def _answer_params(self, names: tuple[str, ...], t: float) -> None:
        """PARAM_REQUEST_READ: a PARAM_VALUE for each name the autopilot has (the server's)."""
        params = self.world.autopilot.parameters()
        for name in names:
            if name in params:
                (value,) = float32(params[name])
                self._execute(self.tracker.on_param(ev.ParamValue(name, value)), t)

    def _request_mode(self, kind: str, attempt: int, t: float) -> None:
        """MAV_CMD_DO_SET_MODE with the flavour's params, as the backend sends and retries it."""
        tr = self.tracker
        ap = self.world.autopilot
        mode = self.flavour.OFFBOARD if kind == "offboard" else self.flavour.HOLD
        base, main, sub = (int(p) for p in mode.params)
        result = ap.request_mode(ap.mode_from_custom(base, main, sub), t)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        tc = tr.cfg.tracker
        if result == mavlink.MAV_RESULT_UNSUPPORTED or attempt >= tc.command_retries:
            failed = ev.CommandFailed(kind, RESULT_NAMES.get(result, str(result)))
            self._execute(tr.handle(failed, self.vehicle_s), t)
        else:
            self._retries.append(_Retry(self.vehicle_s + tc.command_timeout_s, kind, attempt + 1))
