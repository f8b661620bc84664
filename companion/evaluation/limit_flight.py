"""The limit flown and measured: its optimum (companion.evaluation.limit) as a run. Pure.

The optimised setpoints are flown through the same inner-loop model at the plant's step
(runs.TRUTH_DT_S, exact zero-order hold, so the nodes' states are met exactly), the airframe's
roll and pitch worked out from its specific force (a + D(v) tilted into, with the yaw), the
pan-tilt mount (sim_bridge's Gimbal, its rate and tilt limits) pointed at where the car is at
every step, the car's visibility from sim_bridge's camera model, and the result measured by
sim_bridge.report's GroundTruth and runs.result_of: the very report and measures a law's run
is measured by. ``fly_limit`` is a spec's limit: its scenario, airframe, flavour and
configuration (R, the limits, the camera: ``[tracker] gimbal`` "track", or "auto" on a
scenario with a gimbal, the pan-tilt mount, else a fixed camera), as the laws' runs of that spec
are flown.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from companion.autopilot import AUTOPILOTS
from companion.config import Config
from companion.control.inner_loop import inner_loop_for
from companion.evaluation.limit import LimitProblem, LimitTrajectory, solve
from companion.evaluation.limit import State as X
from companion.evaluation.runs import (
    LIMIT,
    TRUTH_DT_S,
    RunResult,
    RunSpec,
    result_of,
    run_config,
    scenario_for,
)
from sim_bridge.models.camera import in_view
from sim_bridge.models.gimbal import Gimbal, GimbalPose, body_to_ned
from sim_bridge.models.target import TargetTruth, sample_track
from sim_bridge.models.vehicle import GRAVITY_M_S2, VehicleState
from sim_bridge.report import GroundTruth, Sample
from sim_bridge.scenario import Scenario

__all__ = ["LIMIT", "fly", "fly_limit", "limit_report", "problem_for"]


def fly(prob: LimitProblem, traj: LimitTrajectory) -> list[VehicleState]:
    """The vehicle at every truth sample: the setpoints held per node, flown through the model
    at the truth's step (so the nodes' states are met exactly), its attitude from its
    specific force."""
    loop, dt = prob.loop, prob.dt_s
    Ad, Bd = loop.discrete(dt)
    Ady, Bdy = loop.yaw_discrete(dt)
    x = traj.states[0].copy()
    out = []
    for i in range(len(prob.track)):
        out.append(_vehicle_state(prob, x))
        u = traj.inputs[min(i // prob.per_node, prob.nodes - 1)]
        x[X.PN : X.PN + 3] = Ad @ x[X.PN : X.PN + 3] + Bd * u[X.UN]
        x[X.PE : X.PE + 3] = Ad @ x[X.PE : X.PE + 3] + Bd * u[X.UE]
        x[X.PSI : X.PSI + 2] = Ady @ x[X.PSI : X.PSI + 2] + Bdy * u[X.UR]
    return out


def _vehicle_state(prob: LimitProblem, x: np.ndarray) -> VehicleState:
    """The airframe at model state x: tilted into a + D(v) at height_m, level otherwise."""
    loop = prob.loop
    v = np.array([x[X.VN], x[X.VE]])
    w = np.array([x[X.WN], x[X.WE]])
    a = w if loop.flavour == "px4" else (w - v) / loop.lag_s
    f = a + loop.drag_slope_1_s(np.hypot(*v)) * v
    yaw = x[X.PSI]
    f_fwd = math.cos(yaw) * f[0] + math.sin(yaw) * f[1]
    f_right = -math.sin(yaw) * f[0] + math.cos(yaw) * f[1]
    thrust = math.sqrt(f_fwd**2 + f_right**2 + GRAVITY_M_S2**2)
    return VehicleState(
        north=float(x[X.PN]),
        east=float(x[X.PE]),
        down=-prob.height_m,
        vn=float(v[0]),
        ve=float(v[1]),
        roll=math.asin(f_right / thrust),
        pitch=math.atan(-f_fwd / GRAVITY_M_S2),
        yaw=math.remainder(float(yaw), 2.0 * math.pi),
        yaw_rate=float(x[X.OMEGA]),
        an=float(a[0]),
        ae=float(a[1]),
    )


def _pointing(vehicle: VehicleState, car: TargetTruth) -> tuple[float, float]:
    """(pan, tilt) of a mount on this airframe whose optical axis is on the car (rad)."""
    rel = np.array([car.north - vehicle.north, car.east - vehicle.east, -vehicle.down])
    x, y, z = body_to_ned(vehicle.roll, vehicle.pitch, vehicle.yaw).T @ rel
    return math.atan2(y, x), math.atan2(z, math.hypot(x, y))


def limit_report(
    prob: LimitProblem, traj: LimitTrajectory, name: str, autopilot: str, settle_s: float
) -> dict[str, Any]:
    """The optimum measured as the plant measures a run (sim_bridge.report's report)."""
    cam = prob.camera
    gimbal = Gimbal(math.radians(cam.pan_deg), math.radians(cam.tilt_deg))
    truth = GroundTruth(name, autopilot, prob.R_m, settle_s)
    for i, (vehicle, car) in enumerate(zip(fly(prob, traj), prob.track, strict=True)):
        if prob.camera_kind == "pan-tilt" and i > 0:  # pointed at where the car is now
            pan, tilt = _pointing(vehicle, car)
            gimbal.command(-tilt, pan, math.nan, math.nan, 0)
            gimbal.step(prob.dt_s, vehicle.roll, vehicle.pitch, vehicle.yaw)
        pose = GimbalPose(gimbal.pose.pan, gimbal.pose.tilt)
        view = in_view(cam, vehicle, pose, car, 0.0)
        truth.record(Sample(car.t_s, "limit", True, True, vehicle, car, view, pose.pan, pose.tilt))
    return truth.to_dict(0, {"linearisation_error_m": traj.linearisation_error_m})


def problem_for(sc: Scenario, cfg: Config, autopilot: str, dt_s: float) -> LimitProblem:
    """A run's scenario, configuration (R, the limits, the camera's mount as the app finds it)
    and flavour as a LimitProblem, the car's truth every dt_s; held until the flavour takes
    the setpoints (the app's Autopilot.stream_before_engage_s)."""
    loop = inner_loop_for(autopilot, cfg.limits.max_accel_m_s2, cfg.predictive.psc_jerk_xy_m_s3)
    v = sc.vehicle
    return LimitProblem(
        track=sample_track(sc.make_target(), sc.duration_s, dt_s),
        dt_s=dt_s,
        start_north_m=v.north,
        start_east_m=v.east,
        start_yaw_rad=math.radians(v.yaw_deg),
        height_m=v.alt,
        R_m=sc.R,
        R_max_m=cfg.law.R_max,
        loop=loop,
        limits=cfg.limits,
        camera=sc.camera,
        camera_kind="pan-tilt" if _gimbal_moves(sc, cfg) else "fixed",
        engage_s=AUTOPILOTS[autopilot].stream_before_engage_s,
    )


def _gimbal_moves(sc: Scenario, cfg: Config) -> bool:
    """The camera the app would fly: "auto" takes the scenario's gimbal when it has one."""
    return cfg.tracker.gimbal == "track" or (cfg.tracker.gimbal == "auto" and sc.camera.gimbal)


def fly_limit(spec: RunSpec) -> RunResult:
    """The limit of a spec (its law and seed unused: the result's spec has law LIMIT, seed 0)
    as a run's result; deterministic."""
    spec = replace(spec, law=LIMIT, seed=0)
    sc = scenario_for(spec)
    cfg = run_config(spec, sc)
    prob = problem_for(sc, cfg, spec.autopilot, TRUTH_DT_S)
    report = limit_report(prob, solve(prob), sc.name, spec.autopilot, sc.settle_s)
    return result_of(spec, sc, report)
