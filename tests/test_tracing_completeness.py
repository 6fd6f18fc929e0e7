"""The image budget: a cut keeps the shortest candidates, says what it cut, and loses no path below its bound."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from raytrack.cli import main
from raytrack.geometry.floorplan import floor_plan, free_space_points
from raytrack.io import load_building
from raytrack.tracing import TraceConfig, Tracer
from raytrack.tracing.beams import _beam_excludes, _beam_excludes_rows
from raytrack.tracing.images import _bounds, _chain_floor
from tests.scenes import l_room, shoebox


def _setup(building, n_rx: int, seed: int = 1):
    xy = free_space_points(floor_plan(building), n_rx, np.random.default_rng(seed), clearance_m=0.1)
    rx = np.column_stack([xy, np.full(n_rx, 1.2)])
    return building.anchors[0].position_m if building.anchors else np.array([2.0, 3.0, 2.5]), rx


def _keys(p, rows=None):
    rows = range(len(p)) if rows is None else rows
    return {(int(p.rx_index[i]), int(p.order[i]), round(float(p.length_m[i]), 9)) for i in rows}


def _cut_trace(building, tx, rx, order: int, budget: int):
    tracer = Tracer(building, TraceConfig(max_order=order, max_images=budget))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        paths = tracer.trace(tx, rx)
    return paths, tracer.completeness(tx, rx), [str(w.message) for w in caught]


def _assert_exact_below_bound(full, cut, report):
    """The cut result is a subset of the full one and holds every full path shorter than its order's bound."""
    got, want = _keys(cut), _keys(full)
    assert got <= want, f"{len(got - want)} paths of the cut trace are not in the full one"
    bound = np.concatenate([[np.inf], report.complete_below_m])[full.order]
    short = _keys(full, np.flatnonzero(full.length_m < bound))
    missing = short - got
    assert not missing, f"{len(missing)} paths shorter than the bound are missing, e.g. {sorted(missing)[:3]}"
    lost = want - got
    if lost:  # something was cut: then the report says so
        assert not report.is_complete


@pytest.fixture(scope="module")
def office():
    return load_building("office")


