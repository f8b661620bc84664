"""The evaluation harness: every (law, scenario, airframe, seed) flown, measured and tabulated.

A run flies the app's own tracker (companion.tracker.Tracker: its mode, loss and control
rules, the configured law, the limits layer, the estimator) on a suite scenario, with one
configuration for both plants: configs/default.toml's (a camera fixed to the nose, the gimbal
left alone, the estimator as target source), the spec's law, R from the scenario, the command
limits set to the airframe's speed and acceleration, the simulated camera as a calibrated one.

- ``--plant models`` (companion.evaluation.model_plant): the Tracker on sim_bridge's World
  (the plant's own flavour, airframe, gimbal, target and camera models, stepped as its server
  steps them), fed the events the app's backend would decode, the MAVLink wire left out. No
  clock: a run is a pure function of its ``RunSpec``, so the same seeds give the same table
  whatever the process, the order or the machine (``--jobs`` and ``--cluster`` agree).
- ``--plant mavlink``: the app itself (a companion.evaluation.flight.Flight, pymavlink backend)
  against sim_bridge's Plant over UDP, in lockstep (deterministic too, about 10x slower).

Both are measured by the plant's ground truth (sim_bridge.report): in-view fraction (the
camera model's pinhole on its mount, which here turns with the airframe's roll and pitch too);
lost events (out of view longer than report.LOST_AFTER_S); horizontal distance error
|d - R| as RMS and max; max |e2| (nose-to-target bearing); max lateral acceleration; control
effort (RMS horizontal acceleration); and, on the models, the fraction of time the tracker
held (HOLD). All over t >= the scenario's settle_s. Losses and their reacquisition
(sim_bridge.report.LossLog: a loss is more than LOST_AFTER_S in which the car cannot be seen,
out of view or occluded; reacquired when it is seen again for REACQUIRE_S without a break): the
losses per run, the share of them reacquired and the median and worst time to reacquire
(pooled over every loss of the runs a row combines), the largest distance during a loss, and
the share of runs that end with the car lost.

SEARCH (the tracker's mode between COAST and HOLD, ``[tracker] search_s``): a spec flies with
the configuration's search_s, or SEARCH_ON_S where the configuration has it off (``search``
true), or with search_s = 0, straight from COAST to HOLD (``search`` false, the default
configuration's); ``companion eval --search both`` flies both.

Target sources (companion.evaluation.sources): the app's estimator; "estimator-ungated", the
same with the course always flagged valid (a diagnostic of the tracker's course gate); or
"oracle", the truth's course, speed and turn rate at each detection with its noisy position
(the law without the filter).

Feasibility: a run whose car is faster at its peak than the airframe can fly (the scenario's
[vehicle] max_speed) is marked infeasible, and the means over scenarios leave it out, so that
an impossible case is not read as a failure of a law. The car's peak lateral acceleration is
reported beside it but excuses nothing: a vehicle 10 m off need not follow the car's path.
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
import math
import sys
import tomllib
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import Config, load_config
from companion.evaluation.flight import Flight, calibrated_camera
from companion.evaluation.flight import fly as fly_app
from companion.evaluation.model_plant import ModelPlant
from companion.evaluation.sources import SOURCES, make_source
from sim_bridge.models.target import sample_track
from sim_bridge.report import Sample
from sim_bridge.scenario import Scenario, load_scenario, parse_scenario

__all__ = [
    "AIRFRAMES_M_S2",
    "AUTOPILOTS",
    "METRICS",
    "PLANTS",
    "SEARCHES",
    "SEARCH_ON_S",
    "SOURCES",
    "RunResult",
    "RunSpec",
    "SummaryRow",
    "agreement",
    "fly",
    "make_specs",
    "random_manoeuvres_toml",
    "run_all",
    "summarize",
]

AIRFRAMES_M_S2 = (2.0, 3.0, 5.0)  # the airframes: maximum horizontal acceleration
DEFAULT_LAWS = ("paper", "ardupilot-follow", "px4-follow", "paper-plus")
PLANTS = ("models", "mavlink")
AUTOPILOTS = ("px4", "ardupilot")
SEARCHES = {"on": (True,), "off": (False,), "both": (True, False)}  # --search: RunSpec.search values
SEARCH_ON_S = 20.0  # how long a spec with search searches where the configuration has search_s = 0
MAVLINK_ANSWER_TIMEOUT_S = 2.0  # lockstep: a loaded machine slows the run, it does not change it
WALL_TIMEOUT_MAX_S = (60.0, 10.0)  # tracker.link_timeout_s, state_timeout_s: their largest values
SOLVER_BUDGET_MAX_MS = 1000.0  # predictive.solver_budget_ms: its largest value
TRUTH_DT_S = 0.02  # the car's track is sampled at the plant's step for its peaks
# Models predict the app when both agree this well (issue 13): relative, or absolute.
AGREE_RELATIVE = 0.2
AGREE_DISTANCE_M = 0.5
AGREE_E2_DEG = 3.0

# (key, header, unit, how the runs of a row are combined in the summary): "mean" over seeds, and
# over the scenarios' means in the overall rows; "max" the largest; "share" (reacquired losses
# over losses) and "median" (of the times to reacquire) pooled over every loss of the row's runs.
METRICS = (
    ("in_view_fraction", "in view", "%", "mean"),
    ("lost_events", "lost", "count", "mean"),
    ("distance_error_rms_m", "d-R rms", "m", "mean"),
    ("distance_error_max_m", "d-R max", "m", "mean"),
    ("e2_max_abs_deg", "e2 max", "deg", "mean"),
    ("lateral_accel_max_m_s2", "max a_lat", "m/s^2", "mean"),
    ("control_effort_rms_m_s2", "effort", "m/s^2 rms", "mean"),
    ("hold_fraction", "hold", "%", "mean"),
    ("losses", "losses", "count", "mean"),
    ("reacquired_fraction", "reacquired", "%", "share"),
    ("reacquire_median_s", "reacquire median", "s", "median"),
    ("reacquire_max_s", "reacquire worst", "s", "max"),
    ("loss_d_max_m", "d max in a loss", "m", "max"),
    ("ends_lost_fraction", "ends lost", "%", "mean"),
)


@dataclass(frozen=True, slots=True, order=True)
class RunSpec:
    """One run: a law on a scenario file, flown by an airframe of max_accel, with one seed."""

    scenario_path: str
    law: str
    max_accel_m_s2: float
    seed: int
    source: str = "estimator"  # one of SOURCES (companion.evaluation.sources)
    plant: str = "models"  # one of PLANTS (module docstring)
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


# --- one run ----------------------------------------------------------------------------------------


def scenario_for(spec: RunSpec) -> Scenario:
    """The spec's scenario with its airframe's acceleration and the plant's noise seed (the
    scenario's seed with the spec's)."""
    sc = load_scenario(spec.scenario_path)
    limits_ = replace(sc.vehicle.limits, max_accel=spec.max_accel_m_s2)
    return replace(sc, vehicle=replace(sc.vehicle, limits=limits_), seed=sc.seed * 1000 + spec.seed)


def run_config(spec: RunSpec, sc: Scenario) -> Config:
    """The app's configuration for a run, the same on both plants (module docstring).

    The two wall-clock failsafes (no HEARTBEAT, no state) are at their widest: in lockstep the
    wall clock is the host's speed, not the flight's, and a loaded host must not fire them (on
    the models the tracker's clock is plant time and they cannot fire in a run anyway). So is
    the predictive law's solver budget (OSQP's own wall-clock time limit): a loaded host would
    otherwise decide which steps fall back, and the per-step cost is bench_predictive's to show.
    Without search (spec.search false) the tracker's search_s is 0: COAST goes straight to HOLD;
    with it, the configured search_s or, where that is 0, SEARCH_ON_S."""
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
            link_timeout_s=WALL_TIMEOUT_MAX_S[0],
            state_timeout_s=WALL_TIMEOUT_MAX_S[1],
            search_s=(cfg.tracker.search_s or SEARCH_ON_S) if spec.search else 0.0,
        ),
        predictive=replace(cfg.predictive, solver_budget_ms=SOLVER_BUDGET_MAX_MS),
    )


def feasibility(sc: Scenario) -> Feasibility:
    """The car's peak speed and lateral acceleration (v * omega) over the whole scenario."""
    track = sample_track(sc.make_target(), sc.duration_s, TRUTH_DT_S)
    return Feasibility(
        max(t.speed for t in track),
        max(abs(t.speed * t.yaw_rate) for t in track),
        sc.vehicle.limits.max_speed,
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
    flight = Flight(sc, cfg, spec.autopilot, lockstep=True, answer_timeout_s=MAVLINK_ANSWER_TIMEOUT_S)
    report = asyncio.run(fly_app(flight)).report
    timeouts = report["wall"]["lockstep_timeouts"]
    if timeouts:  # the plant stepped without the app's answer: this run is not reproducible
        print(f"{sc.name} ({spec.autopilot}, {spec.law}): {timeouts} lockstep timeouts", file=sys.stderr)
    return report


def fly(spec: RunSpec, trace: Trace | None = None) -> RunResult:
    """Fly one run on its plant and measure it from the plant's ground truth; deterministic."""
    sc = scenario_for(spec)
    cfg = run_config(spec, sc)
    report = fly_mavlink(spec, sc, cfg) if spec.plant == "mavlink" else fly_models(spec, sc, cfg, trace)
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
        feasibility=feasibility(sc),
        losses=int(report["losses"]),
        losses_reacquired=int(report["losses_reacquired"]),
        reacquire_s=tuple(float(x) for x in report["reacquire_s"]),
        loss_d_max_m=None if report["loss_d_max_m"] is None else float(report["loss_d_max_m"]),
        ends_lost=bool(report["ends_lost"]),
    )


