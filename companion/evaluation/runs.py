"""One run of the evaluation: a law on a scenario, flown by an airframe with one seed, on the
models or by the app over MAVLink, and measured from the plant's ground truth.

The harness (companion.evaluation.harness) sweeps runs; its docstring says what a run flies and
what each measure is.
"""

from __future__ import annotations

import asyncio
import math
import sys
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from companion.config import Config, load_config
from companion.evaluation.flight import LOCKSTEP_GUARD_S, Flight, calibrated_camera
from companion.evaluation.flight import fly as fly_app
from companion.evaluation.model_plant import ModelPlant
from companion.evaluation.sources import make_source
from sim_bridge.autopilot import FLAVOURS
from sim_bridge.models.target import sample_track
from sim_bridge.report import Sample
from sim_bridge.scenario import Scenario, load_scenario

PLANTS = ("models", "mavlink")
AUTOPILOTS = ("px4", "ardupilot")
SEARCH_ON_S = 20.0  # how long a spec with search searches where the configuration has search_s = 0
TRUTH_DT_S = 0.02  # the car's track is sampled at the plant's step for its peaks
LIMIT = "limit"  # the law name of the limit's runs (companion.evaluation.limit_flight): no law flies them


@dataclass(frozen=True, slots=True, order=True)
class RunSpec:
    """One run: a law on a scenario file, flown by an airframe of max_accel, with one seed."""

    scenario_path: str
    law: str
    max_accel_m_s2: float
    seed: int
    source: str = "estimator"  # one of SOURCES (companion.evaluation.sources)
    plant: str = "models"  # one of PLANTS (the harness's docstring)
    autopilot: str = "px4"  # the plant's flavour, one of AUTOPILOTS
    config: str = ""  # the app's configuration file ("": the defaults, configs/default.toml's)
    search: bool = False  # SEARCH ([tracker] search_s, or SEARCH_ON_S); False: search_s = 0, COAST -> HOLD


@dataclass(frozen=True, slots=True)
class Feasibility:
    """The car against the airframe: a car faster than the airframe cannot be kept."""

    target_speed_max_m_s: float
    target_lateral_accel_max_m_s2: float  # reported, not a reason to excuse a law
    airframe_speed_max_m_s: float

    @property
    def feasible(self) -> bool:
        return self.target_speed_max_m_s <= self.airframe_speed_max_m_s


@dataclass(frozen=True, slots=True)
class RunResult:
    spec: RunSpec
    scenario: str
    in_view_fraction: float
    lost_events: int
    distance_error_rms_m: float
    distance_error_max_m: float
    e2_max_abs_deg: float
    lateral_accel_max_m_s2: float
    control_effort_rms_m_s2: float
    hold_fraction: float
    feasibility: Feasibility
    losses: int = 0  # sim_bridge.report's loss keys (its module docstring)
    losses_reacquired: int = 0
    reacquire_s: tuple[float, ...] = ()  # per reacquired loss
    loss_d_max_m: float | None = None  # None: no loss (not NaN: NaN is unequal to itself)
    ends_lost: bool = False

    @property
    def reacquired_fraction(self) -> float:
        return self.losses_reacquired / self.losses if self.losses else math.nan

    @property
    def reacquire_median_s(self) -> float:
        return float(np.median(self.reacquire_s)) if self.reacquire_s else math.nan

    @property
    def reacquire_max_s(self) -> float:
        return max(self.reacquire_s, default=math.nan)

    @property
    def ends_lost_fraction(self) -> float:
        return float(self.ends_lost)


@dataclass(slots=True)
class Trace:
    """Time series of one run on the models (for figures), one entry per plant step."""

    t_s: list[float] = field(default_factory=list)
    north: list[float] = field(default_factory=list)
    east: list[float] = field(default_factory=list)
    target_north: list[float] = field(default_factory=list)
    target_east: list[float] = field(default_factory=list)
    distance: list[float] = field(default_factory=list)
    in_view: list[bool] = field(default_factory=list)

    def add(self, s: Sample) -> None:
        self.t_s.append(s.t_s)
        self.north.append(s.vehicle.north)
        self.east.append(s.vehicle.east)
        self.target_north.append(s.target.north)
        self.target_east.append(s.target.east)
        self.distance.append(s.distance_m)
        self.in_view.append(s.in_view)


def airframe_speed_m_s(sc: Scenario, config: str) -> tuple[float, str]:
    """The airframe's top speed and where it comes from: the scenario's [vehicle] max_speed,
    else the app's configuration's limits.max_speed_m_s (what the app flies to; `companion
    demo` takes a scenario without it the same way)."""
    if sc.vehicle.limits.max_speed is not None:
        return sc.vehicle.limits.max_speed, "the scenario's [vehicle] max_speed"
    return load_config(config or None).limits.max_speed_m_s, "the configuration's limits.max_speed_m_s"


def scenario_for(spec: RunSpec) -> Scenario:
    """The spec's scenario with its airframe's acceleration (and its top speed, where the
    scenario has none: airframe_speed_m_s) and the plant's noise seed (the scenario's seed
    with the spec's)."""
    sc = load_scenario(spec.scenario_path)
    max_speed, _ = airframe_speed_m_s(sc, spec.config)
    limits_ = replace(sc.vehicle.limits, max_speed=max_speed, max_accel=spec.max_accel_m_s2)
    return replace(sc, vehicle=replace(sc.vehicle, limits=limits_), seed=sc.seed * 1000 + spec.seed)


