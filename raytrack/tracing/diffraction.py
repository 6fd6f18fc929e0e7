"""First-order edge diffraction: TX → diffraction point on a wedge → RX, as :class:`Paths`.

Stages, each vectorised over (wedge, receiver) pairs:

1. *Keller's cone.* On the line of a straight edge the diffraction point Q is where the
   incident and diffracted rays make equal angles with the edge. Unfolding the two rays
   about the edge into one plane makes them one straight line, so with t the position
   along the edge and ρ the distance from it,

       (t_Q − t_TX) / ρ_TX = (t_RX − t_Q) / ρ_RX   ⇒   t_Q = (t_TX ρ_RX + t_RX ρ_TX) / (ρ_TX + ρ_RX),

   exact, no iteration. Q is kept only on the edge segment.
2. *Visibility.* TX and RX must both lie in the wedge's exterior (air) angle,
   0 < φ', φ < nπ, away from the edge by ``min_segment_m``.
3. *Occlusion.* Both legs TX → Q and Q → RX must be clear, by the specular stage's
   :func:`~raytrack.tracing.occlusion.segments_clear`. Q lies on the planes of both wedge
   faces: a straight leg leaving it cannot meet either plane again, so both are passed as
   the leg's own surfaces (hits on them are round-off).
4. *Field.* :func:`raytrack.em.utd.diffraction_transfer` (UTD with Luebbers' lossy faces)
   and the antenna patterns, in the conventions of the specular paths.

Only the diffraction point Q is an interaction (``DIFFRACTION``, surface and material of
the 0-face); walls are opaque to these paths.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.em.antenna import direction_to_angles, get_pattern
from raytrack.em.interactions import InteractionType
from raytrack.em.jones import path_gain
from raytrack.em.utd import diffraction_transfer
from raytrack.errors import InputError
from raytrack.geometry.building import Building
from raytrack.materials import material_table
from raytrack.tracing.occlusion import segments_clear
from raytrack.tracing.paths import Paths
from raytrack.tracing.scene import TraceScene, build_trace_scene
from raytrack.tracing.tracer import TraceConfig
from raytrack.tracing.wedges import Wedges, wedges_of

_ANGLE_TOL_RAD = 1e-9  # a point within this of a face's plane (φ = 0 or nπ) is on the face: no diffraction


@dataclass(frozen=True, slots=True)
class DiffractionPoints:
    """Geometry of first-order diffracted paths (before the field stage).

    Attributes
    ----------
    wedge : (N,) int64
        Index into the :class:`~raytrack.tracing.wedges.Wedges` searched.
    rx_index : (N,) int64
    point_m : (N, 3) float64
        Diffraction point Q on the edge.
    s_prime_m, s_m : (N,) float64
        |Q − TX| and |RX − Q|.
    """

    wedge: np.ndarray
    rx_index: np.ndarray
    point_m: np.ndarray
    s_prime_m: np.ndarray
    s_m: np.ndarray

    def __len__(self) -> int:
        return int(len(self.wedge))


def find_diffraction_points(scene: TraceScene, wedges: Wedges, tx_m: np.ndarray, rx_m: np.ndarray,
                            min_segment_m: float = 1e-3, chunk: int = 1_000_000) -> DiffractionPoints:
    """Every valid first-order diffraction point of every (wedge, receiver) pair.

    Parameters
    ----------
    scene : TraceScene
    wedges : Wedges
        Usually :func:`~raytrack.tracing.wedges.wedges_of` ``(scene)``.
    tx_m : (3,) float64
    rx_m : (R, 3) float64
    min_segment_m : float
        Legs shorter than this, and TX/RX closer than this to the edge, are degenerate.
    chunk : int
        (wedge, receiver) pairs per batch.

    Returns
    -------
    DiffractionPoints, receiver-major (then wedge) order.
    """
    tx = np.asarray(tx_m, dtype=np.float64).reshape(3)
    rx = np.asarray(rx_m, dtype=np.float64).reshape(-1, 3)
    E, R = len(wedges), len(rx)
    parts: list[tuple[np.ndarray, ...]] = []
    if E and R:
        # The TX side is per wedge: wedges that TX cannot see are dropped before any receiver.
        t_a, rho_a, phi_a = edge_cylindrical(wedges, tx[None])
        n_pi = wedges.n * np.pi
        seen = np.flatnonzero((rho_a[0] >= min_segment_m) & (phi_a[0] > _ANGLE_TOL_RAD)
                              & (phi_a[0] < n_pi - _ANGLE_TOL_RAD))
        sub = wedges.select(seen)
        step = max(1, chunk // max(len(seen), 1))
        for lo in range(0, R, step):
            parts.append(_candidates(scene, sub, seen, tx, rx, lo, min(lo + step, R), t_a[0, seen], rho_a[0, seen],
                                     min_segment_m))
    if not parts:
        z = np.zeros(0, dtype=np.int64)
        return DiffractionPoints(wedge=z, rx_index=z, point_m=np.zeros((0, 3)), s_prime_m=np.zeros(0),
                                 s_m=np.zeros(0))
    cols = [np.concatenate(c) for c in zip(*parts)]
    return DiffractionPoints(wedge=cols[0], rx_index=cols[1], point_m=cols[2], s_prime_m=cols[3], s_m=cols[4])


def edge_cylindrical(wedges: Wedges, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(P, E)`` position along each edge, distance from it and angle φ ∈ [0, 2π) of each point.

    Three matrix products (the edge frames are orthonormal), not a (P, E, 3) temporary.
    """
    o = wedges.origin_m
    t = points_m @ wedges.edge.T - np.einsum("ij,ij->i", o, wedges.edge)[None, :]
    x = points_m @ wedges.tangent0.T - np.einsum("ij,ij->i", o, wedges.tangent0)[None, :]
    y = points_m @ wedges.normal0.T - np.einsum("ij,ij->i", o, wedges.normal0)[None, :]
    phi = np.arctan2(y, x)
    return t, np.hypot(x, y), np.where(phi < 0.0, phi + 2.0 * np.pi, phi)


