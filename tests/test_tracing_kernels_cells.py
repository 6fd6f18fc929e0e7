"""Empty cells and the leg prefilter agree with the ray walk whenever they decide a leg."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.catalog import list_maps
from raytrack.io import load_building
from raytrack.tracing import Tracer
from raytrack.tracing.cells import locate_points
from raytrack.tracing.legs import BLOCKED, CLEAR, classify_legs
from raytrack.tracing.specular import backtrack
from tests.scenes import l_room, shoebox
from tests.test_tracing_kernels_paths import _receivers, _walk

BUILDINGS = sorted(list_maps())


@pytest.fixture(scope="module")
def tracers():
    out = {name: Tracer(load_building(name)) for name in BUILDINGS}
    out["l_room"] = Tracer(l_room())
    out["shoebox_code"] = Tracer(shoebox())
    return out


@pytest.mark.parametrize("name", BUILDINGS)
def test_leaves_tile_the_box_and_are_empty(name, tracers, rng):
    scene = tracers[name].scene
    cells = scene.cells
    lo, hi = scene.building.bounds_m
    vol = np.prod(cells.box_m[:, 1] - cells.box_m[:, 0], axis=1)
    np.testing.assert_allclose(vol.sum(), np.prod(hi - lo), rtol=1e-9, err_msg="leaves do not tile the bounds")
    # Points find a leaf that holds them.
    pts = rng.uniform(lo, hi, (2000, 3))
    leaf = locate_points(cells, pts)
    box = cells.box_m[leaf]
    assert np.all((pts >= box[:, 0] - 1e-12) & (pts <= box[:, 1] + 1e-12)), "a point outside its leaf"
    # Inside an empty leaf, away from its faces, no segment meets anything (embree says).
    empty = np.flatnonzero(cells.empty)
    pick = rng.choice(empty, 3000)
    span = cells.box_m[pick, 1] - cells.box_m[pick, 0]
    inner = np.all(span > 1e-3, axis=1)
    pick, span = pick[inner], span[inner]
    a = cells.box_m[pick, 0] + (1e-4 + rng.uniform(0, 1, (len(pick), 3)) * (1 - 2e-4)) * span
    b = cells.box_m[pick, 0] + (1e-4 + rng.uniform(0, 1, (len(pick), 3)) * (1 - 2e-4)) * span
    none = np.full(len(pick), -1)
    hits = _walk(scene, a, b, none, none, 1)[0][:, 0] >= 0
    assert not hits.any(), f"{int(hits.sum())} of {len(pick)} segments inside empty leaves hit a face"


@pytest.mark.parametrize("name", BUILDINGS + ["l_room", "shoebox_code"])
def test_decided_legs_agree_with_the_walk(name, tracers, rng):
    tracer = tracers[name]
    scene, b = tracer.scene, tracer.building
    if name in BUILDINGS:
        rx, tx = _receivers(b, 40, rng), b.anchors[0].position_m
    else:
        lo, hi = b.bounds_m
        rx = rng.uniform(lo + 0.3, hi - 0.3, (40, 3))
        tx = lo + np.array([2.1, 2.2, 1.5])  # inside the L (and the shoebox)
        free = ~scene.inside_solid(rx) & ~scene.on_surface(rx, 1e-3)[0]
        rx = rx[free]
    tree = tracer.image_tree(tx, 3)
    tx_leaf = int(locate_points(scene.cells, tx[None])[0])
    rx_leaf = locate_points(scene.cells, rx)
    decided = total = 0
    for k in range(1, 4):
        for node, rxi, pts in backtrack(scene, tree.images[k - 1], tree.sequences[k - 1], rx):
            surf = tree.sequences[k - 1][node]
            for opaque in (True, False):
                valid, status = classify_legs(scene, tx, tx_leaf, rx, rx_leaf, rxi, pts, surf, 1e-3, opaque)
                verts = np.concatenate([np.broadcast_to(tx, (len(node), 1, 3)), pts, rx[rxi][:, None, :]], axis=1)
                ends = np.concatenate([np.full((len(node), 1), -1), surf, np.full((len(node), 1), -1)], axis=1)
                for leg in range(k + 1):
                    for code, blocked in ((CLEAR, False), (BLOCKED, True)):
                        rows = np.flatnonzero(status[:, leg] == code)
                        more = _walk(scene, verts[rows, leg], verts[rows, leg + 1], ends[rows, leg],
                                     ends[rows, leg + 1], 0)[2]
                        wrong = np.flatnonzero(more != blocked)
                        assert len(wrong) == 0, (
                            f"{name} order {k} leg {leg}: {len(wrong)} of {len(rows)} legs decided "
                            f"{'blocked' if blocked else 'clear'} disagree with the walk, e.g. "
                            f"{verts[rows[wrong[0]], leg].tolist()} -> {verts[rows[wrong[0]], leg + 1].tolist()}"
                        )
                        decided += len(rows)
                    total += len(node)
                assert not opaque or not np.any(valid & (status == BLOCKED).any(axis=1)), "blocked yet valid"
                assert opaque or not np.any(status == BLOCKED), "blocked decided for penetrable walls"
    assert decided > 0.3 * total, f"{name}: the prefilter decided only {decided} of {total} legs"
