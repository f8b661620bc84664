"""configs/default.toml and the key tables of docs/configuration.md, written from the keys'
declarations (companion.config.ENTRIES), so that neither can drift from the parser.

    python -m companion.config_reference --write     # rewrite both files in the source tree
    python -m companion.config_reference             # exit 1, naming them, if either is stale

In docs/configuration.md only the regions between ``<!-- keys [section] ... -->`` and
``<!-- end keys -->`` are generated; the prose around them is the docs' own.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import textwrap
from pathlib import Path

from companion.config import ENTRIES, SECTIONS, Entry

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TOML = ROOT / "configs" / "default.toml"
DOCS = ROOT / "docs" / "configuration.md"
COMMAND = "python -m companion.config_reference --write"
TOML_HEADER = f"""\
# companion: every configuration key, its meaning, unit, range and default.
# All keys are optional; this file sets each to its default. Unknown keys are errors.
# The angles shown as name_deg (or name_rad) may be given in either unit, not both;
# the camera's angles (hfov_deg, tilt_deg, ...) in degrees only.
# Written from the declarations in companion/ by `{COMMAND}`:
# do not edit by hand.
"""
_REGION = re.compile(r"(<!-- keys \[(\w+)\][^>]*-->\n)(.*?)(<!-- end keys -->)", re.DOTALL)


def _num(x: float) -> str:
    """A number as the reference shows it: 0.5, 1000, 1e-6."""
    return re.sub(r"e([+-])0*(\d)", lambda m: f"e{'-' if m[1] == '-' else ''}{m[2]}", f"{x:g}")


def _degrees(e: Entry) -> bool:
    return e.key.kind == "angle"


def shown_name(e: Entry) -> str:
    """The key as the reference writes it: an angle in its degree spelling."""
    return e.name.replace("_rad", "_deg", 1) if _degrees(e) else e.name


def _range(e: Entry, quote: str) -> str:
    k = e.key
    if k.choices:
        return ", ".join(f"{quote}{c}{quote}" for c in k.choices)
    lo, hi = (round(math.degrees(k.lo), 4), round(math.degrees(k.hi), 4)) if _degrees(e) else (k.lo, k.hi)
    if k.kind in ("number", "angle", "integer"):
        return f"{_num(lo)}..{_num(hi)}"
    if k.kind == "integers":
        return f"list of {_num(lo)}..{_num(hi)}, not empty"
    if k.kind == "peer":
        return f'{quote}""{quote} or {quote}host:port{quote}, port 1..65535'
    return "bool" if k.kind == "boolean" else ""


def toml_value(e: Entry) -> str:
    """The default as TOML (an angle in degrees; a missing signing key as "")."""
    d = e.default
    if d is None:
        return '""'
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, tuple):
        return "[" + ", ".join(str(i) for i in d) + "]"
    if isinstance(d, str):
        return json.dumps(d)
    if isinstance(d, int):
        return str(d)
    text = f"{(math.degrees(d) if _degrees(e) else d):.12g}"
    return text if any(c in text for c in ".e") else text + ".0"


def default_toml() -> str:
    """configs/default.toml: each key at its default, after a comment of meaning, unit, range."""
    lines = [TOML_HEADER.rstrip("\n")]
    for section in SECTIONS:
        lines += ["", f"[{section}]"]
        for e in (e for e in ENTRIES if e.section == section):
            facts = ", ".join(part for part in (e.key.unit, _range(e, '"')) if part)
            comment = f"{e.key.meaning[0].upper()}{e.key.meaning[1:]}." + (f" {facts}." if facts else "")
            lines += textwrap.wrap(
                comment, 96, initial_indent="# ", subsequent_indent="# ", break_on_hyphens=False
            )
            lines.append(f"{shown_name(e)} = {toml_value(e)}")
    return "\n".join(lines) + "\n"


def key_table(section: str) -> str:
    """The markdown table of one section's keys."""
    rows = ["| key | meaning | unit | range | default |", "|---|---|---|---|---|"]
    for e in (e for e in ENTRIES if e.section == section):
        name = f"`{shown_name(e)}`" + (f" (or `{e.name}`)" if _degrees(e) else "")
        meaning = e.key.meaning.replace("|", "\\|")
        rows.append(f"| {name} | {meaning} | {e.key.unit} | {_range(e, '`')} | `{toml_value(e)}` |")
    return "\n".join(rows) + "\n"


def docs_with_tables(docs: str) -> str:
    """docs/configuration.md with every generated region rewritten."""
    return _REGION.sub(lambda m: m[1] + key_table(m[2]) + m[4], docs)


def stale_files() -> list[Path]:
    """The generated files whose text differs from what the declarations give."""
    stale = []
    if DEFAULT_TOML.read_text(encoding="utf-8") != default_toml():
        stale.append(DEFAULT_TOML)
    docs = DOCS.read_text(encoding="utf-8")
    if docs != docs_with_tables(docs):
        stale.append(DOCS)
    return stale


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m companion.config_reference", description=__doc__)
    parser.add_argument("--write", action="store_true", help="rewrite the stale files")
    args = parser.parse_args(argv)
    stale = stale_files()
    if args.write:
        DEFAULT_TOML.write_text(default_toml(), encoding="utf-8")
        DOCS.write_text(docs_with_tables(DOCS.read_text(encoding="utf-8")), encoding="utf-8")
    for path in stale:
        print(f"{path.relative_to(ROOT)}: {'rewritten' if args.write else f'stale; run {COMMAND}'}")
    return 0 if args.write or not stale else 1


if __name__ == "__main__":
    sys.exit(main())
