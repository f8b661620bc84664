"""Flight folders: each `companion run` records into its own dated folder under a root, and the
oldest are deleted at start to keep the root under a size cap.

A flight folder is named by its start, UTC, sortable (`2026-12-21T17-47-49Z`, then `-1`, `-2`
if that name is taken) and holds a marker file. Only a folder with both is the app's: the cap
deletes nothing else under the root (a user's own folder, a `--log-dir` put there), and never
the folder of the run that is starting, which is made after the pruning.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

MARKER_NAME = ".companion-flight"  # in every folder this module made, and only those
MB = 1_000_000  # keep_mb counts decimal megabytes, as disk sizes are sold
_NAME = re.compile(r"(\d{4}-\d\d-\d\dT\d\d-\d\d-\d\dZ)(?:-(\d+))?")


@dataclass(frozen=True, slots=True)
class Flight:
    path: Path
    size_bytes: int


def folder_name(start_utc: datetime) -> str:
    return start_utc.strftime("%Y-%m-%dT%H-%M-%SZ")


def _order(path: Path) -> tuple[str, int]:
    """Oldest first: by the start in the name, then by the suffix (`-10` after `-9`)."""
    m = _NAME.fullmatch(path.name)
    assert m is not None
    return m[1], int(m[2] or 0)


def _size_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def flights(root: Path) -> list[Flight]:
    """The app's flight folders under root, oldest first."""
    if not root.is_dir():
        return []
    found = [
        p for p in root.iterdir()
        if p.is_dir() and not p.is_symlink() and _NAME.fullmatch(p.name) and (p / MARKER_NAME).is_file()
    ]  # fmt: skip
    return [Flight(p, _size_bytes(p)) for p in sorted(found, key=_order)]


def newest(root: Path) -> Path | None:
    found = flights(root)
    return found[-1].path if found else None


def prune(root: Path, keep_mb: float) -> list[Flight]:
    """Delete the oldest flights until the rest total at most keep_mb (0: no cap); the deleted."""
    found = flights(root)
    total = sum(f.size_bytes for f in found)
    deleted: list[Flight] = []
    for f in found:
        if keep_mb <= 0 or total <= keep_mb * MB:
            break
        shutil.rmtree(f.path)
        total -= f.size_bytes
        deleted.append(f)
    return deleted


def discard(path: Path) -> bool:
    """Delete a flight folder of the app's (marked, dated); False for anything else."""
    if not (_NAME.fullmatch(path.name) and (path / MARKER_NAME).is_file() and not path.is_symlink()):
        return False
    shutil.rmtree(path)
    return True


def new_flight(root: Path, start_utc: datetime) -> Path:
    """A new flight folder under root, marked; a suffix if the second's name is taken (two runs
    in one second, or a clock set back). OSError if root cannot be written."""
    root.mkdir(parents=True, exist_ok=True)
    base = folder_name(start_utc)
    for n in range(10_000):
        path = root / (base if n == 0 else f"{base}-{n}")
        try:
            path.mkdir()  # not exist_ok: two apps starting together each get their own
        except FileExistsError:
            continue
        (path / MARKER_NAME).write_text(f"companion run, started {start_utc.isoformat()}\n", encoding="utf-8")
        return path
    raise FileExistsError(f"{root / base}: 10000 flights started in that second")
