"""The particle filter with a multipath term: one anchor locates a tag its first path alone puts on a circle."""

from __future__ import annotations

import numpy as np
import pytest
from tracking_walls import SegmentWalls

from raytrack.channel.mpc import MultipathComponents
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.tracking.likelihood import MissedDetectionModel, MultipathTerm
from raytrack.tracking.measurement import MeasurementModel
from raytrack.tracking.models import make_measurement_model
from raytrack.tracking.mpc_likelihood import MultipathLikelihood
from raytrack.tracking.multipath import MultipathEpoch, split_epochs
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.particle import ParticleFilter, ParticleFilterConfig
from raytrack.tracking.runner import make_tracker, run_filter
from raytrack.tracking.virtual_anchors import reflectors, virtual_anchors

SIGMA_S = 0.1e-9
HEIGHT_M = 1.2
LX, LY = 6.0, 4.0
ROOM = np.array([[[0, 0], [0, LY]], [[LX, 0], [LX, LY]], [[0, 0], [LX, 0]], [[0, LY], [LX, LY]]], dtype=float)
ANCHOR = np.array([[1.0, 1.0, HEIGHT_M]])


def term(walls: np.ndarray, bounds: np.ndarray) -> MultipathLikelihood:
    refl = reflectors(walls, np.arange(len(walls)))
    return MultipathLikelihood(virtual_anchors(refl, ANCHOR), refl, SegmentWalls(walls, bounds), sigma_s=SIGMA_S,
                               map_sigma_s=0.0, tag_height_m=HEIGHT_M)


def epoch(delays_s: np.ndarray) -> MultipathEpoch:
    z = np.sort(delays_s)
    comp = MultipathComponents(np.zeros(len(z), np.int64), z, np.ones(len(z), complex), np.full(len(z), SIGMA_S),
                               np.full(len(z), np.nan), 1)
    return MultipathEpoch(comp, np.array([0]))


def filter_(walls, bounds, rng, multipath=None, n=3000) -> ParticleFilter:
    model = MeasurementModel(ANCHOR, HEIGHT_M, ToaModel(sigma_s=SIGMA_S))
    cfg = ParticleFilterConfig(num_particles=n, bounds_xy=tuple(map(tuple, bounds)), init_uniform_fraction=1.0)
    return ParticleFilter(model, cfg, rng, wall_map=SegmentWalls(walls, bounds), multipath=multipath)


def mass_near(pf: ParticleFilter, xy: np.ndarray, radius_m: float = 0.25) -> float:
    near = np.linalg.norm(pf.particles[:, :2] - xy, axis=1) < radius_m
    return float(pf.weights[near].sum())


def path_delays(tag: np.ndarray, sources: np.ndarray) -> np.ndarray:
    return np.linalg.norm(sources - tag, axis=1) / C


def test_one_anchor_concentrates_where_the_first_path_alone_does_not(rng):
    bounds = np.array([[0.0, 0.0], [LX, LY]])
    truth = np.array([4.2, 2.7])
    images = np.array([[-1.0, 1.0], [2 * LX - 1.0, 1.0], [1.0, -1.0], [1.0, 2 * LY - 1.0]])
    with_mpc = filter_(ROOM, bounds, np.random.default_rng(1), term(ROOM, bounds))
    first_only = filter_(ROOM, bounds, np.random.default_rng(1))
    for k in range(15):
        true = path_delays(truth, np.vstack([ANCHOR[:, :2], images[:3]]))  # one reflection missed
        z = np.r_[true + SIGMA_S * rng.standard_normal(len(true)), rng.uniform(0.0, 60e-9)]  # and a false alarm
        t = 0.1 * (k + 1)
        with_mpc.step(t, np.array([z[0]]), components=epoch(z))
        first_only.step(t, np.array([z[0]]))
    near_mpc, near_first = mass_near(with_mpc, truth), mass_near(first_only, truth)
    assert near_mpc > 0.8, f"multipath PF: posterior mass within 0.25 m of the tag {near_mpc:.3f}"
    assert near_first < 0.3, f"first-path PF: posterior mass within 0.25 m of the tag {near_first:.3f}"
    err = float(np.linalg.norm(with_mpc.estimate[:2] - truth))
    assert err < 0.15, f"multipath PF estimate {with_mpc.estimate[:2]} is {err:.3f} m from {truth}"


