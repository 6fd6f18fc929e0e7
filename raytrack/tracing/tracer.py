"""The image-source tracer: building + transmitter + receivers → :class:`Paths`.

Stages (each its own module): virtual sources of the TX (``images``, cached per TX) →
exact reflection points per receiver (``specular``) → occlusion and wall penetration
(``legs`` decides most legs from the building's empty ``cells``, ``occlusion`` asks the
ray tracer about the rest) → polarimetric field (``raytrack.em``); with
``diffraction=True`` the edge-diffracted paths (``diffraction``, on the building's
``wedges``; with a reflection before or after the edge, ``edge_reflection``) are added,
with ``diffraction="shadow"`` only to the receivers whose direct path a wall takes more than
``diffraction_shadow_db`` from (where a diffracted path can be the first arrival); with
``scattering=True`` the diffusely scattered paths off rough surfaces (``scattering``).
``trace`` is the one obvious call; :class:`Tracer` keeps the per-building and per-TX
caches between calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from raytrack.errors import GeometryError, InputError
from raytrack.geometry.building import Building
from raytrack.materials import material_table
from raytrack.tracing.field import compute_field
from raytrack.tracing.cells import locate_points
from raytrack.tracing.completeness import Completeness, completeness_of
from raytrack.tracing.images import ImageTree, build_image_tree
from raytrack.tracing.legs import CLEAR, QUERY, classify_legs
from raytrack.tracing.occlusion import penetrations, segment_hits
from raytrack.tracing.paths import NONE, REFLECTION, TRANSMISSION, Paths, concatenate
from raytrack.tracing.repeats import merge_coplanar
from raytrack.tracing.scene import TraceScene, build_trace_scene
from raytrack.tracing.specular import backtrack


def is_diffraction_mode(value: object) -> bool:
    """True, False or ``"shadow"``: the values of ``TraceConfig.diffraction`` (and of a radio's)."""
    return isinstance(value, (bool, np.bool_)) or value == "shadow"


@dataclass(frozen=True, slots=True)
class TraceConfig:
    """What to trace.

    Parameters
    ----------
    max_order : int
        Highest number of specular reflections (0 = direct path only).
    frequency_hz : float or None
        Carrier; None uses the building's default.
    transmission : {"direct", "all", "none"}
        Which segments may pass through walls: only the direct TX→RX segment (default,
        so a blocked direct path arrives late and weak), every segment, or none.
    max_transmissions : int
        Walls a path may penetrate (each physical wall once, solid or thin).
    slab : bool
        ITU-R P.2040 single-layer slab of the wall's thickness (True) or half-space
        Fresnel coefficients (False).
    tx_antenna, rx_antenna : {"iso", "dipole"}
    tx_polarization, rx_polarization : {"V", "H"}
    min_segment_m : float
        Paths with a shorter segment are degenerate and dropped.
    max_images : int
        Bound on the virtual-source tree (it grows like S^order). Past it the images
        that can only give the longest paths are cut, with a warning; what stays
        complete is in :meth:`Tracer.completeness` (every path of an order shorter than
        its ``complete_below_m`` is found).
    max_order_cap : int
        Highest ``max_order`` accepted at all.
    allow_outside : bool
        Accept TX/RX outside the building's bounding box (open scenes such as a single
        wall). Off by default: outside a building is usually a unit or frame mistake. A
        building whose sidecar says ``allow_outside = true`` (``Building.allow_outside``)
        accepts them either way.
    chunk : int
        Candidate (image, receiver) pairs processed per batch: bounds memory.
    diffraction : bool or "shadow"
        Also trace the edge-diffracted paths TX → edge → RX (UTD,
        :mod:`raytrack.tracing.diffraction`; interaction ``DIFFRACTION``, walls opaque to
        them) and, with ``max_order >= 1``, those with one reflection before or after the
        edge (:mod:`raytrack.tracing.edge_reflection`). ``"shadow"``: only to the receivers
        in a wall's shadow, whose direct path is missing or loses more than
        ``diffraction_shadow_db`` to the walls it crosses — where a diffracted path can be
        the first arrival a receiver detects (and the paths with a reflection at the edge
        only where the first-order ones are strong,
        :func:`~raytrack.tracing.diffraction.shadow_diffracted_paths`). In sight, or behind a
        partition the direct path crosses with little loss, the direct path comes first and
        is the strongest, and a diffracted one only reshapes the pulse around it. Off by
        default (as Sionna RT's: a comparison traces every wedge or none).
    diffraction_shadow_db : float
        With ``diffraction="shadow"``: the direct path's loss through walls (dB, over free
        space at the same length, polarimetric) beyond which a receiver is in shadow. On the
        office and the L corridor (``benchmarks/bench_diffraction_shadow.py``) 10 dB kept the
        detected first arrival within 1 ns of the all-receiver trace at 99.6 % of links.
    scattering : bool
        Also trace the diffusely scattered paths TX → surface tile → RX off every surface
        whose material has a scattering coefficient S > 0 (:mod:`raytrack.tracing.scattering`,
        the effective-roughness model of :mod:`raytrack.em.scattering`; interaction
        ``DIFFUSE``, code 2), and keep √(1 − S²) of every reflection's amplitude on those
        surfaces, so that reflected plus scattered power is |Γ|² of the incident. The
        scattered paths are first order (one tile, legs through no wall) whatever
        ``max_order`` and ``transmission`` say. Off by default: materials' S is then
        ignored and every result is as before.
    scattering_tile_m : float
        Side of the square tiles the rough surfaces are cut into (m). The total scattered
        power converges as it shrinks (O(tile²)); paths grow as 1/tile².
    scattering_coefficient : float or None
        With ``scattering``, S for every material instead of each material's own (a map
        whose materials say nothing of roughness); None keeps the materials'.
    scattering_seed : int
        Seed of the tiles' fixed random phases (the diffuse field is incoherent: one frozen
        realisation of the rough surfaces, the same for every TX and RX).
    """

    max_order: int = 2
    frequency_hz: float | None = None
    transmission: Literal["direct", "all", "none"] = "direct"
    max_transmissions: int = 2
    slab: bool = True
    tx_antenna: str = "iso"
    rx_antenna: str = "iso"
    tx_polarization: str = "V"
    rx_polarization: str = "V"
    min_segment_m: float = 1e-3
    max_images: int = 2_000_000
    max_order_cap: int = 6
    allow_outside: bool = False
    chunk: int = 1_000_000
    diffraction: bool | Literal["shadow"] = False
    diffraction_shadow_db: float = 10.0
    scattering: bool = False
    scattering_tile_m: float = 0.5
    scattering_coefficient: float | None = None
    scattering_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.max_order, (int, np.integer)) or self.max_order < 0:
            raise InputError(f"max_order must be a non-negative integer, got {self.max_order!r}")
        if self.max_order > self.max_order_cap:
            raise InputError(
                f"max_order={self.max_order} exceeds the cap of {self.max_order_cap} reflections "
                "(image counts grow like surfaces^order; raise max_order_cap knowingly)"
            )
        if self.transmission not in ("direct", "all", "none"):
            raise InputError(f"transmission must be 'direct', 'all' or 'none', got {self.transmission!r}")
        if self.max_transmissions < 0:
            raise InputError(f"max_transmissions must be >= 0, got {self.max_transmissions}")
        if self.frequency_hz is not None and not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise InputError(f"frequency_hz must be positive and finite, got {self.frequency_hz!r}")
        if not self.min_segment_m > 0:
            raise InputError(f"min_segment_m must be > 0, got {self.min_segment_m}")
        if not is_diffraction_mode(self.diffraction):
            raise InputError(f"diffraction must be True, False or 'shadow', got {self.diffraction!r}")
        d = self.diffraction_shadow_db
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating, np.integer)) \
                or not (math.isfinite(d) and d >= 0):
            raise InputError(f"diffraction_shadow_db must be a finite number of dB >= 0, got {d!r}")
        if not isinstance(self.scattering, (bool, np.bool_)):
            raise InputError(f"scattering must be True or False, got {self.scattering!r}")
        if not (isinstance(self.scattering_tile_m, (int, float, np.floating, np.integer))
                and math.isfinite(self.scattering_tile_m) and self.scattering_tile_m > 0):
            raise InputError(f"scattering_tile_m must be a positive finite number of m, got {self.scattering_tile_m!r}")
        s = self.scattering_coefficient
        if s is not None and not (isinstance(s, (int, float, np.floating, np.integer)) and 0.0 <= s <= 1.0):
            raise InputError(f"scattering_coefficient must be None or in [0, 1], got {s!r}")
        if isinstance(self.scattering_seed, bool) or not isinstance(self.scattering_seed, (int, np.integer)) \
                or self.scattering_seed < 0:
            raise InputError(f"scattering_seed must be a non-negative integer, got {self.scattering_seed!r}")

    def scattering_coefficients(self, material_s: np.ndarray) -> np.ndarray:
        """``(M,)`` each material's S as this trace uses it: ``scattering_coefficient`` for every
        material when set, else the materials' own ``material_s``."""
        s = np.asarray(material_s, dtype=np.float64)
        return s if self.scattering_coefficient is None else np.full(len(s), float(self.scattering_coefficient))

    @property
    def width(self) -> int:
        """Interaction slots per path (at least 1, so every result has the same rank)."""
        t = 0 if self.transmission == "none" else self.max_transmissions
        if self.transmission == "all":
            return max(self.max_order + t, 1)
        return max(self.max_order, t, 1)


