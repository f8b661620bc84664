"""Far starts (issue 18): a law flown from a start far from the car on sim_bridge's own
per-flavour autopilot model, the car's true state given to the law (no camera, no estimator),
and the issue's rule checked as the flight goes.

- `Start`: the car d0 m off at a bearing, still or on a straight course; the vehicle airborne at
  the configured altitude, at a heading, hovering or moving.
- `top_speed`: the fastest the flavour's airframe flies level under the configured limits, flown
  on its model, not assumed (ArduCopter's 30 deg ANGLE_MAX against its drag tops out near 10 m/s,
  under the 12 m/s the limits allow).
- `Rule`: the times of the rule for one start, from d0 and the closing speed (its docstring).
- `Judge`: the Rule applied to a flight's samples (t, d) as they come, at any step: the models'
  flights here and the plant's trace over MAVLink (tests/test_app_far.py).
- `fly`: the flight: each step the law's command -> companion.control.limits.apply (with the
  approach envelope the tracker gives it) -> the flavour's autopilot (sim_bridge.autopilot: a
  BODY_NED velocity and yaw-rate setpoint as the app sends it, the altitude held by vz as the
  tracker holds it), until its Judge ends it.
- `law_config`, `make_law`: configs/default.toml's configuration and the law as the tracker
  builds it (a fixed nose camera), the predictive law's wall-clock solver budget at its widest
  so that a loaded machine decides nothing (as the eval harness sets it).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cache

from companion.config import Config, load_config
from companion.control import CameraView, law, limits, make_controller
from companion.control.controller import Controller
from companion.values import OwnMotion, TargetState
from sim_bridge.autopilot import FLAVOURS, Autopilot, SetpointIn
from sim_bridge.autopilot.base import mavlink
from sim_bridge.models.vehicle import AirframeLimits, Vehicle, VehicleState

LAWS = ("paper", "paper-plus", "px4-follow", "ardupilot-follow", "predictive")
AUTOPILOTS = ("px4", "ardupilot")
FOLLOW_MODE = {"px4": "OFFBOARD", "ardupilot": "GUIDED"}  # where each takes velocity setpoints
DT_S = 0.02  # the app's 50 Hz setpoint stream
TYPE_MASK_VEL_YAWRATE = 0x05C7
CAR_SPEED_SHARE = 0.8  # the car at most this share of the airframe's top speed: it can be caught
D0_MAX_M = 300.0

# The rule's slack (Rule's docstring):
LAG_S = 1.5  # the autopilot's loop behind the command (ArduCopter's 5 m/s^3 jerk: 0.8 s to full accel)
FINAL_S = 4.0  # the law slowing into the band (the paper's: 1/k1 = 1 s per e-fold) and the loop behind it
WINDOW_S = 1.0  # the "never moves away for more than 1 s"
GROW_TOL_M = 0.5  # what the distance to the band may grow over a window: a stall, not a flight away
BAND_TOL_M = (
    1.0  # the band's edges as the loops hold them (PX4's velocity integrator creeps back to R for seconds)
)
SETTLED_S = 3.0  # in the band this long without a break: settled, the flight ends
SETTLE_MAX_S = 20.0  # settled within this long of the first entry, or it never settles


def law_config(autopilot: str) -> Config:
    cfg = load_config(None)
    return replace(
        cfg,
        vehicle=replace(cfg.vehicle, autopilot=autopilot),
        predictive=replace(cfg.predictive, solver_budget_ms=0.0),  # no wall-clock guard: iterations decide
    )


def make_law(name: str, cfg: Config) -> Controller:
    """The law as the tracker builds it with `gimbal = "fixed"` (the default): the nose camera's view."""
    cam = cfg.camera
    view = CameraView(math.radians(cam.tilt_deg), math.radians(cam.vfov_deg), cfg.vehicle.altitude_m)
    return make_controller(name, cfg.law, cfg.limits, cfg.vehicle.autopilot, cfg.predictive, view)


def approach_gate(autopilot: str) -> limits.ApproachGate:
    """The limits' approach envelope as the tracker builds it (it keeps whether the vehicle is
    closing from far: one per flight)."""
    cfg = law_config(autopilot)
    return limits.ApproachGate(cfg.law, cfg.limits)


