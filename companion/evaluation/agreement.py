"""Models against the app: each run flown on both plants, paired, and whether they agree."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

from companion.evaluation.runs import LIMIT, RunResult, RunSpec

# Models predict the app when both agree this well (issue 13): relative, or absolute.
AGREE_RELATIVE = 0.2
AGREE_DISTANCE_M = 0.5
AGREE_E2_DEG = 3.0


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
