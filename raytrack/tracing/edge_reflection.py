"""Second-order paths through an edge: one specular reflection before or after the diffraction.

By the image method, for every reflecting surface σ and wedge:

* **reflection first**, TX → R → Q → RX: the transmitter mirrored in σ's plane, TX', is the
  source the edge sees (the reflection unfolds TX → R → Q into the straight line TX' → Q),
  so Q is Keller's point of TX' and RX on the edge (:mod:`raytrack.tracing.diffraction`),
  and R is where TX' → Q crosses the plane;
* **diffraction first**, TX → Q → R → RX: the same with the receiver mirrored, RX', and R
  on Q → RX'.

A candidate is kept only if the edge sees both (unfolded) ends in its exterior angle, Q
lies on the edge segment and on the reflecting side of σ (the side of the real TX, or RX),
R lies inside σ's polygon, every leg is at least ``min_segment_m`` long, and all three
legs are clear (walls are opaque to these paths, as to the first-order diffracted ones).
σ's plane must not contain the edge (a wedge's own faces: that reflection is the UTD
coefficient's D₃, D₄ terms already).

Field: the plane reflection keeps the wavefront's curvature about the image, so UTD's
spreading takes the unfolded lengths s' = |Q − TX'| (or s = |RX' − Q|); the world-frame
operators compose as D ∘ J_R (reflection first) or J_R ∘ D
(:func:`raytrack.em.utd.diffraction_dyad`, :func:`raytrack.em.jones.reflection_dyad`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.em.antenna import direction_to_angles, get_pattern
from raytrack.em.interactions import DIFFRACTION, REFLECTION
from raytrack.em.jones import path_gain, reflection_dyad
from raytrack.em.scattering import specular_factor
from raytrack.em.utd import diffraction_dyad, to_path_basis
from raytrack.materials import material_table
from raytrack.tracing.diffraction import edge_cylindrical
from raytrack.tracing.images import mirror
from raytrack.tracing.occlusion import segments_clear
from raytrack.tracing.paths import Paths
from raytrack.tracing.scene import TraceScene
from raytrack.tracing.wedges import Wedges

_ANGLE_TOL_RAD = 1e-9  # as the first-order stage: an end on a face's plane sees no edge


@dataclass(frozen=True, slots=True)
class EdgeReflectionPoints:
    """Geometry of reflection–diffraction paths (before the field stage).

    Attributes
    ----------
    wedge, surface, rx_index : (N,) int64
        The diffracting wedge, the reflecting surface and the receiver.
    edge_point_m, reflection_point_m : (N, 3) float64
        Q on the edge and R on the surface.
    reflect_first : (N,) bool
        TX → R → Q → RX (True) or TX → Q → R → RX.
    """

    wedge: np.ndarray
    surface: np.ndarray
    rx_index: np.ndarray
    edge_point_m: np.ndarray
    reflection_point_m: np.ndarray
    reflect_first: np.ndarray

    def __len__(self) -> int:
        return int(len(self.wedge))


@dataclass(frozen=True, slots=True)
class _Mirror:
    """One reflecting side of one surface σ, and what every candidate of a trace shares."""

    scene: TraceScene
    wedges: Wedges
    surface: int
    sign: float  # +1: σ's normal side, −1: its back (thin surfaces only)
    tx_m: np.ndarray
    rx_m: np.ndarray
    reflect_first: bool
    min_segment_m: float
    tol_m: float


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _mirror(points_m: np.ndarray, normal: np.ndarray, offset_m: float) -> np.ndarray:
    """The image of ``(k, 3)`` points in the one plane ``normal · x = offset_m`` (:func:`images.mirror`)."""
    k = len(points_m)
    return mirror(points_m, np.broadcast_to(normal, (k, 3)), np.full(k, offset_m))


def find_edge_reflections(scene: TraceScene, wedges: Wedges, tx_m: np.ndarray, rx_m: np.ndarray,
                          min_segment_m: float = 1e-3, chunk: int = 1_000_000) -> EdgeReflectionPoints:
    """Every valid reflection → diffraction and diffraction → reflection path (module doc).

    Parameters
    ----------
    scene : TraceScene
    wedges : Wedges
    tx_m : (3,) float64
    rx_m : (R, 3) float64
    min_segment_m : float
    chunk : int
        Candidate (wedge, receiver) pairs per batch, per surface.
    """
    tx = np.asarray(tx_m, dtype=np.float64).reshape(3)
    rx = np.asarray(rx_m, dtype=np.float64).reshape(-1, 3)
    n, off, two = scene.normal, scene.offset_m, scene.two_sided
    tol = 1e-9 * scene.scale_m
    parts: list[tuple[np.ndarray, ...]] = []
    if not len(wedges) or not len(rx):
        return _points(parts)
    ends_side = np.stack([wedges.origin_m, wedges.end_m], axis=1) @ n.T - off  # (E, 2, S)
    t_tx, rho_tx, phi_tx = (c[0] for c in edge_cylindrical(wedges, tx[None]))
    tx_sees = _sees(wedges.n, rho_tx, phi_tx, min_segment_m)  # diffraction first: the real TX's wedges
    side_tx = tx @ n.T - off
    side_rx = rx @ n.T - off  # (R, S)
    for s in range(scene.num_surfaces):
        off_plane = np.abs(ends_side[:, :, s]).max(axis=1) > tol  # σ's plane does not hold the edge
        for sign in (1.0, -1.0) if two[s] else (1.0,):  # a solid's face reflects on its normal side only
            reach = off_plane & ((sign * ends_side[:, :, s]).max(axis=1) > tol)  # part of the edge on that side
            if sign * side_tx[s] > tol:  # reflection first: TX's image is the source
                image = _mirror(tx[None], n[s], off[s])
                w = np.flatnonzero(reach)
                w = w[_through_box(scene, s, sign, image[0], wedges, w, tol)]
                t_i, rho_i, phi_i = (c[0] for c in edge_cylindrical(wedges.select(w), image))
                seen = _sees(wedges.n[w], rho_i, phi_i, min_segment_m)
                side = _Mirror(scene, wedges, s, sign, tx, rx, True, min_segment_m, tol)
                parts += _pairs(side, w[seen], (t_i[seen], rho_i[seen]), np.arange(len(rx)), rx, image[0], chunk)
            w = np.flatnonzero(reach & tx_sees)  # diffraction first: the receivers' images are the observers
            r_side = np.flatnonzero(sign * side_rx[:, s] > tol)
            if len(w) and len(r_side):
                side = _Mirror(scene, wedges, s, sign, tx, rx, False, min_segment_m, tol)
                parts += _pairs(side, w, (t_tx[w], rho_tx[w]), r_side, _mirror(rx[r_side], n[s], off[s]), tx, chunk)
    return _points(parts)


def _through_box(scene: TraceScene, s: int, sign: float, image_m: np.ndarray, wedges: Wedges, w: np.ndarray,
                 tol: float) -> np.ndarray:
    """``(|w|,)`` bool: some point Q of the edge on σ's reflecting side is seen from ``image_m`` (the TX
    mirrored in σ) through σ's (u, v) box — a necessary condition of a reflection-first path via σ.

    Along the edge Q(t) = O + t ê the crossing R(t) of the line image → Q(t) with σ's plane has
    coordinates (N_u(t)/D(t), N_v(t)/D(t)), N and D linear in t, and D = d_image − d_Q(t) keeps one
    sign while Q stays on the reflecting side; so each bound of the box, like the side itself, is
    one linear inequality in t, and the edge passes iff their intersection with [0, length] is
    not empty. Exact for the box: the polygon inside it is tested per path later.
    """
    if not len(w):
        return np.zeros(0, dtype=bool)
    axes, base = _plane_frame(scene, s)
    a = image_m @ axes.T - base  # the image's (d, u, v); sign · d_a < 0
    q0 = wedges.origin_m[w] @ axes.T - base  # Q(t) = q0 + t q1 in (d, u, v)
    q1 = wedges.edge[w] @ axes.T
    # R = a + f (Q − a), f = d_a / (d_a − d_Q):  D·R_uv = d_a Q_uv − d_Q a_uv  with D = d_a − d_Q
    d0, d1 = a[0] - q0[:, 0], -q1[:, 0]  # D(t) = d0 + d1 t, sign · D < 0 on the reflecting side
    lo = np.zeros(len(w))
    hi = wedges.length_m[w].astype(np.float64).copy()

    def keep_where(c0: np.ndarray, c1: np.ndarray) -> None:
        """Narrow [lo, hi] to c0 + c1 t >= 0."""
        with np.errstate(divide="ignore", invalid="ignore"):
            root = -c0 / c1
        up = c1 > 0
        lo[up] = np.maximum(lo[up], root[up])
        down = c1 < 0
        hi[down] = np.minimum(hi[down], root[down])
        flat = c1 == 0
        hi[flat & (c0 < 0)] = -np.inf

    keep_where(sign * q0[:, 0] - tol, sign * q1[:, 0])  # Q on the reflecting side
    uv_lo, uv_hi = scene.uv_min[s] - tol, scene.uv_max[s] + tol
    for k in (1, 2):
        n0 = a[0] * q0[:, k] - q0[:, 0] * a[k]  # D·R_k = n0 + n1 t
        n1 = a[0] * q1[:, k] - q1[:, 0] * a[k]
        g = -sign  # sign of D on the reflecting side: multiply through by it
        keep_where(g * (n0 - uv_lo[k - 1] * d0), g * (n1 - uv_lo[k - 1] * d1))  # R_k >= lo
        keep_where(g * (uv_hi[k - 1] * d0 - n0), g * (uv_hi[k - 1] * d1 - n1))  # R_k <= hi
    return lo <= hi + tol


def _plane_frame(scene: TraceScene, s: int) -> tuple[np.ndarray, np.ndarray]:
    """σ's plane and polygon frame: ``x @ axes.T - base`` is a point's (signed distance d, u, v)."""
    bs = scene.building.surfaces
    axes = np.stack([scene.normal[s], bs.u_axis[s], bs.v_axis[s]])  # (3, 3): d, u, v
    base = np.array([scene.offset_m[s], bs.origin_m[s] @ bs.u_axis[s], bs.origin_m[s] @ bs.v_axis[s]])
    return axes, base


def _sees(n: np.ndarray, rho: np.ndarray, phi: np.ndarray, min_segment_m: float) -> np.ndarray:
    """A point off the edge, strictly inside the wedge's exterior angle 0 < φ < nπ."""
    return (rho >= min_segment_m) & (phi > _ANGLE_TOL_RAD) & (phi < n * np.pi - _ANGLE_TOL_RAD)


