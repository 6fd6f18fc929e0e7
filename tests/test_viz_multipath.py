"""Multipath logs read back: the virtual anchors, those seen from the estimate, the associated paths."""

from __future__ import annotations

import numpy as np
from tracking_walls import SegmentWalls

from raytrack.channel.mpc import MultipathComponents
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.tracking.mpc_likelihood import MultipathLikelihood
from raytrack.tracking.multipath import MultipathEpoch
from raytrack.tracking.virtual_anchors import reflectors, virtual_anchors
from raytrack.viz import component_rows, open_recording, set_epoch, summarize_rrd
from raytrack.viz.multipath import associated_paths, log_multipath_epoch, log_virtual_anchors, specular_path

LX, LY = 6.0, 4.0
ROOM = np.array([[[0, 0], [0, LY]], [[LX, 0], [LX, LY]], [[0, 0], [LX, 0]], [[0, LY], [LX, LY]]], dtype=float)
INNER = np.array([[[3.0, 0.0], [3.0, 1.0]]])  # hides the reflection off y = 0 from the far half of the room
ANCHOR = np.array([[1.0, 1.5, 2.0]])
TAG = np.array([4.5, 2.5])


def likelihood() -> MultipathLikelihood:
    walls = np.vstack([ROOM, INNER])
    refl = reflectors(walls, np.arange(len(walls)))
    return MultipathLikelihood(virtual_anchors(refl, ANCHOR), refl, SegmentWalls(walls, np.array([[0, 0], [LX, LY]])),
                               sigma_s=0.1e-9, map_sigma_s=0.0)


def test_the_specular_path_obeys_the_law_of_reflection():
    like = likelihood()
    va = like.virtual
    _, w, _ = like.expected(TAG[None], 0)
    for v in np.flatnonzero(w[0, 1:] > 0):
        line = specular_path(va, like.reflectors, v, TAG)
        n = like.reflectors.normal[va.reflector[v, 0]]
        a, b = line[0] - line[1], line[2] - line[1]
        # equal angles with the wall's normal, on opposite sides of it
        np.testing.assert_allclose(abs(a @ n) / np.linalg.norm(a), abs(b @ n) / np.linalg.norm(b), atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(line[2] - va.position_m[v]),
                                   np.linalg.norm(a) + np.linalg.norm(b), rtol=1e-12)


def test_the_recording_shows_what_the_estimate_sees(tmp_path, rng):
    like = likelihood()
    va = like.virtual
    tau, w, _ = like.expected(TAG[None], 0)
    seen = np.flatnonzero(w[0, 1:] > 0)
    z = np.sort(np.r_[tau[0][w[0] > 0], 55e-9])  # every expected path, and one false alarm
    comps = MultipathComponents(np.zeros(len(z), np.int64), z, np.ones(len(z), complex), np.full(len(z), 0.05e-9),
                                np.full(len(z), np.nan), 1)
    path = tmp_path / "mpc.rrd"
    with open_recording(path) as rec:
        log_virtual_anchors(rec, va, ["A1"])
        for k in range(3):
            set_epoch(rec, k, 0.1 * k)
            log_multipath_epoch(rec, like, TAG, MultipathEpoch(comps, np.array([0])), ["A1"], 1.2)
    s = summarize_rrd(path)
    assert s["world/virtual_anchors/A1"]["static_rows"] == 1
    assert s["world/virtual_anchors/A1/visible"]["temporal_rows"] == 3
    assert s["world/associated_paths/A1"]["temporal_rows"] == 3
    everything = component_rows(path, "world/virtual_anchors/A1", "Points3D:positions")[0]
    assert len(everything) == int(va.reachable.sum())
    visible = component_rows(path, "world/virtual_anchors/A1/visible", "Points3D:positions")
    np.testing.assert_allclose(visible[0][:, :2], va.position_m[seen], atol=1e-6)
    assert len(seen) < len(va), "the inner wall hides no virtual anchor: the test shows nothing"
    strips = component_rows(path, "world/associated_paths/A1", "LineStrips3D:strips")[0]
    assert len(strips) == len(z) - 1, f"{len(strips)} paths for {len(z) - 1} components that are not clutter"
    for line in strips:  # every associated path starts at the anchor and ends at the estimate
        np.testing.assert_allclose(line[0], ANCHOR[0], atol=1e-5)
        np.testing.assert_allclose(line[-1], [*TAG, 1.2], atol=1e-5)


def test_a_component_is_associated_with_the_nearest_path_in_delay():
    like = likelihood()
    direct = np.linalg.norm(TAG - ANCHOR[0, :2]) / C
    lines, kinds = associated_paths(like, TAG, 0, np.array([direct + 0.05e-9, direct + 30e-9]))
    assert kinds == ["direct"], kinds  # the second is 30 ns from every path: clutter
    np.testing.assert_allclose(lines[0], [ANCHOR[0, :2], TAG])
