"""The paper's claims on a flight, checked on the plant's report: docs/law.md's bounds.

d in [R, R + R_max] and |e2| <= theta_max after settle_s, the target in view. They are the
paper's claims on its ideal kinematics, stated for its configuration (PAPER_CONFIG); on the
calibrated autopilot models the paper's law can exceed them (docs/plant.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.config import Config

PAPER_CONFIG = Path(__file__).resolve().parents[1] / "data" / "paper.toml"  # configs/paper.toml
# In-view slack: the plant samples every 20 ms; one sample out of view at a frame edge is not a loss.
MIN_IN_VIEW_FRACTION = 0.99
# The paper's d in [R, R + R_max] assumes perfect target knowledge. From a camera, the filter
# needs a few frames to see a turn begin, and in that time the vehicle closes a few cm more
# than it should (measured: 2-7 cm at the sudden turn's onset). 10 cm of slack, 1% of R.
D_SLACK_M = 0.1


@dataclass(frozen=True, slots=True)
class Bounds:
    d_min_m: float
    d_max_m: float
    e2_max_rad: float
    in_view_min: float = MIN_IN_VIEW_FRACTION


def paper_bounds(cfg: Config) -> Bounds:
    """docs/law.md's bounds, d with D_SLACK_M either side (see D_SLACK_M)."""
    return Bounds(cfg.law.R - D_SLACK_M, cfg.law.R + cfg.law.R_max + D_SLACK_M, cfg.law.theta_max)


def violations(report: dict[str, Any], b: Bounds) -> list[str]:
    """What in the plant's report breaks the paper's bounds (empty: all hold)."""
    out = []
    d = report["distance_m"]
    if d["min"] is None or d["min"] < b.d_min_m or d["max"] > b.d_max_m:
        out.append(f"d in [{d['min']}, {d['max']}] m, allowed [{b.d_min_m:g}, {b.d_max_m:g}]")
    e2 = report["pointing_error_rad"]["max_abs"]
    if e2 > b.e2_max_rad:
        out.append(f"|e2| max {e2:.3f} rad > {b.e2_max_rad:.3f}")
    if report["in_view_fraction"] < b.in_view_min or report["lost_events"] > 0:
        out.append(
            f"target in view {report['in_view_fraction']:.3f} of the time, {report['lost_events']} loss(es)"
        )
    return out
