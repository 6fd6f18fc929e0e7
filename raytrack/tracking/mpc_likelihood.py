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

Forms (``mode``): ``"hard"`` — ``P_k = detection_probability`` where the VA is visible, 0
elsewhere; ``"soft"`` — the segment check relaxed for map errors at wall ends and
doorways: a VA whose specular point falls ``v`` metres off its wall keeps
``P_k = detection_probability · exp(−λ v²)`` (λ = ``soft_weight_1_m2``); occlusion and the
wrong side of the wall stay hard. The direct path has ``los_detection_probability`` where
the wall map sees no wall between anchor and x, ``blocked_detection_probability`` (and the
wider ``blocked_sigma_s``, for the slower through-wall path) where it does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.tracking.constraints import WallMap
from raytrack.tracking.virtual_anchors import Reflectors, VirtualAnchors, reflection_softness, visibility

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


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

    def __post_init__(self) -> None:
        for name in ("detection_probability", "los_detection_probability", "blocked_detection_probability"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InputError(f"{name} must lie in [0, 1], got {v!r}")
        for name in ("clutter_rate", "max_delay_s", "sigma_s", "blocked_sigma_s", "soft_weight_1_m2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be positive and finite, got {v!r}")
        if not (math.isfinite(self.map_sigma_s) and self.map_sigma_s >= 0):
            raise InputError(f"map_sigma_s must be finite and >= 0, got {self.map_sigma_s!r}")
        if self.mode not in ("hard", "soft"):
            raise InputError(f"mode must be 'hard' or 'soft', got {self.mode!r}")

    def expected(self, xy: np.ndarray, anchor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The expected components of one anchor from every hypothesis.

        Returns
        -------
        delay_s : (n, K) float64
            Column 0 the direct path, then the anchor's virtual anchors (in the hard form
            only those :attr:`~raytrack.tracking.virtual_anchors.VirtualAnchors.reachable`).
        weight : (n, K) float64
            ``P_k(x)`` (0: not expected).
        sigma_extra_s : (n, K) float64
            Model σ added in quadrature (``σ_map``, or ``blocked_sigma_s`` for a blocked direct path).
        """
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))[:, :2]
        if not 0 <= int(anchor) < len(self.virtual.anchor_m):
            raise InputError(f"anchor must lie in 0..{len(self.virtual.anchor_m) - 1}, got {anchor!r}")
        a = self.virtual.anchor_m[int(anchor)]
        dz2 = 0.0 if self.tag_height_m is None else (a[2] - float(self.tag_height_m)) ** 2
        direct = np.sqrt(np.sum((p - a[:2]) ** 2, axis=1) + dz2) / SPEED_OF_LIGHT_M_S
        mine = self.virtual.anchor_index == int(anchor)
        if self.mode == "hard":  # VAs never visible add nothing (the soft form may still give them weight)
            mine &= self.virtual.reachable
        cols = np.flatnonzero(mine)
        sub = self.virtual.select(cols)
        view = visibility(sub, self.reflectors, p, tag_height_m=self.tag_height_m, wall_map=self.wall_map)
        w = np.where(view.visible, self.detection_probability, 0.0)
        if self.mode == "soft":
            off, _ = reflection_softness(sub, self.reflectors, p)
            # blocked legs stay blocked: only VAs whose specular point is off the wall gain weight
            w = np.where(view.visible | ~(off > 0), w, self.detection_probability * np.exp(-self.soft_weight_1_m2 * off**2))
        if np.any((w > 0) & (view.delay_s < direct[:, None] * (1 - 1e-12))):  # τ_k ≥ τ_direct where expected
            raise InputError("a virtual anchor is nearer than its anchor: the virtual anchors are not of these anchors")
        blocked = self.wall_map.crosses_wall(np.broadcast_to(a[:2], p.shape), p)
        w0 = np.where(blocked, self.blocked_detection_probability, self.los_detection_probability)
        s0 = np.where(blocked, self.blocked_sigma_s, self.map_sigma_s)
        delay = np.column_stack([direct, view.delay_s])
        weight = np.column_stack([w0, w])
        extra = np.column_stack([s0, np.full(view.delay_s.shape, self.map_sigma_s)])
        return delay, weight, extra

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
        var = s[None, None, :] ** 2 + extra[:, :, None] ** 2  # (n, K, L)
        log_n = -0.5 * (z[None, None, :] - tau[:, :, None]) ** 2 / var - 0.5 * np.log(var) - _LOG_SQRT_2PI
        with np.errstate(divide="ignore"):
            terms = np.concatenate([np.full((len(tau), 1, len(z)), math.log(self.clutter_rate / self.max_delay_s)),
                                    np.log(w)[:, :, None] + log_n], axis=1)
        peak = terms.max(axis=1, keepdims=True)
        log_lambda = (peak + np.log(np.sum(np.exp(terms - peak), axis=1, keepdims=True)))[:, 0, :]  # eq. (1)
        return -self.clutter_rate - w.sum(axis=1) + log_lambda.sum(axis=1)  # eq. (2)

    def epoch_log_likelihood(self, xy: np.ndarray, components, anchors: np.ndarray) -> np.ndarray:
        """Sum of eq. (2) over the CIRs of one epoch.

        Parameters
        ----------
        xy : (n, 2) float64
        components : raytrack.channel.mpc.MultipathComponents
            One epoch's components (``cir_index`` 0..num_cirs−1).
        anchors : (num_cirs,) int64
            The anchor of each CIR (a CIR with no component still counts: its expected
            components were all missed).
        """
        idx = np.asarray(anchors, dtype=np.int64).reshape(-1)
        if len(idx) != components.num_cirs:
            raise InputError(f"anchors must name the anchor of each of the {components.num_cirs} CIRs, got {len(idx)}")
        total = np.zeros(len(np.atleast_2d(xy)))
        for c, m in enumerate(idx):
            mine = components.cir_index == c
            total += self.log_likelihood(xy, int(m), components.delay_s[mine], components.delay_sigma_s[mine])
        return total

