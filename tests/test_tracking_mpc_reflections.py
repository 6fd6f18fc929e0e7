"""The reflections-only multipath term: the first arrival is the first-path density's, the rest add to it."""

from __future__ import annotations

import numpy as np
import pytest
from tracking_walls import SegmentWalls

from raytrack.channel.mpc import MultipathComponents
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.tracking.mpc_likelihood import MultipathLikelihood
from raytrack.tracking.multipath import MultipathEpoch, split_epochs
from raytrack.tracking.virtual_anchors import reflectors, virtual_anchors

LX, LY = 6.0, 4.0
ROOM = np.array([[[0, 0], [0, LY]], [[LX, 0], [LX, LY]], [[0, 0], [LX, 0]], [[0, LY], [LX, LY]]], dtype=float)
INNER = np.array([[[3.0, 1.5], [3.0, 4.0]]])
ANCHORS = np.array([[1.0, 1.0, 2.5], [5.0, 3.0, 2.2]])


def likelihood(first_path: str, **kw) -> MultipathLikelihood:
    walls = np.vstack([ROOM, INNER])
    refl = reflectors(walls, np.arange(len(walls)))
    wall_map = SegmentWalls(walls, np.array([[0.0, 0.0], [LX, LY]]))
    return MultipathLikelihood(virtual_anchors(refl, ANCHORS), refl, wall_map, tag_height_m=1.2,
                               vertical_mirrors_m=(0.0, 3.0), sigma_s=0.3e-9, map_sigma_s=0.1e-9,
                               first_path=first_path, **kw)


def components(delays: list[np.ndarray]) -> MultipathComponents:
    cir = np.concatenate([np.full(len(z), c, np.int64) for c, z in enumerate(delays)])
    z = np.concatenate(delays)
    return MultipathComponents(cir, z, np.ones(len(z), complex), np.full(len(z), 0.05e-9), np.full(len(z), np.nan),
                               len(delays))


def points(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0.1, LX - 0.1, n), rng.uniform(0.1, LY - 0.1, n)])


def truth_delays(like: MultipathLikelihood, tag: np.ndarray, anchor: int, rng: np.random.Generator) -> np.ndarray:
    tau, w, _ = like.expected(tag[None], anchor)
    return np.sort(np.sort(tau[0][w[0] > 0])[:5] + 0.1e-9 * rng.standard_normal(5))


@pytest.mark.parametrize("resolution_s", [0.0, 1.5e-9])
def test_compiled_pass_matches_the_dense_reference(rng, resolution_s):
    like = likelihood("explained", resolution_s=resolution_s)
    xy = points(rng, 300)
    z0 = truth_delays(like, np.array([4.5, 3.5]), 0, rng)
    z1 = np.sort(rng.uniform(5e-9, 40e-9, 4))
    mpc = components([z0, np.zeros(0), z1])  # the middle CIR is empty
    got = like.epoch_log_likelihood(xy, mpc, np.array([0, 1, 1]))
    want = (like.log_likelihood(xy, 0, z0, np.full(5, 0.05e-9)) + like.log_likelihood(xy, 1, [])
            + like.log_likelihood(xy, 1, z1, np.full(4, 0.05e-9)))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)


def test_the_first_arrival_is_left_to_the_first_path_density(rng):
    # where the first arrival lies changes nothing (it stays the earliest): its delay is
    # the TOA density's to weigh, not this term's; the scored form does depend on it
    xy = points(rng, 200)
    z = truth_delays(likelihood("scored"), np.array([4.5, 3.5]), 0, rng)
    moved = z.copy()
    moved[0] -= 0.8e-9
    for form, same in (("explained", True), ("scored", False)):
        like = likelihood(form)
        a = like.epoch_log_likelihood(xy, components([z]), np.array([0]))
        b = like.epoch_log_likelihood(xy, components([moved]), np.array([0]))
        assert np.allclose(a, b, rtol=0, atol=1e-9) == same, \
            f"{form}: moving the first arrival by 0.8 ns changed the term by up to {np.max(np.abs(a - b)):.3g}"


def test_the_explained_term_is_the_scored_one_less_the_direct_path():
    # one hypothesis, components far apart (no merging): the scored eq. (2) factors into the
    # direct path's part (its miss mass, and its intensity at the first arrival) and the rest
    like_s, like_e = likelihood("scored"), likelihood("explained")
    p = np.array([[4.5, 3.5]])
    tau, w, extra = like_s.expected(p, 0)
    direct = float(tau[0, 0])
    z = np.array([direct, direct + 20e-9])
    sigma = np.hypot(0.05e-9, extra[0, 0])
    lam_direct = like_s.clutter_rate / like_s.max_delay_s + w[0, 0] * np.exp(-0.5 * ((z[0] - direct) / sigma) ** 2) \
        / (sigma * np.sqrt(2 * np.pi))
    scored = like_s.log_likelihood(p, 0, z, np.full(2, 0.05e-9))[0]
    explained = like_e.log_likelihood(p, 0, z, np.full(2, 0.05e-9))[0]
    # the rest's intensity at the first arrival is the clutter floor (nothing else expected within 10 σ)
    np.testing.assert_allclose(scored - explained, -w[0, 0] + np.log(lam_direct), rtol=1e-9)


