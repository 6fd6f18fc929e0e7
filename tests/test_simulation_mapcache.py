"""The traced-map cache: reused when nothing changed, rebuilt when the mesh, the anchors or the radio did."""

from __future__ import annotations

import shutil
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from raytrack.catalog import resolve_map
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.mapcache import TracedMapSpec, load_or_build

SPEC = TracedMapSpec(cell_m=1.5, samples_per_cell=2)


@pytest.fixture()
def shoebox(tmp_path):
    src = resolve_map("shoebox")
    dst = tmp_path / "scene"
    shutil.copytree(src.parent, dst, ignore=shutil.ignore_patterns("*.glb", "*.obj", "*.mtl", "office*", "mall*",
                                                                   "lcorridor*", "build_maps.py"))
    return dst / src.name


def _build(mesh: Path, cache: Path, spec=SPEC, anchors=None):
    building = load_building(str(mesh))
    plan = floor_plan(building)
    a = building.anchor_positions_m() if anchors is None else anchors
    return load_or_build(building, plan, mesh, a, spec, cache_dir=cache)


def test_cache_reused_and_rebuilt_on_any_change(shoebox, tmp_path):
    cache = tmp_path / "cache"
    first, status = _build(shoebox, cache)
    assert status == "built" and len(list(cache.glob("*.npz"))) == 1
    again, status = _build(shoebox, cache)
    assert status == "cached"
    assert again.bandwidths_hz == first.bandwidths_hz and again.start == first.start and again.num_hypotheses == 2
    for band_a, band_b in zip(again.bands, first.bands):
        assert band_a.factors == band_b.factors and band_a.start == band_b.start and band_a.num_hypotheses == 3
        for a, b in zip(band_a.maps, band_b.maps):  # every hypothesis comes back as it was built
            np.testing.assert_array_equal(a.log_density, b.log_density)
            np.testing.assert_array_equal(a.attempts, b.attempts)
    # each bandwidth detects on its own: the stated receiver's map differs from its half's
    assert not np.array_equal(first.bands[0].maps[1].bias_samples_s, first.bands[1].maps[1].bias_samples_s,
                              equal_nan=True)
    # a map of other wall-delay or bandwidth hypotheses is another map
    assert _build(shoebox, cache, replace(SPEC, wall_delay_hypotheses=((1.0, 1.0),), wall_delay_start=0, wall_loss_db=None,
                                          through_wall_order=None))[1] == "built"
    assert _build(shoebox, cache, replace(SPEC, bandwidth_factors=(1.0,), bandwidth_start=0))[1] == "built"
    assert _build(shoebox, cache, replace(SPEC, through_wall_order=(0, 0, 0)))[1] == "built"
    # another receiver, other anchors, another mesh: each a map of its own
    assert _build(shoebox, cache, replace(SPEC, radio=replace(SPEC.radio, bandwidth_hz=1e9)))[1] == "built"
    moved = load_building(str(shoebox)).anchor_positions_m() + [0.1, 0.0, 0.0]
    assert _build(shoebox, cache, anchors=moved)[1] == "built"
    shoebox.write_text(shoebox.read_text() + "<!-- edited -->\n")  # same geometry, other bytes: the digest decides
    assert _build(shoebox, cache)[1] == "built"
    assert len(list(cache.glob("*.npz"))) == 7


def test_corrupt_or_foreign_cache_is_rebuilt_not_trusted(shoebox, tmp_path):
    cache = tmp_path / "cache"
    _, status = _build(shoebox, cache)
    (path,) = cache.glob("*.npz")
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])  # truncated
    with pytest.warns(RuntimeWarning, match="unusable"):
        tm, status = _build(shoebox, cache)
    assert status == "rebuilt"
    # a file that parses but was written under another key
    other = tmp_path / "other"
    _build(shoebox, other, replace(SPEC, seed=5))
    (foreign,) = other.glob("*.npz")
    shutil.copy(foreign, path)
    with pytest.warns(RuntimeWarning, match="another map"):
        assert _build(shoebox, cache)[1] == "rebuilt"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _build(shoebox, cache)[1] == "cached"  # the rebuilt file is whole again