MIRROR_BOUNDS = np.array([[-1.0, 0.0], [4.0, 4.0]])
SHORT_WALL = np.array([[[1.0, 0.0], [3.0, 0.0]]])  # under the anchor, x in [1, 3]
LONG_WALL = np.array([[[-5.0, 0.0], [7.0, 0.0]]])  # the same line, past both ends of the box
TAG, MIRROR = np.array([1.8, 2.0]), np.array([0.2, 2.0])  # same direct and reflected delays off the line


def mirror_epochs(count: int) -> list[MultipathEpoch]:
    noise = np.random.default_rng(3)
    sources = np.array([ANCHOR[0, :2], [1.0, -1.0]])
    return [epoch(path_delays(TAG, sources) + SIGMA_S * noise.standard_normal(2)) for _ in range(count)]


def test_the_segment_check_rules_out_the_mirror_hypothesis():
    # the tag at x = 1.8 sees the wall's reflection (specular point x = 1.27); its mirror
    # point x = 0.2 would see it at x = 0.73, off the wall: without the segment check the
    # filter could not tell them apart
    pf = filter_(SHORT_WALL, MIRROR_BOUNDS, np.random.default_rng(2), term(SHORT_WALL, MIRROR_BOUNDS))
    for k, e in enumerate(mirror_epochs(12)):
        pf.step(0.1 * (k + 1), e.components.delay_s[:1], components=e)
    at_tag, at_mirror = mass_near(pf, TAG, 0.3), mass_near(pf, MIRROR, 0.3)
    assert at_tag > 0.8 and at_mirror < 0.05, f"posterior mass at the tag {at_tag:.3f}, at its mirror {at_mirror:.3f}"


@pytest.mark.parametrize("walls", ["short", "long"])
def test_the_posterior_changes_with_the_wall_ends(walls):
    wall = SHORT_WALL if walls == "short" else LONG_WALL
    like = term(wall, MIRROR_BOUNDS)
    gx, gy = np.meshgrid(np.arange(-0.975, 4.0, 0.05), np.arange(0.025, 4.0, 0.05))
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    ll = sum(like.epoch_log_likelihood(xy, e.components, e.anchors) for e in mirror_epochs(12))
    w = np.exp(ll - ll.max())
    w /= w.sum()
    at_tag = float(w[np.linalg.norm(xy - TAG, axis=1) < 0.3].sum())
    at_mirror = float(w[np.linalg.norm(xy - MIRROR, axis=1) < 0.3].sum())
    if walls == "short":
        assert at_tag > 0.95 and at_mirror < 0.01, f"tag {at_tag:.3f}, mirror {at_mirror:.3f}"
    else:  # off an unbounded mirror both explain the measurements equally
        np.testing.assert_allclose(at_tag, at_mirror, atol=0.1, err_msg=f"tag {at_tag:.3f}, mirror {at_mirror:.3f}")
        assert at_tag + at_mirror > 0.9


def test_without_components_the_filter_is_unchanged(rng):
    bounds = np.array([[0.0, 0.0], [LX, LY]])
    plain = filter_(ROOM, bounds, np.random.default_rng(7), n=500)
    armed = filter_(ROOM, bounds, np.random.default_rng(7), term(ROOM, bounds), n=500)
    for k in range(5):
        toa = np.array([np.linalg.norm(np.array([3.0, 2.0]) - ANCHOR[0, :2]) / C])
        a, b = plain.step(0.1 * (k + 1), toa), armed.step(0.1 * (k + 1), toa)
        np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(plain.log_weights, armed.log_weights)