def run_config(spec: RunSpec, sc: Scenario) -> Config:
    """The app's configuration for a run, the same on both plants (the harness's docstring).

    The app runs on the vehicle's clock (tracker.clock = "vehicle"): in lockstep the wall clock
    is the host's speed, not the flight's, and a loaded host must decide neither a failsafe nor
    which of the predictive law's solves its wall-clock guard stops (off on that clock; the
    per-step cost is bench_predictive's to show). On the models the tracker's clock is plant
    time anyway. Without search (spec.search false) the tracker's search_s is 0: COAST goes straight to HOLD;
    with it, the configured search_s or, where that is 0, SEARCH_ON_S (a fixed camera searches
    only with the configuration's tracker.search_fixed_camera, as in the app)."""
    cfg = load_config(spec.config or None)
    airframe = sc.vehicle.limits
    return replace(
        cfg,
        law_name=spec.law,
        law=replace(cfg.law, R=sc.R),
        limits=replace(cfg.limits, max_speed_m_s=airframe.max_speed, max_accel_m_s2=airframe.max_accel),
        vehicle=replace(cfg.vehicle, autopilot=spec.autopilot, altitude_m=sc.vehicle.alt),
        camera=calibrated_camera(cfg.camera, sc),
        tracker=replace(
            cfg.tracker,
            clock="vehicle",
            search_s=(cfg.tracker.search_s or SEARCH_ON_S) if spec.search else 0.0,
        ),
    )


def feasibility(sc: Scenario, autopilot: str) -> Feasibility:
    """The car's peak speed and lateral acceleration (v * omega) over the whole scenario, and
    the fastest the flavour's plant flies this airframe (its speed bound, or where the drag
    takes all the lean its autopilot allows: ArduCopter's stock ANGLE_MAX holds 10.1 m/s)."""
    track = sample_track(sc.make_target(), sc.duration_s, TRUTH_DT_S)
    loop = FLAVOURS[autopilot].make_inner_loop(sc.make_vehicle())
    return Feasibility(
        max(t.speed for t in track),
        max(abs(t.speed * t.yaw_rate) for t in track),
        min(sc.vehicle.limits.max_speed, loop.speed_max_m_s()),
    )


def fly_models(spec: RunSpec, sc: Scenario, cfg: Config, trace: Trace | None = None) -> dict[str, Any]:
    """The run on the models (companion.evaluation.model_plant); the plant's report."""
    plant = ModelPlant(
        sc,
        cfg,
        spec.autopilot,
        lambda truth_at: make_source(spec.source, cfg, truth_at),
        trace.add if trace is not None else None,
    )
    return plant.run()


def fly_mavlink(spec: RunSpec, sc: Scenario, cfg: Config) -> dict[str, Any]:
    """The run flown by the app over MAVLink against the lockstep Plant; the plant's report."""
    if spec.source != "estimator":
        raise ValueError("--plant mavlink flies the app, whose target source is its estimator")
    flight = Flight(sc, cfg, spec.autopilot, lockstep=True, answer_timeout_s=LOCKSTEP_GUARD_S)
    result = asyncio.run(fly_app(flight))
    if result.cut_short:  # the app stopped before the scenario's end: no result to tabulate
        raise RuntimeError(f"{sc.name}: the app stopped at t = {result.plant.clock.t_s:.2f} s")
    report = result.report
    timeouts = report["wall"]["lockstep_timeouts"]
    if timeouts:  # the plant stepped without the app's answer: this run is not reproducible
        print(f"{sc.name} ({spec.autopilot}, {spec.law}): {timeouts} lockstep timeouts", file=sys.stderr)
    return report


def fly(spec: RunSpec, trace: Trace | None = None) -> RunResult:
    """Fly one run on its plant and measure it from the plant's ground truth; deterministic."""
    sc = scenario_for(spec)
    cfg = run_config(spec, sc)
    report = fly_mavlink(spec, sc, cfg) if spec.plant == "mavlink" else fly_models(spec, sc, cfg, trace)
    return result_of(spec, sc, report)


def result_of(spec: RunSpec, sc: Scenario, report: dict[str, Any]) -> RunResult:
    """A run's measures from the plant's ground-truth report (sim_bridge.report)."""
    d = report["distance_m"]
    tracker = report.get("tracker", {})  # the models' own part of the report
    return RunResult(
        spec=spec,
        scenario=sc.name,
        in_view_fraction=float(report["in_view_fraction"]),
        lost_events=int(report["lost_events"]),
        distance_error_rms_m=float(d["rms_error"]),
        distance_error_max_m=max(float(d["max"]) - sc.R, sc.R - float(d["min"])),
        e2_max_abs_deg=math.degrees(float(report["pointing_error_rad"]["max_abs"])),
        lateral_accel_max_m_s2=float(report["vehicle"]["max_lateral_accel"]),
        control_effort_rms_m_s2=float(report["vehicle"]["accel_rms"]),
        hold_fraction=float(tracker.get("hold_fraction", math.nan)),
        feasibility=feasibility(sc, spec.autopilot),
        losses=int(report["losses"]),
        losses_reacquired=int(report["losses_reacquired"]),
        reacquire_s=tuple(float(x) for x in report["reacquire_s"]),
        loss_d_max_m=None if report["loss_d_max_m"] is None else float(report["loss_d_max_m"]),
        ends_lost=bool(report["ends_lost"]),
    )
