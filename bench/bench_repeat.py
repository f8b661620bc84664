"""The same flight, the same result, on a loaded machine (issue 22 item 5).

Each case is flown twice, in a child process as a user would run it: once as the machine is,
once with HOGS busy-loop processes beside it (each takes a core for as long as the flight
lasts). In lockstep the app runs on the vehicle's clock, so the load may slow a flight but not
change it. Compared, per case, everything it writes but the host's speed:

- `companion demo` (lockstep): the demo's scenario with the paper's config (the demo's
  default) and with configs/default.toml (the predictive law), and scenarios/occlusion.toml
  with configs/default.toml (a demo of it once never engaged under load): report.json without
  `wall` (the wall time) and `link` (which counts the app's HEARTBEATs, 1 Hz of wall time);
  trace.csv and controller.csv byte for byte. A step that went on without the app's answer (wall.
  lockstep_timeouts, after the 2 s guard) is reported: such a flight is not the same flight.
- `companion eval --plant mavlink --jobs 1` on the held-out suite, laws paper and predictive,
  both flavours: results.json byte for byte (and the runs it says stepped without an answer).

Run: `.venv/bin/python bench/bench_repeat.py [--hogs 2] [--only demo|eval]`. Writes
bench/repeat_results.json; exits 1 if a case differs.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).with_name("repeat_results.json")
HOST_ONLY = ("wall", "link")  # the report's parts that measure the host, not the flight
PREDICTIVE = ["--config", str(ROOT / "configs" / "default.toml")]
DEMOS = {
    "demo-paper": [],
    "demo-predictive": PREDICTIVE,
    "demo-occlusion": ["--scenario", str(ROOT / "scenarios" / "occlusion.toml"), *PREDICTIVE],
}
EVAL_ARGS = [
    "--plant", "mavlink", "--suite", str(ROOT / "scenarios" / "evasive"), "--laws", "paper,predictive",
    "--autopilots", "px4,ardupilot", "--airframes", "5", "--seeds", "1", "--jobs", "1",
    "--no-figures", "--quiet",
]  # fmt: skip


@contextlib.contextmanager
def hogs(n: int) -> Iterator[None]:
    """n processes that spin until the block ends (stopped by their own ids)."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def companion(args: list[str]) -> tuple[float, str]:
    """Run `companion ARGS` to its end; its wall time (s) and what it said on stderr. Exit 1
    is a flight that lost the car (the demo's verdict), still a flight to compare."""
    start = time.monotonic()
    cmd = [sys.executable, "-m", "companion", *args]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    if done.returncode not in (0, 1):
        raise RuntimeError(f"companion {' '.join(args)}: exit {done.returncode}\n{done.stderr}")
    return time.monotonic() - start, done.stderr


def demo_outputs(out: Path) -> dict[str, Any]:
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    return {
        "report": {k: v for k, v in report.items() if k not in HOST_ONLY},
        "trace.csv": (out / "trace.csv").read_bytes(),
        "controller.csv": (out / "controller.csv").read_bytes(),
        "lockstep_timeouts": report["wall"]["lockstep_timeouts"],
    }


def fly_case(case: str, out: Path) -> tuple[dict[str, Any], float]:
    """One flight of case (a DEMOS key or "eval"): what it wrote, its wall time."""
    if case == "eval":
        wall_s, said = companion(["eval", *EVAL_ARGS, "--out", str(out)])
        # runs.fly_mavlink says each run whose plant stepped without an answer
        timeouts = said.count("lockstep timeouts")
        return {"results.json": (out / "results.json").read_bytes(), "lockstep_timeouts": timeouts}, wall_s
    wall_s, _ = companion(["demo", "--out", str(out), *DEMOS[case]])
    return demo_outputs(out), wall_s


def differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """What differs between two flights' outputs (their timeouts aside)."""
    return [k for k in a if k != "lockstep_timeouts" and a[k] != b[k]]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hogs", type=int, default=2, help="busy-loop processes in the loaded run (default 2)")
    p.add_argument("--only", choices=("demo", "eval"), help="only the demos, or only the eval")
    args = p.parse_args(argv)
    cases = [c for c in (*DEMOS, "eval") if args.only is None or c.startswith(args.only)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            load_before = os.getloadavg()[0]
            quiet, quiet_s = fly_case(case, Path(tmp) / case / "quiet")
            with hogs(args.hogs):
                loaded, loaded_s = fly_case(case, Path(tmp) / case / "loaded")
                load_during = os.getloadavg()[0]
            diff = differences(quiet, loaded)
            timeouts = (quiet["lockstep_timeouts"], loaded["lockstep_timeouts"])
            rows.append(
                {
                    "case": case,
                    "same": not diff and timeouts == (0, 0),
                    "differs": diff,
                    "lockstep_timeouts": list(timeouts),
                    "wall_s": [round(quiet_s, 1), round(loaded_s, 1)],
                    "load_average": [round(load_before, 2), round(load_during, 2)],
                }
            )
            r = rows[-1]
            print(
                f"{case:16s} {'same' if r['same'] else 'DIFFERS ' + ','.join(diff)}"
                f"  wall {quiet_s:.1f} s quiet, {loaded_s:.1f} s with {args.hogs} hogs"
                f"  (load {load_before:.1f} -> {load_during:.1f}; lockstep timeouts {timeouts})"
            )
    RESULTS.write_text(
        json.dumps(
            {"utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "hogs": args.hogs, "cases": rows},
            indent=2,
        )
        + "\n",
        encoding="utf-8",
    )
    return 0 if all(r["same"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
