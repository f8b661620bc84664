"""`companion` command line: one subcommand per module, errors as one line and an exit code."""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import sys
from collections.abc import Sequence

from companion.errors import EXIT_INTERRUPTED, EXIT_USAGE, RuntimeFailure, UsageError

# Each entry: a module with `add_parser(subparsers)` that sets `func(args) -> int` as default.
SUBCOMMANDS = {
    "paper": "companion.commands.paper",
    "run": "companion.commands.run",
    "demo": "companion.commands.demo",
    "plot": "companion.commands.plot",
    "eval": "companion.commands.eval",
}


def version() -> str:
    """The installed distribution's version (pyproject.toml's), or "unknown" from a bare tree."""
    try:
        return importlib.metadata.version("companion-tracker")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of ``only`` one: importing them all pulls in the
    plant, matplotlib and the solver, seconds on a Raspberry Pi before `companion run` starts."""
    parser = argparse.ArgumentParser(
        prog="companion",
        description="Track a moving ground target through MAVLink offboard control (Xin & Fang 2011).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in SUBCOMMANDS.items():
        if only is None or name == only:
            importlib.import_module(module).add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    parser = build_parser(only=command)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (UsageError, RuntimeFailure) as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:
        # a bad scenario file; sim_bridge is imported only by the commands that fly the plant,
        # so a command that did not import it cannot raise this
        scenario = sys.modules.get("sim_bridge.scenario")
        if scenario is None or not isinstance(exc, scenario.ScenarioError):
            raise
        print(f"companion: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
