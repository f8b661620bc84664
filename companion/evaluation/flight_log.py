"""A recorded flight's one-page summary (summary.md), from its controller.csv columns
(companion.telemetry.read_csv) and, if the run wrote them, its shutdown counters. Pure.

Everything is the controller's own view: d and e1 = R - d are against the estimated target.
Times are shares of the recorded span, each control step counted until the next one. In view
is approximated by the detections the estimator took: a step is in view when one was taken
within IN_VIEW_WINDOW_S before it (the camera reported the car and it was believed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

IN_VIEW_WINDOW_S = 1.0


@dataclass(frozen=True, slots=True)
class FlightSummary:
    duration_s: float
    control_steps: int
    mode_s: dict[str, float]  # time in each mode, in the order first entered
    engaged_share: float
    in_view_share: float | None  # None: the CSV has no detections column (an older version's)
    d_min_m: float  # NaN: no step had a target
    d_median_m: float
    d_max_m: float
    d_minus_R_rms_m: float
    e2_max_abs_rad: float
    counters: dict[str, int] | None  # None: not recorded


def _step_spans_s(t: np.ndarray) -> np.ndarray:
    """Each step's time until the next; the last step's is 0 (the recording ends with it)."""
    return np.append(np.diff(t), 0.0)


def _in_view_share(t: np.ndarray, detections: np.ndarray, span_s: np.ndarray, duration_s: float) -> float:
    taken = np.flatnonzero(np.diff(detections, prepend=detections[0]) > 0)
    if taken.size == 0 or duration_s <= 0.0:
        return 0.0
    # The latest step at or before each step at which a detection had been taken.
    last = np.searchsorted(t[taken], t, side="right") - 1
    since_s = np.where(last >= 0, t - t[taken[np.maximum(last, 0)]], math.inf)
    return float(np.sum(span_s[since_s <= IN_VIEW_WINDOW_S]) / duration_s)


def _share(span_s: np.ndarray, mask: np.ndarray, duration_s: float) -> float:
    return float(np.sum(span_s[mask]) / duration_s) if duration_s > 0.0 else 0.0


def summarize(
    columns: Mapping[str, Sequence[float | str]], counters: Mapping[str, int] | None
) -> FlightSummary:
    """The summary of read_csv's columns (at least one step); counters as counters.json holds them."""
    t = np.asarray(columns["t_s"], dtype=float)
    span_s = _step_spans_s(t)
    duration_s = float(t[-1] - t[0])
    modes = [str(m) for m in columns["mode"]]
    mode_s: dict[str, float] = {}
    for mode, s in zip(modes, span_s, strict=True):
        mode_s[mode] = mode_s.get(mode, 0.0) + float(s)
    d = np.asarray(columns["distance"], dtype=float)
    d = d[np.isfinite(d)]
    e1 = np.asarray(columns["e1"], dtype=float)
    e1 = e1[np.isfinite(e1)]
    e2 = np.abs(np.asarray(columns["e2"], dtype=float))
    e2 = e2[np.isfinite(e2)]
    nan = math.nan
    in_view = None
    if "detections" in columns:
        in_view = _in_view_share(t, np.asarray(columns["detections"], dtype=float), span_s, duration_s)
    return FlightSummary(
        duration_s=duration_s,
        control_steps=len(t),
        mode_s=mode_s,
        engaged_share=_share(span_s, np.asarray(columns["engaged"], dtype=float) > 0.5, duration_s),
        in_view_share=in_view,
        d_min_m=float(d.min()) if d.size else nan,
        d_median_m=float(np.median(d)) if d.size else nan,
        d_max_m=float(d.max()) if d.size else nan,
        d_minus_R_rms_m=float(np.sqrt(np.mean(e1 * e1))) if e1.size else nan,
        e2_max_abs_rad=float(e2.max()) if e2.size else nan,
        counters=dict(counters) if counters is not None else None,
    )


def _pct(share: float) -> str:
    return f"{100.0 * share:.1f} %"


def _m(x: float) -> str:
    return "no target" if math.isnan(x) else f"{x:.2f} m"


def _rows(s: FlightSummary) -> list[tuple[str, str]]:
    """The summary's table: (what, value)."""
    rows = [("duration", f"{s.duration_s:.1f} s ({s.control_steps} control steps)")]
    for mode, t_s in s.mode_s.items():
        rows.append((f"time in {mode}", f"{t_s:.1f} s ({_pct(t_s / s.duration_s if s.duration_s else 0.0)})"))
    in_view = _pct(s.in_view_share) if s.in_view_share is not None else "not recorded"
    e2 = "no target" if math.isnan(s.e2_max_abs_rad) else f"{math.degrees(s.e2_max_abs_rad):.1f} deg"
    rows += [
        ("engaged", _pct(s.engaged_share)),
        (f"in view (a detection taken within {IN_VIEW_WINDOW_S:g} s)", in_view),
        ("d min / median / max", f"{_m(s.d_min_m)} / {_m(s.d_median_m)} / {_m(s.d_max_m)}"),
        ("d - R RMS", _m(s.d_minus_R_rms_m)),
        ("max abs(e2)", e2),
    ]
    if s.counters is not None:
        rows.append(("setpoints sent", str(s.counters.get("setpoints", 0))))
    return rows


def markdown(s: FlightSummary, title: str, figures: Sequence[str]) -> str:
    """summary.md: one page, numbers first, then the counters and the figures' names."""
    lines = [
        f"# Flight {title}",
        "",
        "From controller.csv: the controller's own view (d and e1 against the estimated target).",
        "",
        "| | |",
        "|---|---|",
        *(f"| {what} | {value} |" for what, value in _rows(s)),
        "",
        "## Counters",
        "",
    ]
    if s.counters is None:
        lines.append("No counters.json (the run did not end cleanly, or an older version recorded it).")
    else:
        lines += [f"- {k}: {v}" for k, v in sorted(s.counters.items()) if v] or ["- all zero"]
    lines += ["", "## Figures", "", *(f"- {name}" for name in figures)]
    return "\n".join(lines) + "\n"
