"""Figures of an evaluation: metric heat maps (scenario x law, one panel per airframe), trajectories."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:
    from companion.evaluation.runs import Trace
    from companion.evaluation.summary import SummaryRow

# (metric key, title, scale for display, colour map: high is good -> "viridis", else reversed)
HEATMAPS = (
    ("in_view_fraction", "target in view (%)", 100.0, "viridis"),
    ("distance_error_rms_m", "distance error |d - R| RMS (m)", 1.0, "viridis_r"),
    ("lost_events", "lost events (> 1 s out of view) per run", 1.0, "viridis_r"),
)


def heatmaps(rows: Sequence[SummaryRow], out_dir: Path, suffix: str = "") -> list[Path]:
    """One PNG per metric in HEATMAPS (named KEY + suffix), of rows of one plant and autopilot;
    returns their paths."""
    airframes = sorted({r.max_accel_m_s2 for r in rows})
    scenarios = sorted({r.scenario for r in rows})
    laws = list(dict.fromkeys(r.law for r in rows))
    paths = []
    for key, title, scale, cmap in HEATMAPS:
        fig, axes = plt.subplots(
            1, len(airframes), figsize=(4.2 * len(airframes), 0.45 * len(scenarios) + 2.2)
        )
        axes = np.atleast_1d(axes)
        values = {(r.max_accel_m_s2, r.scenario, r.law): r.values[key] * scale for r in rows}
        vmax = max(values.values(), default=1.0)
        for ax, accel in zip(axes, airframes, strict=True):
            grid = np.array([[values.get((accel, s, law), np.nan) for law in laws] for s in scenarios])
            ax.imshow(grid, cmap=cmap, vmin=0.0, vmax=vmax, aspect="auto")
            ax.set_xticks(range(len(laws)), laws, rotation=30, ha="right")
            ax.set_yticks(range(len(scenarios)), scenarios if ax is axes[0] else [""] * len(scenarios))
            ax.set_title(f"max accel {accel:g} m/s^2")
            for i in range(len(scenarios)):
                for j in range(len(laws)):
                    ax.text(j, i, f"{grid[i, j]:.0f}" if scale > 1 else f"{grid[i, j]:.1f}", ha="center",
                            va="center", fontsize=7, color="w")  # fmt: skip
        fig.suptitle(title)
        fig.tight_layout()
        path = out_dir / f"{key}{suffix}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def trajectories(traces: Mapping[str, Trace], out_path: Path, title: str) -> Path:
    """Vehicle tracks of several laws on one scenario, with the target's track."""
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    first = next(iter(traces.values()))
    ax.plot(first.target_east, first.target_north, "k--", lw=1.0, label="target")
    for name, tr in traces.items():
        ax.plot(tr.east, tr.north, lw=1.2, label=name)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return out_path