def _candidates(scene: TraceScene, wedges: Wedges, wedge_id: np.ndarray, tx: np.ndarray, rx: np.ndarray, lo: int,
                hi: int, t_a: np.ndarray, rho_a: np.ndarray, min_segment_m: float) -> tuple[np.ndarray, ...]:
    """Keller point, segment, visibility and occlusion tests for receivers ``lo:hi`` × ``wedges``."""
    t_b, rho_b, phi_b = edge_cylindrical(wedges, rx[lo:hi])
    t_q = (t_a * rho_b + t_b * rho_a) / (rho_a + rho_b)  # unfolded straight line (ρ_TX > 0 here)
    tol = 1e-9 * scene.scale_m
    n_pi = wedges.n * np.pi
    ok = ((rho_b >= min_segment_m) & (phi_b > _ANGLE_TOL_RAD) & (phi_b < n_pi - _ANGLE_TOL_RAD)
          & (t_q >= -tol) & (t_q <= wedges.length_m + tol))
    r, w = np.nonzero(ok)  # receiver-major
    rxi = r + lo
    q = wedges.origin_m[w] + np.clip(t_q[r, w], 0.0, wedges.length_m[w])[:, None] * wedges.edge[w]
    s_prime = np.linalg.norm(q - tx, axis=1)
    s = np.linalg.norm(rx[rxi] - q, axis=1)
    long_enough = (s_prime >= min_segment_m) & (s >= min_segment_m)
    w, rxi, q, s_prime, s = w[long_enough], rxi[long_enough], q[long_enough], s_prime[long_enough], s[long_enough]
    s0, sn = wedges.surface0[w], wedges.surfacen[w]
    # The receiver leg first (it fails most often), then the transmitter leg of the survivors.
    keep = np.flatnonzero(segments_clear(scene, q, rx[rxi], s0, sn))
    keep = keep[segments_clear(scene, np.broadcast_to(tx, (len(keep), 3)), q[keep], s0[keep], sn[keep])]
    return wedge_id[w[keep]], rxi[keep], q[keep], s_prime[keep], s[keep]