class Tracer:
    """Image-source tracer bound to one building, with caches.

    The building's planes, polygons and embree scene are built once; the image tree
    of each transmitter is kept (an LRU of ``cache_size`` transmitters), so tracing many
    receiver batches from one anchor costs only the per-receiver stages.
    """

    def __init__(self, building: Building, config: TraceConfig | None = None, cache_size: int = 16,
                 scene: TraceScene | None = None):
        if scene is not None and scene.building is not building:
            raise InputError("Tracer: scene was built for another Building object")
        self.building = building
        self.config = config or TraceConfig()
        # a scene from raytrack.tracing.scenecache skips the build (the CLI's cached scenes)
        self.scene: TraceScene = build_trace_scene(building) if scene is None else scene
        self._trees: dict[tuple, ImageTree] = {}
        self._cache_size = cache_size
        self._tiles: dict[tuple, object] = {}  # (tile size, seed, rough surfaces) → Tiles

    def image_tree(self, tx_m: np.ndarray, max_order: int | None = None, max_images: int | None = None,
                   rx_m: np.ndarray | None = None) -> ImageTree:
        """The (cached) virtual sources of ``tx_m``.

        ``rx_m`` (receivers outside the building's bounds, in an open scene) widens the
        region a cut's completeness bound holds for; inside the bounds it changes nothing.
        """
        order = self.config.max_order if max_order is None else max_order
        bound = self.config.max_images if max_images is None else max_images
        region = np.array(self.building.bounds_m, dtype=np.float64)
        if rx_m is not None and len(rx_m):
            rx = np.asarray(rx_m, dtype=np.float64).reshape(-1, 3)
            region = np.stack([np.minimum(region[0], rx.min(axis=0)), np.maximum(region[1], rx.max(axis=0))])
        key = (tuple(np.round(np.asarray(tx_m, dtype=np.float64), 12)), order, bound,
               tuple(np.round(region.reshape(-1), 9)))
        tree = self._trees.get(key)
        if tree is None:
            tree = build_image_tree(self.scene, tx_m, order, bound, region)
            if len(self._trees) >= self._cache_size:
                self._trees.pop(next(iter(self._trees)))
            self._trees[key] = tree
        return tree

    def trace(self, tx_m: np.ndarray, rx_m: np.ndarray, **overrides: object) -> Paths:
        """All valid paths from ``tx_m`` to each receiver.

        Parameters
        ----------
        tx_m : (3,) float64
        rx_m : (R, 3) or (3,) float64
        **overrides
            Fields of :class:`TraceConfig` for this call only.

        Raises
        ------
        GeometryError
            TX/RX outside the building's bounds, inside a solid wall, on a surface, or
            a receiver coincident with the transmitter (the message names the index).
        FrequencyRangeError
            The carrier is outside a material's validity range.
        """
        cfg = replace(self.config, **overrides) if overrides else self.config
        tx_m, rx_m = self._check_points(tx_m, rx_m, cfg)
        frequency_hz = float(cfg.frequency_hz or self.building.frequency_hz)
        table = material_table(self.building.materials, frequency_hz)  # raises on out-of-range materials
        if cfg.scattering:
            table["scattering_coefficient"] = cfg.scattering_coefficients(table["scattering_coefficient"])
        tree = self.image_tree(tx_m, cfg.max_order, cfg.max_images, rx_m) if cfg.max_order > 0 else None
        ends = _Ends(tx_m, int(locate_points(self.scene.cells, tx_m[None])[0]), rx_m,
                     locate_points(self.scene.cells, rx_m))
        parts = [self._direct(ends, cfg)]
        if tree is not None:
            for k in range(1, tree.max_order + 1):
                parts.extend(merge_coplanar(self.scene, self._reflected(tree, k, ends, cfg)))
        paths = compute_field(self.scene, tx_m, rx_m, parts, cfg, table, frequency_hz)
        extra: list[Paths] = []
        if cfg.diffraction:
            # imported here: UTD's Fresnel integral loads scipy.special, which a specular trace never needs
            from raytrack.tracing.diffraction import diffracted_paths, shadow_diffracted_paths

            if cfg.diffraction == "shadow":
                extra.extend(shadow_diffracted_paths(self.scene, tx_m, rx_m, frequency_hz, cfg, paths))
            else:
                extra.extend(diffracted_paths(self.scene, tx_m, rx_m, frequency_hz, cfg))
        if cfg.scattering:
            extra.append(self._scattered(tx_m, rx_m, frequency_hz, table, cfg))
        return concatenate([paths, *extra]) if extra else paths

    def tiles(self, scattering_coefficient: np.ndarray, tile_m: float, seed: int = 0):
        """The (cached) :class:`~raytrack.tracing.scattering.Tiles` of the surfaces with S > 0.

        ``scattering_coefficient`` (M,) per material; ``tile_m`` the tiles' side; ``seed``
        that of their phases.
        """
        from raytrack.tracing.scattering import rough_surfaces, surface_tiles

        rough = rough_surfaces(self.scene, scattering_coefficient)
        key = (float(tile_m), int(seed), rough.tobytes())
        tiles = self._tiles.get(key)
        if tiles is None:
            tiles = surface_tiles(self.scene, rough, tile_m, np.random.default_rng(seed))
            if len(self._tiles) >= 4:
                self._tiles.pop(next(iter(self._tiles)))
            self._tiles[key] = tiles
        return tiles

    def _scattered(self, tx_m: np.ndarray, rx_m: np.ndarray, frequency_hz: float, table: dict,
                   cfg: TraceConfig) -> Paths:
        from raytrack.tracing.scattering import scattered_paths, visible_pairs

        tiles = self.tiles(table["scattering_coefficient"], cfg.scattering_tile_m, cfg.scattering_seed)
        pairs = visible_pairs(self.scene, tiles, tx_m, rx_m, cfg.min_segment_m, cfg.chunk)
        return scattered_paths(self.scene, tiles, pairs, tx_m, rx_m, frequency_hz, table, cfg)

    def completeness(self, tx_m: np.ndarray, rx_m: np.ndarray, **overrides: object) -> Completeness:
        """Which orders :meth:`trace` with the same arguments traced completely.

        Reads the (cached) image tree, so after a trace it costs nothing; an order whose
        images were cut past ``max_images`` says from which path length on paths may be
        missing (the same bound for every receiver in the building's bounds).
        """
        cfg = replace(self.config, **overrides) if overrides else self.config
        tx_m, rx_m = self._check_points(tx_m, rx_m, cfg)
        tree = self.image_tree(tx_m, cfg.max_order, cfg.max_images, rx_m) if cfg.max_order > 0 else None
        return completeness_of(tree, cfg.max_images, len(rx_m))

    # -- validation of inputs ------------------------------------------------------------
    def _check_points(self, tx_m: np.ndarray, rx_m: np.ndarray, cfg: TraceConfig) -> tuple[np.ndarray, np.ndarray]:
        tx = np.asarray(tx_m, dtype=np.float64).reshape(-1)
        if tx.shape != (3,) or not np.all(np.isfinite(tx)):
            raise InputError(f"tx_m must be 3 finite numbers, got {tx_m!r}")
        rx = np.asarray(rx_m, dtype=np.float64)
        if rx.ndim == 1:
            rx = rx.reshape(1, -1)
        if rx.ndim != 2 or rx.shape[1] != 3:
            raise InputError(f"rx_m must be (R, 3), got shape {np.shape(rx_m)}")
        bad = np.flatnonzero(~np.all(np.isfinite(rx), axis=1))
        if len(bad):
            raise InputError(f"rx {int(bad[0])} is not finite: {rx[bad[0]]}")
        lo, hi = self.building.bounds_m
        margin = 1e-9 * self.scene.scale_m
        pts = np.vstack([tx, rx])
        outside = np.flatnonzero(np.any((pts < lo - margin) | (pts > hi + margin), axis=1))
        if len(outside) and not (cfg.allow_outside or self.building.allow_outside):
            i = int(outside[0])
            who = "tx" if i == 0 else f"rx {i - 1}"
            raise GeometryError(
                f"{who} at {pts[i].tolist()} m is outside the building {self.building.name!r} "
                f"(bounds {lo.tolist()} – {hi.tolist()} m; an open scene takes allow_outside=True, "
                "--allow-outside on the command line, or allow_outside = true in its sidecar)"
            )
        on, surf = self.scene.on_surface(pts, cfg.min_segment_m)
        if on.any():
            i = int(np.flatnonzero(on)[0])
            who = "tx" if i == 0 else f"rx {i - 1}"
            part = self.building.part_names[int(self.building.surfaces.part_index[surf[i]])]
            raise GeometryError(f"{who} at {pts[i].tolist()} m lies on surface {int(surf[i])} (part {part!r})")
        inside = self.scene.inside_solid(pts)
        if inside.any():
            i = int(np.flatnonzero(inside)[0])
            who = "tx" if i == 0 else f"rx {i - 1}"
            face = self.scene.solid_face_containing(pts[i])
            part = self.building.part_names[int(self.building.face_part[face])] if face >= 0 else "?"
            raise GeometryError(
                f"{who} at {pts[i].tolist()} m is inside a wall or solid of {self.building.name!r} (part {part!r}); "
                "if that part is a room, load it with wall_model='thin' (`--wall-model thin`, or its sidecar's "
                "[wall_models])")
        near = np.flatnonzero(np.linalg.norm(rx - tx, axis=1) < cfg.min_segment_m)
        if len(near):
            raise GeometryError(f"rx {int(near[0])} coincides with the transmitter at {tx.tolist()} m")
        return tx, rx

    # -- paths by kind -------------------------------------------------------------------
    def _direct(self, ends: "_Ends", cfg: TraceConfig) -> "PathSet":
        tx, rx = ends.tx_m, ends.rx_m
        R = len(rx)
        a = np.broadcast_to(tx, (R, 3))
        t_max = 0 if cfg.transmission == "none" else cfg.max_transmissions
        _, status = classify_legs(self.scene, tx, ends.tx_leaf, rx, ends.rx_leaf, np.arange(R), np.zeros((R, 0, 3)),
                                  np.zeros((R, 0), dtype=np.int64), cfg.min_segment_m, False)
        trans = penetrations(self.scene, a, rx, np.full(R, -1), np.full(R, -1), t_max, status[:, 0] == CLEAR)
        ok = trans.valid
        rows = np.flatnonzero(ok)
        w = max(t_max, 1)
        return PathSet(
            rx_index=rows, order=0,
            interaction=np.where(trans.surface[rows] >= 0, TRANSMISSION, NONE).astype(np.int8)[:, :w],
            surface=trans.surface[rows][:, :w], points_m=trans.points_m[rows][:, :w],
            virtual_tx_m=np.broadcast_to(tx, (len(rows), 3)).copy(),
        )

    def _reflected(self, tree: ImageTree, k: int, ends: "_Ends", cfg: TraceConfig) -> list["PathSet"]:
        chain, seq = tree.images[k - 1], tree.sequences[k - 1]
        tx, rx = ends.tx_m, ends.rx_m
        out = []
        t_max = cfg.max_transmissions if cfg.transmission == "all" else 0
        for node, rxi, pts in backtrack(self.scene, chain, seq, rx, cfg.chunk):
            surf = seq[node]
            # Lengths, and the legs the empty cells decide (most of them) without a ray query.
            valid, status = classify_legs(self.scene, tx, ends.tx_leaf, rx, ends.rx_leaf, rxi, pts, surf,
                                          cfg.min_segment_m, t_max == 0)
            if t_max == 0:
                # Opaque walls: query the undecided legs one at a time, the receiver's leg first
                # (it fails most often), so later legs are queried only for the survivors.
                alive = valid
                for leg in range(k, -1, -1):
                    ask = np.flatnonzero(alive & (status[:, leg] == QUERY))
                    if len(ask) == 0:
                        continue
                    a = np.broadcast_to(tx, (len(ask), 3)) if leg == 0 else pts[ask, leg - 1]
                    b = rx[rxi[ask]] if leg == k else pts[ask, leg]
                    sa = np.full(len(ask), -1) if leg == 0 else surf[ask, leg - 1]
                    sb = np.full(len(ask), -1) if leg == k else surf[ask, leg]
                    alive[ask[segment_hits(self.scene, a, b, sa, sb, 0)[2]]] = False
                keep = np.flatnonzero(alive)
                if len(keep) == 0:
                    continue
                interaction = np.full((len(keep), k), REFLECTION, dtype=np.int8)
                surfaces = surf[keep]
                points = pts[keep]
            else:
                # One batch of segment queries for all k + 1 legs of all candidates.
                idx = np.flatnonzero(valid)
                m = len(idx)
                verts = np.concatenate([np.broadcast_to(tx, (m, 1, 3)), pts[idx], rx[rxi[idx]][:, None, :]], axis=1)
                ends_s = np.concatenate([np.full((m, 1), -1), surf[idx], np.full((m, 1), -1)], axis=1)
                a = verts[:, :-1].reshape(-1, 3)
                b = verts[:, 1:].reshape(-1, 3)
                sa = ends_s[:, :-1].reshape(-1)
                sb = ends_s[:, 1:].reshape(-1)
                trans = penetrations(self.scene, a, b, sa, sb, t_max, status[idx].reshape(-1) == CLEAR)
                per_path_valid = trans.valid.reshape(m, k + 1).all(axis=1)
                n_trans = trans.count.reshape(m, k + 1).sum(axis=1)
                per_path_valid &= n_trans <= t_max
                keep = idx[per_path_valid]
                if len(keep) == 0:
                    continue
                interaction, surfaces, points = _interleave(
                    surf[keep], pts[keep],
                    trans.surface.reshape(m, k + 1, -1)[per_path_valid],
                    trans.points_m.reshape(m, k + 1, -1, 3)[per_path_valid],
                )
            out.append(PathSet(
                rx_index=rxi[keep], order=k, interaction=interaction, surface=surfaces, points_m=points,
                virtual_tx_m=chain[node[keep], -1],
            ))
        return out


