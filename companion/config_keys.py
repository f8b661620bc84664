"""One configuration key, declared once on the dataclass field it sets. Pure, stdlib only.

A field declared with one of the helpers below (``R: float = number(10.0, "m", 0.5, 1000.0,
"desired distance")``) carries its default as a dataclass default and the rest of its
declaration (how the TOML value is read, unit, range, one line of meaning) in its metadata.
companion.config reads the file from these declarations, and companion.config_reference writes
configs/default.toml and the key tables of docs/configuration.md from them; the core's params
(LawParams, LimitParams) declare their keys here, below the config, so the law knows no TOML.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

KEY = "config_key"  # the metadata entry of a declared field


@dataclass(frozen=True, slots=True)
class Key:
    """How one key is read and documented; its default is the field's.

    kind: "number", "angle" (radians in the field; in the file name_rad or name_deg; unit and
    range shown in degrees in the reference), "integer", "string" (one of choices, if given),
    "boolean", "integers" (a non-empty list), "peer" ("" or "host:port"), "signing_key".
    name: the key in the file when it is not the field's name; section: the file's section of a
    key that sits on Config itself (the law's name, in [law])."""

    kind: str
    meaning: str
    unit: str = ""
    lo: float = -math.inf
    hi: float = math.inf
    choices: tuple[str, ...] = ()
    name: str = ""
    section: str = ""


def declared(default: Any, key: Key) -> Any:
    """A dataclass field with this default and this declaration."""
    return field(default=default, metadata={KEY: key})


def number(default: float, unit: str, lo: float, hi: float, meaning: str) -> Any:
    return declared(default, Key("number", meaning, unit, lo, hi))


def angle(
    default_rad: float, unit_deg: str, lo_rad: float, hi_rad: float, meaning: str, name: str = ""
) -> Any:
    """An angle in radians; unit_deg names the degree unit the reference shows it in."""
    return declared(default_rad, Key("angle", meaning, unit_deg, lo_rad, hi_rad, name=name))


def integer(default: int, lo: int, hi: int, meaning: str, unit: str = "") -> Any:
    return declared(default, Key("integer", meaning, unit, lo, hi))


def choice(default: str, choices: tuple[str, ...], meaning: str, name: str = "", section: str = "") -> Any:
    return declared(default, Key("string", meaning, choices=choices, name=name, section=section))


def text(default: str, meaning: str, unit: str = "") -> Any:
    return declared(default, Key("string", meaning, unit))


def flag(default: bool, meaning: str) -> Any:
    return declared(default, Key("boolean", meaning))


def integers(default: tuple[int, ...], lo: int, hi: int, meaning: str) -> Any:
    return declared(default, Key("integers", meaning, "", lo, hi))