def diffraction_paths(scene: TraceScene, wedges: Wedges, points: DiffractionPoints, tx_m: np.ndarray,
                      rx_m: np.ndarray, frequency_hz: float, config: TraceConfig) -> Paths:
    """:class:`Paths` (width 1, sorted by receiver then delay) of diffraction points.

    ``order`` is 1 (one interaction; a direct path is the only order 0), ``virtual_tx_m``
    the TX unfolded about the edge onto the line of the last leg (so ``length_m ==
    |rx − virtual_tx_m|`` and the delay gradient is the last leg's direction over c, Q
    being stationary), and ``reflection_residual_rad`` the law-of-edge-diffraction
    residual |β₀' − β₀| (zero by construction).
    """
    tx = np.asarray(tx_m, dtype=np.float64).reshape(3)
    rx = np.asarray(rx_m, dtype=np.float64).reshape(-1, 3)
    n = len(points)
    if n == 0:
        return Paths.empty(tx, rx, frequency_hz, 1)
    b = scene.building
    table = material_table(b.materials, frequency_hz)  # raises on out-of-range materials
    w, q = points.wedge, points.point_m
    s_in = (q - tx) / points.s_prime_m[:, None]
    s_out = (rx[points.rx_index] - q) / points.s_m[:, None]
    m0, mn = wedges.material0[w], wedges.materialn[w]
    thick = b.surfaces.thickness_m
    transfer = diffraction_transfer(
        s_in, s_out, points.s_prime_m, points.s_m, wedges.edge[w], wedges.tangent0[w], wedges.normal0[w],
        wedges.normaln[w], wedges.n[w], (table["eta"][m0], table["eta"][mn]),
        (thick[wedges.surface0[w]], thick[wedges.surfacen[w]]), frequency_hz, slab=config.slab,
    )
    gain = path_gain(transfer, s_in, s_out, get_pattern(config.tx_antenna, config.tx_polarization),
                     get_pattern(config.rx_antenna, config.rx_polarization))
    length = points.s_prime_m + points.s_m
    th_d, ph_d = direction_to_angles(s_in)
    th_a, ph_a = direction_to_angles(-s_out)
    e = wedges.edge[w]
    residual = np.abs(np.arccos(np.clip(np.einsum("ij,ij->i", s_in, e), -1, 1))
                      - np.arccos(np.clip(np.einsum("ij,ij->i", s_out, e), -1, 1)))
    virtual = rx[points.rx_index] - length[:, None] * s_out
    z = np.zeros(n)
    paths = Paths(
        tx_m=tx, rx_m=rx, frequency_hz=float(frequency_hz), rx_index=points.rx_index.astype(np.int64),
        order=np.ones(n, dtype=np.int64), interaction=np.full((n, 1), int(InteractionType.DIFFRACTION), np.int8),
        surface=wedges.surface0[w][:, None].astype(np.int64), material=m0[:, None].astype(np.int64),
        vertices_m=q[:, None, :].copy(), length_m=length, delay_s=length / SPEED_OF_LIGHT_M_S, excess_delay_s=z,
        gain=gain, transfer=transfer, aod_theta_rad=th_d, aod_phi_rad=ph_d, aoa_theta_rad=th_a, aoa_phi_rad=ph_a,
        los=np.zeros(n, dtype=bool), num_transmissions=np.zeros(n, dtype=np.int64), virtual_tx_m=virtual,
        delay_gradient_s_m=s_out / SPEED_OF_LIGHT_M_S, reflection_residual_rad=residual,
    )
    return paths.sorted()


def trace_diffraction(
    scene_or_building: TraceScene | Building,
    tx_m: np.ndarray,
    rx_m: np.ndarray,
    frequency_hz: float | None = None,
    config: TraceConfig | None = None,
) -> Paths:
    """All first-order edge-diffracted paths from ``tx_m`` to each receiver.

    Parameters
    ----------
    scene_or_building : TraceScene or Building
        A :class:`TraceScene` (e.g. ``Tracer(building).scene``) is reused with its cached
        wedges; a :class:`Building` is prepared for this call only.
    tx_m : (3,) float64
    rx_m : (R, 3) or (3,) float64
    frequency_hz : float, optional
        Carrier; by default the config's, else the building's.
    config : TraceConfig, optional
        Antennas, polarisations, ``slab`` and ``min_segment_m`` are used (defaults as the
        specular tracer's).

    Returns
    -------
    Paths
        Width 1, interaction ``DIFFRACTION``; combine with the specular paths by
        :func:`raytrack.tracing.paths.concatenate`.

    Raises
    ------
    InputError
        Malformed or non-finite positions, or a receiver at the transmitter.
    """
    if isinstance(scene_or_building, TraceScene):
        scene = scene_or_building
    elif isinstance(scene_or_building, Building):
        scene = build_trace_scene(scene_or_building)
    else:
        raise InputError(f"trace_diffraction takes a TraceScene or a Building, got {type(scene_or_building).__name__}")
    cfg = config or TraceConfig()
    if frequency_hz is not None:
        cfg = replace(cfg, frequency_hz=float(frequency_hz))
    f = float(cfg.frequency_hz or scene.building.frequency_hz)
    tx = np.asarray(tx_m, dtype=np.float64).reshape(-1)
    if tx.shape != (3,) or not np.all(np.isfinite(tx)):
        raise InputError(f"tx_m must be 3 finite numbers, got {tx_m!r}")
    rx = np.asarray(rx_m, dtype=np.float64)
    rx = rx.reshape(1, -1) if rx.ndim == 1 else rx
    if rx.ndim != 2 or rx.shape[1] != 3:
        raise InputError(f"rx_m must be (R, 3), got shape {np.shape(rx_m)}")
    bad = np.flatnonzero(~np.all(np.isfinite(rx), axis=1))
    if len(bad):
        raise InputError(f"rx {int(bad[0])} is not finite: {rx[bad[0]]}")
    near = np.flatnonzero(np.linalg.norm(rx - tx, axis=1) < cfg.min_segment_m)
    if len(near):
        raise InputError(f"rx {int(near[0])} coincides with the transmitter at {tx.tolist()} m")
    wedges = wedges_of(scene)
    points = find_diffraction_points(scene, wedges, tx, rx, cfg.min_segment_m, cfg.chunk)
    return diffraction_paths(scene, wedges, points, tx, rx, f, cfg)


