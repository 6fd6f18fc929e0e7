"""Stage 1 of the tracer: the tree of virtual sources (images) of a transmitter.

The image of a point x across the plane n·x = δ is (seed eqs. 5–7)

    x' = x − 2 (n·x − δ) n

and a path reflecting on surfaces s1, …, sk is a straight line from the k-th image to
the receiver, unfolded. Images depend only on the transmitter and the building, so the
tree is built once per transmitter and reused for every receiver batch.

Sequences that cannot be a physical path are pruned before any receiver is seen:
* the same surface twice in a row, or a surface coplanar with the previous one;
* a source on the back side of a one-sided (solid) face;
* a next surface with no part on the side the reflected ray travels into;
* a next surface entirely outside the beam from the image through the previous
  surface's aperture (separating-plane test on bounding rectangles; conservative).

The tree is bounded by ``max_images``. An order that would pass it is not dropped: its
images are ranked by a lower bound on the length of any path through them
(:func:`length_floor_m`), the nearest kept, and the tree records per order how many were
cut and the length below which the order is still complete (``complete_below_m``), so a
trace can say which orders may lack paths, and only paths longer than that.

An order too large even to enumerate (a city's: the parents times the surfaces past
:data:`MAX_PAIR_TESTS`) takes its sequences, and so do the orders above it, from rays
shot from the transmitter (:mod:`~raytrack.tracing.proposals`); the tree records it in
``rays`` and gives it ``complete_below_m = 0``: sampled, never called complete. The rays
are shot on a second thread while the order below is enumerated, when the growth of the
orders so far projects that they will be needed.
"""

from __future__ import annotations

import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from raytrack.tracing import proposals
from raytrack.tracing.beams import _reachable_pairs
from raytrack.tracing.proposals import ray_sequences
from raytrack.tracing.scene import TraceScene

MAX_PAIR_TESTS = 1 << 26
"""(image, surface) pairs past which an order is proposed by rays rather than enumerated:
~6.7·10^7, seconds of work (a furnished floor's order 2 stays well below it, a city's
order 3 is 10^9 and more)."""


@dataclass(frozen=True, slots=True)
class ImageTree:
    """Virtual sources of one transmitter, by reflection order.

    Attributes
    ----------
    tx_m : (3,) float64
    images : tuple of (N_k, k, 3) float64, k = 1..K
        Image chains: ``images[k-1][i, j]`` is the TX mirrored across the first j + 1
        surfaces of ``sequences[k-1][i]``; ``[:, -1]`` is the path's virtual source.
    sequences : tuple of (N_k, k) int64
        Surface indices in the order the path meets them (TX side first).
    cut : (K,) int64
        Images of each order generated and then left out because of ``max_images``.
    unexpanded : (K,) int64
        Images of order k − 1 whose children (order k) were never generated because the
        budget was spent on nearer ones (their children are not counted in ``cut``).
    complete_below_m : (K,) float64
        Every path of order k shorter than this has its image in the tree (``inf``: the
        order is complete). A cut keeps the images with the smallest lower bound on the
        length of any path through them (:func:`length_floor_m`), so what is missing is
        longer, and weaker, than this.
    max_images : int
        The budget the tree was built with.
    rays : (K,) int64 or None
        Rays that proposed the sequences of each order, 0 where the order was enumerated
        (:mod:`raytrack.tracing.proposals`); such an order's ``complete_below_m`` is 0.
    """

    tx_m: np.ndarray
    images: tuple
    sequences: tuple
    cut: np.ndarray
    unexpanded: np.ndarray
    complete_below_m: np.ndarray
    max_images: int
    rays: np.ndarray | None = None

    @property
    def max_order(self) -> int:
        return len(self.images)

    @property
    def count(self) -> int:
        return int(sum(len(i) for i in self.images))

    @property
    def complete(self) -> np.ndarray:
        """``(K,) bool``: no image of that order was left out."""
        return np.isinf(self.complete_below_m)

    @property
    def truncated_at(self) -> int | None:
        """The lowest order with images left out (None: complete)."""
        bad = np.flatnonzero(~self.complete)
        return int(bad[0]) + 1 if len(bad) else None


