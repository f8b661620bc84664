"""Target estimator: cost of one update (predict + gate + update) per model, the accuracy table
of issue 3 for each model side by side (goal: under 300 us per update for the default), and
issue 14's evasive car: rejected detections and re-initialisations on swerves.

Run: `.venv/bin/python bench/bench_estimator.py`. Prints the tables and writes
bench/estimator_results.json. The tracks are tests/estimator_tracks.py's, the same as the tests'.
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import time
from dataclasses import asdict
from pathlib import Path

from scipy.stats import chi2

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

# the shared track module lives with the tests
from estimator_tracks import (
    DEGRADED,
    TRACKS,
    detections,
    image_detections,
    lane_change,
    mean_accuracy,
    mean_nees,
    occlusion_response,
    run,
    truth_of,
    turn_response,
)

from companion.estimation.estimator import MODELS, EstimatorParams, TargetEstimator
from sim_bridge.models.target import sample_track

RESULTS = Path(__file__).with_name("estimator_results.json")
SEEDS = range(20)
TURN_SEEDS = range(40)
NEES_RUNS = 50
TIMING_RUNS = 10
TIMING_PASSES = 3
SWERVE_SEEDS = range(5)
SWERVE_SPEEDS_M_S = (8.0, 10.0, 12.0)
SWERVE_RATES_DEG_S = (40.0, 50.0, 60.0)
SWERVE_DETECTION_HZ = (10.0, 15.0)
SWERVE_HEADING_DEG = 45.0  # each leg of the double lane change turns the car this far
IMAGE_FOLLOW_R_M = (10.0, 15.0)


def update_cost_us(model: str) -> dict[str, float]:
    """Per-call cost of update() and estimate() over the sudden-turn track, microseconds.

    Best of TIMING_PASSES passes for each statistic: the machine is shared, and interference
    only ever adds time.
    """
    truth = truth_of("sudden_turn")
    tracks = [detections(truth, seed) for seed in range(TIMING_RUNS)]
    stats: list[dict[str, float]] = []
    for _ in range(TIMING_PASSES):
        per_update, per_estimate = [], []
        for dets in tracks:
            est = TargetEstimator(EstimatorParams(model=model))
            for d in dets:
                t0 = time.perf_counter_ns()
                est.update(d.measurement)
                t1 = time.perf_counter_ns()
                est.estimate(d.measurement.t_s + 0.1)
                t2 = time.perf_counter_ns()
                per_update.append((t1 - t0) / 1e3)
                per_estimate.append((t2 - t1) / 1e3)
        per_update.sort()
        stats.append(
            {
                "update_median_us": statistics.median(per_update),
                "update_p95_us": per_update[int(0.95 * len(per_update))],
                "update_p99_us": per_update[int(0.99 * len(per_update))],
                "estimate_median_us": statistics.median(per_estimate),
            }
        )
    return {key: min(s[key] for s in stats) for key in stats[0]}


def accuracy_table(model: str) -> dict[str, dict[str, dict[str, float]]]:
    p = EstimatorParams(model=model)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for track in TRACKS:
        out[track] = {
            "clean": asdict(mean_accuracy(p, track, SEEDS)),
            "degraded": asdict(mean_accuracy(p, track, SEEDS, DEGRADED)),
        }
    return out


def swerve_table(model: str) -> dict[str, dict[str, int]]:
    """Rejected detections and re-initialisations of the real car on double lane changes.

    Position detections with 0.5 m noise at 10 and 15 Hz, every (speed, turn rate), and the
    image path (a vehicle R behind, the app's ray-ground projection with 1 deg attitude error)
    at 10 Hz for the slowest and the fastest swerve.
    """
    p = EstimatorParams(model=model)
    out: dict[str, dict[str, int]] = {}
    for v in SWERVE_SPEEDS_M_S:
        for w in SWERVE_RATES_DEG_S:
            car_s = SWERVE_HEADING_DEG / w
            duration_s = 13.0 + 8.0 * car_s
            for hz in SWERVE_DETECTION_HZ:
                truth = sample_track(lane_change(v, w, car_s), duration_s, 1.0 / hz)
                runs = [run(p, truth, detections(truth, seed)) for seed in SWERVE_SEEDS]
                out[f"{v:g} m/s +-{w:g} deg/s, {hz:g} Hz"] = _counts(runs)
    slowest = (SWERVE_SPEEDS_M_S[0], SWERVE_RATES_DEG_S[0])
    for v, w in (slowest, (SWERVE_SPEEDS_M_S[-1], SWERVE_RATES_DEG_S[-1])):
        car_s = SWERVE_HEADING_DEG / w
        for r in IMAGE_FOLLOW_R_M:
            runs = []
            for seed in SWERVE_SEEDS:
                car = lane_change(v, w, car_s)
                truth, dets = image_detections(car, 13.0 + 8.0 * car_s, seed, follow_r_m=r)
                runs.append(run(p, truth, dets))
            out[f"{v:g} m/s +-{w:g} deg/s, image, R {r:g} m"] = _counts(runs)
    return out


def _counts(runs: list) -> dict[str, int]:  # type: ignore[type-arg]
    return {
        "detections": sum(sum(r.results.values()) for r in runs),
        "outlier": sum(r.results["outlier"] for r in runs),
        "reinitialised": sum(r.results["reinitialised"] for r in runs),
    }


def main() -> int:
    results: dict[str, object] = {
        "machine": f"{platform.processor() or platform.machine()}, Python {platform.python_version()}",
        "seeds": len(SEEDS),
        "degraded": asdict(DEGRADED),
    }
    nees_lo, nees_hi = (chi2.ppf(q, 2 * NEES_RUNS) / NEES_RUNS for q in (0.025, 0.975))
    for model in MODELS:
        p = EstimatorParams(model=model)
        nees = mean_nees(p, "sudden_turn", range(NEES_RUNS))
        results[model] = {
            "cost": update_cost_us(model),
            "accuracy": accuracy_table(model),
            "turn": asdict(turn_response(p, TURN_SEEDS)),
            "turn_degraded": asdict(turn_response(p, TURN_SEEDS, DEGRADED)),
            "nees_pos": {
                "mean": float(nees.mean()),
                "bounds_95": [float(nees_lo), float(nees_hi)],
                "ticks_in_bounds": float(((nees >= nees_lo) & (nees <= nees_hi)).mean()),
                "max": float(nees.max()),
            },
            "occlusion": [asdict(occlusion_response(p, s)) for s in range(10)],
            "swerves": swerve_table(model),
        }
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    print_tables(results)
    return 0


def print_tables(r: dict) -> None:  # type: ignore[type-arg]
    print(f"machine: {r['machine']}; {r['seeds']} seeds; degraded = {r['degraded']}")
    print("\ncost per call (us)      " + "".join(f"{m:>22s}" for m in MODELS))
    for key in ("update_median_us", "update_p95_us", "update_p99_us", "estimate_median_us"):
        print(f"  {key:22s}" + "".join(f"{r[m]['cost'][key]:22.0f}" for m in MODELS))
    cols = ("pos_rms_m", "speed_rms_m_s", "course_rms_deg", "yaw_rate_rms_deg_s")
    print("\nRMS errors from t = 3 s (clean / degraded)")
    print(f"  {'track':14s}{'metric':20s}" + "".join(f"{m:>18s}" for m in MODELS))
    for track in TRACKS:
        for c in cols:
            cells = "".join(
                f"{r[m]['accuracy'][track]['clean'][c]:9.2f} /{r[m]['accuracy'][track]['degraded'][c]:6.2f}"
                for m in MODELS
            )
            print(f"  {track:14s}{c:20s}{cells}")
    print(f"\nsudden turn (30 deg/s), turn-rate response over {len(TURN_SEEDS)} runs (clean / degraded)")
    for key in ("settle_s", "peak_ratio", "first_within_s", "within_by_1_5_s", "settled_rms_deg_s"):
        cells = "".join(f"{r[m]['turn'][key]:9.2f} /{r[m]['turn_degraded'][key]:6.2f}" for m in MODELS)
        print(f"  {key:34s}{cells}")
    print(f"\nposition NEES over {NEES_RUNS} runs (sudden turn)")
    for m in MODELS:
        n = r[m]["nees_pos"]
        lo, hi = n["bounds_95"]
        print(
            f"  {m:5s} mean {n['mean']:.2f} in [{lo:.2f}, {hi:.2f}]; "
            f"ticks in bounds {100 * n['ticks_in_bounds']:.0f} %; max {n['max']:.1f}"
        )
    print("\n5 s occlusion (10 seeds): lost after / recovered after, s")
    for m in MODELS:
        occ = r[m]["occlusion"]
        lost = max(o["lost_after_s"] for o in occ)
        rec = sorted(o["recovered_after_s"] for o in occ)
        print(f"  {m:5s} lost within {lost:.2f}; recovery median {rec[len(rec) // 2]:.2f} max {rec[-1]:.2f}")
    print(
        f"\nswerves (double lane changes, {len(SWERVE_SEEDS)} seeds each): real-car detections rejected / "
        "re-initialisations / detections"
    )
    for case in r[MODELS[0]]["swerves"]:
        cells = "".join(
            f"{r[m]['swerves'][case]['outlier']:8d} /{r[m]['swerves'][case]['reinitialised']:3d} /"
            f"{r[m]['swerves'][case]['detections']:5d}"
            for m in MODELS
        )
        print(f"  {case:36s}{cells}")


if __name__ == "__main__":
    sys.exit(main())