def diffracted_paths(scene: TraceScene, tx_m: np.ndarray, rx_m: np.ndarray, frequency_hz: float,
                     config: TraceConfig) -> list[Paths]:
    """The tracer's diffraction stage, inputs already checked: the first-order diffracted paths,
    and with ``config.max_order >= 1`` those with a reflection before or after the edge
    (:mod:`raytrack.tracing.edge_reflection`).

    The wedges are :func:`~raytrack.tracing.wedges.wedges_of` ``(scene)``, extracted once
    per scene. ``tx_m`` (3,), ``rx_m`` (R, 3) float64.
    """
    from raytrack.tracing.edge_reflection import edge_reflection_paths, find_edge_reflections

    wedges = wedges_of(scene)
    points = find_diffraction_points(scene, wedges, tx_m, rx_m, config.min_segment_m, config.chunk)
    out = [diffraction_paths(scene, wedges, points, tx_m, rx_m, frequency_hz, config)]
    if config.max_order >= 1:
        both = find_edge_reflections(scene, wedges, tx_m, rx_m, config.min_segment_m, config.chunk)
        out.append(edge_reflection_paths(scene, wedges, both, tx_m, rx_m, frequency_hz, config))
    return out


EDGE_REFLECTION_WITHIN_DB = 20.0
"""``diffraction="shadow"`` traces the reflection–diffraction paths only to the shadowed receivers
whose first-order diffracted field comes within this much of the strongest specular path: a
reflection before or after the edge adds a reflection loss to the same edge's field. On the
office it cut the receivers that need them from 44 % to 13 % of the links with the detected
first arrival unchanged (``benchmarks/bench_diffraction_shadow.py``)."""


def shadow_diffracted_paths(scene: TraceScene, tx_m: np.ndarray, rx_m: np.ndarray, frequency_hz: float,
                            config: TraceConfig, specular: Paths) -> list[Paths]:
    """The diffraction stage where a diffracted path can be the first arrival (``diffraction="shadow"``).

    1. The receivers in shadow (:func:`shadowed_receivers` of the ``specular`` trace,
       ``config.diffraction_shadow_db``) get the first-order diffracted paths.
    2. Those of them whose strongest first-order diffracted path is within
       :data:`EDGE_REFLECTION_WITHIN_DB` of their strongest specular path also get the
       paths with a reflection before or after the edge (``config.max_order >= 1``).

    Every path returned is one :func:`diffracted_paths` finds for the same receiver.
    """
    from raytrack.tracing.edge_reflection import edge_reflection_paths, find_edge_reflections

    sel = shadowed_receivers(specular, config.diffraction_shadow_db)
    if not len(sel):
        return []
    wedges = wedges_of(scene)
    points = find_diffraction_points(scene, wedges, tx_m, rx_m[sel], config.min_segment_m, config.chunk)
    first = diffraction_paths(scene, wedges, points, tx_m, rx_m[sel], frequency_hz, config)
    out = [first.on_receivers(rx_m, sel)]
    if config.max_order >= 1:
        strong = first.peak_power > specular.peak_power[sel] * 10.0 ** (-EDGE_REFLECTION_WITHIN_DB / 10.0)
        near = sel[strong]
        if len(near):
            both = find_edge_reflections(scene, wedges, tx_m, rx_m[near], config.min_segment_m, config.chunk)
            out.append(edge_reflection_paths(scene, wedges, both, tx_m, rx_m[near], frequency_hz,
                                             config).on_receivers(rx_m, near))
    return out


def shadowed_receivers(paths: Paths, shadow_db: float) -> np.ndarray:
    """Receivers (indices into ``paths.rx_m``) whose direct path is missing or loses more than
    ``shadow_db`` to the walls it crosses: where a diffracted path can arrive first.

    The loss is polarimetric and antenna-free, ``‖T‖²_F / 2`` of the direct path's transfer
    matrix against free space's ``(λ / 4πL)²`` at the same length, so a wall's slab
    attenuation, not a pattern's null, decides. ``paths`` is a specular trace (order 0 is
    the direct path, through walls or not).
    """
    direct = paths.order == 0
    length = paths.length_m[direct]
    free = (SPEED_OF_LIGHT_M_S / paths.frequency_hz / (4.0 * np.pi * length)) ** 2
    kept = np.sum(np.abs(paths.transfer[direct]) ** 2, axis=(1, 2)) / (2.0 * free)
    lit = np.zeros(paths.num_rx, dtype=bool)
    lit[paths.rx_index[direct][kept >= 10.0 ** (-float(shadow_db) / 10.0)]] = True
    return np.flatnonzero(~lit)
