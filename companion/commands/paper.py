"""`companion paper`: the paper's two simulation cases on the plant models, with figures."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from companion.control import law
from companion.evaluation import figures, paper
from sim_bridge.scenario import find_scenario, load_scenario

CASES = {"straight": "straight", "turn": "sudden-turn"}
ALIASES = {"sudden-turn": "turn"}  # the case by its scenario's name, as `companion demo` calls it


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paper",
        help="reproduce the paper's simulation cases (no MAVLink)",
        description="Fly the law on sim_bridge's plant models with perfect target knowledge "
        "(Xin & Fang 2011, section 4) and write figures like the paper's Figs. 5-10.",
    )
    p.add_argument("--case", choices=sorted([*CASES, *ALIASES]), default="turn",
                   help="paper case: straight, or turn (scenario sudden-turn; default: turn)")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("out/paper"), help="figure folder")
    p.set_defaults(func=run)


def claims_hold(case: str, m: paper.PaperMetrics, R_m: float, R_max_m: float) -> bool:
    """The claims: case 1 |e1| < 0.05 m, |e2| < 0.01 rad; case 2 d in [R, R + R_max], |e2| <= pi/12
    (docs/law.md)."""
    if case == "straight":
        return m.e1_max_abs_m < 0.05 and m.e2_max_abs_rad < 0.01
    return (
        m.distance_min_m >= R_m - 0.05
        and m.distance_max_m <= R_m + R_max_m
        and m.e2_max_abs_rad <= math.pi / 12
        and m.e3_max_abs_rad < math.pi / 2
    )


def run(args: argparse.Namespace) -> int:
    args.case = ALIASES.get(args.case, args.case)
    scenario = load_scenario(find_scenario(CASES[args.case]))
    params = law.LawParams(R=scenario.R)
    trace = paper.run(scenario, params)
    m = paper.metrics(trace, scenario.settle_s)
    out_dir = args.out / scenario.name
    paths = figures.write_figures(paper.asdict(trace), out_dir, scenario.name, params.R, params.R_max)
    ok = claims_hold(args.case, m, params.R, params.R_max)
    print(f"case {args.case} ({scenario.description}), metrics after t = {m.settle_s:.0f} s:")
    print(f"  distance d          [{m.distance_min_m:.3f}, {m.distance_max_m:.3f}] m (R = {params.R:g})")
    print(f"  max |e1|            {m.e1_max_abs_m:.2e} m")
    print(f"  max |e2|            {m.e2_max_abs_rad:.2e} rad (pi/12 = {math.pi / 12:.4f})")
    print(f"  max |e3| (all t)    {m.e3_max_abs_rad:.3f} rad (pi/2 = {math.pi / 2:.4f})")
    print(f"  peak command speed  {m.cmd_speed_max_m_s:.2f} m/s")
    print(f"  paper's claims      {'hold' if ok else 'DO NOT HOLD'}")
    for path in paths:
        print(f"  figure              {path}")
    return 0 if ok else 1
