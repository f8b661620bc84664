"""configs/default.toml and docs/configuration.md's key tables are written from the keys'
declarations; a stale file fails here with the command that rewrites it."""

from __future__ import annotations

from dataclasses import fields

from companion import config_reference
from companion.config import ENTRIES, Config, parse_config


def test_generated_files_are_fresh() -> None:
    stale = [str(p.relative_to(config_reference.ROOT)) for p in config_reference.stale_files()]
    assert not stale, f"{', '.join(stale)} stale: run `{config_reference.COMMAND}`"


def test_every_docs_section_has_its_generated_table() -> None:
    docs = config_reference.DOCS.read_text(encoding="utf-8")
    for section in {e.section for e in ENTRIES}:
        assert f"<!-- keys [{section}]" in docs, section


def test_every_field_of_the_config_is_a_key() -> None:
    """No field without a declaration, so none that a file cannot set."""
    attrs = {(e.owner, e.attr) for e in ENTRIES}
    for f in fields(Config):
        section = f.default_factory
        names = [g.name for g in fields(section)] if callable(section) else [""]
        assert all((f.name, n) in attrs for n in names), f.name


def test_every_declared_default_is_within_its_range_and_parses_to_itself() -> None:
    for e in ENTRIES:
        if e.key.kind in ("number", "angle", "integer"):
            assert e.key.lo <= e.default <= e.key.hi, (e.section, e.name)
    assert parse_config({}) == Config()