def new_autopilot(cfg: Config, state: VehicleState) -> Autopilot:
    """The flavour's model, its airframe set to the limits (as the eval harness matches them),
    airborne at the configured altitude with the state's velocity, in its velocity-setpoint mode."""
    vehicle = Vehicle(
        state, AirframeLimits(max_speed=cfg.limits.max_speed_m_s, max_accel=cfg.limits.max_accel_m_s2)
    )
    ap = FLAVOURS[cfg.vehicle.autopilot](vehicle, 0.0)
    vn, ve = state.vn, state.ve
    ap.start_airborne(cfg.vehicle.altitude_m)
    state.vn, state.ve = vn, ve
    ap.inner_loop.reset()  # its loops start from the moving state
    ap.set_mode(FOLLOW_MODE[cfg.vehicle.autopilot])
    return ap


def send(ap: Autopilot, cfg: Config, cmd: limits.Command, t_s: float) -> None:
    """A body-frame velocity and yaw-rate setpoint as the app sends it, vz holding the altitude."""
    vc, st = cfg.vehicle, ap.vehicle.state
    vz = min(max(-vc.altitude_gain_1_s * (vc.altitude_m + st.down), -vc.max_climb_m_s), vc.max_climb_m_s)
    sp = SetpointIn(mavlink.MAV_FRAME_BODY_NED, TYPE_MASK_VEL_YAWRATE, 0.0, 0.0, 0.0,
                    cmd.vx, cmd.vy, vz, 0.0, cmd.yaw_rate)  # fmt: skip
    refused = ap.offer_setpoint(sp, t_s)
    assert refused is None, refused


@cache
def top_speed(autopilot: str) -> float:
    """The level speed the flavour's model holds after 20 s of the limits' full speed forward."""
    cfg = law_config(autopilot)
    ap = new_autopilot(cfg, VehicleState())
    full = limits.Command(cfg.limits.max_speed_m_s, 0.0, 0.0)
    for k in range(round(20.0 / DT_S)):
        send(ap, cfg, full, k * DT_S)
        ap.step(k * DT_S, DT_S)
    st = ap.vehicle.state
    return min(math.hypot(st.vn, st.ve), cfg.limits.max_speed_m_s)


@cache
def top_accel(autopilot: str) -> float:
    """The mean acceleration (m/s^2) of the flavour's model reversing from top_speed forward to
    top_speed backward under the limits' full speed commands: the loop's lag and jerk limit
    included (ArduCopter's GUIDED reverses at about 3 m/s^2 where the limits allow 5)."""
    cfg = law_config(autopilot)
    v_top = top_speed(autopilot)
    ap = new_autopilot(cfg, VehicleState(vn=v_top))
    back = limits.Command(-cfg.limits.max_speed_m_s, 0.0, 0.0)
    k = 0
    while ap.vehicle.state.vn > -0.9 * v_top:
        send(ap, cfg, back, k * DT_S)
        ap.step(k * DT_S, DT_S)
        k += 1
    return 1.9 * v_top / (k * DT_S)


@dataclass(frozen=True, slots=True)
class Start:
    """A far start: NED angles in rad, speeds in m/s, the vehicle at the origin."""

    autopilot: str
    d0_m: float  # horizontal distance to the car
    bearing_rad: float  # the car's bearing from the vehicle
    yaw_rad: float  # the vehicle's heading
    car_speed_m_s: float = 0.0  # 0: still
    car_course_rad: float = 0.0
    speed_m_s: float = 0.0  # the vehicle's; 0: hovering
    course_rad: float = 0.0

    def car_at(self, t_s: float) -> TargetState:
        c, s = math.cos(self.car_course_rad), math.sin(self.car_course_rad)
        v = self.car_speed_m_s
        return TargetState(
            self.d0_m * math.cos(self.bearing_rad) + v * c * t_s,
            self.d0_m * math.sin(self.bearing_rad) + v * s * t_s,
            self.car_course_rad,
            v,
            0.0,
        )

    def vehicle_state(self) -> VehicleState:
        c, s = math.cos(self.course_rad), math.sin(self.course_rad)
        return VehicleState(yaw=self.yaw_rad, vn=self.speed_m_s * c, ve=self.speed_m_s * s)

    def __str__(self) -> str:
        return (
            f"{self.autopilot}: car {self.d0_m:.1f} m off at bearing {math.degrees(self.bearing_rad):.0f} "
            f"deg, {self.car_speed_m_s:.1f} m/s on course {math.degrees(self.car_course_rad):.0f} deg; "
            f"vehicle heading {math.degrees(self.yaw_rad):.0f} deg, {self.speed_m_s:.1f} m/s on course "
            f"{math.degrees(self.course_rad):.0f} deg"
        )


