"""The ground target: a unicycle (paper eq. 4) driven by the scenario's segments. Pure, no I/O."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


@dataclass(frozen=True, slots=True)
class Segment:
    """One leg of the target's drive.

    ``speed`` is the speed the leg drives at, m/s. With ``accel`` = 0 the target takes it at
    once; with ``accel`` > 0 it ramps from its current speed towards it at ``accel`` m/s^2
    (up or down). ``yaw_rate`` is the turn rate, rad/s (NED: positive turns east of north).
    ``visible`` = False occludes the target for the leg.
    """

    duration_s: float
    speed: float
    yaw_rate: float = 0.0
    accel: float = 0.0
    visible: bool = True


@dataclass(frozen=True, slots=True)
class TargetTruth:
    """The target's true state: NED position m, course rad, speed m/s, turn rate rad/s."""

    t_s: float
    north: float
    east: float
    heading: float
    speed: float
    yaw_rate: float
    accel: float
    visible: bool


class TargetModel:
    """Integrates eq. (4) x' = v cos psi, y' = v sin psi, psi' = omega through the segments.

    The last segment lasts for ever. Each step integrates the arc exactly for the speed and
    turn rate held over the step, so the truth does not depend on the caller's step size
    beyond the speed ramp.
    """

    def __init__(
        self,
        north: float,
        east: float,
        heading: float,
        segments: list[Segment],
        initial_speed: float | None = None,
    ) -> None:
        if not segments:
            raise ValueError("a target needs at least one segment")
        self._segments = list(segments)
        self._ends: list[float] = []
        total = 0.0
        for seg in self._segments:
            total += seg.duration_s
            self._ends.append(total)
        first = self._segments[0]
        speed0 = first.speed if initial_speed is None else initial_speed
        self.state = TargetTruth(0.0, north, east, heading, speed0, first.yaw_rate, 0.0, first.visible)

    def segment_at(self, t_s: float) -> Segment:
        """The segment that drives the target at time t_s."""
        for seg, end in zip(self._segments, self._ends, strict=True):
            if t_s < end:
                return seg
        return self._segments[-1]

    def step(self, dt_s: float) -> TargetTruth:
        """Advance by dt_s and return the new truth."""
        s = self.state
        seg = self.segment_at(s.t_s)
        if seg.accel > 0.0 and s.speed != seg.speed:
            dv = seg.speed - s.speed
            step_dv = math.copysign(min(abs(dv), seg.accel * dt_s), dv)
            accel = step_dv / dt_s
            v0, v1 = s.speed, s.speed + step_dv
        else:
            accel = 0.0
            v0 = v1 = seg.speed
        v_mean = 0.5 * (v0 + v1)
        omega = seg.yaw_rate
        psi0 = s.heading
        psi1 = psi0 + omega * dt_s
        if abs(omega * dt_s) > 1e-9:
            dn = v_mean / omega * (math.sin(psi1) - math.sin(psi0))
            de = v_mean / omega * (math.cos(psi0) - math.cos(psi1))
        else:
            dn = v_mean * dt_s * math.cos(psi0 + 0.5 * omega * dt_s)
            de = v_mean * dt_s * math.sin(psi0 + 0.5 * omega * dt_s)
        t1 = s.t_s + dt_s
        nxt = self.segment_at(t1)
        heading = math.remainder(psi1, 2.0 * math.pi)
        self.state = TargetTruth(t1, s.north + dn, s.east + de, heading, v1, omega, accel, nxt.visible)
        return self.state

    def jump(self, forward_m: float, right_m: float) -> TargetTruth:
        """Teleport the target by (forward_m, right_m) relative to its course; speed and course
        kept. Not a motion (eq. 4 does not apply): the car the camera follows is another one."""
        s = self.state
        c, sn = math.cos(s.heading), math.sin(s.heading)
        north, east = s.north + forward_m * c - right_m * sn, s.east + forward_m * sn + right_m * c
        self.state = replace(s, north=north, east=east)
        return self.state


def sample_track(model: TargetModel, duration_s: float, dt_s: float) -> list[TargetTruth]:
    """The truth from t = 0 to duration_s every dt_s (t = 0 included)."""
    out = [model.state]
    n = round(duration_s / dt_s)
    for _ in range(n):
        out.append(model.step(dt_s))
    return out
