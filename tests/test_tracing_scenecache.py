"""The trace scene cached on disk: the same scene and paths as a fresh build, rebuilt when it cannot be trusted."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from raytrack.errors import InputError, RaytrackWarning
from raytrack.io import load_building
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracing.scene import build_trace_scene
from raytrack.tracing.scenecache import cached_trace_scene, scene_key


@pytest.fixture(scope="module")
def office():
    return load_building("office")


def _same(a, b, where=""):
    for f in fields(a):
        if f.name in ("building", "_embree", "_solid_mesh"):
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if hasattr(x, "__dataclass_fields__"):
            _same(x, y, f"{where}{f.name}.")
        else:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=f"{where}{f.name}")


def test_a_cached_scene_is_the_built_one_and_traces_the_same_paths(office, tmp_path):
    first, status = cached_trace_scene(office, tmp_path)
    assert status == "built" and len(list(tmp_path.glob("*.npz"))) == 1
    again, status = cached_trace_scene(office, tmp_path)
    assert status == "cached"
    _same(build_trace_scene(office), again)
    assert (again._solid_mesh is None) == (first._solid_mesh is None)  # the office has solid walls
    rx = np.array([[3.0, 3.0, 1.2], [12.0, 8.0, 1.2], [17.5, 2.5, 1.2], [6.0, 10.0, 1.2]])
    tx = office.anchors[0].position_m
    cfg = TraceConfig(max_order=2, transmission="all")
    built = Tracer(office, cfg).trace(tx, rx)
    cached = Tracer(office, cfg, scene=again).trace(tx, rx)
    assert len(built) == len(cached) > 0
    np.testing.assert_array_equal(built.length_m, cached.length_m)
    np.testing.assert_array_equal(built.gain, cached.gain)
    np.testing.assert_array_equal(built.surface, cached.surface)
    with pytest.raises(InputError, match="another Building"):
        Tracer(load_building("office"), cfg, scene=again)


def test_the_key_follows_the_geometry(office):
    moved = load_building("office")
    assert scene_key(moved) == scene_key(office)  # the same file, the same key
    moved.mesh.vertices[0] += 1e-6
    assert scene_key(moved) != scene_key(office)
    assert scene_key(load_building("lcorridor")) != scene_key(office)


def test_a_corrupt_or_foreign_file_is_rebuilt_not_trusted(office, tmp_path):
    _, status = cached_trace_scene(office, tmp_path)
    path = next(tmp_path.glob("*.npz"))
    path.write_bytes(path.read_bytes()[:1000])  # truncated
    with pytest.warns(RaytrackWarning, match="unusable scene cache"):
        scene, status = cached_trace_scene(office, tmp_path)
    assert status == "rebuilt"
    _same(build_trace_scene(office), scene)
    other = tmp_path / "other"
    cached_trace_scene(load_building("lcorridor"), other)
    next(other.glob("*.npz")).replace(path)  # another geometry's file under this key's name
    with pytest.warns(RaytrackWarning, match="another geometry"):
        _, status = cached_trace_scene(office, tmp_path)
    assert status == "rebuilt"
    _, status = cached_trace_scene(office, tmp_path)
    assert status == "cached"


def test_an_unwritable_cache_still_traces(office, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.warns(RaytrackWarning, match="cannot write the scene cache"):
        scene, status = cached_trace_scene(office, blocker / "scenes")
    assert status == "built" and scene.building is office