def mirror(points_m: np.ndarray, normal: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """Mirror ``(n, 3)`` points across planes ``normal · x = offset_m`` (``(n, 3)``, ``(n,)``)."""
    dist = np.einsum("ij,ij->i", points_m, normal) - offset_m
    return points_m - 2.0 * dist[:, None] * normal  # x' = x − 2(n·x − δ)n (seed eq. 5)


def _corners(scene: TraceScene) -> np.ndarray:
    """``(S, 4, 3)`` world corners of each surface's bounding rectangle, counter-clockwise in (u, v)."""
    s = scene.building.surfaces
    lo, hi = scene.uv_min, scene.uv_max
    uv = np.stack([lo, np.column_stack([hi[:, 0], lo[:, 1]]), hi, np.column_stack([lo[:, 0], hi[:, 1]])], axis=1)
    return s.origin_m[:, None, :] + uv[..., :1] * s.u_axis[:, None, :] + uv[..., 1:] * s.v_axis[:, None, :]


@dataclass(frozen=True, slots=True)
class _Bounds:
    """Per surface: bounding rectangle corners and its gap to the region receivers lie in."""

    corners: np.ndarray  # (S, 4, 3)
    gap_m: np.ndarray  # (S,) distance from the rectangle's axis-aligned box to the region


def _bounds(scene: TraceScene, region_m: np.ndarray) -> _Bounds:
    corners = _corners(scene)
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    sep = np.maximum(np.maximum(region_m[0] - hi, lo - region_m[1]), 0.0)
    return _Bounds(corners, np.linalg.norm(sep, axis=1))


def length_floor_m(scene: TraceScene, bounds: _Bounds, image_m: np.ndarray, surface: np.ndarray) -> np.ndarray:
    """A lower bound on the length of any path whose last image so far is ``image_m`` on ``surface``.

    The unfolded path runs from the image to its point p on the surface, then on to a
    receiver in the region: length >= |image − p| + |p − rx| >= dist(image, rect) +
    dist(rect's box, region), the rectangle being the surface polygon's bounding box.
    Later reflections only lengthen the rest (triangle inequality), so a child's floor
    is at least its parent's and the bound is taken cumulatively.

    Parameters
    ----------
    image_m : (n, 3) float64
    surface : (n,) int64
    """
    s = scene.building.surfaces
    rel = image_m - s.origin_m[surface]
    h = np.einsum("ij,ij->i", image_m, scene.normal[surface]) - scene.offset_m[surface]
    u = np.einsum("ij,ij->i", rel, s.u_axis[surface])
    v = np.einsum("ij,ij->i", rel, s.v_axis[surface])
    lo, hi = scene.uv_min[surface], scene.uv_max[surface]
    du = np.maximum(np.maximum(lo[:, 0] - u, u - hi[:, 0]), 0.0)
    dv = np.maximum(np.maximum(lo[:, 1] - v, v - hi[:, 1]), 0.0)
    floor = np.sqrt(h * h + du * du + dv * dv) + bounds.gap_m[surface]
    return floor * (1.0 - 1e-12)  # round-off never makes the bound exceed a true length


def _chain_floor(scene: TraceScene, bounds: _Bounds, chain: np.ndarray, seq: np.ndarray) -> np.ndarray:
    """``(n,)`` cumulative :func:`length_floor_m` of image chains ``(n, k, 3)``, ``(n, k)``."""
    out = np.zeros(len(seq))
    for j in range(seq.shape[1]):
        out = np.maximum(out, length_floor_m(scene, bounds, chain[:, j], seq[:, j]))
    return out


def _children(scene: TraceScene, bounds: _Bounds, chain: np.ndarray, seq: np.ndarray, rows: np.ndarray,
              tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Images one order up of the parents ``rows``: ``(parent row, sequence, chain)`` of each child."""
    n, off, two = scene.normal, scene.offset_m, scene.two_sided
    img = chain[rows, -1]
    last = seq[rows, -1]
    # Side of `last` the reflected ray travels into: where the source was, opposite the image.
    travel_front = np.einsum("ij,ij->i", img, n[last]) - off[last] < 0
    img = np.ascontiguousarray(img)
    # Reach (a corner of the next surface on the side travelled into, the image off its
    # plane) and the beam test, pair by pair in one compiled pass; the same verdicts as
    # masking the (m, S) tables and testing the beam of each surviving pair.
    ni, si = _reachable_pairs(img, last, travel_front, scene.front_has, scene.back_has, img @ n.T, off, two, tol,
                              np.ascontiguousarray(bounds.corners[last]), bounds.corners, 1e-9)
    node = rows[ni]
    new_seq = np.column_stack([seq[node], si]).astype(np.int64)
    new_img = mirror(img[ni], n[si], off[si])
    return node, new_seq, np.concatenate([chain[node], new_img[:, None, :]], axis=1)


def build_image_tree(scene: TraceScene, tx_m: np.ndarray, max_order: int, max_images: int = 2_000_000,
                     region_m: np.ndarray | None = None, max_pair_tests: int | None = None,
                     rays: int | None = None) -> ImageTree:
    """Images of ``tx_m`` up to ``max_order`` reflections, at most ``max_images`` of them.

    Parameters
    ----------
    scene : TraceScene
    tx_m : (3,) float64
    max_order : int
        0 gives an empty tree (LOS only).
    max_images : int
        Bound on the total number of images (they grow like S^k). Orders are built in
        turn; where one would pass the budget, its images with the smallest
        :func:`length_floor_m` are kept (parents expanded nearest first, stopping once
        no child of theirs could beat the kept ones), the rest are cut, and the tree
        records per order how many and which path lengths stay complete; a warning names
        them. Memory is about ``max_images × K × 3 × 8`` bytes plus one chunk.
    region_m : (2, 3) float64, optional
        Box the receivers lie in (default the building's bounds); only the completeness
        bound of a cut depends on it.
    max_pair_tests : int, optional
        Enumerating order k tests every (order k − 1 image, surface) pair. Past this many
        (a city: 10^4 surfaces), order k and every order above it take their sequences
        from ``rays`` rays shot from the TX instead (:mod:`raytrack.tracing.proposals`,
        Sionna RT's way), and the tree records them in ``rays``: their paths are exact but
        the set is sampled, never called complete. Order 1 is always enumerated.
    rays : int, optional
        Rays proposing those sequences (0: cut by ``max_images`` instead). Both default
        to the module's :data:`MAX_PAIR_TESTS` and :data:`~raytrack.tracing.proposals.RAYS`
        as they are at the call.
    """
    tx_m = np.asarray(tx_m, dtype=np.float64)
    max_pair_tests = MAX_PAIR_TESTS if max_pair_tests is None else int(max_pair_tests)
    rays = proposals.RAYS if rays is None else int(rays)
    region = np.asarray(scene.building.bounds_m if region_m is None else region_m, dtype=np.float64)
    n, off, two = scene.normal, scene.offset_m, scene.two_sided
    S = scene.num_surfaces
    tol = 1e-9 * scene.scale_m
    bounds = _bounds(scene, region)
    K = max_order
    images: list[np.ndarray] = []
    sequences: list[np.ndarray] = []
    cut = np.zeros(K, dtype=np.int64)
    unexpanded = np.zeros(K, dtype=np.int64)
    below = np.full(K, np.inf)
    floors: list[np.ndarray | None] = []  # cumulative length floors, once a cut needs them
    left = int(max_images)
    chunk = max(1, 4_000_000 // max(S, 1))
    by_rays = np.zeros(K, dtype=np.int64)
    proposed: tuple[np.ndarray, ...] | None = None
    shooting = None
    stop = threading.Event()
    for k in range(1, K + 1):
        if shooting is None and proposed is None and rays > 0 and k < K:
            # If the next order will likely need rays (its pairs projected from this order's
            # growth: N_k ≈ N_{k-1}² / N_{k-2}, N_1 ≈ S), shoot them on a second core while this
            # order is enumerated (the compiled pair test releases the GIL); stopped if unused.
            n1 = len(images[-1]) if k > 1 else 1
            n2 = len(images[-2]) if k > 2 else 1
            projected = S if k == 1 else n1 * n1 / max(n2, 1)
            if projected * S > max_pair_tests:
                pool = ThreadPoolExecutor(max_workers=1)
                shooting = pool.submit(ray_sequences, scene, tx_m, K, rays, stop)
                pool.shutdown(wait=False)
        if k > 1 and rays > 0 and (proposed is not None or len(images[-1]) * S > max_pair_tests):
            if proposed is None:
                proposed = shooting.result() if shooting is not None else ray_sequences(scene, tx_m, K, rays)
            seq = proposed[k - 1]
            chain = _mirror_chains(scene, tx_m, seq)
            by_rays[k - 1] = rays
            below[k - 1] = 0.0  # nothing guaranteed: sampled, whatever the length
            floor = None
            if len(seq) > left:
                floor = _chain_floor(scene, bounds, chain, seq)
                seq, chain, floor, cut[k - 1], _ = _keep_nearest(seq, chain, floor, left, np.inf)
            left -= len(seq)
            images.append(chain)
            sequences.append(seq)
            floors.append(floor)
            continue
        if k > 1 and len(images[-1]) == 0:  # no image of this order: none of a higher order either
            images.append(np.zeros((0, k, 3)))
            sequences.append(np.zeros((0, k), dtype=np.int64))
            floors.append(np.zeros(0))
            below[k - 1] = below[k - 2]
            continue
        if k == 1:
            d_tx = n @ tx_m - off
            ok = np.where(two, np.abs(d_tx) > tol, d_tx > tol)  # TX must face a one-sided surface
            seq = np.flatnonzero(ok)[:, None].astype(np.int64)
            chain = mirror(np.broadcast_to(tx_m, (len(seq), 3)), n[seq[:, 0]], off[seq[:, 0]])[:, None, :]
            floor = None
            if len(seq) > left:
                floor = _chain_floor(scene, bounds, chain, seq)
                seq, chain, floor, cut[0], below[0] = _keep_nearest(seq, chain, floor, left, np.inf)
        else:
            prev_chain, prev_seq = images[-1], sequences[-1]
            below[k - 1] = below[k - 2]  # a path missing one order down is missing its children too
            parts: list[tuple[np.ndarray, np.ndarray]] = []
            count = 0
            rows = np.arange(len(prev_seq))
            done = 0
            if np.isinf(below[k - 2]):  # nothing cut yet: plain enumeration in tree order
                while done < len(rows) and count <= left:
                    _, sq, ch = _children(scene, bounds, prev_chain, prev_seq, rows[done:done + chunk], tol)
                    parts.append((sq, ch))
                    count += len(sq)
                    done += chunk
            if done >= len(rows) and count <= left:
                seq = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, k), dtype=np.int64)
                chain = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, k, 3))
                floor = None
            else:
                seq, chain, floor, cut[k - 1], unexpanded[k - 1], below[k - 1] = _budgeted_order(
                    scene, bounds, prev_chain, prev_seq, floors[-1], parts, rows[done:], left, below[k - 1], chunk,
                    tol)
        left -= len(seq)
        images.append(chain)
        sequences.append(seq)
        floors.append(floor)
    if shooting is not None and proposed is None:  # not needed after all: stopped within a batch
        stop.set()
        shooting.result()
    if (np.isfinite(below) & (by_rays == 0)).any():
        lines = [f"order {k + 1}: {len(images[k])} images kept, {cut[k]} cut"
                 + (f", {unexpanded[k]} images of order {k} not expanded" if unexpanded[k] else "")
                 + f"; paths longer than {below[k]:.3f} m may be missing"
                 for k in range(K) if np.isfinite(below[k]) and by_rays[k] == 0]
        warnings.warn(f"image-source tree past max_images={max_images}: " + "; ".join(lines)
                      + " (raise max_images or lower max_order)", stacklevel=2)
    if by_rays.any():
        first = int(np.flatnonzero(by_rays)[0]) + 1
        which = f"order {K}" if first == K else f"orders {first}-{K}"
        count = sum(len(images[k]) for k in range(first - 1, K))
        warnings.warn(f"{which} too large to enumerate ({S} surfaces): their {count} surface sequences were "
                      f"proposed by {rays} rays from the transmitter; a path no ray followed may be missing",
                      stacklevel=2)
    return ImageTree(tx_m=tx_m, images=tuple(images), sequences=tuple(sequences), cut=cut, unexpanded=unexpanded,
                     complete_below_m=below, max_images=int(max_images), rays=by_rays)


def _mirror_chains(scene: TraceScene, tx_m: np.ndarray, seq: np.ndarray) -> np.ndarray:
    """``(n, k, 3)`` image chains of surface sequences ``(n, k)``: the TX mirrored across each in turn."""
    n, k = seq.shape
    chain = np.empty((n, k, 3))
    prev = np.broadcast_to(np.asarray(tx_m, dtype=np.float64), (n, 3))
    for j in range(k):
        prev = chain[:, j] = mirror(prev, scene.normal[seq[:, j]], scene.offset_m[seq[:, j]])
    return chain


def _keep_nearest(seq, chain, floor, budget, below):
    """The ``budget`` rows of smallest ``floor`` (in tree order), the number cut and the new bound."""
    if len(seq) <= budget:
        return seq, chain, floor, 0, below
    part = np.argpartition(floor, budget)  # budget < len: the cut side is never empty
    keep, drop = np.sort(part[:budget]), part[budget:]
    return seq[keep], chain[keep], floor[keep], len(drop), min(below, float(floor[drop].min()))


def _budgeted_order(scene, bounds, prev_chain, prev_seq, prev_floor, parts, rows, budget, below, chunk, tol):
    """One order under a budget: parents nearest first, the children of smallest floor kept.

    ``parts`` are children already generated (of parents not in ``rows``); returns
    ``(seq, chain, floor, cut, unexpanded, complete_below_m)``.
    """
    if prev_floor is None:
        prev_floor = _chain_floor(scene, bounds, prev_chain, prev_seq)
    k = prev_seq.shape[1] + 1
    seq = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, k), dtype=np.int64)
    chain = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, k, 3))
    floor = _chain_floor(scene, bounds, chain, seq)
    seq, chain, floor, cut, below = _keep_nearest(seq, chain, floor, budget, below)
    rows = rows[np.argsort(prev_floor[rows], kind="stable")]
    done = 0
    while done < len(rows):
        # Children's floors are at least their parent's: once the kept set is full and the
        # next parent's floor reaches its largest, no remaining child can enter it.
        if len(seq) >= budget and (budget == 0 or prev_floor[rows[done]] >= floor.max()):
            break
        node, sq, ch = _children(scene, bounds, prev_chain, prev_seq, rows[done:done + chunk], tol)
        fl = np.maximum(prev_floor[node], length_floor_m(scene, bounds, ch[:, -1], sq[:, -1]))
        seq, chain, floor = np.concatenate([seq, sq]), np.concatenate([chain, ch]), np.concatenate([floor, fl])
        seq, chain, floor, c, below = _keep_nearest(seq, chain, floor, budget, below)
        cut += c
        done += chunk
    unexpanded = len(rows) - min(done, len(rows))
    if unexpanded:
        below = min(below, float(prev_floor[rows[done]]))
    order = np.lexsort(seq.T[::-1])  # tree order: by sequence
    return seq[order], chain[order], floor[order], cut, unexpanded, below