# --- sweeps -------------------------------------------------------------------------------------------


def suite_files(suite_dir: Path) -> list[Path]:
    """The scenario files of a suite folder, sorted by name."""
    return sorted(suite_dir.glob("*.toml"))


def make_specs(
    scenario_paths: Iterable[Path],
    laws: Iterable[str],
    seeds: int,
    airframes: Iterable[float] = AIRFRAMES_M_S2,
    source: str = "estimator",
    plants: Iterable[str] = ("models",),
    autopilots: Iterable[str] = ("px4",),
    config: str = "",
    searches: Iterable[bool] = (False,),
) -> list[RunSpec]:
    """Every (scenario, law, airframe, seed, plant, autopilot, search), sorted."""
    paths, laws, airframes, plants, autopilots, searches = (
        list(x) for x in (scenario_paths, laws, airframes, plants, autopilots, searches)
    )
    return sorted(
        RunSpec(str(p), name, float(a), s, source, plant, autopilot, config, search)
        for p in paths
        for name in laws
        for a in airframes
        for s in range(seeds)
        for plant in plants
        for autopilot in autopilots
        for search in searches
    )


def run_all(
    specs: Sequence[RunSpec],
    jobs: int = 1,
    cluster: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[RunResult]:
    """Fly every spec: in-process (jobs = 1), in jobs processes, or on a Dask scheduler."""
    results: list[RunResult] = []
    total = len(specs)

    def done(result: RunResult) -> None:
        results.append(result)
        if progress is not None:
            progress(len(results), total)

    if cluster is not None:
        from distributed import Client
        from distributed import as_completed as dask_completed

        with Client(cluster) as client:
            for future in dask_completed(client.map(fly, list(specs), pure=True)):
                done(future.result())
    elif jobs <= 1:
        for spec in specs:
            done(fly(spec))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for future in as_completed([pool.submit(fly, spec) for spec in specs]):
                done(future.result())
    return sorted(results, key=lambda r: r.spec)


def text_progress(stream: io.TextIOBase | None = None) -> Callable[[int, int], None]:
    """A one-line progress bar on stderr (a bar is one line of text: no library for it)."""
    out = stream or sys.stderr

    def show(done: int, total: int) -> None:
        width = 30
        filled = round(width * done / total) if total else width
        out.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} runs")
        if done == total:
            out.write("\n")
        out.flush()

    return show


