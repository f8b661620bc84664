"""The packages' structure: imports point downward only, no circle, the command line imported
by nothing, the core never sees the wire, and no function too long to read whole."""

from __future__ import annotations

import ast
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("companion", "sim_bridge", "strict_toml")
CORE = ("companion.values", "companion.events", "companion.actions", "companion.tracker",
        "companion.tracking", "companion.control", "companion.estimation")  # fmt: skip
MAX_FUNCTION_LINES = 80


def modules() -> dict[str, ast.Module]:
    out = {}
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*.py"):
            name = ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            out[name] = ast.parse(p.read_text(encoding="utf-8"), str(p))
    return out


def imports(tree: ast.Module) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
    return names


def graph() -> dict[str, set[str]]:
    """Module -> the project's modules it imports (a package's __init__ importing its own
    modules is not an edge: it is the package's front)."""
    mods = modules()
    out: dict[str, set[str]] = {}
    for name, tree in mods.items():
        deps = {n for n in imports(tree) if n in mods and n != name}
        is_init = (ROOT / Path(*name.split(".")) / "__init__.py").exists()
        out[name] = {d for d in deps if not (is_init and d.startswith(name + "."))}
    return out


def test_no_import_circle() -> None:
    try:
        tuple(TopologicalSorter(graph()).static_order())
    except CycleError as exc:
        pytest.fail(f"import circle: {' -> '.join(exc.args[1])}")


def test_the_command_line_is_imported_by_nothing() -> None:
    users = {m for m, deps in graph().items() if not m.startswith("companion.commands")
             and any(d.startswith("companion.commands") for d in deps)}  # fmt: skip
    assert users <= {"companion.__main__"}


def test_sim_bridge_never_imports_the_app() -> None:
    assert not {m for m, deps in graph().items() if m.startswith("sim_bridge")
                and any(d.startswith("companion") for d in deps)}  # fmt: skip


def test_the_core_never_sees_the_wire() -> None:
    wire = ("companion.mavlink", "companion.app", "companion.commands", "pymavlink", "mavsdk")
    wire += ("asyncio", "socket", "time")  # no I/O, no clock
    seen = {m: sorted(n for n in imports(t) if n.startswith(wire)) for m, t in modules().items()}
    assert {m: n for m, n in seen.items() if n and m.startswith(CORE)} == {}


def test_no_function_is_too_long_to_read_whole() -> None:
    long = [
        f"{name}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)"
        for name, tree in modules().items()
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno is not None
        and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert long == []
