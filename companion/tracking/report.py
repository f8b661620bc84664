"""What the tracker reports of each step: the controller record, NAMED_VALUE_FLOAT for the
ground station, and the periodic summary line. Pure."""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.actions import Action, NamedValues, Notice, Record
from companion.config import Config
from companion.control import law
from companion.control.controller import line_of_sight
from companion.tracking.control_step import Step
from companion.tracking.counters import TrackerCounters
from companion.values import OwnMotion, TargetState, VehiclePose

DEBUG = 7  # MAV_SEVERITY of the summary: on the console with -v, never on the GCS


@dataclass(frozen=True, slots=True)
class Geometry:
    """The paper's errors for the record, whatever law flies: d (m), e1, e2, e3 (5), gamma (16)."""

    distance: float
    e1: float
    e2: float
    e3: float
    gamma: float


NO_GEOMETRY = Geometry(math.nan, math.nan, math.nan, math.nan, math.nan)


def geometry(own: OwnMotion, target: TargetState | None, R: float) -> Geometry:
    if target is None:
        return NO_GEOMETRY
    d, e2 = line_of_sight(own, target)
    if d <= 0.0:
        return NO_GEOMETRY
    theta_d = law.wrap_pi(own.yaw + e2)
    e3 = law.wrap_pi(target.heading - theta_d)
    return Geometry(d, R - d, e2, e3, law.gamma_load(target.speed, e3, d))


def record(
    t_s: float, mode: str, pose: VehiclePose, step: Step, geo: Geometry, engaged: bool, detections: int
) -> Record:
    """The controller record of one step (telemetry.CSV_COLUMNS)."""
    target, sp = step.target, step.setpoint
    nan = math.nan
    return Record(
        t_s=t_s,
        mode=mode,
        north=pose.north_m,
        east=pose.east_m,
        down=pose.down_m,
        yaw=pose.yaw_rad,
        target_north=target.north if target else nan,
        target_east=target.east if target else nan,
        target_heading=target.heading if target else nan,
        target_speed=target.speed if target else nan,
        target_yaw_rate=target.yaw_rate if target else nan,
        distance=geo.distance,
        e1=geo.e1,
        e2=geo.e2,
        e3=geo.e3,
        gamma=geo.gamma,
        vx=sp.vx,
        vy=sp.vy,
        vz=sp.vz,
        yaw_rate=sp.yaw_rate,
        engaged=engaged,
        course_known=step.course_known,
        detections=detections,
    )


class StepReport:
    """The record, the named values at their rate and the summary at its period."""

    def __init__(self, cfg: Config, counters: TrackerCounters) -> None:
        self.tm = cfg.telemetry
        self.R = cfg.law.R
        self.counters = counters
        self.last_record: Record | None = None
        self.last_named_t_s = -math.inf
        self.last_summary_t_s: float | None = None

    def report(
        self, t_s: float, time_boot_ms: int, mode: str, pose: VehiclePose, step: Step, engaged: bool,
        fallbacks: bool,
    ) -> list[Action]:  # fmt: skip
        """The step's record, then what is due of the named values (with the fall-back count
        when the law has one) and the summary."""
        geo = geometry(step.own, step.target, self.R)
        self.last_record = record(t_s, mode, pose, step, geo, engaged, self.counters.detections)
        out: list[Action] = [self.last_record]
        named_due = t_s - self.last_named_t_s >= 1.0 / self.tm.named_value_rate_hz - 1e-3
        if step.target is not None and self.tm.named_value_float and named_due:
            self.last_named_t_s = t_s
            values = tuple(
                (k, v) for k, v in (("d", geo.distance), ("e1", geo.e1), ("e2", geo.e2)) if math.isfinite(v)
            )
            if fallbacks:
                values += (("fallbacks", float(self.counters.law_fallbacks)),)
            out.append(NamedValues(time_boot_ms, values))
        return out

    def summary_due(self, t_s: float) -> bool:
        if self.last_summary_t_s is None:
            self.last_summary_t_s = t_s
            return False
        if t_s - self.last_summary_t_s < self.tm.summary_period_s:
            return False
        self.last_summary_t_s = t_s
        return True

    def summary(self, mode: str) -> str:
        r, c = self.last_record, self.counters
        if r is None:
            return f"{mode}: no control step yet"
        est = ", ".join(f"{k} {v}" for k, v in sorted(c.estimator.items()))
        return (
            f"{mode} t={r.t_s:.1f}s {r.target_text()}{'' if math.isnan(r.e1) else f' e1={r.e1:+.2f}m'} "
            f"engaged={str(r.engaged).lower()} setpoints={c.setpoints} "
            f"detections={c.detections} dropped={c.detections_dropped}"
            f" [{est}]"
        )

    def summary_notice(self, t_s: float, mode: str) -> list[Action]:
        return [Notice(self.summary(mode), DEBUG)] if self.summary_due(t_s) else []
