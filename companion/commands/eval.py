"""`companion eval`: every (law, scenario, airframe, seed) of a suite, flown and tabulated."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from companion import control
from companion.config import load_config
from companion.errors import RuntimeFailure, UsageError
from companion.evaluation import harness as evaluation
from sim_bridge.scenario import ScenarioError, find_scenario, load_scenario, scenario_dirs

# The source tree's suite, else the installed copy (the Docker image puts it under /etc).
DEFAULT_SUITE = next(
    (d / "suite" for d in scenario_dirs() if (d / "suite").is_dir()),
    Path(__file__).resolve().parents[2] / "scenarios" / "suite",
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="compare the laws on the manoeuvre suite (the app's tracker on the plant, deterministic)",
        description="Fly every (law, scenario, airframe, seed) of a suite with the app's own tracker "
        "(its configuration, estimator, limits layer and mode rule) on sim_bridge's plant models, or "
        "the app itself over MAVLink, and write results.md, results.csv, results.json and figures "
        "(and agreement.md with --plant both). The same seeds give the same table, whatever --jobs "
        "or --cluster.",
    )
    p.add_argument("--suite", type=Path, default=DEFAULT_SUITE, help="folder of scenario .toml files")
    p.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help="fly only this scenario instead of the whole suite: a file, a name in --suite "
        "(tunnel-at-speed) or in the scenario folders (suite/tunnel-at-speed); repeatable",
    )
    p.add_argument(
        "--laws",
        default=",".join(evaluation.DEFAULT_LAWS),
        help=f"comma-separated laws among {', '.join(control.NAMES)} (default: all)",
    )
    p.add_argument(
        "--airframes",
        default=",".join(f"{a:g}" for a in evaluation.AIRFRAMES_M_S2),
        help="comma-separated maximum horizontal accelerations, m/s^2 (default: 2,3,5)",
    )
    p.add_argument("--seeds", type=int, default=3, help="seeds per (law, scenario, airframe) (default: 3)")
    p.add_argument("--source", choices=evaluation.SOURCES, default="estimator", help="target source")
    p.add_argument(
        "--plant",
        choices=(*evaluation.PLANTS, "both"),
        default="models",
        help="models: the app's tracker on sim_bridge's models, the MAVLink wire left out (fast); "
        "mavlink: the app over MAVLink against sim_bridge's plant in lockstep (slow; estimator only); "
        "both: each run on both, and agreement.md comparing them",
    )
    p.add_argument(
        "--autopilots",
        default="px4",
        help=f"comma-separated plant flavours among {', '.join(evaluation.AUTOPILOTS)} (default: px4)",
    )
    p.add_argument(
        "--search",
        choices=tuple(evaluation.SEARCHES),
        help="on: the tracker's SEARCH ([tracker] search_s, or 20 s where the configuration has it "
        "off; a fixed camera only with search_fixed_camera, as in the app); off: search_s = 0, COAST "
        "straight to HOLD; both: every run with and without it, side by side (default: as the "
        "configuration has it, on in configs/default.toml)",
    )
    p.add_argument(
        "--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: all cores)"
    )
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="the app's configuration (default: configs/default.toml's defaults); the law, "
                        "R and the airframe's limits are set per run")  # fmt: skip
    p.add_argument("--cluster", metavar="ADDRESS", help="run on this Dask scheduler (pip install .[cluster])")
    p.add_argument(
        "--limit",
        action="store_true",
        help="add a row `limit` per (scenario, airframe, autopilot): the best any tracker could do, "
        "one trajectory optimisation over the flight with the car's path known (OSQP, offline: "
        "seconds to a minute per scenario), each law's ratio to it, and the scenarios beyond the airframe",
    )
    p.add_argument("--out", type=Path, default=Path("out/eval"), help="output folder (default: out/eval)")
    p.add_argument("--no-figures", action="store_true", help="tables only")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _laws(text: str) -> list[str]:
    laws = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in laws if name not in control.NAMES]
    if not laws or unknown:
        raise UsageError(f"--laws {text!r}: expected names among {', '.join(control.NAMES)}")
    return laws


def _airframes(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or not all(0.1 <= v <= 50.0 for v in values):
        raise UsageError(f"--airframes {text!r}: expected accelerations in [0.1, 50] m/s^2, comma-separated")
    return values


def _autopilots(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names or any(name not in evaluation.AUTOPILOTS for name in names):
        raise UsageError(f"--autopilots {text!r}: expected names among {', '.join(evaluation.AUTOPILOTS)}")
    return names


def _scenario_files(names: list[str], suite: Path) -> list[Path]:
    """--scenario's files: a path, a name in the suite folder, or a name find_scenario knows."""
    files = []
    for name in names:
        in_suite = suite / f"{name.removesuffix('.toml')}.toml"
        if not Path(name).is_file() and in_suite.is_file():
            files.append(in_suite)
            continue
        try:
            files.append(find_scenario(name))
        except ScenarioError:
            raise UsageError(
                f"--scenario {name!r}: no such file, nor in {suite} or the scenario folders"
            ) from None
    return sorted(set(files))


