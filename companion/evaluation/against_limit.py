"""Each law against the limit: a row of the eval's tables beside the limit's row of the same
(airframe, scenario, autopilot, plant, search), as ratios, and where the limit itself loses
the car. Pure.

The ratios are law / limit: d-R RMS and max |e2| (1 is the limit, more is worse), in view
(1 is the limit, less is worse). Where the limit's value is below RATIOS' floor (a straight
held to d = R within 0.1 m, the nose on the car within 1 deg) no ratio is shown ("-"): read
the values beside it. The limit keeps the car when it is in view KEPT_IN_VIEW of the time, with
no lost event, and the car is no faster than the airframe (runs.Feasibility); where it does
not, the scenario is beyond the airframe: no tracker could keep it, and a law is judged there
only against the limit's numbers, not the bar.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.evaluation.runs import LIMIT
from companion.evaluation.summary import SummaryRow, search_label

KEPT_IN_VIEW = 0.99  # issue 20's bar: where the limit keeps the car this much, a law must too
# (metric key, header, unit, format of the values, the limit's value below which no ratio is
# shown: a limit that holds d = R or points at the car to a tenth makes any law's ratio huge)
RATIOS = (
    ("distance_error_rms_m", "d-R rms", "m", "{:.2f}", 0.1),
    ("in_view_fraction", "in view", "%", "{:.1%}", 0.0),
    ("e2_max_abs_deg", "e2 max", "deg", "{:.1f}", 1.0),
)


def _key(r: SummaryRow) -> tuple[float, str, str, str, bool]:
    return (r.max_accel_m_s2, r.scenario, r.autopilot, r.plant, r.search)


def limit_keeps(limit: SummaryRow) -> bool:
    """The limit keeps the car (the module docstring): else the scenario is beyond the airframe."""
    v = limit.values
    return limit.feasible and v["in_view_fraction"] >= KEPT_IN_VIEW and v["lost_events"] == 0


def ratio(law: float, limit: float, floor: float = 0.0) -> float:
    """law / limit; nan where the limit is below floor, or 0 (or either is nan)."""
    if math.isnan(law) or math.isnan(limit) or limit < floor or limit == 0.0:
        return math.nan
    return law / limit


def paired(rows: Sequence[SummaryRow]) -> list[tuple[SummaryRow, SummaryRow]]:
    """(law's row, the limit's row) for every law's row that has a limit beside it."""
    limits = {_key(r): r for r in rows if r.law == LIMIT}
    return [(r, limits[_key(r)]) for r in rows if r.law != LIMIT and _key(r) in limits]


def beyond_airframe(rows: Sequence[SummaryRow]) -> list[SummaryRow]:
    """The limit's rows (per scenario) where it loses the car."""
    return [r for r in rows if r.law == LIMIT and r.scenario != "all" and not limit_keeps(r)]


def against_limit_markdown(rows: Sequence[SummaryRow]) -> str:
    """One line per law's row: each RATIOS metric, law / limit and the ratio."""
    head = ["airframe (m/s^2)", "scenario", "law"]
    head += [f"{h} law / limit ({u}) | ratio" for _, h, u, *_ in RATIOS] + ["autopilot", "plant", "search"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * (len(head) + len(RATIOS))]
    for law, limit in paired(rows):
        scenario = law.scenario
        if scenario != "all" and not limit_keeps(limit):
            scenario += " (beyond the airframe)"
        cells = [f"{law.max_accel_m_s2:g}", scenario, law.law]
        for key, _, _, fmt, floor in RATIOS:
            a, b = law.values[key], limit.values[key]
            q = ratio(a, b, floor)
            cells.append(f"{fmt.format(a)} / {fmt.format(b)} | {'-' if math.isnan(q) else f'{q:.2f}'}")
        lines.append("| " + " | ".join([*cells, law.autopilot, law.plant, search_label(law.search)]) + " |")
    return "\n".join(lines) + "\n"


def beyond_airframe_markdown(rows: Sequence[SummaryRow]) -> str:
    """The scenarios beyond the airframe, one line, or that there are none."""
    beyond = beyond_airframe(rows)
    if not beyond:
        return "The limit keeps the car on every scenario.\n"
    return (
        "Beyond the airframe (the limit itself loses the car): "
        + ", ".join(
            f"{r.scenario} at {r.max_accel_m_s2:g} m/s^2 ({r.autopilot}, in view "
            f"{r.values['in_view_fraction']:.1%}, {r.values['lost_events']:g} lost"
            f"{'' if r.feasible else ', the car faster'})"
            for r in beyond
        )
        + "\n"
    )
