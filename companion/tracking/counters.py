"""What the tracker counts, by stable name: shared by its parts, reported at shutdown."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(slots=True)
class TrackerCounters:
    control_steps: int = 0
    setpoints: int = 0
    watchdog_setpoints: int = 0
    detections: int = 0
    detections_dropped: int = 0
    detections_out_of_range: int = 0  # farther than the camera can see (plausibility.OUT_OF_RANGE)
    detections_too_fast: int = 0  # faster than any target, relative to the track (plausibility.TOO_FAST)
    law_errors: int = 0
    law_fallbacks: int = 0  # steps the law flew its fall-back (the predictive law's solver failed)
    law_solver_late: int = 0  # of those, the solves the wall-clock guard stopped (solver_budget_ms)
    stale_states: int = 0
    estimator: dict[str, int] = field(default_factory=dict)

    def shutdown_values(self) -> dict[str, int]:
        """The counters for the shutdown "counters:" line: the detections (what reached the
        tracker, what was dropped and why, what the estimator did with the rest) and the law's
        fall-backs, those the wall-clock guard caused apart."""
        out = {
            "detections": self.detections,
            "detections_dropped": self.detections_dropped,
            "detections_out_of_range": self.detections_out_of_range,
            "detections_too_fast": self.detections_too_fast,
            "law_fallbacks": self.law_fallbacks,
            "law_solver_late": self.law_solver_late,
        }
        return out | {f"estimator_{k}": v for k, v in sorted(self.estimator.items())}
