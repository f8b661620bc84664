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

The limit (``--limit``, companion.evaluation.limit and limit_flight): per (scenario, airframe,
autopilot) the best any tracker could do with the car's path known, a row ``limit`` measured
as the runs are, each law's ratio to it (against_limit), and the scenarios where even the
limit loses the car: beyond the airframe.

Here the sweep: every spec made, flown and written out. Its parts: a run (companion.evaluation.runs:
RunSpec, fly, RunResult), the tables (summary), models against the app (agreement), the heat maps
(heatmaps), seeded random scenarios (manoeuvres); this module names what a caller of the
evaluation needs from them.
"""

from __future__ import annotations

import io
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from companion.evaluation.against_limit import against_limit_markdown, beyond_airframe_markdown
from companion.evaluation.agreement import agreement, agreement_markdown
from companion.evaluation.limit_flight import fly_limit
from companion.evaluation.manoeuvres import random_manoeuvres_toml
from companion.evaluation.runs import (
    AUTOPILOTS,
    LIMIT,
    PLANTS,
    SEARCH_ON_S,
    Feasibility,
    RunResult,
    RunSpec,
    Trace,
    airframe_speed_m_s,
    fly,
    run_config,
    scenario_for,
)
from companion.evaluation.sources import SOURCES
from companion.evaluation.summary import (
    METRICS,
    SummaryRow,
    feasibility_markdown,
    feasibility_rows,
    overall,
    search_label,
    summarize,
    to_csv,
    to_json,
    to_markdown,
)

# The evaluation's API: the sweep below and the names of its parts a caller needs.
__all__ = [
    "AIRFRAMES_M_S2",
    "AUTOPILOTS",
    "DEFAULT_LAWS",
    "LIMIT",
    "METRICS",
    "PLANTS",
    "SEARCHES",
    "SEARCH_ON_S",
    "SOURCES",
    "Feasibility",
    "RunResult",
    "RunSpec",
    "SummaryRow",
    "Trace",
    "against_limit_markdown",
    "agreement",
    "agreement_markdown",
    "airframe_speed_m_s",
    "beyond_airframe_markdown",
    "feasibility_markdown",
    "fly",
    "fly_spec",
    "make_specs",
    "overall",
    "random_manoeuvres_toml",
    "run_all",
    "run_config",
    "scenario_for",
    "suite_files",
    "summarize",
    "text_progress",
    "to_csv",
    "to_json",
    "to_markdown",
    "write_outputs",
]

AIRFRAMES_M_S2 = (2.0, 3.0, 5.0)  # the airframes: maximum horizontal acceleration
DEFAULT_LAWS = ("paper", "ardupilot-follow", "px4-follow", "paper-plus")
SEARCHES = {"on": (True,), "off": (False,), "both": (True, False)}  # --search: RunSpec.search values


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
    limit: bool = False,
) -> list[RunSpec]:
    """Every (scenario, law, airframe, seed, plant, autopilot, search), sorted; with limit, and
    the limit of each (scenario, airframe, plant, autopilot, search) once (seed 0)."""
    paths, laws, airframes, plants, autopilots, searches = (
        list(x) for x in (scenario_paths, laws, airframes, plants, autopilots, searches)
    )
    names = [*laws, LIMIT] if limit else laws
    return sorted(
        RunSpec(str(p), name, float(a), s, source, plant, autopilot, config, search)
        for p in paths
        for name in names
        for a in airframes
        for s in (range(1) if name == LIMIT else range(seeds))
        for plant in plants
        for autopilot in autopilots
        for search in searches
    )


def fly_spec(spec: RunSpec) -> RunResult:
    """A spec's run: the limit's (companion.evaluation.limit_flight) for law LIMIT, else flown."""
    return fly_limit(spec) if spec.law == LIMIT else fly(spec)


def run_all(
    specs: Sequence[RunSpec],
    jobs: int = 1,
    cluster: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[RunResult]:
    """Fly every spec (fly_spec): in-process (jobs = 1), in jobs processes, or on a Dask scheduler."""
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
            for future in dask_completed(client.map(fly_spec, list(specs), pure=True)):
                done(future.result())
    elif jobs <= 1:
        for spec in specs:
            done(fly_spec(spec))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for future in as_completed([pool.submit(fly_spec, spec) for spec in specs]):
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


def write_outputs(results: Sequence[RunResult], out_dir: Path, figures: bool = True) -> list[Path]:
    """results.md, results.csv, results.json, agreement.md when both plants flew (and heat-map
    figures per plant and autopilot) in out_dir; their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = summarize(results)
    totals = overall(rows)
    infeasible = [(s, a, ap) for s, a, ap, f in feasibility_rows(results) if not f.feasible]
    md = "## Per law and airframe (mean over the feasible scenarios)\n\n" + to_markdown(totals)
    if infeasible:
        md += "\nLeft out, the car faster than the airframe: " + ", ".join(
            f"{s} at {a:g} m/s^2 ({ap})" for s, a, ap in infeasible
        )
        md += "\n"
    md += "\n## Per scenario (mean over seeds)\n\n" + to_markdown(rows)
    if any(r.law == LIMIT for r in rows):
        md += "\n## Against the limit (mean over the feasible scenarios)\n\n" + against_limit_markdown(totals)
        md += "\n## Against the limit, per scenario\n\n" + against_limit_markdown(rows)
        md += "\n" + beyond_airframe_markdown(rows)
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
            suffix += f"-search-{search_label(search)}" if by_search else ""
            group = [r for r in rows if (r.plant, r.autopilot, r.search) == (plant, autopilot, search)]
            paths += heatmaps(group, out_dir, suffix)
    return paths
