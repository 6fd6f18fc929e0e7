"""Multipath-assisted tracking in Rerun: the virtual anchors, those the estimate sees, the paths behind the components.

Entities (``world/...``, 3-D at the anchors' and the tag's heights):

* ``world/virtual_anchors/{anchor}`` — static: every virtual anchor of the anchor that is
  visible from somewhere, labelled with its wall;
* ``world/virtual_anchors/{anchor}/visible`` — per epoch: those visible from the estimate;
* ``world/associated_paths/{anchor}`` — per epoch: for each measured component of the
  anchor's CIR, the path anchor → specular point(s) → estimate of the expected component
  it is associated with (the nearest within ``gate_sigma`` σ in delay: the direct path in
  green, a reflection in yellow, its floor or ceiling image in orange); unassociated
  components (clutter) draw nothing.

Every function takes ``recording=``; :func:`log_multipath_epoch` logs at the current time
(:func:`raytrack.viz.tracking.set_epoch`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from raytrack.errors import InputError
from raytrack.tracking.mpc_likelihood import MultipathLikelihood
from raytrack.tracking.multipath import MultipathEpoch
from raytrack.tracking.virtual_anchors import VirtualAnchors, visibility
from raytrack.viz.recording import entity_path

VIRTUAL_COLOR = (150, 150, 150, 160)
VISIBLE_COLOR = (255, 200, 40, 255)
PATH_COLORS = {"direct": (60, 220, 90, 255), "reflection": (255, 200, 40, 255), "image": (255, 140, 40, 255)}


def log_virtual_anchors(recording: rr.RecordingStream, virtual: VirtualAnchors, anchor_ids: Sequence[str]) -> None:
    """Static: every reachable virtual anchor, ``world/virtual_anchors/{anchor}``, labelled ``wall N``."""
    ids = [str(a) for a in anchor_ids]
    if len(ids) != len(virtual.anchor_m):
        raise InputError(f"{len(ids)} anchor ids for {len(virtual.anchor_m)} anchors")
    for m, name in enumerate(ids):
        v = np.flatnonzero((virtual.anchor_index == m) & virtual.reachable)
        xyz = np.column_stack([virtual.position_m[v], np.full(len(v), virtual.anchor_m[m, 2])])
        labels = [f"wall {int(w)}" for w in virtual.wall_id[v, 0]]
        recording.log(entity_path("world", "virtual_anchors", name),
                      rr.Points3D(xyz.reshape(-1, 3), labels=labels, colors=VIRTUAL_COLOR, radii=0.08), static=True)


def specular_path(virtual: VirtualAnchors, refl, v: int, xy: np.ndarray) -> np.ndarray:
    """``(order + 2, 2)`` plan polyline anchor → specular point(s) → ``xy`` of virtual anchor ``v``."""
    cur = np.asarray(xy, dtype=np.float64).reshape(2)
    points = [cur]
    for k in range(int(virtual.order[v]) - 1, -1, -1):
        w, image = int(virtual.reflector[v, k]), virtual.images_m[v, k]
        h_i = (image - refl.origin_m[w]) @ refl.normal[w]
        h_c = (cur - refl.origin_m[w]) @ refl.normal[w]
        cur = image + h_i / (h_i - h_c) * (cur - image)  # where image → cur meets the wall's line
        points.append(cur)
    points.append(virtual.anchor_m[virtual.anchor_index[v], :2])
    return np.array(points[::-1])


def associated_paths(like: MultipathLikelihood, xy: np.ndarray, anchor: int, delay_s: np.ndarray,
                     sigma_s: np.ndarray | None = None, gate_sigma: float = 3.0) -> tuple[list[np.ndarray], list[str]]:
    """Plan polylines and kinds (``"direct"``, ``"reflection"``, ``"image"``) of the expected components
    the measured ``delay_s (L,)`` of ``anchor``'s CIR are associated with, seen from ``xy (2,)``."""
    p = np.asarray(xy, dtype=np.float64).reshape(1, 2)
    tau, w, extra = like.expected(p, anchor)
    va = like.virtual
    mine = np.flatnonzero((va.anchor_index == int(anchor)) & (va.reachable if like.mode == "hard" else True))
    plain = 1 + len(mine)  # expected()'s columns: direct, the VAs; then each vertical image of those
    z = np.asarray(delay_s, dtype=np.float64).reshape(-1)
    s = np.full(len(z), like.sigma_s) if sigma_s is None else np.where(np.isfinite(sigma_s), sigma_s, like.sigma_s)
    lines, kinds = [], []
    for zl, sl in zip(z, s):
        sigma = np.sqrt(sl**2 + extra[0] ** 2)
        score = np.where(w[0] > 0, np.abs(zl - tau[0]) / sigma, np.inf)
        c = int(np.argmin(score))
        if not score[c] <= gate_sigma:
            continue
        src = c % plain
        if src == 0:
            lines.append(np.vstack([va.anchor_m[int(anchor), :2], p[0]]))
        else:
            lines.append(specular_path(va, like.reflectors, int(mine[src - 1]), p[0]))
        kinds.append("image" if c >= plain else ("direct" if src == 0 else "reflection"))
    return lines, kinds


def log_multipath_epoch(recording: rr.RecordingStream, like: MultipathLikelihood, estimate_xy: np.ndarray,
                        epoch: MultipathEpoch, anchor_ids: Sequence[str], tag_height_m: float) -> None:
    """The virtual anchors visible from the estimate and the associated paths of each of the epoch's CIRs.

    Parameters
    ----------
    recording : rerun.RecordingStream
    like : MultipathLikelihood
        The filter's multipath term.
    estimate_xy : (2,) float64
    epoch : MultipathEpoch
    anchor_ids : sequence of str
        Of every anchor of ``like``.
    tag_height_m : float
    """
    ids = [str(a) for a in anchor_ids]
    va = like.virtual
    if len(ids) != len(va.anchor_m):
        raise InputError(f"{len(ids)} anchor ids for {len(va.anchor_m)} anchors")
    p = np.asarray(estimate_xy, dtype=np.float64).reshape(-1)[:2]
    if not np.all(np.isfinite(p)):
        raise InputError(f"estimate_xy must be finite, got {estimate_xy}")
    comps = epoch.components
    for c, m in enumerate(epoch.anchors):
        mine = np.flatnonzero((va.anchor_index == m) & va.reachable)
        seen = visibility(va.select(mine), like.reflectors, p[None], wall_map=like.wall_map).visible[0]
        xyz = np.column_stack([va.position_m[mine[seen]], np.full(int(seen.sum()), va.anchor_m[m, 2])])
        recording.log(entity_path("world", "virtual_anchors", ids[m], "visible"),
                      rr.Points3D(xyz.reshape(-1, 3), colors=VISIBLE_COLOR, radii=0.14))
        at = comps.cir_index == c
        lines, kinds = associated_paths(like, p, int(m), comps.delay_s[at], comps.delay_sigma_s[at])
        strips = []
        for line in lines:  # anchor at its height, the tag at its own; bounces between, linearly along the path
            length = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))]
            z = va.anchor_m[m, 2] + (tag_height_m - va.anchor_m[m, 2]) * length / max(length[-1], 1e-12)
            strips.append(np.column_stack([line, z]))
        recording.log(entity_path("world", "associated_paths", ids[m]),
                      rr.LineStrips3D(strips, colors=[PATH_COLORS[k] for k in kinds], radii=0.03))
