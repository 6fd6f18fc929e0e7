"""Multipath-assisted likelihood: measured multipath components against the map's virtual anchors.

For a hypothesis x and anchor m, the *expected* components are the direct path (the
anchor itself) and every virtual anchor of m visible from x (:mod:`~raytrack.tracking.virtual_anchors`),
each k with delay ``τ_k(x)`` and detection probability ``P_k(x)``. The measured components
``z_1..z_L`` (delays from :func:`raytrack.channel.mpc.extract_mpc` or an MPC file) are
associated with them probabilistically: every expected component yields a detection with
probability ``P_k``, and false alarms are a Poisson process of ``μ_c`` per CIR, uniform on
``[0, max_delay_s]``. In the Poisson form of this model (each component's detections a
Poisson count of mean ``P_k``: the PMHT / PPP approximation of the one-to-one association,
tight where ``P_k`` is not near 1 or components are well separated), the measured set is a
Poisson process of intensity

    λ(z | x) = μ_c / T_max + Σ_k P_k(x) N(z; τ_k(x), σ²)                             (1)

and, summing over every association,

    log p(Z | x) = −μ_c − Σ_k P_k(x) + Σ_l log λ(z_l | x)                              (2)

— linear in L·K, one array expression over all hypotheses. The first term is the
evidence of a missed component: a hypothesis that predicts reflections nobody measured
pays ``P_k`` each. ``σ² = σ_l² + σ_map²``: the component's own delay σ (NaN → ``sigma_s``)
plus the map's error.

Causality, ``τ_k ≥ τ_direct``: every virtual anchor lies at least as far from x as its
anchor (a mirror image across a line is never nearer than the reflected leg pair), so the
expected reflections never precede the direct path, and a measured component earlier than
``τ_direct(x)`` by many σ can only be a false alarm — eq. (1) gives it only the clutter
intensity. :meth:`MultipathLikelihood.log_likelihood` checks the first property on every
call.

Detection probabilities: constants (below), or with a ``budget``
(:class:`~raytrack.tracking.mpc_budget.DetectionBudget`) each component's own, from its
path length, its bounces' reflection loss at their angle of incidence and, for a direct
path through a wall, that wall's loss, against the extractor's threshold: a strong
reflection that nobody measured then costs nearly its full ``P``, a faint one little.

Forms (``mode``): ``"hard"`` — ``P_k = detection_probability`` where the VA is visible, 0
elsewhere; ``"soft"`` — the segment check relaxed for map errors at wall ends and
doorways: a VA whose specular point falls ``v`` metres off its wall keeps
``P_k = detection_probability · exp(−λ v²)`` (λ = ``soft_weight_1_m2``); occlusion and the
wrong side of the wall stay hard. The direct path has ``los_detection_probability`` where
the wall map sees no wall between anchor and x, ``blocked_detection_probability`` (and the
wider ``blocked_sigma_s``, for the slower through-wall path) where it does.

Vertical images: walls are vertical, so a path that also bounces off a horizontal
mirror (the floor, the ceiling: ``vertical_mirrors_m``) has the plan path of its parent
component and is visible exactly where the parent is; it arrives at
``sqrt(r² + (2 z_mirror − z_anchor − z_tag)²) / c`` for the parent's plan length r. Each
expected component then has one copy per mirror, with ``P`` scaled by
``vertical_detection_factor`` — without them the strong floor and ceiling reflections of
a building are left to the clutter term, where a wrong hypothesis can claim them. A
direct path through a wall has none: its images cross the wall at a steeper incidence,
weaker still (and a tracer that lets only the direct path through walls has none).

Resolution: paths closer than about a pulse period reach the receiver as one component
(:func:`raytrack.channel.mpc.extract_mpc` finds one), which the Poisson form would count
as one detection and one miss. With ``resolution_s`` the expected components of a
hypothesis that lie closer than that are merged first, into one that is detected when
any of them is (``1 − Π(1 − P_k)``) at their ``P``-weighted mean delay.

First path explained (``first_path="explained"``): a filter that keeps its own first-path
TOA density (e.g. the traced map's) already explains the first arrival, so this term adds
only what the reflections say: in each CIR with components the earliest measured one and
the direct path are left out of eqs. (1)–(2), and the rest are associated as above. A path
``g`` after the direct one keeps the share ``r(g / resolution_s)`` of its detection
probability (``r`` a smoothstep from 0 to 1): the rest lies in the direct path's pulse,
which the first-path density explains. Cutting the direct path's whole merged run instead
(every path chained to it closer than ``resolution_s``) made the term a staircase across a
corridor seen along its centre line, where the side walls' reflections trail the direct
path by a fraction of a pulse: a point 0.2–0.3 m from a wall scored up to 4 nats an epoch
over the centre line, and on the L corridor at 1 GHz the filter held a track 1 m beside the
walk. A CIR with no component still pays the direct path's miss (the first-path density
has no missed-detection evidence). Nothing of the direct path's delay is counted twice.

The hard form of :meth:`MultipathLikelihood.epoch_log_likelihood` runs in one compiled
pass over hypotheses and CIRs (:mod:`~raytrack.tracking.mpc_kernel`); the soft form
and :meth:`~MultipathLikelihood.log_likelihood` evaluate :meth:`~MultipathLikelihood.expected`
densely (the reference the kernel is tested against).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.tracking.constraints import WallMap
from raytrack.tracking.mpc_budget import TABLE_DEGREE, TABLE_STEP, DetectionBudget, table_rows, table_value
from raytrack.tracking.mpc_kernel import (CUTOFF_SIGMA, KernelEpoch, KernelScene, epoch_kernel, merge_rows,
                                          resolved_share)
from raytrack.tracking.virtual_anchors import (Reflectors, VirtualAnchors, reflection_softness, visibility,
                                               visible_by_va)

if TYPE_CHECKING:
    from raytrack.channel.mpc import MultipathComponents

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


class LineOfSight(Protocol):
    """Which anchors each hypothesis sees directly (e.g. :class:`~raytrack.tracking.los.FloorPlanLos`, rastered)."""

    def line_of_sight_all(self, xy: np.ndarray) -> np.ndarray:
        """``xy (n, 2)`` → ``(n, M)`` bool: the segment anchor → point crosses no wall."""
        ...


@dataclass(frozen=True, eq=False)
class EpochGeometry:
    """What one epoch's hypotheses see (:meth:`MultipathLikelihood.epoch_geometry`).

    Attributes
    ----------
    xy_m : (n, 2) float64
    anchors : (C,) int64 — the anchor of each CIR
    visible : (n, V) bool — each reachable virtual anchor seen from each hypothesis (point-major:
    the kernel reads one hypothesis's row at a time)
    blocked : (n, M) bool — the direct path of each anchor crosses a wall
    """

    xy_m: np.ndarray
    anchors: np.ndarray
    visible: np.ndarray
    blocked: np.ndarray


@dataclass(frozen=True, eq=False)
class MultipathLikelihood:
    """Eq. (2) per hypothesis, for one anchor's measured components or a whole epoch's.

    Parameters
    ----------
    virtual : VirtualAnchors
        Of the tracker's anchors (``virtual.anchor_m`` are the anchors, in order).
    reflectors : Reflectors
        Those ``virtual`` was built from.
    wall_map : WallMap
        Line of sight of the direct path; order-2 visibility.
    detection_probability : float
        ``P_k`` of a visible virtual anchor.
    los_detection_probability, blocked_detection_probability : float
        ``P_k`` of the direct path, clear or through walls.
    clutter_rate : float
        ``μ_c``: false components expected per CIR.
    max_delay_s : float
        ``T_max``: the false alarms' delays are uniform on ``[0, T_max]``.
    sigma_s : float
        Delay σ of a component that reports none.
    map_sigma_s : float
        ``σ_map``: the map's error, added in quadrature.
    blocked_sigma_s : float
        σ of a through-wall direct path.
    mode : {"hard", "soft"}
    soft_weight_1_m2 : float
        λ of the soft form.
    tag_height_m : float, optional
        For 3-D delays (anchors are ``virtual.anchor_m``).
    vertical_mirrors_m : tuple of float
        Heights of horizontal mirrors (floor, ceiling); needs ``tag_height_m``.
    vertical_detection_factor : float
        ``P`` of a vertical image relative to its parent's.
    line_of_sight : LineOfSight, optional
        Of the same anchors: the direct path's wall test (default ``wall_map.crosses_wall``
        per anchor; a raster is faster).
    resolution_s : float
        Expected components closer than this (e.g. the pulse period) are one component:
        detected with ``1 − Π(1 − P_k)`` at their ``P``-weighted mean delay, their spread
        added to the model variance; 0 keeps every component apart.
    direct_sigma_s : float, optional
        Model σ of a clear direct path instead of ``map_sigma_s`` (a filter that weighs the
        first path with its own density gives it a wide one: the component then is
        explained, not counted twice).
    tempering : float
        The log-likelihood is multiplied by this, in (0, 1]: the model's delay error is
        mostly the map's, the same at a place from one epoch to the next, so consecutive
        epochs carry less than independent ones would.
    budget : DetectionBudget, optional
        Every ``P`` from its link budget instead of the constants (hard form; the soft
        form's off-wall weight multiplies it).
    first_path : {"scored", "explained"}
        "scored": eq. (2) over every component, the direct path included (the filter drops
        its first-path TOA of these anchors); "explained": the earliest measured component
        of each CIR and the direct path's expected component are the first-path density's
        (see the module doc).
    """

    virtual: VirtualAnchors
    reflectors: Reflectors
    wall_map: WallMap
    detection_probability: float = 0.7
    los_detection_probability: float = 0.95
    blocked_detection_probability: float = 0.5
    clutter_rate: float = 1.0
    max_delay_s: float = 200e-9
    sigma_s: float = 0.1e-9
    map_sigma_s: float = 0.05e-9
    blocked_sigma_s: float = 1e-9
    mode: Literal["hard", "soft"] = "hard"
    soft_weight_1_m2: float = 100.0
    tag_height_m: float | None = None
    vertical_mirrors_m: tuple[float, ...] = ()
    vertical_detection_factor: float = 0.7
    line_of_sight: LineOfSight | None = None
    direct_sigma_s: float | None = None
    resolution_s: float = 0.0
    first_path: Literal["scored", "explained"] = "scored"
    budget: DetectionBudget | None = None
    tempering: float = 1.0

    @property
    def direct_sigma(self) -> float:
        """Model σ of a clear direct path: ``direct_sigma_s``, else ``map_sigma_s``."""
        return self.map_sigma_s if self.direct_sigma_s is None else float(self.direct_sigma_s)

    def __post_init__(self) -> None:
        for name in ("detection_probability", "los_detection_probability", "blocked_detection_probability"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InputError(f"{name} must lie in [0, 1], got {v!r}")
        for name in ("clutter_rate", "max_delay_s", "sigma_s", "blocked_sigma_s", "soft_weight_1_m2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be positive and finite, got {v!r}")
        if not (math.isfinite(self.resolution_s) and self.resolution_s >= 0):
            raise InputError(f"resolution_s must be finite and >= 0, got {self.resolution_s!r}")
        if self.direct_sigma_s is not None and not (math.isfinite(self.direct_sigma_s) and self.direct_sigma_s >= 0):
            raise InputError(f"direct_sigma_s must be finite and >= 0, got {self.direct_sigma_s!r}")
        if not (math.isfinite(self.map_sigma_s) and self.map_sigma_s >= 0):
            raise InputError(f"map_sigma_s must be finite and >= 0, got {self.map_sigma_s!r}")
        if self.mode not in ("hard", "soft"):
            raise InputError(f"mode must be 'hard' or 'soft', got {self.mode!r}")
        if not 0.0 < self.tempering <= 1.0:
            raise InputError(f"tempering must lie in (0, 1], got {self.tempering!r}")
        if self.first_path not in ("scored", "explained"):
            raise InputError(f"first_path must be 'scored' or 'explained', got {self.first_path!r}")
        if self.first_path == "explained" and not min(self.los_detection_probability,
                                                      self.blocked_detection_probability) > 0:
            raise InputError("first_path='explained' needs a direct path that may be detected (P > 0, clear or blocked)")
        mirrors = tuple(float(z) for z in self.vertical_mirrors_m)
        if mirrors and (self.tag_height_m is None or not all(math.isfinite(z) for z in mirrors)):
            raise InputError(f"vertical_mirrors_m need tag_height_m and finite heights, got {self.vertical_mirrors_m!r}")
        if not 0.0 <= self.vertical_detection_factor <= 1.0:
            raise InputError(f"vertical_detection_factor must lie in [0, 1], got {self.vertical_detection_factor!r}")
        object.__setattr__(self, "vertical_mirrors_m", mirrors)
        if self.budget is not None and (self.budget.wall_power.shape[0] != len(self.reflectors)
                                        or self.budget.mirror_power.shape[0] != len(mirrors)):
            raise InputError(f"budget: {self.budget.wall_power.shape[0]} walls and {self.budget.mirror_power.shape[0]} "
                             f"mirrors for {len(self.reflectors)} reflectors and {len(mirrors)} vertical mirrors")
        # the hard form's kernel reads the reachable VAs of every anchor once, grouped by anchor
        va = self.virtual
        keep = np.flatnonzero(va.reachable)
        keep = keep[np.argsort(va.anchor_index[keep], kind="stable")]
        start = np.searchsorted(va.anchor_index[keep], np.arange(len(va.anchor_m) + 1)).astype(np.int64)
        reach = va.select(keep)
        normal, power, gain = self._bounce_tables(reach)
        grid = 2 if self.budget is None else self.budget.mirror_power.shape[1]
        mirror = np.ones((1 + len(mirrors), grid)) if self.budget is None else np.vstack([np.ones(grid),
                                                                                         self.budget.mirror_power])
        scene = KernelScene(
            np.ascontiguousarray(va.anchor_m[:, :2]), self.height_offsets_m2(), np.ascontiguousarray(reach.position_m),
            start, normal, power, gain, np.ascontiguousarray(mirror),
            np.array([self.los_detection_probability, self.blocked_detection_probability, self.detection_probability,
                      self.vertical_detection_factor]),
            np.array([self.direct_sigma**2, self.blocked_sigma_s**2, self.map_sigma_s**2]),
            np.zeros(5) if self.budget is None else self.budget.packed(), *self._detection_tables(),
            np.array([self.resolution_s, self.clutter_rate / self.max_delay_s, self.clutter_rate, CUTOFF_SIGMA**2,
                      float(self.first_path == "explained")]))
        object.__setattr__(self, "_reach", (reach, start, scene))
        object.__setattr__(self, "_used_cache", {})

    def _detection_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's ``detection_form`` and ``detection_table`` (KernelScene)."""
        if self.budget is None:
            return np.zeros(5), np.zeros((1, TABLE_DEGREE + 1))
        u0, table = self.budget.kernel_table()
        return np.array([*self.budget.erfc_form(), u0, 1.0 / TABLE_STEP]), table

    def _used_vas(self, used: tuple[int, ...]) -> tuple[np.ndarray, VirtualAnchors | None]:
        """The kernel's VA rows of the anchors ``used`` and their selection (None: all rows), built once per set."""
        cache = self._used_cache  # type: ignore[attr-defined]
        if used not in cache:
            reach, va_start, _ = self._reach  # type: ignore[attr-defined]
            keep = np.concatenate([np.arange(va_start[m], va_start[m + 1]) for m in used] + [np.zeros(0, np.int64)])
            if len(cache) >= 64:  # bounded: anchors drop in and out of an epoch in few patterns
                cache.clear()
            cache[used] = (keep, None if len(keep) == len(reach) else reach.select(keep))
        return cache[used]

    def _bounce_tables(self, va: VirtualAnchors) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per VA: the unit normal and ``|Γ|²`` table of its last bounce, and its earlier bounces' power
        at normal incidence (ones and zeros without a budget)."""
        last = va.reflector[np.arange(len(va)), np.maximum(va.order - 1, 0)]
        normal = np.ascontiguousarray(self.reflectors.normal[last].reshape(-1, 2))
        if self.budget is None:
            return normal, np.ones((len(va), 2)), np.ones(len(va))
        table = self.budget.wall_power
        gain = np.ones(len(va))
        for k in range(va.reflector.shape[1] - 1):
            earlier = (k < va.order - 1) & (va.reflector[:, k] >= 0)
            gain[earlier] *= table[va.reflector[earlier, k], -1]
        return normal, np.ascontiguousarray(table[last]), gain

    def height_offsets_m2(self) -> np.ndarray:
        """``(M, J)`` squared height differences anchor → tag of the plain path and each vertical image."""
        za = self.virtual.anchor_m[:, 2]
        if self.tag_height_m is None:
            return np.zeros((len(za), 1))
        zt = float(self.tag_height_m)
        return np.column_stack([za - zt] + [2.0 * z - za - zt for z in self.vertical_mirrors_m]) ** 2

    def _blocked(self, p: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """``(n, len(anchors))`` bool: the direct path of each anchor crosses a wall."""
        if self.line_of_sight is not None:
            clear = np.asarray(self.line_of_sight.line_of_sight_all(p), dtype=bool)
            if clear.shape != (len(p), len(self.virtual.anchor_m)):
                raise InputError(f"line_of_sight gives {clear.shape[1:]} anchors, the virtual anchors "
                                 f"{len(self.virtual.anchor_m)}")
            return ~clear[:, anchors]
        a = self.virtual.anchor_m[:, :2]
        return np.column_stack([self.wall_map.crosses_wall(np.broadcast_to(a[m], p.shape), p) for m in anchors]
                               + [np.zeros((len(p), 0), bool)])

    def expected(self, xy: np.ndarray, anchor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The expected components of one anchor from every hypothesis.

        Returns
        -------
        delay_s : (n, K) float64
            Column 0 the direct path, then the anchor's virtual anchors (in the hard form
            only those :attr:`~raytrack.tracking.virtual_anchors.VirtualAnchors.reachable`);
            with vertical mirrors the same block again per mirror, as its images.
        weight : (n, K) float64
            ``P_k(x)`` (0: not expected).
        sigma_extra_s : (n, K) float64
            Model σ added in quadrature (``σ_map``, or ``blocked_sigma_s`` for a blocked direct path).
        """
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))[:, :2]
        if not 0 <= int(anchor) < len(self.virtual.anchor_m):
            raise InputError(f"anchor must lie in 0..{len(self.virtual.anchor_m) - 1}, got {anchor!r}")
        a = self.virtual.anchor_m[int(anchor)]
        dz2 = self.height_offsets_m2()[int(anchor)]  # (J,)
        direct_m = np.sqrt(np.sum((p - a[:2]) ** 2, axis=1))  # plan lengths
        mine = self.virtual.anchor_index == int(anchor)
        if self.mode == "hard":  # VAs never visible add nothing (the soft form may still give them weight)
            mine &= self.virtual.reachable
        cols = np.flatnonzero(mine)
        sub = self.virtual.select(cols)
        view = visibility(sub, self.reflectors, p, wall_map=self.wall_map)  # plan delays (anchor height)
        w = np.where(view.visible, self.detection_probability, 0.0)
        if self.mode == "soft":
            off, _ = reflection_softness(sub, self.reflectors, p)
            # blocked legs stay blocked: only VAs whose specular point is off the wall gain weight
            w = np.where(view.visible | ~(off > 0), w, self.detection_probability * np.exp(-self.soft_weight_1_m2 * off**2))
        va_m = view.delay_s * SPEED_OF_LIGHT_M_S
        if np.any((w > 0) & (va_m < direct_m[:, None] * (1 - 1e-12))):  # τ_k ≥ τ_direct where expected
            raise InputError("a virtual anchor is nearer than its anchor: the virtual anchors are not of these anchors")
        blocked = self._blocked(p, np.array([int(anchor)]))[:, 0]
        w0 = np.where(blocked, self.blocked_detection_probability, self.los_detection_probability)
        s0 = np.where(blocked, self.blocked_sigma_s, self.direct_sigma)
        plan_m = np.column_stack([direct_m, va_m])
        weight = np.column_stack([w0, w])
        extra = np.column_stack([s0, np.full(view.delay_s.shape, self.map_sigma_s)])
        # the plain paths, then each vertical image of every one of them (same visibility, scaled P)
        delay = np.concatenate([np.sqrt(plan_m**2 + h2) for h2 in dz2], axis=1) / SPEED_OF_LIGHT_M_S
        scale = np.repeat(np.r_[1.0, np.full(len(dz2) - 1, self.vertical_detection_factor)], plan_m.shape[1])
        weight = np.tile(weight, len(dz2)) * scale
        weight[:, plan_m.shape[1]::plan_m.shape[1]] *= ~blocked[:, None]  # a blocked direct path: no vertical images
        if self.budget is not None:  # the same visibility (and soft weight), each P from its link budget
            shape = np.where(w > 0, w / self.detection_probability, 0.0) if self.detection_probability > 0 else w > 0
            own = self._budget_probability(p, a[:2], sub, dz2, blocked)
            weight = own * (np.tile(np.column_stack([np.ones(len(p)), shape]), len(dz2)) * (weight > 0))
        if self.first_path == "explained":
            weight[:, 0] = np.maximum(weight[:, 0], 1e-12)  # the direct path stays the first expected component
        return delay, weight, np.tile(extra, len(dz2))

    def _budget_probability(self, p: np.ndarray, anchor_xy: np.ndarray, sub: VirtualAnchors, dz2: np.ndarray,
                            blocked: np.ndarray) -> np.ndarray:
        """``(n, J (1 + V))`` eq. (1) of :mod:`~raytrack.tracking.mpc_budget` in :meth:`expected`'s layout."""
        bud = self.budget
        assert bud is not None
        normal, power, gain = self._bounce_tables(sub)
        d_va = p[:, None, :] - sub.position_m[None]
        r_va, r_0 = np.linalg.norm(d_va, axis=2), np.linalg.norm(p - anchor_xy, axis=1)
        across = np.abs(np.einsum("nvi,vi->nv", d_va, normal))
        mirrors = np.vstack([np.ones(bud.mirror_power.shape[1]), bud.mirror_power])
        cols = []
        for j, h2 in enumerate(dz2):
            l0, lv = np.sqrt(r_0**2 + h2), np.sqrt(r_va**2 + h2)
            f0 = np.where(blocked, bud.blocked_power, 1.0) if j == 0 else table_value(mirrors[j], np.sqrt(h2) / l0)
            fv = gain * table_rows(power, across / lv) * (1.0 if j == 0 else table_value(mirrors[j], np.sqrt(h2) / lv))
            cols += [(bud.snr_1m * f0 / l0**2)[:, None], bud.snr_1m * fv / lv**2]
        return bud.probability(np.concatenate(cols, axis=1))

    def log_likelihood(self, xy: np.ndarray, anchor: int, delay_s: np.ndarray,
                       delay_sigma_s: np.ndarray | None = None) -> np.ndarray:
        """Eq. (2) for one anchor's measured components ``delay_s (L,)``: ``(n,)`` log-likelihoods."""
        z = np.asarray(delay_s, dtype=np.float64).reshape(-1)
        s = np.full(len(z), np.nan) if delay_sigma_s is None else np.asarray(delay_sigma_s, np.float64).reshape(-1)
        if s.shape != z.shape:
            raise InputError(f"delay_sigma_s must have the shape of delay_s {z.shape}, got {s.shape}")
        if not np.all(np.isfinite(z)) or np.any(z < 0):
            raise InputError("measured delays must be finite and >= 0")
        s = np.where(np.isfinite(s) & (s > 0), s, self.sigma_s)
        tau, w, extra = self.expected(xy, anchor)
        explain = self.first_path == "explained" and len(z) > 0
        if explain:
            # the direct path (column 0, the earliest) and the first arrival are the TOA's; each later
            # path keeps the share of its detection that the direct path's pulse does not hold
            first = int(np.argmin(z))
            z, s = np.delete(z, first), np.delete(s, first)
            if self.resolution_s > 0:
                share = resolved_share(tau[:, 1:] - tau[:, :1], float(self.resolution_s))
                w = np.column_stack([w[:, :1], w[:, 1:] * share])
            tau, w, extra = tau[:, 1:], w[:, 1:], extra[:, 1:]
        if self.resolution_s > 0:  # unresolved expected components are one
            tau, w, e2 = np.array(tau), np.array(w), np.array(extra) ** 2
            merge_rows(tau, w, e2, float(self.resolution_s))
            extra = np.sqrt(e2)
        var = s[None, None, :] ** 2 + extra[:, :, None] ** 2  # (n, K, L)
        log_n = -0.5 * (z[None, None, :] - tau[:, :, None]) ** 2 / var - 0.5 * np.log(var) - _LOG_SQRT_2PI
        with np.errstate(divide="ignore"):
            terms = np.concatenate([np.full((len(tau), 1, len(z)), math.log(self.clutter_rate / self.max_delay_s)),
                                    np.log(w)[:, :, None] + log_n], axis=1)
        peak = terms.max(axis=1, keepdims=True)
        log_lambda = (peak + np.log(np.sum(np.exp(terms - peak), axis=1, keepdims=True)))[:, 0, :]  # eq. (1)
        return self.tempering * (-self.clutter_rate - w.sum(axis=1) + log_lambda.sum(axis=1))  # eq. (2)

    def epoch_log_likelihood(self, xy: np.ndarray, components: "MultipathComponents",
                             anchors: np.ndarray, band_share: np.ndarray | None = None) -> np.ndarray:
        """Sum of eq. (2) over the CIRs of one epoch.

        Parameters
        ----------
        xy : (n, 2) float64
        components : raytrack.channel.mpc.MultipathComponents
            One epoch's components (``cir_index`` 0..num_cirs−1).
        anchors : (num_cirs,) int64
            The anchor of each CIR (a CIR with no component still counts: its expected
            components were all missed).
        band_share : ignored
            The term is built for one bandwidth (the seam's argument,
            :class:`~raytrack.tracking.likelihood.MultipathTerm`).

        Returns
        -------
        (n,) float64
        """
        idx = np.asarray(anchors, dtype=np.int64).reshape(-1)
        if len(idx) != components.num_cirs:
            raise InputError(f"anchors must name the anchor of each of the {components.num_cirs} CIRs, got {len(idx)}")
        if self.mode == "soft":
            p = self._anchored_points(xy, idx)
            total = np.zeros(len(p))
            for c, m in enumerate(idx):
                mine = components.cir_index == c
                total += self.log_likelihood(p, int(m), components.delay_s[mine], components.delay_sigma_s[mine])
            return total  # tempered per CIR
        return self.score_epoch(self.epoch_geometry(xy, idx), components)

    def _anchored_points(self, xy: np.ndarray, idx: np.ndarray) -> np.ndarray:
        if len(idx) and not (0 <= idx.min() and idx.max() < len(self.virtual.anchor_m)):
            raise InputError(f"anchors must lie in 0..{len(self.virtual.anchor_m) - 1}, got {idx.tolist()}")
        return np.ascontiguousarray(np.atleast_2d(np.asarray(xy, dtype=np.float64))[:, :2])

    def epoch_geometry(self, xy: np.ndarray, anchors: np.ndarray) -> "EpochGeometry":
        """Which virtual anchors each hypothesis sees and which direct paths a wall blocks, for the hard
        form's :meth:`score_epoch`: the receiver's settings do not enter, so terms that
        :meth:`shares_geometry` with this one score the same geometry."""
        idx = np.asarray(anchors, dtype=np.int64).reshape(-1)
        p = self._anchored_points(xy, idx)
        reach, _, _ = self._reach  # type: ignore[attr-defined]
        used = np.unique(idx)
        keep, sub = self._used_vas(tuple(used.tolist()))
        if sub is None:  # every anchor's VAs: no copy
            visible = visible_by_va(reach, self.reflectors, p, wall_map=self.wall_map)
        else:
            visible = np.zeros((len(reach), len(p)), bool)
            visible[keep] = visible_by_va(sub, self.reflectors, p, wall_map=self.wall_map)
        blocked = np.zeros((len(p), len(self.virtual.anchor_m)), bool)
        blocked[:, used] = self._blocked(p, used)
        return EpochGeometry(p, idx, np.ascontiguousarray(visible.T), blocked)

    def shares_geometry(self, other: "MultipathLikelihood") -> bool:
        """Whether ``other``'s :meth:`epoch_geometry` is this one's (the same virtual anchors, reflectors,
        walls, line of sight, heights and mirrors)."""
        return (other.virtual is self.virtual and other.reflectors is self.reflectors
                and other.wall_map is self.wall_map and other.line_of_sight is self.line_of_sight
                and other.tag_height_m == self.tag_height_m and other.vertical_mirrors_m == self.vertical_mirrors_m)

    def score_epoch(self, geometry: "EpochGeometry", components: "MultipathComponents") -> np.ndarray:
        """The hard form of :meth:`epoch_log_likelihood` on a computed :meth:`epoch_geometry`."""
        if self.mode != "hard":
            raise InputError("score_epoch is the hard form's; the soft form scores through epoch_log_likelihood")
        idx = geometry.anchors
        if len(idx) != components.num_cirs:
            raise InputError(f"the geometry holds {len(idx)} CIRs, the components {components.num_cirs}")
        z = np.asarray(components.delay_s, dtype=np.float64)
        if not np.all(np.isfinite(z)) or np.any(z < 0):
            raise InputError("measured delays must be finite and >= 0")
        s = np.asarray(components.delay_sigma_s, dtype=np.float64)
        s = np.where(np.isfinite(s) & (s > 0), s, self.sigma_s)
        order = np.lexsort((z, components.cir_index))  # the kernel's binary search needs delays sorted per CIR
        comp_start = np.searchsorted(components.cir_index[order], np.arange(len(idx) + 1)).astype(np.int64)
        _, _, scene = self._reach  # type: ignore[attr-defined]
        p = geometry.xy_m
        out = np.zeros(len(p))
        epoch_kernel(scene, KernelEpoch(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]),
                                        geometry.visible, geometry.blocked, idx, comp_start,
                                        np.ascontiguousarray(z[order]), np.ascontiguousarray(s[order] ** 2)), out)
        if self.tempering != 1.0:
            out *= self.tempering
        return out

