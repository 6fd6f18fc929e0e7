"""Counts in CLI messages read as English: 1 path, 2 paths, 1 entity."""

from __future__ import annotations

from pathlib import Path

from raytrack.cli.plural import plural
from raytrack.cli.view import format_summary


def test_plural():
    assert [plural(n, "path") for n in (0, 1, 2)] == ["0 paths", "1 path", "2 paths"]
    assert plural(1, "entity", "entities") == "1 entity"
    assert plural(3, "recovery", "recoveries") == "3 recoveries"


def test_view_summary_of_one_entity():
    summary = {"world/truth": {"rows": 1, "instances": 1, "static": True, "ranges": {}}}
    head = format_summary(Path("a.rrd"), summary).splitlines()[0]
    assert head == "a.rrd: 1 entity, 1 row", head
