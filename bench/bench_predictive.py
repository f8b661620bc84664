"""Per-step cost of the predictive law (issue 14 goal: one step <= 2 ms at p99).

Run: `make bench` or `.venv/bin/python bench/bench_predictive.py`. Flies the law's own closed
loop (the vehicle through its inner-loop model of each flavour, camera fixed to the nose)
behind a car that swerves (8 m/s, +-40 deg/s, the turns of scenarios/evasive/swerve-8ms.toml)
and then circles tighter than R, at 50 Hz, and times every ControlOutput (wall clock,
perf_counter). Merges predictive_step_ms_{px4,ardupilot} (p50, p99, max) into bench/results.json.
The solver budget is raised so that a stalled process is counted, not turned into a fall-back.
"""

from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from companion.control.inner_loop import inner_loop_for
from companion.control.law import LawParams
from companion.control.limits import LimitParams
from companion.control.predictive import CameraView, PredictiveController, PredictiveParams
from companion.values import OwnMotion, TargetState

RESULTS = Path(__file__).with_name("results.json")
DT_S = 0.02
# (duration s, turn rate deg/s) of the car at 8 m/s: straight, swerve, straight, a tight circle
CAR = [(4.0, 0.0), (1.0, 40.0), (2.0, -40.0), (1.0, 40.0), (4.0, 0.0), (12.0, 47.7)]


def fly(autopilot: str) -> np.ndarray:
    """Step times (ms) of one closed-loop flight."""
    limits = LimitParams(max_accel_m_s2=5.0)
    ctl = PredictiveController(
        LawParams(), limits, PredictiveParams(solver_budget_ms=1000.0), autopilot,
        CameraView(math.radians(45.0), math.radians(50.0), 10.0),
    )  # fmt: skip
    loop = inner_loop_for(autopilot, limits.max_accel_m_s2)
    Ad, Bd = loop.discrete(DT_S)
    Ady, Bdy = loop.yaw_discrete(DT_S)
    xn, xe, xy = np.array([0.0, 8.0, 8.0 if autopilot == "ardupilot" else 0.0]), np.zeros(3), np.zeros(2)
    car_n, car_e, car_psi = 11.0, 0.0, 0.0
    times = []
    for duration_s, rate_deg_s in CAR:
        speed = 8.0 if rate_deg_s != 47.7 else 5.0
        for _ in range(int(duration_s / DT_S)):
            omega = math.radians(rate_deg_s)
            own = OwnMotion(xn[0], xe[0], xy[0], xn[1], xe[1])
            car = TargetState(car_n, car_e, car_psi, speed, omega)
            t0 = time.perf_counter()
            out = ctl.step(own, car, DT_S)
            times.append((time.perf_counter() - t0) * 1000.0)
            c, s = math.cos(xy[0]), math.sin(xy[0])
            un, ue = c * out.vx - s * out.vy, s * out.vx + c * out.vy
            xn, xe, xy = Ad @ xn + Bd * un, Ad @ xe + Bd * ue, Ady @ xy + Bdy * out.yaw_rate
            car_psi += omega * DT_S
            car_n += speed * math.cos(car_psi) * DT_S
            car_e += speed * math.sin(car_psi) * DT_S
    return np.array(times)


def main() -> dict[str, object]:
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    print(f"{'predictive step':<28}{'p50 ms':>8}{'p99 ms':>8}{'max ms':>8}{'goal p99':>9}")
    for autopilot in ("px4", "ardupilot"):
        t = fly(autopilot)
        p50, p99, worst = (float(np.percentile(t, q)) for q in (50, 99, 100))
        results[f"predictive_step_ms_{autopilot}"] = {"p50": round(p50, 3), "p99": round(p99, 3),
                                                      "max": round(worst, 3), "steps": len(t)}  # fmt: skip
        print(f"{autopilot:<28}{p50:>8.2f}{p99:>8.2f}{worst:>8.2f}{2:>9}")
    results.setdefault("machine", f"{platform.machine()} {platform.python_implementation()} "
                       f"{platform.python_version()}")  # fmt: skip
    RESULTS.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    return results


if __name__ == "__main__":
    main()
