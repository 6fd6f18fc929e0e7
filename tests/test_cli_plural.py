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


def test_one_part_reads_as_one_part(tmp_path):
    """A single-part mesh: `maps check` and the OBJ export's header say '1 part'."""
    import trimesh

    from raytrack.geometry.check import CheckReport
    from raytrack.io import load_building
    from raytrack.io.export import save_obj

    mesh = trimesh.creation.box(extents=(4.0, 3.0, 2.5))
    path = tmp_path / "room.stl"
    mesh.export(path)
    (tmp_path / "room.toml").write_text('default_material = "concrete"\nwall_model = "thin"\n')
    building = load_building(path)
    assert len(building.part_names) == 1
    header = save_obj(building, tmp_path / "out.obj").read_text().splitlines()[0]
    assert header.endswith(" 1 part"), header
    line = CheckReport("room.stl", (), faces=12, vertices=8, parts=("room",)).lines()[0]
    assert line == "room.stl: 12 triangles, 1 part: OK", line
