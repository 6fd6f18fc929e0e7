"""Multipath-assisted likelihood: one anchor locates a tag that its first path alone puts on a circle."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from tracking_walls import SegmentWalls

from raytrack.channel.mpc import MultipathComponents
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.tracking.mpc_likelihood import MultipathLikelihood
from raytrack.tracking.virtual_anchors import reflectors, virtual_anchors

LX, LY = 6.0, 4.0
WALLS = np.array([[[0, 0], [0, LY]], [[LX, 0], [LX, LY]], [[0, 0], [LX, 0]], [[0, LY], [LX, LY]]], dtype=float)
ANCHOR = np.array([[1.0, 1.0, 1.2]])
TRUTH = np.array([4.2, 2.7])
SIGMA_S = 0.1e-9


def room(**kw) -> MultipathLikelihood:
    refl = reflectors(WALLS, np.arange(4))
    wall_map = SegmentWalls(WALLS, np.array([[0.0, 0.0], [LX, LY]]))
    return MultipathLikelihood(virtual_anchors(refl, ANCHOR), refl, wall_map, sigma_s=SIGMA_S, map_sigma_s=0.0, **kw)


def grid(step: float = 0.05) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(step / 2, LX, step), np.arange(step / 2, LY, step))
    return np.column_stack([gx.ravel(), gy.ravel()])


def concentration(xy: np.ndarray, log_like: np.ndarray, radius_m: float) -> float:
    """Posterior mass within ``radius_m`` of the truth under a uniform prior on the grid."""
    w = np.exp(log_like - log_like.max())
    w /= w.sum()
    return float(w[np.linalg.norm(xy - TRUTH, axis=1) < radius_m].sum())


def measured(rng: np.random.Generator) -> np.ndarray:
    """Direct path and three of the four wall reflections (one missed), noisy, plus a false alarm."""
    images = np.array([[-1.0, 1.0], [2 * LX - 1.0, 1.0], [1.0, -1.0], [1.0, 2 * LY - 1.0]])
    true = np.linalg.norm(np.vstack([ANCHOR[:, :2], images[:3]]) - TRUTH, axis=1) / C
    return np.sort(np.r_[true + SIGMA_S * rng.standard_normal(len(true)), rng.uniform(0, 60e-9)])


@pytest.mark.parametrize("mode", ["hard", "soft"])
def test_posterior_concentrates_where_the_first_path_alone_does_not(rng, mode):
    xy = grid()
    z = measured(rng)
    mpc = room(mode=mode).log_likelihood(xy, 0, z)
    d = np.linalg.norm(xy - ANCHOR[0, :2], axis=1) / C
    first_only = -0.5 * ((z[0] - d) / SIGMA_S) ** 2  # the first arrival as the direct path
    near_mpc, near_first = concentration(xy, mpc, 0.25), concentration(xy, first_only, 0.25)
    assert near_mpc > 0.9, f"{mode}: multipath posterior mass within 0.25 m is {near_mpc:.3f}"
    assert near_first < 0.2, f"first-path posterior mass within 0.25 m is {near_first:.3f}"
    best = xy[np.argmax(mpc)]
    assert np.linalg.norm(best - TRUTH) < 0.1, f"{mode}: maximum at {best}, truth {TRUTH}"


def test_no_measurement_leaves_only_the_missed_detections():
    like = room(detection_probability=0.6, los_detection_probability=0.9, clutter_rate=2.0)
    p = np.array([[3.0, 2.0], [0.5, 3.5]])
    # in a rectangle the direct path and all four reflections are expected everywhere: eq. (2) with L = 0
    np.testing.assert_allclose(like.log_likelihood(p, 0, []), -2.0 - 0.9 - 4 * 0.6, rtol=1e-12)


def test_one_measurement_by_hand():
    like = room(detection_probability=0.6, los_detection_probability=0.9, clutter_rate=2.0, max_delay_s=100e-9)
    p = np.array([[3.0, 2.0]])
    tau, w, _ = like.expected(p, 0)
    z = tau[0, 2] + 0.05e-9
    gauss = np.exp(-0.5 * ((z - tau[0]) / SIGMA_S) ** 2) / (SIGMA_S * math.sqrt(2 * math.pi))
    want = -2.0 - w.sum() + math.log(2.0 / 100e-9 + np.sum(w[0] * gauss))
    np.testing.assert_allclose(like.log_likelihood(p, 0, [z]), want, rtol=1e-12)
    # the MPC container of one epoch gives the same
    mpc = MultipathComponents(np.zeros(1, np.int64), np.array([z]), np.ones(1, complex), np.array([np.nan]),
                              np.array([np.nan]), 1)
    np.testing.assert_allclose(like.epoch_log_likelihood(p, mpc, np.array([0])), want, rtol=1e-12)


def test_soft_form_keeps_a_reflection_just_past_a_wall_end():
    # one short wall: its specular point for TAG falls 0.1 m past the end
    walls = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    refl = reflectors(walls, np.array([0]))
    wall_map = SegmentWalls(walls, np.array([[-5.0, -5.0], [5.0, 5.0]]))
    va = virtual_anchors(refl, np.array([[0.5, 1.0]]))
    tag = np.array([[1.7, 1.0]])  # specular point (1.1, 0)
    hard = MultipathLikelihood(va, refl, wall_map, mode="hard")
    soft = MultipathLikelihood(va, refl, wall_map, mode="soft", soft_weight_1_m2=50.0)
    assert hard.expected(tag, 0)[1][0, 1] == 0.0
    np.testing.assert_allclose(soft.expected(tag, 0)[1][0, 1], 0.7 * np.exp(-50.0 * 0.1**2), rtol=1e-9)


def test_bad_input_is_refused():
    with pytest.raises(InputError, match="detection_probability"):
        room(detection_probability=1.5)
    with pytest.raises(InputError, match="mode"):
        room(mode="medium")
    with pytest.raises(InputError, match="anchor"):
        room().log_likelihood(grid(1.0), 3, [1e-8])
    with pytest.raises(InputError, match="finite and >= 0"):
        room().log_likelihood(grid(1.0), 0, [-1e-8])
    like = room()
    moved = dataclasses.replace(like, virtual=dataclasses.replace(like.virtual, anchor_m=np.array([[5.0, 3.0, 1.2]])))
    with pytest.raises(InputError, match="nearer than its anchor"):
        moved.log_likelihood(grid(0.5), 0, [1e-8])


def test_compiled_epoch_pass_matches_the_dense_reference(rng):
    # two anchors, an inner wall that blocks some direct paths, floor and ceiling images
    walls = np.vstack([WALLS, [[[3.0, 1.5], [3.0, 4.0]]]])
    refl = reflectors(walls, np.arange(len(walls)))
    wall_map = SegmentWalls(walls, np.array([[0.0, 0.0], [LX, LY]]))
    anchors = np.array([[1.0, 1.0, 2.5], [5.0, 3.0, 2.2]])
    like = MultipathLikelihood(virtual_anchors(refl, anchors), refl, wall_map, tag_height_m=1.2,
                               vertical_mirrors_m=(0.0, 3.0), sigma_s=0.3e-9, map_sigma_s=0.1e-9)
    xy = np.column_stack([rng.uniform(0.1, LX - 0.1, 400), rng.uniform(0.1, LY - 0.1, 400)])
    tau, w, _ = like.expected(np.array([[4.5, 3.5]]), 0)
    z0 = np.sort(tau[0][w[0] > 0])[:5] + 0.1e-9 * rng.standard_normal(5)  # anchor 0's paths from one point
    z1 = np.sort(rng.uniform(5e-9, 40e-9, 4))
    cir = np.r_[np.zeros(5, np.int64), np.full(4, 2, np.int64)]  # CIR 1 (anchor 0 again) is empty
    mpc = MultipathComponents(cir, np.r_[z0, z1], np.ones(9, complex), np.r_[np.full(5, 0.05e-9), np.full(4, np.nan)],
                              np.full(9, np.nan), 3)
    got = like.epoch_log_likelihood(xy, mpc, np.array([0, 1, 1]))
    want = (like.log_likelihood(xy, 0, z0, np.full(5, 0.05e-9)) + like.log_likelihood(xy, 1, [])
            + like.log_likelihood(xy, 1, z1))
    assert np.any(like._blocked(xy, np.array([0]))), "the inner wall blocks no direct path"
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)


def test_unresolved_components_merge_into_one(rng):
    # the compiled pass and the dense reference agree with merging on; two reflections
    # 0.1 ns apart measured once cost no miss beyond the merged component's
    walls = np.vstack([WALLS, [[[3.0, 1.5], [3.0, 4.0]]]])
    refl = reflectors(walls, np.arange(len(walls)))
    wall_map = SegmentWalls(walls, np.array([[0.0, 0.0], [LX, LY]]))
    like = MultipathLikelihood(virtual_anchors(refl, ANCHOR), refl, wall_map, tag_height_m=1.2,
                               vertical_mirrors_m=(0.0, 3.0), sigma_s=0.3e-9, resolution_s=2e-9)
    xy = np.column_stack([rng.uniform(0.1, LX - 0.1, 300), rng.uniform(0.1, LY - 0.1, 300)])
    z = np.sort(rng.uniform(5e-9, 40e-9, 6))
    mpc = MultipathComponents(np.zeros(6, np.int64), z, np.ones(6, complex), np.full(6, np.nan), np.full(6, np.nan), 1)
    np.testing.assert_allclose(like.epoch_log_likelihood(xy, mpc, np.array([0])), like.log_likelihood(xy, 0, z),
                               rtol=1e-10, atol=1e-9)
    # anchor (1, 2) and tag (4, 2) in the plain room: the reflections off x = 0, y = 0 and
    # y = 4 all travel 5 m, the one off x = 6 7 m, the direct path 3 m
    refl = reflectors(WALLS, np.arange(4))
    room_map = SegmentWalls(WALLS, np.array([[0.0, 0.0], [LX, LY]]))
    va = virtual_anchors(refl, np.array([[1.0, 2.0, 1.2]]))
    kw = dict(detection_probability=0.6, los_detection_probability=0.9, clutter_rate=1.0)
    apart = MultipathLikelihood(va, refl, room_map, **kw)
    merged = MultipathLikelihood(va, refl, room_map, resolution_s=0.5e-9, **kw)
    p = np.array([[4.0, 2.0]])
    np.testing.assert_allclose(apart.log_likelihood(p, 0, [])[0], -1.0 - 0.9 - 4 * 0.6, rtol=1e-12)
    np.testing.assert_allclose(merged.log_likelihood(p, 0, [])[0], -1.0 - 0.9 - 0.6 - (1 - 0.4**3), rtol=1e-12)
    # one component at 5 m: the merged run explains it with P = 1 − 0.4³, not three misses
    z = [5.0 / C]
    gauss = 1.0 / (math.hypot(apart.sigma_s, apart.map_sigma_s) * math.sqrt(2 * math.pi))
    np.testing.assert_allclose(merged.log_likelihood(p, 0, z)[0],
                               -1.0 - 0.9 - 0.6 - (1 - 0.4**3) + math.log(1.0 / 200e-9 + (1 - 0.4**3) * gauss),
                               rtol=1e-9)
