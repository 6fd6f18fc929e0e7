"""`raytrack simulate` reads a map as `trace` does: --wall-model and --allow-outside."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from raytrack.cli import main

MAPS = Path(__file__).resolve().parent.parent / "maps"


@pytest.fixture
def open_shoebox(tmp_path):
    """The shoebox with anchor A5 0.5 m above its ceiling: outside the mesh's bounds."""
    shutil.copy(MAPS / "shoebox.xml", tmp_path / "room.xml")
    shutil.copytree(MAPS / "meshes", tmp_path / "meshes")
    text = (MAPS / "shoebox.toml").read_text().replace("[5.0, 4.0, 2.8]", "[5.0, 4.0, 3.5]")
    assert "3.5]" in text
    (tmp_path / "room.toml").write_text(text.replace('name = "shoebox"', 'name = "room"'))
    return tmp_path / "room.xml"


ARGS = ["--seconds", "1", "--rate-hz", "5", "--filters", "ekf", "--no-rrd", "--quiet"]


def test_an_anchor_outside_the_bounds_needs_allow_outside(open_shoebox, capsys):
    assert main(["simulate", str(open_shoebox), *ARGS]) != 0
    err = capsys.readouterr().err
    assert "outside the building 'room'" in err and "--allow-outside" in err, err
    assert main(["simulate", str(open_shoebox), "--allow-outside", *ARGS]) == 0
    assert "ekf" in capsys.readouterr().out


def test_wall_model_is_passed_to_the_loader(monkeypatch):
    import raytrack.io

    seen = {}
    real = raytrack.io.load_building

    def spy(path, **kwargs):
        seen.update(kwargs)
        return real(path, **kwargs)

    monkeypatch.setattr(raytrack.io, "load_building", spy)
    assert main(["simulate", "shoebox", "--wall-model", "thin", *ARGS]) == 0
    assert seen.get("wall_model") == "thin"