# --- summaries and outputs ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SummaryRow:
    """One (airframe, scenario, law, autopilot, plant, search): each metric combined over the
    seeds as METRICS says; "all" rows (overall) combine the feasible scenarios and carry no
    feasibility. losses, losses_reacquired and reacquire_s pool every loss of the row's runs."""

    scenario: str
    law: str
    max_accel_m_s2: float
    runs: int
    values: dict[str, float]
    autopilot: str = "px4"
    plant: str = "models"
    feasibility: Feasibility | None = None
    search: bool = False
    losses: int = 0
    losses_reacquired: int = 0
    reacquire_s: tuple[float, ...] = ()

    @property
    def feasible(self) -> bool:
        return self.feasibility is None or self.feasibility.feasible


def _combine(
    how: str, values: Sequence[float | None], losses: int, reacquired: int, times: Sequence[float]
) -> float:
    """One METRICS value of a row from its parts' values and its pooled losses (nan: none)."""
    if how == "share":
        return reacquired / losses if losses else math.nan
    if how == "median":
        return float(np.median(times)) if times else math.nan
    if how == "max":
        return max((v for v in values if v is not None and not math.isnan(v)), default=math.nan)
    return float(np.mean(values))


def _combined(
    parts: Sequence[Any], value: Callable[[Any, str], float | None]
) -> tuple[dict[str, float], int, int, tuple[float, ...]]:
    losses = sum(p.losses for p in parts)
    reacquired = sum(p.losses_reacquired for p in parts)
    times = tuple(t for p in parts for t in p.reacquire_s)
    values = {
        key: _combine(how, [value(p, key) for p in parts], losses, reacquired, times)
        for key, _, _, how in METRICS
    }
    return values, losses, reacquired, times


