"""Far starts on the models (issue 18 item 1): every law, both flavours, many seeded random starts.

tests/test_far_starts.py checks issue 18's rule on a few drawn starts per law; this flies many
more (the same draws for every law, `--starts` per flavour, seed `--seed`) and tabulates what the
test does not hold a law to: how deep it dips under the band on arrival (ArduCopter's GUIDED
loop lags the approach envelope's braking), and how often the stricter reading of the rule
(within 1 m of the band from the first entry on: far_starts.BAND_TOL_M) is broken.

Columns per (law, autopilot): starts; broke the issue's rule (moved away from the band for more
than 1 s after the grace time, not in the band by the bound, not settled); left the band after
arriving (more than 1 m outside it); the least d after arrival (m); median time to the band
over its bound (far_starts.Rule).

Run: `.venv/bin/python bench/bench_far_starts.py [--starts 40] [--seed 0]`; writes
bench/far_starts_results.json and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

# the far-start flights live with the tests that check them
from far_starts import AUTOPILOTS, CAR_SPEED_SHARE, D0_MAX_M, LAWS, Start, fly, top_speed

OUT = Path(__file__).with_name("far_starts_results.json")


def draw_starts(autopilot: str, n: int, rng: random.Random) -> list[Start]:
    """test_far_starts.far_starts's space: d0 0.5-300 m, any bearing, heading and courses; the car
    still (a quarter) or up to 0.8 of the top speed, the vehicle hovering (a quarter) or moving."""
    v_top = top_speed(autopilot)

    def angle() -> float:
        return rng.uniform(-math.pi, math.pi)

    def speed(top: float) -> float:
        return 0.0 if rng.random() < 0.25 else rng.uniform(0.0, top)

    def start() -> Start:
        d0, bearing, yaw = rng.uniform(0.5, D0_MAX_M), angle(), angle()
        car, car_course = speed(CAR_SPEED_SHARE * v_top), angle()
        return Start(autopilot, d0, bearing, yaw, car, car_course, speed(v_top), angle())

    return [start() for _ in range(n)]


def row(law_name: str, starts: list[Start]) -> dict[str, object]:
    flights = [fly(s, law_name) for s in starts]
    broke = [f for f in flights if f.judge.broken() - {"left"}]
    arrived = [f for f in flights if f.judge.entered_s is not None]
    reach = [f.judge.entered_s / f.judge.rule.reach_s for f in arrived]
    return {
        "starts": len(flights),
        "broke_rule": len(broke),
        "left_after_arrival": sum("left" in f.judge.broken() for f in flights),
        "d_min_after_arrival_m": min((f.judge.d_after_m[0] for f in arrived), default=None),
        "reach_share_median": statistics.median(reach) if reach else None,
        "first_broken": str(broke[0]) if broke else "",
    }


def fmt(x: object, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=40, help="random starts per flavour")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    results: dict[str, dict[str, object]] = {}
    print("| law | autopilot | starts | broke the rule | left after arrival | d min after arrival (m) "
          "| time to band / bound (median) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for autopilot in AUTOPILOTS:
        starts = draw_starts(autopilot, args.starts, random.Random(f"{args.seed}-{autopilot}"))
        for name in LAWS:
            r = row(name, starts)
            results[f"{name}/{autopilot}"] = r
            cells = (name, autopilot, r["starts"], r["broke_rule"], r["left_after_arrival"],
                     fmt(r["d_min_after_arrival_m"], ".1f"), fmt(r["reach_share_median"], ".2f"))  # fmt: skip
            print("| " + " | ".join(str(c) for c in cells) + " |")
            if r["first_broken"]:
                print(f"  first broken: {r['first_broken']}", file=sys.stderr)
    OUT.write_text(json.dumps({"seed": args.seed, "results": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