def test_the_seam_is_typed_and_refuses_mismatches(rng):
    bounds = np.array([[0.0, 0.0], [LX, LY]])
    like: MultipathTerm = term(ROOM, bounds)
    with pytest.raises(InputError, match="missed-detection"):
        ParticleFilter(MeasurementModel(ANCHOR, HEIGHT_M, ToaModel(), missed=MissedDetectionModel()),
                       ParticleFilterConfig(num_particles=100), rng, multipath=like)
    model = make_measurement_model(ANCHOR, HEIGHT_M, ToaModel(), likelihood="floorplan",
                                   wall_map=SegmentWalls(ROOM, bounds), missed=False)
    pf = filter_(ROOM, bounds, rng, n=100)
    with pytest.raises(InputError, match="no multipath term"):
        pf.step(0.1, np.array([1e-8]), components=epoch(np.array([1e-8])))
    with pytest.raises(InputError, match="anchors"):
        MultipathEpoch(MultipathComponents(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, complex), np.zeros(0),
                                           np.zeros(0), 2), np.array([0]))
    with pytest.raises(InputError, match="particle filter"):
        make_tracker("ekf", model, multipath=like)


def test_split_epochs_and_run_filter(rng):
    # 3 epochs x 2 anchors, epoch-major CIR numbering; epoch 1 anchor 0 has no component
    cir = np.array([0, 0, 1, 3, 4, 5, 5])
    z = np.array([2e-8, 1e-8, 3e-8, 4e-8, 5e-8, 7e-8, 6e-8])
    comp = MultipathComponents(cir, z, np.ones(7, complex), np.full(7, np.nan), np.full(7, np.nan), 6)
    epochs = split_epochs(comp, 3, 2)
    assert [e.components.counts().tolist() for e in epochs] == [[2, 1], [0, 1], [1, 2]]
    np.testing.assert_array_equal(epochs[2].components.delay_s, [5e-8, 7e-8, 6e-8])
    np.testing.assert_array_equal(epochs[1].without_first_paths(np.array([1.0, 2.0])), [np.nan, np.nan])
    with pytest.raises(InputError, match="CIRs"):
        split_epochs(comp, 2, 2)
    bounds = np.array([[0.0, 0.0], [LX, LY]])
    pf = filter_(ROOM, bounds, rng, term(ROOM, bounds), n=200)
    one = [epoch(np.array([1e-8, 2e-8])), None, epoch(np.array([1.2e-8]))]
    res = run_filter(pf, np.array([0.1, 0.2, 0.3]), np.full((3, 1), 1e-8), components=one)
    assert len(res) == 3 and np.all(np.isfinite(res.states))


def test_the_multipath_term_scores_the_particles_the_first_paths_score(rng):
    # the term runs in a thread beside the first paths: it must see the same moved particles
    # and enter the weights once, as a direct call of the term on them does (the components
    # stand in for their anchor's first path: the plain filter gets no TOA)
    bounds = np.array([[0.0, 0.0], [LX, LY]])
    like = term(ROOM, bounds)
    cfg = ParticleFilterConfig(num_particles=800, bounds_xy=tuple(map(tuple, bounds)), init_uniform_fraction=1.0,
                               ess_threshold=0.0)
    model = MeasurementModel(ANCHOR, HEIGHT_M, ToaModel(sigma_s=SIGMA_S))
    plain = ParticleFilter(model, cfg, np.random.default_rng(5), wall_map=SegmentWalls(ROOM, bounds))
    armed = ParticleFilter(model, cfg, np.random.default_rng(5), wall_map=SegmentWalls(ROOM, bounds), multipath=like)
    images = np.array([[-1.0, 1.0], [2 * LX - 1.0, 1.0], [1.0, -1.0]])
    added = 0.0
    for k in range(4):
        z = path_delays(np.array([4.2, 2.7]), np.vstack([ANCHOR[:, :2], images])) + SIGMA_S * rng.standard_normal(4)
        e = epoch(z)
        plain.step(0.1 * (k + 1), np.array([np.nan]))
        armed.step(0.1 * (k + 1), np.array([z[0]]), components=e)
        np.testing.assert_array_equal(plain.particles, armed.particles)
        added = added + like.epoch_log_likelihood(armed.particles[:, :2], e.components, e.anchors)
        expected = plain.log_weights + added
        expected = expected - np.logaddexp.reduce(expected)
        assert np.isfinite(armed.log_weights).sum() > 100
        np.testing.assert_allclose(armed.log_weights, expected, atol=1e-9)