def band(name: str, cfg: Config) -> tuple[float, float]:
    """The band the law holds (m): [R, R + R_max]; the predictive law's with a fixed camera may
    slide down to view_band_floor_m below R where the airframe's drag lean would take the car
    off the frame's top edge (companion.control.tracking_qp, TrackingQp._view_band)."""
    p = cfg.law
    if name == "predictive":
        return max(p.R - cfg.predictive.view_band_floor_m, cfg.limits.min_distance_m + 1.0), p.R + p.R_max
    return p.R, p.R + p.R_max


def band_distance(d_m: float, edges: tuple[float, float]) -> float:
    """How far d is outside the band [lo, hi], m (0 inside)."""
    return max(edges[0] - d_m, 0.0, d_m - edges[1])


@dataclass(frozen=True, slots=True)
class Rule:
    """Issue 18's rule for one start, its times from d0 and the closing speed.

    The band is `band`'s. The vehicle flies at most v_top (`top_speed`), the car at v_car <= 0.8
    v_top on a straight course: flying at the car the vehicle closes at least v_top - v_car >=
    0.2 v_top, whatever the geometry. It changes its velocity at a = `top_accel` (the flavour's
    model measured, its loop's lag and jerk limit in it). With b the distance to the band and v0
    the vehicle's speed at the start:

    - grace_s = (v0 + v_car) / a + LAG_S: the time to cancel the vehicle's own speed away from
      the car and reach the car's, behind the autopilot's lag; till then b may grow.
    - approach (till it is within BAND_TOL_M of the band, grace_s or later): from grace_s on, b
      grows by no more than GROW_TOL_M over any WINDOW_S (1 s) in which the vehicle itself moves
      away from the band (its mean velocity along the line of sight away from it: a car that
      passes a hovering vehicle opens the distance while the vehicle speeds up after it, toward
      it), and it is there by reach_s = grace_s + b_grace / (v_top - v_car) + FINAL_S, where
      b_grace = b0 + (v0 + v_car) grace_s is the farthest the band can be at grace_s.
    - arrival (from that first entry): it stays within BAND_TOL_M of the band to the end. The end:
      SETTLED_S in the band without a break; a flight that is not, SETTLE_MAX_S after the first
      entry, never settles.
    """

    grace_s: float
    reach_s: float

    @classmethod
    def of(cls, start: Start, cfg: Config, edges: tuple[float, float]) -> Rule:
        v_top, v_car, v0 = top_speed(start.autopilot), start.car_speed_m_s, start.speed_m_s
        grace = (v0 + v_car) / top_accel(start.autopilot) + LAG_S
        b_grace = band_distance(start.d0_m, edges) + (v0 + v_car) * grace
        return cls(grace, grace + b_grace / (v_top - v_car) + FINAL_S)


