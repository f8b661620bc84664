"""Models against the app: each run flown on both plants, paired, and whether they agree."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace

from companion.evaluation.runs import LIMIT, RunResult, RunSpec

# The models agree with the app (issue 22) when each measure is within AGREE_RELATIVE of the
# app's value, or within its absolute floor where the value is near zero (a d-R RMS of 0.05 m,
# an |e2| of 0.6 deg, an in-view share a hair under 1).
AGREE_RELATIVE = 0.01
AGREE_DISTANCE_M = 0.01
AGREE_E2_DEG = 0.1
AGREE_IN_VIEW = 0.001  # of the flight: 0.1 percentage point


@dataclass(frozen=True, slots=True)
class Agreement:
    """One run flown on both plants: d-R RMS (m), in view (fraction) and max |e2| (deg), each
    as (models, app (mavlink))."""

    spec: RunSpec  # its plant field is "models"
    scenario: str
    distance_rms_m: tuple[float, float]
    e2_max_deg: tuple[float, float]
    in_view: tuple[float, float]

    @property
    def agrees(self) -> bool:
        """Within AGREE_RELATIVE of the app's value, or within the absolute floors."""
        return all(
            abs(a - b) <= max(AGREE_RELATIVE * abs(b), floor)
            for (a, b), floor in (
                (self.distance_rms_m, AGREE_DISTANCE_M),
                (self.e2_max_deg, AGREE_E2_DEG),
                (self.in_view, AGREE_IN_VIEW),
            )
        )


def agreement(results: Iterable[RunResult]) -> list[Agreement]:
    """Every run flown on both plants, paired (models, app); the limit is no plant's."""
    by_spec = {r.spec: r for r in results if r.spec.law != LIMIT}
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
                    (m.in_view_fraction, app.in_view_fraction),
                )
            )
    return out


def agreement_markdown(rows: Sequence[Agreement]) -> str:
    bound = (
        f"{100 * AGREE_RELATIVE:g} % or {AGREE_DISTANCE_M:g} m / {AGREE_E2_DEG:g} deg / "
        f"{100 * AGREE_IN_VIEW:g} point"
    )
    lines = [
        f"| autopilot | scenario | law | airframe (m/s^2) | seed | d-R RMS models / app (m) "
        f"| in view models / app (%) | max \\|e2\\| models / app (deg) | within {bound} |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for a in rows:
        s = a.spec
        lines.append(
            f"| {s.autopilot} | {a.scenario} | {s.law} | {s.max_accel_m_s2:g} | {s.seed} "
            f"| {a.distance_rms_m[0]:.3f} / {a.distance_rms_m[1]:.3f} "
            f"| {100 * a.in_view[0]:.1f} / {100 * a.in_view[1]:.1f} "
            f"| {a.e2_max_deg[0]:.2f} / {a.e2_max_deg[1]:.2f} | {'yes' if a.agrees else 'NO'} |"
        )
    if rows:
        lines.append(
            "\nLargest differences: "
            + ", ".join(
                _largest(rows, what, unit, pick)
                for what, unit, pick in (
                    ("d-R RMS", "m", lambda a: a.distance_rms_m),
                    ("in view", "points", lambda a: (100 * a.in_view[0], 100 * a.in_view[1])),
                    ("max |e2|", "deg", lambda a: a.e2_max_deg),
                )
            )
            + f"; {sum(a.agrees for a in rows)} of {len(rows)} within the bound."
        )
    return "\n".join(lines) + "\n"


def _largest(
    rows: Sequence[Agreement], what: str, unit: str, pick: Callable[[Agreement], tuple[float, float]]
) -> str:
    """The largest difference of one measure, and the run it is in (none where all are equal)."""
    a = max(rows, key=lambda r: abs(pick(r)[0] - pick(r)[1]))
    diff = abs(pick(a)[0] - pick(a)[1])
    where = f" ({a.scenario}, {a.spec.autopilot}, {a.spec.law})" if diff > 0.0 else ""
    return f"{what} {diff:.2g} {unit}{where}"
