"""Ray-proposed orders (tracing.proposals) on small scenes, where the enumerated tree is the oracle.

Forcing every order above 1 onto rays (``images.MAX_PAIR_TESTS = 0``) must give paths that
the enumerated tree also gives, with the same lengths; in the shoebox, where every mirror
sequence has a wide ray tube, all of them (the closed-form lattice); and the completeness
record must call those orders sampled, never complete.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from raytrack.geometry.floorplan import floor_plan, free_space_points
from raytrack.io import load_building
from raytrack.tracing import TraceConfig, Tracer, images, proposals
from raytrack.tracing.proposals import fibonacci_directions, ray_sequences
from tests.scenes import shoebox, shoebox_lattice


def _keys(p):
    return {(int(p.rx_index[i]), int(p.order[i]), tuple(p.surface[i, :p.order[i]].tolist()),
             round(float(p.length_m[i]), 9)) for i in range(len(p))}


def _sampled_trace(monkeypatch, building, tx, rx, order, rays=1 << 16):
    monkeypatch.setattr(images, "MAX_PAIR_TESTS", 0)
    monkeypatch.setattr(proposals, "RAYS", rays)
    tracer = Tracer(building, TraceConfig(max_order=order))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        paths = tracer.trace(tx, rx)
    return paths, tracer.completeness(tx, rx), [str(w.message) for w in caught]


def test_fibonacci_directions_are_unit_and_even():
    d = fibonacci_directions(20_000)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=1e-3)
    # Every octant gets its share (1/8) within 1 %.
    octant = (d > 0) @ np.array([1, 2, 4])
    np.testing.assert_allclose(np.bincount(octant, minlength=8) / len(d), 1 / 8, atol=1e-3)


def test_shoebox_rays_propose_every_lattice_path(monkeypatch):
    size = (10.0, 8.0, 3.0)
    building = shoebox(size)
    tx = np.array([2.3, 3.2, 1.7])
    rx = np.array([[7.9, 1.9, 0.7], [5.7, 6.7, 0.8], [1.1, 7.1, 2.4]])
    exact = Tracer(building, TraceConfig(max_order=3)).trace(tx, rx)
    sampled, report, messages = _sampled_trace(monkeypatch, building, tx, rx, 3)
    assert _keys(sampled) == _keys(exact)
    for r in range(len(rx)):
        want = np.sort(shoebox_lattice(tx, rx[r], size, 3))
        np.testing.assert_allclose(np.sort(sampled.length_m[sampled.rx_index == r]), want, atol=1e-9)
    assert report.incomplete_orders == (2, 3) and report.rays[0] == 0 and np.all(report.rays[1:] > 0)
    assert "order 2 SAMPLED" in report.describe() and "order 3 SAMPLED" in report.describe()
    assert any("proposed by" in m for m in messages)


def test_office_sampled_paths_are_enumerated_ones(monkeypatch):
    office = load_building("office")
    xy = free_space_points(floor_plan(office), 60, np.random.default_rng(3), clearance_m=0.1)
    rx = np.column_stack([xy, np.full(60, 1.2)])
    tx = office.anchors[0].position_m
    exact = Tracer(office, TraceConfig(max_order=3)).trace(tx, rx)
    sampled, report, _ = _sampled_trace(monkeypatch, office, tx, rx, 3)
    got, want = _keys(sampled), _keys(exact)
    assert got <= want, f"{len(got - want)} sampled paths not among the enumerated ones"
    # Orders 0 and 1 are enumerated either way; the rays find most of the rest.
    low = {k for k in want if k[1] <= 1}
    assert low <= got
    assert len(got) >= 0.9 * len(want), f"rays proposed {len(got)} of {len(want)} paths"
    assert report.incomplete_orders == (2, 3)


def test_ray_sequences_follow_the_mirrors():
    """Each proposed sequence is one a reflected ray can follow: no plane twice in a row."""
    building = shoebox()
    tracer = Tracer(building)
    seqs = ray_sequences(tracer.scene, np.array([2.0, 3.0, 1.5]), 3, 4096)
    assert [s.shape[1] for s in seqs] == [1, 2, 3]
    assert len(seqs[0]) == 6 and len(seqs[1]) == 30  # a closed box: every wall, every ordered pair
    for s in seqs[1:]:
        assert np.all(s[:, 1:] != s[:, :-1])
        assert len(np.unique(s, axis=0)) == len(s)


def test_no_rays_keeps_the_budget_cut():
    """``rays=0`` leaves an over-large order to the length-bounded cut (nothing sampled)."""
    building = load_building("office")
    tracer = Tracer(building, TraceConfig(max_order=3))
    with pytest.warns(UserWarning, match="max_images=500"):
        tree = images.build_image_tree(tracer.scene, building.anchors[0].position_m, 3, 500, max_pair_tests=0,
                                       rays=0)
    assert not tree.rays.any() and tree.count <= 500


def test_rays_shot_ahead_but_not_needed_change_nothing():
    """Rays start on a second thread when some order might need them (S^K past the pair
    budget); if every order can be enumerated after all, the tree is the enumerated one."""
    building = shoebox()
    scene = Tracer(building).scene
    tx = np.array([2.0, 3.0, 1.5])
    exact = images.build_image_tree(scene, tx, 3, max_pair_tests=10**9)
    ahead = images.build_image_tree(scene, tx, 3, max_pair_tests=200, rays=1 << 20)  # 6^3 > 200 >= 30 * 6
    assert not ahead.rays.any() and ahead.truncated_at is None
    for a, b in zip(exact.sequences, ahead.sequences):
        np.testing.assert_array_equal(a, b)