@dataclass(frozen=True, slots=True)
class _Ends:
    """The path ends of one trace and the leaves of the empty cells holding them."""

    tx_m: np.ndarray
    tx_leaf: int
    rx_m: np.ndarray
    rx_leaf: np.ndarray


@dataclass(frozen=True, slots=True)
class PathSet:
    """Paths of one kind before the field stage (internal)."""

    rx_index: np.ndarray
    order: int
    interaction: np.ndarray  # (m, w) int8
    surface: np.ndarray  # (m, w) int64, -1 padded
    points_m: np.ndarray  # (m, w, 3), NaN padded
    virtual_tx_m: np.ndarray  # (m, 3)


def _interleave(refl_surface, refl_points, trans_surface, trans_points):
    """Merge reflections with the transmissions of each leg into one ordered sequence."""
    m, k = refl_surface.shape
    t = trans_surface.shape[2]
    slots = (k + 1) * t + k
    surf = np.full((m, slots), -1, dtype=np.int64)
    kind = np.zeros((m, slots), dtype=np.int8)
    pts = np.full((m, slots, 3), np.nan)
    col = 0
    for leg in range(k + 1):
        surf[:, col:col + t] = trans_surface[:, leg]
        pts[:, col:col + t] = trans_points[:, leg]
        kind[:, col:col + t] = np.where(trans_surface[:, leg] >= 0, TRANSMISSION, NONE)
        col += t
        if leg < k:
            surf[:, col] = refl_surface[:, leg]
            pts[:, col] = refl_points[:, leg]
            kind[:, col] = REFLECTION
            col += 1
    order = np.argsort(kind == NONE, axis=1, kind="stable")  # compact: real interactions first
    surf = np.take_along_axis(surf, order, axis=1)
    kind = np.take_along_axis(kind, order, axis=1)
    pts = np.take_along_axis(pts, order[..., None], axis=1)
    width = int((kind != NONE).sum(axis=1).max())
    return kind[:, :width], surf[:, :width], pts[:, :width]


def trace(building: Building, tx_m: np.ndarray, rx_m: np.ndarray, **config: object) -> Paths:
    """Trace all specular (and penetrating, and with ``diffraction=True`` diffracted) paths to each receiver.

    A convenience over :class:`Tracer` for one-off calls; keyword arguments are
    :class:`TraceConfig` fields (``max_order=2``, ``frequency_hz=...``, ...).

    Parameters
    ----------
    building : Building
    tx_m : (3,) float64
    rx_m : (R, 3) float64

    Returns
    -------
    Paths
    """
    return Tracer(building, TraceConfig(**config)).trace(tx_m, rx_m)