class Judge:
    """The Rule applied to a flight's samples (t, d) as they come, any step (module docstring).

    `add` takes the next sample and says whether the flight can end: the approach broke, or the
    vehicle settled in the band, or did not within SETTLE_MAX_S of its first entry. `note(t)`,
    if given, describes the flight near t for a message (the command sent, say)."""

    def __init__(
        self, rule: Rule, edges: tuple[float, float], note: Callable[[float], str] | None = None
    ) -> None:
        self.rule, self.edges = rule, edges
        self.note = note or (lambda t: "")
        self.approach = ""  # how the approach broke the rule ("": it did not)
        self.arrival = ""  # how the vehicle left the band after it first got there ("": it did not)
        self.settled = False
        self.entered_s: float | None = None  # first time within BAND_TOL_M of the band, grace_s or later
        self.d_after_m = (math.inf, -math.inf)  # the least and largest d from the first entry on
        # (t, d, b, the vehicle's velocity toward the band) of the last WINDOW_S
        self._window: deque[tuple[float, float, float, float]] = deque()
        self._in_band_since: float | None = None

    def _at(self, t: float, d: float) -> str:
        return f"t {t:.2f} s d {d:.1f} m{self.note(t)}"

    def add(self, t: float, d: float, toward_m_s: float | None = None) -> bool:
        """The sample at t: d (m) and, if known, the vehicle's velocity toward the car (m/s)."""
        b = band_distance(d, self.edges)
        inside = b <= BAND_TOL_M
        bandward = 0.0 if toward_m_s is None else toward_m_s if d > self.edges[1] else -toward_m_s
        w = self._window
        w.append((t, d, b, bandward))
        while len(w) > 1 and w[1][0] <= t - WINDOW_S + 1e-9:
            w.popleft()
        if self.entered_s is None:
            t0, d0, b0, _ = w[0]
            if inside and t >= self.rule.grace_s - 1e-9:  # before: carried through it, maybe
                self.entered_s = t
            elif (
                t - t0 >= WINDOW_S - 1e-9
                and t0 >= self.rule.grace_s - 1e-9
                and b > b0 + GROW_TOL_M
                and (toward_m_s is None or sum(x[3] for x in w) <= 0.0)
            ):
                self.approach = (
                    f"moved away from the band: {b0:.2f} -> {b:.2f} m off it in {t - t0:.2f} s "
                    f"({self._at(t0, d0)}; {self._at(t, d)})"
                )
                return True
            elif t > self.rule.reach_s:
                self.approach = f"not in the band by {self.rule.reach_s:.1f} s ({self._at(t, d)})"
                return True
        if self.entered_s is None:
            return False
        self.d_after_m = (min(self.d_after_m[0], d), max(self.d_after_m[1], d))
        if not inside and not self.arrival:
            self.arrival = f"left the band after it got there at {self.entered_s:.2f} s ({self._at(t, d)})"
        self._in_band_since = (
            (self._in_band_since if self._in_band_since is not None else t) if inside else None
        )
        if self._in_band_since is not None and t - self._in_band_since >= SETTLED_S:
            self.settled = True
            return True
        return t - self.entered_s > SETTLE_MAX_S

    def broken(self) -> set[str]:
        """What broke: "away" (moved away from the band on the approach), "late" (not in it by the
        bound), "left" (left it after it got there), "unsettled" (not settled after it got there)."""
        out = {"away"} if self.approach.startswith("moved away") else {"late"} if self.approach else set()
        if self.entered_s is None and not out:
            out.add("late")  # ended (a trace, say) before it got there
        if self.arrival:
            out.add("left")
        if self.entered_s is not None and not self.settled:
            out.add("unsettled")
        return out

    def verdict(self) -> str:
        what = "; ".join(x for x in (self.approach, self.arrival) if x) or "kept the rule"
        if self.entered_s is None and not self.approach:
            what = "never got to the band"
        elif self.entered_s is not None and not self.settled:
            what += f"; not settled {SETTLE_MAX_S:g} s after it got to the band"
        return f"(grace {self.rule.grace_s:.1f} s, bound {self.rule.reach_s:.1f} s): {what}"


@dataclass(slots=True)
class Flight:
    start: Start
    law: str
    judge: Judge
    cmd_ned: list[tuple[float, float]] = field(default_factory=list)  # the limited command per step, NED m/s

    def __str__(self) -> str:
        return f"{self.law} from {self.start} {self.judge.verdict()}"


def fly(start: Start, law_name: str) -> Flight:
    """The start flown with the law until its Judge ends it."""
    cfg = law_config(start.autopilot)
    edges = band(law_name, cfg)
    cmds: list[tuple[float, float]] = []

    def command_at(t: float) -> str:
        vn, ve = cmds[min(round(t / DT_S), len(cmds) - 1)] if cmds else (0.0, 0.0)
        return f", command NED ({vn:.1f}, {ve:.1f}) m/s"

    flight = Flight(start, law_name, Judge(Rule.of(start, cfg, edges), edges, command_at), cmds)
    ctl = make_law(law_name, cfg)
    gate = approach_gate(start.autopilot)  # the envelope as the app builds it, each step
    ap = new_autopilot(cfg, start.vehicle_state())
    st, lp = ap.vehicle.state, cfg.limits
    prev: limits.Command | None = None
    prev_yaw = st.yaw
    k = 0
    while True:
        t = k * DT_S
        car = start.car_at(t)
        dn, de = car.north - st.north, car.east - st.east
        d = math.hypot(dn, de)
        if flight.judge.add(t, d, (st.vn * dn + st.ve * de) / max(d, 1e-9)):
            return flight
        own = OwnMotion(st.north, st.east, st.yaw, st.vn, st.ve)
        out = ctl.step(own, car, DT_S)
        turned = law.wrap_pi(st.yaw - prev_yaw)
        envelope = gate.envelope(own.north, own.east, car)
        cmd = limits.apply(limits.Command(out.vx, out.vy, out.yaw_rate), prev, DT_S, turned,
                           out.bearing_body_rad, out.distance_m, lp, envelope)  # fmt: skip
        prev, prev_yaw = cmd, st.yaw
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        cmds.append((c * cmd.vx - s * cmd.vy, s * cmd.vx + c * cmd.vy))
        send(ap, cfg, cmd, t)
        ap.step(t, DT_S)
        k += 1