def _flown_files(args: argparse.Namespace, plants: list[str]) -> list[Path]:
    """The scenario files to fly (--scenario's, else the suite's), each loaded to check it: a bad file
    fails here, in one line, before any run starts."""
    if args.scenario:
        files = _scenario_files(args.scenario, args.suite)
    elif not args.suite.is_dir():
        raise UsageError(f"--suite {args.suite}: no such folder")
    else:
        files = evaluation.suite_files(args.suite)
    if not files:
        raise UsageError(f"--suite {args.suite}: no .toml scenario files in it")
    for path in files:
        if load_scenario(path).events and "models" in plants:
            raise UsageError(f"{path}: scenario events are flown by --plant mavlink only")
    return files


def run(args: argparse.Namespace) -> int:
    laws = _laws(args.laws)
    autopilots = _autopilots(args.autopilots)
    plants = list(evaluation.PLANTS) if args.plant == "both" else [args.plant]
    airframes = _airframes(args.airframes)
    if args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}: expected at least 1")
    if args.jobs < 1:
        raise UsageError(f"--jobs {args.jobs}: expected at least 1")
    files = _flown_files(args, plants)
    if args.cluster is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise UsageError("--cluster needs Dask: pip install '.[cluster]'") from None
    if "mavlink" in plants and args.source != "estimator":
        raise UsageError("--plant mavlink flies the app, whose target source is its estimator: drop --source")
    config = ""
    cfg = load_config(args.config)  # a bad file fails here, in one line, before any run starts
    if args.config is not None:
        config = str(args.config.resolve())
    for path in files:
        max_speed, source = evaluation.airframe_speed_m_s(load_scenario(path), config)
        if source != "the scenario's [vehicle] max_speed":
            print(f"eval: {path.name}: airframe top speed {max_speed:g} m/s from {source} (the scenario "
                  "has no [vehicle] max_speed); max_accel from --airframes", file=sys.stderr)  # fmt: skip
    searches = evaluation.SEARCHES[args.search or ("on" if cfg.tracker.search_s > 0.0 else "off")]
    specs = evaluation.make_specs(
        files, laws, args.seeds, airframes, args.source, plants, autopilots, config, searches, args.limit
    )
    progress = None if args.quiet else evaluation.text_progress()
    try:
        results = evaluation.run_all(specs, jobs=args.jobs, cluster=args.cluster, progress=progress)
    except OSError as exc:  # a scheduler that cannot be reached
        raise RuntimeFailure(f"--cluster {args.cluster}: {exc}") from None
    paths = evaluation.write_outputs(results, args.out, figures=not args.no_figures)
    rows = evaluation.summarize(results)
    totals = evaluation.overall(rows)
    print(evaluation.to_markdown(totals), end="")
    if args.limit:
        print("\nagainst the limit (law / limit, mean over the feasible scenarios):")
        print(evaluation.against_limit_markdown(totals), end="")
        print(evaluation.beyond_airframe_markdown(rows), end="")
    print("\nfeasibility (the means above leave out where the car is faster than the airframe):")
    print(evaluation.feasibility_markdown(results), end="")
    paired = evaluation.agreement(results)
    if paired:
        print("\nmodels against the app (mavlink):\n" + evaluation.agreement_markdown(paired), end="")
    for path in paths:
        print(f"wrote {path}")
    return 0
