"""The evaluation's tables: runs combined per (airframe, scenario, law, autopilot, plant, search)
and over the feasible scenarios, as Markdown, CSV and JSON."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from companion.evaluation.runs import Feasibility, RunResult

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


def search_label(search: bool) -> str:
    return "on" if search else "off"


def to_markdown(rows: Sequence[SummaryRow]) -> str:
    head = ["airframe (m/s^2)", "scenario", "law", *[f"{h} ({u})" for _, h, u, _ in METRICS]]
    head += ["autopilot", "plant", "search"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        scenario = r.scenario if r.feasible else f"{r.scenario} (infeasible)"
        cells = [f"{r.max_accel_m_s2:g}", scenario, r.law, *[_fmt(k, r.values[k]) for k, *_ in METRICS]]
        lines.append("| " + " | ".join([*cells, r.autopilot, r.plant, search_label(r.search)]) + " |")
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


def feasibility_rows(results: Iterable[RunResult]) -> list[tuple[str, float, str, Feasibility]]:
    """(scenario, airframe acceleration, autopilot, feasibility), one per triple flown."""
    seen = {(r.scenario, r.spec.max_accel_m_s2, r.spec.autopilot): r.feasibility for r in results}
    return [(s, a, ap, f) for (s, a, ap), f in sorted(seen.items())]


def feasibility_markdown(results: Iterable[RunResult]) -> str:
    head = "| scenario | airframe (m/s^2) | autopilot | car peak speed (m/s) | airframe max speed (m/s) "
    head += "| car peak lateral accel (m/s^2) | feasible |\n|---|---|---|---|---|---|---|\n"
    return head + "".join(
        f"| {s} | {a:g} | {ap} | {f.target_speed_max_m_s:.2f} | {f.airframe_speed_max_m_s:.2f} "
        f"| {f.target_lateral_accel_max_m_s2:.2f} | {'yes' if f.feasible else 'no: the car is faster'} |\n"
        for s, a, ap, f in feasibility_rows(results)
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
            search_label(r.search),
        ]
        writer.writerow([*cells, *car, r.feasible])
    return buf.getvalue()


def to_json(results: Sequence[RunResult], rows: Sequence[SummaryRow]) -> str:
    doc = {
        "metrics": {k: {"header": h, "unit": u} for k, h, u, _ in METRICS},
        "summary": [{**asdict(r), "feasible": r.feasible} for r in rows],
        "feasibility": [
            {"scenario": s, "max_accel_m_s2": a, "autopilot": ap, **asdict(f), "feasible": f.feasible}
            for s, a, ap, f in feasibility_rows(results)
        ],
        "runs": [{**asdict(r), "spec": asdict(r.spec)} for r in results],
    }
    return json.dumps(doc, indent=1, sort_keys=True, allow_nan=True) + "\n"