def summarize(results: Iterable[RunResult]) -> list[SummaryRow]:
    groups: dict[tuple[float, str, str, str, str, bool], list[RunResult]] = {}
    for r in results:
        s = r.spec
        groups.setdefault((s.max_accel_m_s2, r.scenario, s.law, s.autopilot, s.plant, s.search), []).append(r)
    rows = []
    for (accel, scenario, name, autopilot, plant, search), group in sorted(groups.items()):
        values, losses, reacquired, times = _combined(group, getattr)
        rows.append(
            SummaryRow(
                scenario,
                name,
                accel,
                len(group),
                values,
                autopilot,
                plant,
                group[0].feasibility,
                search,
                losses,
                reacquired,
                times,
            )
        )
    return rows


def _fmt(key: str, value: float) -> str:
    if math.isnan(value):
        return "-"
    if key.endswith("fraction"):
        return f"{100.0 * value:.1f}"
    return f"{value:.2f}"


def _on_off(search: bool) -> str:
    return "on" if search else "off"


def to_markdown(rows: Sequence[SummaryRow]) -> str:
    head = ["airframe (m/s^2)", "scenario", "law", *[f"{h} ({u})" for _, h, u, _ in METRICS]]
    head += ["autopilot", "plant", "search"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        scenario = r.scenario if r.feasible else f"{r.scenario} (infeasible)"
        cells = [f"{r.max_accel_m_s2:g}", scenario, r.law, *[_fmt(k, r.values[k]) for k, *_ in METRICS]]
        lines.append("| " + " | ".join([*cells, r.autopilot, r.plant, _on_off(r.search)]) + " |")
    return "\n".join(lines) + "\n"


def overall(rows: Sequence[SummaryRow]) -> list[SummaryRow]:
    """Per (plant, autopilot, law, airframe, search): the mean over the feasible scenarios'
    means; the largest of their largest; shares and medians pooled over all their losses."""
    groups: dict[tuple[float, str, str, str, bool], list[SummaryRow]] = {}
    for r in rows:
        if r.feasible:
            groups.setdefault((r.max_accel_m_s2, r.law, r.autopilot, r.plant, r.search), []).append(r)
    out = []
    for (accel, name, autopilot, plant, search), group in sorted(groups.items()):
        values, losses, reacquired, times = _combined(group, lambda g, key: g.values[key])
        runs = sum(g.runs for g in group)
        out.append(
            SummaryRow(
                "all", name, accel, runs, values, autopilot, plant, None, search, losses, reacquired, times
            )
        )
    return out


def feasibility_rows(results: Iterable[RunResult]) -> list[tuple[str, float, Feasibility]]:
    """(scenario, airframe acceleration, feasibility), one per pair flown."""
    seen = {(r.scenario, r.spec.max_accel_m_s2): r.feasibility for r in results}
    return [(s, a, f) for (s, a), f in sorted(seen.items())]


def feasibility_markdown(results: Iterable[RunResult]) -> str:
    head = "| scenario | airframe (m/s^2) | car peak speed (m/s) | airframe max speed (m/s) "
    head += "| car peak lateral accel (m/s^2) | feasible |\n|---|---|---|---|---|---|\n"
    return head + "".join(
        f"| {s} | {a:g} | {f.target_speed_max_m_s:.2f} | {f.airframe_speed_max_m_s:.2f} "
        f"| {f.target_lateral_accel_max_m_s2:.2f} | {'yes' if f.feasible else 'no: the car is faster'} |\n"
        for s, a, f in feasibility_rows(results)
    )


def to_csv(rows: Sequence[SummaryRow]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    feas = [f.name for f in fields(Feasibility)]
    head = ["max_accel_m_s2", "scenario", "law", "runs", *[k for k, *_ in METRICS], "autopilot", "plant"]
    writer.writerow([*head, "search", *feas, "feasible"])
    for r in rows:
        values = [f"{r.values[k]:.6g}" for k, *_ in METRICS]
        f = r.feasibility
        car = [f"{getattr(f, k):.6g}" for k in feas] if f is not None else [""] * len(feas)
        cells = [
            r.max_accel_m_s2,
            r.scenario,
            r.law,
            r.runs,
            *values,
            r.autopilot,
            r.plant,
            _on_off(r.search),
        ]
        writer.writerow([*cells, *car, r.feasible])
    return buf.getvalue()


def to_json(results: Sequence[RunResult], rows: Sequence[SummaryRow]) -> str:
    doc = {
        "metrics": {k: {"header": h, "unit": u} for k, h, u, _ in METRICS},
        "summary": [{**asdict(r), "feasible": r.feasible} for r in rows],
        "feasibility": [
            {"scenario": s, "max_accel_m_s2": a, **asdict(f), "feasible": f.feasible}
            for s, a, f in feasibility_rows(results)
        ],
        "runs": [{**asdict(r), "spec": asdict(r.spec)} for r in results],
    }
    return json.dumps(doc, indent=1, sort_keys=True, allow_nan=True) + "\n"


# --- models against the app -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Agreement:
    """One run flown on both plants: d-R RMS (m) and max |e2| (deg), models and app (mavlink)."""

    spec: RunSpec  # its plant field is "models"
    scenario: str
    distance_rms_m: tuple[float, float]
    e2_max_deg: tuple[float, float]

    @property
    def agrees(self) -> bool:
        """Within AGREE_RELATIVE of the app's value, or within the absolute bounds."""
        return all(
            abs(a - b) <= max(AGREE_RELATIVE * abs(b), floor)
            for (a, b), floor in ((self.distance_rms_m, AGREE_DISTANCE_M), (self.e2_max_deg, AGREE_E2_DEG))
        )


def agreement(results: Iterable[RunResult]) -> list[Agreement]:
    """Every run flown on both plants, paired (models, app)."""
    by_spec = {r.spec: r for r in results}
    out = []
    for spec, m in sorted(by_spec.items()):
        app = by_spec.get(replace(spec, plant="mavlink")) if spec.plant == "models" else None
        if app is not None:
            out.append(
                Agreement(
                    spec,
                    m.scenario,
                    (m.distance_error_rms_m, app.distance_error_rms_m),
                    (m.e2_max_abs_deg, app.e2_max_abs_deg),
                )
            )
    return out


def agreement_markdown(rows: Sequence[Agreement]) -> str:
    bound = f"{100 * AGREE_RELATIVE:g} % or {AGREE_DISTANCE_M:g} m / {AGREE_E2_DEG:g} deg"
    lines = [
        f"| autopilot | scenario | law | airframe (m/s^2) | seed | d-R RMS models / app (m) "
        f"| max \\|e2\\| models / app (deg) | within {bound} |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for a in rows:
        s = a.spec
        lines.append(
            f"| {s.autopilot} | {a.scenario} | {s.law} | {s.max_accel_m_s2:g} | {s.seed} "
            f"| {a.distance_rms_m[0]:.2f} / {a.distance_rms_m[1]:.2f} "
            f"| {a.e2_max_deg[0]:.1f} / {a.e2_max_deg[1]:.1f} | {'yes' if a.agrees else 'NO'} |"
        )
    if rows:
        d = max(rows, key=lambda a: abs(a.distance_rms_m[0] - a.distance_rms_m[1]))
        e = max(rows, key=lambda a: abs(a.e2_max_deg[0] - a.e2_max_deg[1]))
        lines.append(
            f"\nLargest differences: d-R RMS {abs(d.distance_rms_m[0] - d.distance_rms_m[1]):.2g} m "
            f"({d.scenario}, {d.spec.autopilot}), max |e2| {abs(e.e2_max_deg[0] - e.e2_max_deg[1]):.2g} deg "
            f"({e.scenario}, {e.spec.autopilot}); {sum(a.agrees for a in rows)} of {len(rows)} "
            "within the bound."
        )
    return "\n".join(lines) + "\n"


def write_outputs(results: Sequence[RunResult], out_dir: Path, figures: bool = True) -> list[Path]:
    """results.md, results.csv, results.json, agreement.md when both plants flew (and heat-map
    figures per plant and autopilot) in out_dir; their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = summarize(results)
    totals = overall(rows)
    infeasible = [(s, a) for s, a, f in feasibility_rows(results) if not f.feasible]
    md = "## Per law and airframe (mean over the feasible scenarios)\n\n" + to_markdown(totals)
    if infeasible:
        md += "\nLeft out, the car faster than the airframe: " + ", ".join(
            f"{s} at {a:g} m/s^2" for s, a in infeasible
        )
        md += "\n"
    md += "\n## Per scenario (mean over seeds)\n\n" + to_markdown(rows)
    md += "\n## Feasibility: the car against the airframe\n\n" + feasibility_markdown(results)
    outputs = [
        ("results.md", md),
        ("results.csv", to_csv(rows)),
        ("results.json", to_json(results, rows)),
    ]
    paired = agreement(results)
    if paired:
        outputs.append(("agreement.md", agreement_markdown(paired)))
    paths = []
    for name, text in outputs:
        path = out_dir / name
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    if figures:
        from companion.evaluation.heatmaps import heatmaps

        groups = sorted({(r.plant, r.autopilot, r.search) for r in rows})
        by_flavour = len({g[:2] for g in groups}) > 1
        by_search = len({g[2] for g in groups}) > 1
        for plant, autopilot, search in groups:
            suffix = f"-{plant}-{autopilot}" if by_flavour else ""
            suffix += f"-search-{_on_off(search)}" if by_search else ""
            group = [r for r in rows if (r.plant, r.autopilot, r.search) == (plant, autopilot, search)]
            paths += heatmaps(group, out_dir, suffix)
    return paths


# --- seeded random manoeuvres --------------------------------------------------------------------------


def random_manoeuvres_toml(seed: int, duration_s: float = 45.0) -> str:
    """A scenario file of seeded random legs (2-5 s, 3-12 m/s, |turn| <= 40 deg/s); deterministic."""
    rng = np.random.default_rng(seed)
    # From 3 to 6 m/s at 1.5 m/s^2 first, as every suite scenario starts.
    legs = ["[[target.segment]]\nduration_s = 6.0\nspeed = 6.0\naccel = 1.5\n"]
    t = 6.0
    while t < duration_s:
        dur = float(np.round(rng.uniform(2.0, 5.0), 1))
        speed = float(np.round(rng.uniform(3.0, 12.0), 1))
        turn = float(np.round(rng.uniform(-40.0, 40.0), 1))
        legs.append(
            f"[[target.segment]]\nduration_s = {dur}\nspeed = {speed}\nyaw_rate_deg = {turn}\naccel = 3.0\n"
        )
        t += dur
    camera = "\n".join(f"{k} = {v!r}" for k, v in _SUITE_CAMERA.items())
    text = (
        f'name = "random-{seed}"\n'
        f'description = "seeded random manoeuvres (seed {seed}): 2-5 s legs, 3-12 m/s, turns <= 40 deg/s"\n'
        f"duration_s = {duration_s}\nsettle_s = 6.0\nseed = {seed}\n\n"
        "[vehicle]\nnorth = 0.0\neast = 0.0\nalt = 10.0\nyaw_deg = 0.0\nmax_speed = 18.0\nmax_accel = 5.0\n\n"
        "[target]\nnorth = 10.0\neast = 0.0\nheading_deg = 0.0\nspeed = 3.0\n\n"
        + "\n".join(legs)
        + f"\n[camera]\n{camera}\n\n[metrics]\nR = 10.0\n"
    )
    parse_scenario(tomllib.loads(text))  # never write a file the loader would refuse
    return text


# The camera of every suite scenario: a real tracker's rate, latency, noise and dropouts.
_SUITE_CAMERA = {
    "source": "image",
    "rate_hz": 15.0,
    "latency_s": 0.08,
    "noise_px": 2.0,
    "noise_m": 0.5,
    "dropout": 0.1,
    "hfov_deg": 80.0,
    "vfov_deg": 50.0,
    "pan_deg": 0.0,
    "tilt_deg": 45.0,
}