def test_an_empty_cir_still_pays_the_direct_miss():
    like = likelihood("explained", detection_probability=0.6, los_detection_probability=0.9)
    p = np.array([[2.0, 2.0]])
    _, w, _ = like.expected(p, 0)
    np.testing.assert_allclose(like.log_likelihood(p, 0, [])[0], -like.clutter_rate - w.sum(), rtol=1e-12)


def test_kept_epochs_leave_the_first_path_toa_to_the_filter():
    mpc = components([np.array([10e-9]), np.array([12e-9])])
    toa = np.array([10e-9, 12e-9, 15e-9])
    np.testing.assert_array_equal(MultipathEpoch(mpc, np.array([0, 2]), "kept").without_first_paths(toa), toa)
    replaced = MultipathEpoch(mpc, np.array([0, 2])).without_first_paths(toa)
    np.testing.assert_array_equal(np.isnan(replaced), [True, False, True])
    assert all(e.first_paths == "kept" for e in split_epochs(components([np.array([1e-8])] * 4), 2, 2, "kept"))
    with pytest.raises(InputError, match="first_paths"):
        MultipathEpoch(mpc, np.array([0, 2]), "both")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="first_path"):
        likelihood("twice")
    with pytest.raises(InputError, match="direct path that may be detected"):
        likelihood("explained", blocked_detection_probability=0.0)


def test_range_of_a_reflection_adds_to_one_first_path(rng):
    # one anchor in a room: the first path alone leaves a circle; with the reflections
    # the term puts the mass near the tag
    refl = reflectors(ROOM, np.arange(4))
    like = MultipathLikelihood(virtual_anchors(refl, ANCHORS[:1]), refl, SegmentWalls(ROOM, np.array([[0, 0], [LX, LY]])),
                               sigma_s=0.1e-9, map_sigma_s=0.0, first_path="explained")
    truth = np.array([4.2, 2.7])
    tau, w, _ = like.expected(truth[None], 0)
    z = np.sort(tau[0][w[0] > 0]) + 0.05e-9 * rng.standard_normal(int((w[0] > 0).sum()))
    gx, gy = np.meshgrid(np.arange(0.025, LX, 0.05), np.arange(0.025, LY, 0.05))
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    d = np.linalg.norm(xy - ANCHORS[0, :2], axis=1) / C
    log_post = -0.5 * ((z[0] - d) / 0.1e-9) ** 2 + like.log_likelihood(xy, 0, z)
    post = np.exp(log_post - log_post.max())
    near = float(post[np.linalg.norm(xy - truth, axis=1) < 0.25].sum() / post.sum())
    assert near > 0.9, f"first path and reflections: posterior mass within 0.25 m of the tag {near:.3f}"


def test_tempering_scales_the_term(rng):
    xy = points(rng, 50)
    z = truth_delays(likelihood("explained"), np.array([4.5, 3.5]), 0, rng)
    full = likelihood("explained").epoch_log_likelihood(xy, components([z]), np.array([0]))
    half = likelihood("explained", tempering=0.5)
    np.testing.assert_allclose(half.epoch_log_likelihood(xy, components([z]), np.array([0])), 0.5 * full, rtol=1e-12)
    np.testing.assert_allclose(half.log_likelihood(xy, 0, z, np.full(len(z), 0.05e-9)), 0.5 * full, rtol=1e-10)
    with pytest.raises(InputError, match="tempering"):
        likelihood("explained", tempering=0.0)


@pytest.mark.parametrize("along_m", [4.0, 12.0, 15.0])
def test_across_a_corridor_the_truth_explains_its_own_paths_best(along_m):
    """A corridor seen along its centre line: the side walls' reflections trail the direct path by a
    fraction of a pulse. Given the truth's own paths, no point across the corridor may score better than
    the truth by more than 0.1 nats. (When the direct path's merged run was cut whole, a point 0.7 m off the centre line
    scored 2.1 nats better 6.75 m from the anchor, 4.2 nats 3.75 m from it: a ghost beside the walk.)"""
    walls = np.array([[[0.0, 0.0], [20.0, 0.0]], [[0.0, 2.5], [20.0, 2.5]], [[0.0, 0.0], [0.0, 2.5]],
                      [[20.0, 0.0], [20.0, 2.5]]])
    refl = reflectors(walls, np.arange(len(walls)))
    b = 1e9
    like = MultipathLikelihood(virtual_anchors(refl, np.array([[18.75, 1.25, 2.5]])), refl,
                               SegmentWalls(walls, np.array([[0.0, 0.0], [20.0, 2.5]])), tag_height_m=1.2,
                               vertical_mirrors_m=(0.0, 3.0), sigma_s=0.3 / b, map_sigma_s=0.3 / b,
                               resolution_s=1.5 / b, first_path="explained")
    tau, w, _ = like.expected(np.array([[along_m, 1.25]]), 0)
    z = np.sort(tau[0][w[0] > 0])
    y = np.linspace(0.3, 2.2, 1901)  # 1 mm apart, the truth at 1.25 m
    ll = like.epoch_log_likelihood(np.column_stack([np.full_like(y, along_m), y]), components([z]), np.array([0]))
    assert ll[950] >= ll.max() - 0.1, f"{y[np.argmax(ll)]:.3f} m scores {ll.max() - ll[950]:.2f} nats over the truth"
