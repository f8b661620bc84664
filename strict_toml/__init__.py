"""Strict reads of a parsed TOML document: typed, range-checked, and no key left unread. Pure.

A ``Table`` wraps one TOML table. Each read names a key, its kind and what it allows, and
remembers the key, so that ``done()`` can refuse every key nobody asked for: a typo must not
quietly mean the default. Any refusal is a ``TomlError`` that carries the key's dotted path, the
value and what was allowed; each caller words it as its own one-line error (the app's config
and sim_bridge's scenarios word it differently). Standard library only: both packages use it.
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

__all__ = ["MISSING", "Allowed", "Table", "TomlError", "did_you_mean", "toml_text"]


def toml_text(value: Any) -> str:
    """A value as TOML writes it, for messages: true / false, "text", [1, 2], 1.5, nan."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_text(v)}" for k, v in value.items()) + "}"
    return repr(value)


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """'; did you mean `x`?' for the closest known name, or "" when none is close."""
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f"; did you mean `{close[0]}`?" if close else ""


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


MISSING: Any = _Missing()  # "no default: the key is required", and "no value" in a TomlError


@dataclass(frozen=True, slots=True)
class Allowed:
    """What a key accepts. kind: "number", "integer", "string", "boolean", "integers" (a
    non-empty list of integers), "table" or "tables" (an array of tables); numbers, integers and
    the items of integers lie in [lo, hi]; a string, if choices are given, is one of them."""

    kind: str
    lo: float = -math.inf
    hi: float = math.inf
    choices: tuple[str, ...] = ()


class TomlError(ValueError):
    """A refused key. problem: "type" (wrong type), "range" (out of range, not finite, not one of
    the choices, an empty list), "missing" (required and absent) or "unknown" (nobody reads it);
    known: for "unknown", the keys the table does read."""

    def __init__(
        self, path: str, problem: str, allowed: Allowed, value: Any = MISSING, known: tuple[str, ...] = ()
    ) -> None:
        super().__init__(f"{path}: {problem} ({allowed.kind}): {value!r}")
        self.path = path
        self.problem = problem
        self.allowed = allowed
        self.value = value
        self.known = known


class Table:
    """One TOML table at a dotted path ("" for the document itself)."""

    def __init__(self, data: Any, path: str = "") -> None:
        if not isinstance(data, dict):
            raise TomlError(path, "type", Allowed("table"), data)
        self.data: dict[str, Any] = data
        self.path = path
        self.used: set[str] = set()

    def key_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.data

    def allow(self, key: str) -> None:
        """Count key as known without reading it (the other spelling of a key read once)."""
        self.used.add(key)

    def _get(self, key: str, default: Any, allowed: Allowed) -> Any:
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is MISSING:
            raise TomlError(self.key_path(key), "missing", allowed)
        return default

    def _refuse(self, key: str, problem: str, allowed: Allowed, value: Any) -> TomlError:
        return TomlError(self.key_path(key), problem, allowed, value)

    def number(
        self, key: str, default: float = MISSING, lo: float = -math.inf, hi: float = math.inf
    ) -> float:
        """A finite number in [lo, hi] (an integer is taken as one); never a boolean."""
        allowed = Allowed("number", lo, hi)
        v = self._get(key, default, allowed)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self._refuse(key, "type", allowed, v)
        v = float(v)
        if not math.isfinite(v) or not lo <= v <= hi:
            raise self._refuse(key, "range", allowed, v)
        return v

    def optional_number(self, key: str, lo: float = -math.inf, hi: float = math.inf) -> float | None:
        """A number if the key is there, else None."""
        if key not in self.data:
            self.used.add(key)
            return None
        return self.number(key, lo=lo, hi=hi)

    def integer(self, key: str, default: int = MISSING, lo: float = -math.inf, hi: float = math.inf) -> int:
        allowed = Allowed("integer", lo, hi)
        v = self._get(key, default, allowed)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self._refuse(key, "type", allowed, v)
        if not lo <= v <= hi:
            raise self._refuse(key, "range", allowed, v)
        return v

    def string(self, key: str, default: str = MISSING, choices: tuple[str, ...] = ()) -> str:
        allowed = Allowed("string", choices=choices)
        v = self._get(key, default, allowed)
        if not isinstance(v, str):
            raise self._refuse(key, "type", allowed, v)
        if choices and v not in choices:
            raise self._refuse(key, "range", allowed, v)
        return v

    def boolean(self, key: str, default: bool = MISSING) -> bool:
        allowed = Allowed("boolean")
        v = self._get(key, default, allowed)
        if not isinstance(v, bool):
            raise self._refuse(key, "type", allowed, v)
        return v

    def integers(self, key: str, default: tuple[int, ...], lo: float, hi: float) -> tuple[int, ...]:
        """A non-empty list of integers, each in [lo, hi]."""
        allowed = Allowed("integers", lo, hi)
        v = self._get(key, list(default), allowed)
        if not isinstance(v, list) or any(isinstance(i, bool) or not isinstance(i, int) for i in v):
            raise self._refuse(key, "type", allowed, v)
        if not v or not all(lo <= i <= hi for i in v):
            raise self._refuse(key, "range", allowed, v)
        return tuple(v)

    def table(self, key: str, required: bool = False) -> Table:
        """The sub-table at key; an empty one if it is absent and not required."""
        value = self._get(key, MISSING if required else {}, Allowed("table"))
        return Table(value, self.key_path(key))

    def tables(self, key: str) -> list[Table]:
        """The array of tables at key (``[[key]]``); none if absent."""
        items = self._get(key, [], Allowed("tables"))
        if not isinstance(items, list):
            raise self._refuse(key, "type", Allowed("tables"), items)
        return [Table(item, f"{self.key_path(key)}[{i}]") for i, item in enumerate(items)]

    def done(self) -> None:
        """Refuse the first (alphabetically) key that no read asked for."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            key = unknown[0]
            raise TomlError(
                self.key_path(key), "unknown", Allowed("key"), self.data[key], tuple(sorted(self.used))
            )