def test_without_a_cut_every_order_is_complete(office):
    tx, rx = _setup(office, 50)
    tracer = Tracer(office, TraceConfig(max_order=2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tracer.trace(tx, rx)
    report = tracer.completeness(tx, rx)
    assert report.is_complete and report.incomplete_orders == ()
    assert np.all(report.cut == 0) and np.all(report.unexpanded == 0) and np.all(np.isinf(report.complete_below_m))
    assert not report.rx_incomplete().any() and report.rx_incomplete().shape == (50, 2)
    assert report.describe().startswith("all 2 reflection orders complete")


@pytest.mark.parametrize("budget", [0, 60, 600, 3000])
def test_office_cut_is_exact_below_its_bound_and_says_which_order(office, budget):
    tx, rx = _setup(office, 150)
    full = Tracer(office, TraceConfig(max_order=3)).trace(tx, rx)
    cut, report, messages = _cut_trace(office, tx, rx, 3, budget)
    assert not report.is_complete
    assert report.images.sum() <= budget
    _assert_exact_below_bound(full, cut, report)
    assert len(messages) == 1 and f"max_images={budget}" in messages[0]
    for k in report.incomplete_orders:
        assert f"order {k}: {report.images[k - 1]} images kept, {report.cut[k - 1]} cut" in messages[0]
        assert f"order {k} INCOMPLETE" in report.describe()
    assert report.rx_incomplete().shape == (150, 3)
    if budget == 0:  # nothing reflected survives: the direct paths are all that is left, and all of them
        assert np.all(cut.order == 0) and _keys(cut) == _keys(full, np.flatnonzero(full.order == 0))
        assert report.incomplete_orders == (1, 2, 3)
    if budget == 3000:  # orders 1 and 2 fit (481 images): only order 3 is cut
        assert report.incomplete_orders == (3,)
        assert report.cut[2] > 0 and np.isfinite(report.complete_below_m[2])


@pytest.mark.parametrize("make, order, budget", [(shoebox, 3, 40), (shoebox, 2, 12), (l_room, 3, 200)])
def test_small_scenes_cut_is_exact_below_its_bound(make, order, budget):
    building = make()
    rng = np.random.default_rng(4)
    lo, hi = np.asarray(building.bounds_m)
    rx = rng.uniform(lo + 0.5, hi - 0.5, size=(40, 3))
    tracer = Tracer(building, TraceConfig(max_order=order))
    tx = None
    for cand in rng.uniform(lo + 0.5, hi - 0.5, size=(20, 3)):  # a TX in free space
        try:
            full = tracer.trace(cand, rx)
        except Exception:
            continue
        tx = cand
        break
    assert tx is not None
    cut, report, _ = _cut_trace(building, tx, rx, order, budget)
    assert not report.is_complete and len(cut) < len(full)
    _assert_exact_below_bound(full, cut, report)


def test_kept_images_are_a_subset_and_cut_counts_add_up(office):
    tx = office.anchors[1].position_m
    tracer = Tracer(office, TraceConfig(max_order=3))
    full = tracer.image_tree(tx)
    with pytest.warns(UserWarning, match="order 3: 2000 images kept"):
        part = tracer.image_tree(tx, max_images=len(full.images[0]) + len(full.images[1]) + 2000)
    for k in range(3):
        whole = {tuple(s) for s in full.sequences[k]}
        kept = {tuple(s) for s in part.sequences[k]}
        assert kept <= whole
        if part.unexpanded[k] == 0:
            assert len(kept) + part.cut[k] == len(whole), f"order {k + 1}"
    assert part.truncated_at == 3 and full.truncated_at is None


def test_the_length_floor_never_exceeds_a_traced_path(office):
    """The bound a cut relies on: no path is shorter than the floor of its image chain."""
    tx, rx = _setup(office, 200, seed=5)
    tracer = Tracer(office, TraceConfig(max_order=3))
    paths = tracer.trace(tx, rx)
    tree = tracer.image_tree(tx)
    bounds = _bounds(tracer.scene, np.asarray(office.bounds_m))
    checked = 0
    for k in (1, 2, 3):
        floor = _chain_floor(tracer.scene, bounds, tree.images[k - 1], tree.sequences[k - 1])
        index = {tuple(s): f for s, f in zip(tree.sequences[k - 1].tolist(), floor)}
        rows = np.flatnonzero(paths.order == k)
        for i in rows:
            f = index[tuple(paths.surface[i, :k].tolist())]
            assert paths.length_m[i] >= f, f"order {k}: path {paths.length_m[i]:.6f} m below its floor {f:.6f} m"
        checked += len(rows)
    assert checked > 500


def test_cli_trace_reports_an_incomplete_order(capsys):
    argv = ["trace", "office", "--tx", "2", "2", "2.5", "--rx", "10", "6", "1.2", "--max-order", "3"]
    assert main(argv + ["--max-images", "3000"]) == 0
    out = capsys.readouterr().out
    assert "completeness: order 3 INCOMPLETE (max_images=3000)" in out and "order 2 INCOMPLETE" not in out
    assert main(argv + ["--max-images", "3000", "--json"]) == 0
    captured = capsys.readouterr()
    assert "order 3 INCOMPLETE" in captured.err and "INCOMPLETE" not in captured.out
    assert main(argv) == 0
    assert "completeness: all 3 reflection orders complete" in capsys.readouterr().out


def test_compiled_beam_test_equals_the_numpy_one():
    rng = np.random.default_rng(0)
    m, S = 300, 200
    image = rng.normal(size=(m, 3)) * 5
    aperture = rng.normal(size=(m, 4, 3))
    corners = rng.normal(size=(S, 4, 3)) * 3
    corners[:5] = aperture[0]  # a candidate on the aperture itself: its corners lie on the side planes
    ni, si = np.nonzero(rng.random((m, S)) < 0.5)
    want = _beam_excludes(image[ni], aperture[ni], corners[si], 1e-9)
    got = np.empty(len(ni), dtype=bool)
    _beam_excludes_rows(image, aperture, ni, si, corners, 1e-9, got)
    assert 0.05 < want.mean() < 0.95
    np.testing.assert_array_equal(got, want)
