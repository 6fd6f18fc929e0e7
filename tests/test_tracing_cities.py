"""Sionna RT's city scene ``etoile`` (13 k triangles, 5 k surfaces) at order 3, against Sionna's paths.

tests/data/sionna/city_etoile.npz is Sionna RT 2.2's bundled scene, stored compactly and
written back to a scene folder here (make_city_reference.py: ``pack`` / ``unpack``); the
fixture reference_etoile.json holds the specular paths Sionna finds for one TX and 12
street-level RX at ``max_depth = 3``. Orders 0–2 are enumerated and must equal Sionna's
paths; order 3 is too large to enumerate (10^9 sequences) and is proposed by rays
(tracing.proposals): Sionna's paths must all be found, the extras are listed with why,
and the completeness record must call order 3 sampled. Munich (order 2) is checked by
benchmarks/bench_cities.py: its scene build alone takes longer than a test may.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from raytrack.io import load_building
from raytrack.tracing import TraceConfig, Tracer
from raytrack.tracing.proposals import ray_sequences
from raytrack.tracing.scenecache import cached_trace_scene

DATA = Path(__file__).parent / "data" / "sionna"
sys.path.insert(0, str(DATA))
from make_city_reference import unpack  # noqa: E402  (the fixtures' own reader)

# Paths raytrack finds and Sionna RT does not, each with its reason (checked below to be exact).
EXPLAINED_EXTRAS = {
    # 566 m, order 3: a ray tube Sionna's 10^6 lattice rays fall outside of; raytrack's
    # 2^21 rays follow it (test_the_extra_path_needs_more_rays_than_sionnas).
    (4, ("element_224-itu_marble", "element_224-itu_marble", "Plane")),
}


@pytest.fixture(scope="module")
def etoile(tmp_path_factory):
    """The scene, Sionna's paths and raytrack's trace of them (one trace for the module)."""
    folder = tmp_path_factory.mktemp("etoile")
    building = load_building(unpack(DATA / "city_etoile.npz", folder / "scene"))
    scene, _ = cached_trace_scene(building, folder / "cache")
    ref = json.loads((DATA / "reference_etoile.json").read_text())
    h = ref["header"]
    tx, rx = np.array(h["tx_positions_m"][0]), np.array(h["rx_positions_m"])
    tracer = Tracer(building, TraceConfig(max_order=3, transmission="none"), scene=scene)
    with pytest.warns(UserWarning, match="proposed by .* rays"):
        paths = tracer.trace(tx, rx)
    return building, scene, ref, tracer, paths


def path_sets(building, paths, ref):
    """``(expected, got)``: lengths by (receiver, objects met) for Sionna's and raytrack's paths."""
    part = [building.part_names[int(i)] for i in building.surfaces.part_index]
    expected, got = defaultdict(list), defaultdict(list)
    for p in ref["paths"]:
        expected[(p["rx"], tuple(p["objects"]))].append(p["length_m"])
    for i in range(len(paths)):
        k = int(paths.order[i])
        got[(int(paths.rx_index[i]), tuple(part[int(s)] for s in paths.surface[i, :k]))].append(
            float(paths.length_m[i]))
    return expected, got


def test_etoile_order_3_has_every_sionna_path(etoile):
    building, scene, ref, tracer, paths = etoile
    h = ref["header"]
    expected, got = path_sets(building, paths, ref)
    missing = {k: v for k, v in expected.items() if len(got.get(k, [])) < len(v)}
    assert not missing, f"{len(missing)} Sionna path groups missing, e.g. {sorted(missing)[:3]}"
    extra = {k for k, v in got.items() if len(expected.get(k, [])) < len(v)}
    assert extra <= EXPLAINED_EXTRAS, f"unexplained extra paths {sorted(extra - EXPLAINED_EXTRAS)[:3]}"
    for key, lengths in expected.items():  # Sionna is float32: ~1e-7 of a 500 m path
        mine = np.sort(got[key])[:len(lengths)]
        np.testing.assert_allclose(mine, np.sort(lengths), rtol=1e-6, atol=1e-4, err_msg=str(key))
    # Orders 0-2 enumerated and equal to Sionna's; order 3 sampled, and said so.
    for k in range(3):
        n_ref = sum(p["order"] == k for p in ref["paths"])
        assert int((paths.order == k).sum()) == n_ref, f"order {k}: {(paths.order == k).sum()} vs Sionna's {n_ref}"
    report = tracer.completeness(np.array(h["tx_positions_m"][0]), np.array(h["rx_positions_m"]))
    assert report.incomplete_orders == (3,) and report.rays[2] > 0 and not report.rays[:2].any()
    assert "order 3 SAMPLED" in report.describe()
    # Every path is a specular path of the mesh: points on their surfaces.
    s = building.surfaces
    for k in (1, 2, 3):
        rows = np.flatnonzero(paths.order == k)
        sid, pts = paths.surface[rows, :k], paths.vertices_m[rows, :k]
        np.testing.assert_allclose(np.einsum("rkj,rkj->rk", pts, s.normal[sid]), s.offset_m[sid], atol=1e-6)
        assert scene.contains(sid.reshape(-1), pts.reshape(-1, 3)).all()


def test_the_extra_path_needs_more_rays_than_sionnas(etoile):
    """The explained extra's surface sequence is not among those Sionna's 10^6 lattice rays follow."""
    building, scene, ref, tracer, paths = etoile
    h = ref["header"]
    part = np.array([building.part_names[int(i)] for i in building.surfaces.part_index])
    rows = [i for i in np.flatnonzero(paths.order == 3)
            if (int(paths.rx_index[i]), tuple(part[paths.surface[i, :3]])) in EXPLAINED_EXTRAS]
    assert rows, "the explained extra path is no longer found"
    wanted = {tuple(paths.surface[i, :3].tolist()) for i in rows}
    few = ray_sequences(scene, np.array(h["tx_positions_m"][0]), 3, h["solver"]["samples_per_src"])[2]
    assert not wanted & {tuple(r) for r in few.tolist()}
    assert len(few) < len(tracer.image_tree(np.array(h["tx_positions_m"][0]), rx_m=np.array(h["rx_positions_m"]))
                          .sequences[2])