def _points(parts: list[tuple[np.ndarray, ...]]) -> EdgeReflectionPoints:
    if not parts:
        z = np.zeros(0, dtype=np.int64)
        return EdgeReflectionPoints(z, z, z, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool))
    cols = [np.concatenate(c) for c in zip(*parts)]
    return EdgeReflectionPoints(*cols)


def _pairs(side: _Mirror, w: np.ndarray, fixed: tuple[np.ndarray, np.ndarray], rxi: np.ndarray, far_m: np.ndarray,
           source_m: np.ndarray, chunk: int) -> list[tuple[np.ndarray, ...]]:
    """Keller points of the (unfolded) source ``source_m`` and the points ``far_m`` (receivers ``rxi``, or
    their images) on the wedges ``w``, as (receiver, wedge) matrices; then :func:`_validate` the survivors.

    ``fixed`` is the source's (position along the edge, distance from it) per wedge of ``w``.
    """
    if not len(w) or not len(rxi):
        return []
    scene, s, sign, tol, min_segment_m = side.scene, side.surface, side.sign, side.tol_m, side.min_segment_m
    reflect_first = side.reflect_first
    sub = side.wedges.select(w)
    t_a, rho_a = fixed
    # σ's plane (signed distance d) and polygon frame (u, v), each linear along the edges:
    # Q's are origin + t ê, so the side and box tests below run on (receiver, wedge) matrices.
    axes, base = _plane_frame(scene, s)
    at_origin = sub.origin_m @ axes.T - base  # (|w|, 3)
    along = sub.edge @ axes.T
    lo_uv, hi_uv = scene.uv_min[s] - tol, scene.uv_max[s] + tol
    out = []
    step = max(1, chunk // len(w))
    for lo in range(0, len(rxi), step):
        far = far_m[lo:lo + step]
        t_b, rho_b, phi_b = edge_cylindrical(sub, far)
        t_q = (t_a * rho_b + t_b * rho_a) / (rho_a + rho_b)  # the unfolded straight line (ρ_a > 0 here)
        ok = _sees(sub.n, rho_b, phi_b, min_segment_m) & (t_q >= -tol) & (t_q <= sub.length_m + tol)
        t_c = np.clip(t_q, 0.0, sub.length_m)
        q_duv = at_origin[None] + t_c[..., None] * along[None]  # (r, |w|, 3)
        ok &= sign * q_duv[..., 0] > tol  # Q on the reflecting side
        # R on the unfolded leg: source → Q (reflection first) or Q → far image; inside σ's box.
        end = (source_m @ axes.T - base)[None, None] if reflect_first else (far @ axes.T - base)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            f = q_duv[..., 0] / (q_duv[..., 0] - end[..., 0])  # fraction from Q towards the other end
        r_uv = q_duv[..., 1:] + f[..., None] * (end[..., 1:] - q_duv[..., 1:])
        ok &= np.all((r_uv >= lo_uv) & (r_uv <= hi_uv), axis=-1)
        r, j = np.nonzero(ok)
        q = sub.origin_m[j] + np.clip(t_q[r, j], 0.0, sub.length_m[j])[:, None] * sub.edge[j]
        out.append(_validate(side, w[j], rxi[lo + r], q, source_m, far_m[lo + r]))
    return out


def _validate(side: _Mirror, w: np.ndarray, rxi: np.ndarray, q: np.ndarray, source_m: np.ndarray,
              far_m: np.ndarray) -> tuple[np.ndarray, ...]:
    """Q on the reflecting side, R inside σ, legs long enough and clear: the surviving paths' columns."""
    scene, wedges, s, sign, tol = side.scene, side.wedges, side.surface, side.sign, side.tol_m
    tx, rx, reflect_first, min_segment_m = side.tx_m, side.rx_m, side.reflect_first, side.min_segment_m
    normal, offset = scene.normal[s], scene.offset_m[s]
    d_q = q @ normal - offset
    front = sign * d_q > tol  # Q on the reflecting side, where the real TX (or RX) is
    w, rxi, q, d_q, far_m = w[front], rxi[front], q[front], d_q[front], far_m[front]
    # R where the unfolded leg crosses the plane: TX' → Q, or Q → RX'.
    if reflect_first:
        d_a = source_m @ normal - offset
        r = source_m + (d_a / (d_a - d_q))[:, None] * (q - source_m)
    else:
        d_b = far_m @ normal - offset
        r = q + (d_q / (d_q - d_b))[:, None] * (far_m - q)
    surf = np.full(len(w), s, dtype=np.int64)
    inside = scene.contains(surf, r)
    w, rxi, q, r, surf = w[inside], rxi[inside], q[inside], r[inside], surf[inside]
    far = rx[rxi]
    txs = np.broadcast_to(tx, q.shape)
    verts = [txs, r, q, far] if reflect_first else [txs, q, r, far]
    long_enough = np.all([np.linalg.norm(verts[i + 1] - verts[i], axis=1) >= min_segment_m for i in range(3)], axis=0)
    w, rxi, q, r, surf, far, txs = (x[long_enough] for x in (w, rxi, q, r, surf, far, txs))
    s0, sn = wedges.surface0[w], wedges.surfacen[w]
    # The leg between R and Q may graze a wedge face near Q: skip the face it is most nearly in.
    leg = _unit(q - r)
    graze = np.where(np.abs(np.einsum("ij,ij->i", leg, wedges.normal0[w]))
                     <= np.abs(np.einsum("ij,ij->i", leg, wedges.normaln[w])), s0, sn)
    none = np.full(len(w), -1, dtype=np.int64)
    if reflect_first:  # the receiver's leg first (it fails most often)
        legs = [(q, far, s0, sn), (r, q, surf, graze), (txs, r, none, surf)]
    else:
        legs = [(r, far, surf, none), (q, r, graze, surf), (txs, q, s0, sn)]
    keep = np.arange(len(w))
    for pa, pb, sa, sb in legs:
        keep = keep[segments_clear(scene, pa[keep], pb[keep], sa[keep], sb[keep])]
    return (w[keep], surf[keep], rxi[keep], q[keep], r[keep], np.full(len(keep), reflect_first))


def edge_reflection_paths(scene: TraceScene, wedges: Wedges, points: EdgeReflectionPoints, tx_m: np.ndarray,
                          rx_m: np.ndarray, frequency_hz: float, config) -> Paths:
    """:class:`Paths` (width 2, order 2, sorted by receiver then delay) of reflection–diffraction points.

    ``config`` is the :class:`~raytrack.tracing.tracer.TraceConfig` (antennas,
    polarisations, ``slab``). ``virtual_tx_m`` is the TX unfolded onto the last leg's line
    (``length_m == |rx − virtual_tx_m|``), ``reflection_residual_rad`` the larger of the law
    of reflection's residual at R and the law of edge diffraction's at Q.
    """
    tx = np.asarray(tx_m, dtype=np.float64).reshape(3)
    rx = np.asarray(rx_m, dtype=np.float64).reshape(-1, 3)
    N = len(points)
    if N == 0:
        return Paths.empty(tx, rx, frequency_hz, 2)
    b = scene.building
    table = material_table(b.materials, frequency_hz)
    w, q, r, first = points.wedge, points.edge_point_m, points.reflection_point_m, points.reflect_first
    far = rx[points.rx_index]
    # Polyline TX → p1 → p2 → RX, the edge being p2 (reflection first) or p1.
    p1 = np.where(first[:, None], r, q)
    p2 = np.where(first[:, None], q, r)
    legs = [p1 - tx, p2 - p1, far - p2]
    lens = [np.linalg.norm(v, axis=1) for v in legs]
    dirs = [v / n[:, None] for v, n in zip(legs, lens)]
    length = lens[0] + lens[1] + lens[2]
    s_in = np.where(first[:, None], dirs[1], dirs[0])  # the rays at Q
    s_out = np.where(first[:, None], dirs[2], dirs[1])
    s_prime = np.where(first, lens[0] + lens[1], lens[0])  # unfolded about the plane
    s_q = np.where(first, lens[2], lens[1] + lens[2])
    m0, mn = wedges.material0[w], wedges.materialn[w]
    thick = b.surfaces.thickness_m
    dyad = diffraction_dyad(s_in, s_out, s_prime, s_q, wedges.edge[w], wedges.tangent0[w], wedges.normal0[w],
                            wedges.normaln[w], wedges.n[w], (table["eta"][m0], table["eta"][mn]),
                            (thick[wedges.surface0[w]], thick[wedges.surfacen[w]]), frequency_hz, slab=config.slab)
    m_r = b.surfaces.material_index[points.surface]
    k_at_r = np.where(first[:, None], dirs[0], dirs[1])  # the ray arriving at R
    refl = reflection_dyad(k_at_r, scene.normal[points.surface], table["eta"][m_r], thick[points.surface],
                           frequency_hz, slab=config.slab)
    if config.scattering:  # a rough wall keeps √(1 − S²) of the specular amplitude, as the specular paths do
        rough = config.scattering_coefficients(table["scattering_coefficient"])
        refl = refl * specular_factor(rough)[m_r][:, None, None]
    operator = np.where(first[:, None, None], dyad @ refl, refl @ dyad)  # D ∘ J_R or J_R ∘ D
    transfer = to_path_basis(operator, dirs[0], dirs[2])
    gain = path_gain(transfer, dirs[0], dirs[2], get_pattern(config.tx_antenna, config.tx_polarization),
                     get_pattern(config.rx_antenna, config.rx_polarization))
    e = wedges.edge[w]
    keller = np.abs(np.arccos(np.clip(np.einsum("ij,ij->i", s_in, e), -1, 1))
                    - np.arccos(np.clip(np.einsum("ij,ij->i", s_out, e), -1, 1)))
    nr = scene.normal[points.surface]
    k_after_r = np.where(first[:, None], dirs[1], dirs[2])
    mirror_law = np.abs(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", k_at_r, nr)), 0, 1))
                        - np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", k_after_r, nr)), 0, 1)))
    kinds = np.where(first[:, None], [REFLECTION, DIFFRACTION], [DIFFRACTION, REFLECTION]).astype(np.int8)
    surfaces = np.where(first[:, None], np.column_stack([points.surface, wedges.surface0[w]]),
                        np.column_stack([wedges.surface0[w], points.surface])).astype(np.int64)
    materials = np.where(first[:, None], np.column_stack([m_r, m0]), np.column_stack([m0, m_r])).astype(np.int64)
    th_d, ph_d = direction_to_angles(dirs[0])
    th_a, ph_a = direction_to_angles(-dirs[2])
    paths = Paths(
        tx_m=tx, rx_m=rx, frequency_hz=float(frequency_hz), rx_index=points.rx_index.astype(np.int64),
        order=np.full(N, 2, dtype=np.int64), interaction=kinds, surface=surfaces, material=materials,
        vertices_m=np.stack([p1, p2], axis=1), length_m=length, delay_s=length / SPEED_OF_LIGHT_M_S,
        excess_delay_s=np.zeros(N), gain=gain, transfer=transfer, aod_theta_rad=th_d, aod_phi_rad=ph_d,
        aoa_theta_rad=th_a, aoa_phi_rad=ph_a, los=np.zeros(N, dtype=bool), num_transmissions=np.zeros(N, np.int64),
        virtual_tx_m=far - length[:, None] * dirs[2], delay_gradient_s_m=dirs[2] / SPEED_OF_LIGHT_M_S,
        reflection_residual_rad=np.maximum(keller, mirror_law),
    )
    return paths.sorted()
