"""The paper's simulation (section 4): the law on sim_bridge's plant models, perfect target knowledge.

No MAVLink here: the law, the limits layer, the idealised vehicle (sim_bridge's
FirstOrderVelocityLoop: first-order, acceleration-limited; not an autopilot model) and the target
model stepped together at a fixed rate. It is what
`companion paper` and the paper-claims tests run.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from companion.control import law, limits
from companion.values import OwnState, TargetState
from sim_bridge.models.ideal_multirotor import FirstOrderVelocityLoop
from sim_bridge.scenario import Scenario

__all__ = ["PaperMetrics", "PaperTrace", "asdict", "metrics", "run"]


@dataclass(slots=True)
class PaperTrace:
    """Time series of one run (lists of floats, one entry per control step)."""

    t_s: list[float] = field(default_factory=list)
    north: list[float] = field(default_factory=list)
    east: list[float] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    target_north: list[float] = field(default_factory=list)
    target_east: list[float] = field(default_factory=list)
    distance: list[float] = field(default_factory=list)
    e1: list[float] = field(default_factory=list)
    e2: list[float] = field(default_factory=list)
    e3: list[float] = field(default_factory=list)
    gamma: list[float] = field(default_factory=list)
    cmd_speed: list[float] = field(default_factory=list)
    cmd_yaw_rate: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class PaperMetrics:
    """What section 4 claims, measured after settle_s (e3 over the whole run)."""

    settle_s: float
    distance_min_m: float
    distance_max_m: float
    e1_max_abs_m: float
    e2_max_abs_rad: float
    e3_max_abs_rad: float
    e1_final_m: float
    e2_final_rad: float
    cmd_speed_max_m_s: float


def run(
    scenario: Scenario,
    law_params: law.LawParams | None = None,
    limit_params: limits.LimitParams | None = None,
    dt_s: float = 0.02,
) -> PaperTrace:
    """Fly the scenario with the law closing the loop on the plant models."""
    lp = law_params or law.LawParams(R=scenario.R)
    mp = limit_params or limits.LimitParams()
    vehicle = FirstOrderVelocityLoop(scenario.make_vehicle())
    target = scenario.make_target()
    trace = PaperTrace()
    prev: limits.Command | None = None
    prev_yaw = vehicle.state.yaw
    steps = round(scenario.duration_s / dt_s)
    for k in range(steps + 1):
        v = vehicle.state
        tt = target.state
        own = OwnState(v.north, v.east, v.yaw)
        ts = TargetState(tt.north, tt.east, tt.heading, tt.speed, tt.yaw_rate)
        out = law.compute(own, limits.stationary_target(ts, mp), lp)
        cmd = limits.apply(
            limits.Command(out.vx, out.vy, out.yaw_rate),
            prev,
            dt_s,
            law.wrap_pi(v.yaw - prev_yaw),
            out.e2,
            out.distance,
            mp,
        )
        trace.t_s.append(k * dt_s)
        trace.north.append(v.north)
        trace.east.append(v.east)
        trace.yaw.append(v.yaw)
        trace.target_north.append(tt.north)
        trace.target_east.append(tt.east)
        trace.distance.append(out.distance)
        trace.e1.append(out.e1)
        trace.e2.append(out.e2)
        trace.e3.append(out.e3)
        trace.gamma.append(out.gamma)
        trace.cmd_speed.append(math.hypot(cmd.vx, cmd.vy))
        trace.cmd_yaw_rate.append(cmd.yaw_rate)
        trace.speed.append(math.hypot(v.vn, v.ve))
        if k == steps:
            break
        vehicle.set_velocity_body(cmd.vx, cmd.vy, 0.0, cmd.yaw_rate)
        prev, prev_yaw = cmd, v.yaw
        vehicle.step(dt_s)
        target.step(dt_s)
    return trace


def metrics(trace: PaperTrace, settle_s: float) -> PaperMetrics:
    """The claims' quantities: distance bounds, |e1|, |e2| after settle_s; |e3| throughout."""
    idx = [i for i, t in enumerate(trace.t_s) if t >= settle_s]
    if not idx:
        raise ValueError(f"settle_s = {settle_s} is after the end of the run")
    d = [trace.distance[i] for i in idx]
    return PaperMetrics(
        settle_s=settle_s,
        distance_min_m=min(d),
        distance_max_m=max(d),
        e1_max_abs_m=max(abs(trace.e1[i]) for i in idx),
        e2_max_abs_rad=max(abs(trace.e2[i]) for i in idx),
        e3_max_abs_rad=max(abs(e) for e in trace.e3),
        e1_final_m=trace.e1[-1],
        e2_final_rad=trace.e2[-1],
        cmd_speed_max_m_s=max(trace.cmd_speed),
    )
