"""The compiled epoch kernel of the multipath likelihood: eq. (2) of :mod:`~raytrack.tracking.mpc_likelihood` for many hypotheses.

Per hypothesis and CIR the expected components are the direct path and the visible
virtual anchors of the CIR's anchor, each with one copy per vertical image (the plain
path, then its reflection in each horizontal mirror: floor, ceiling). The measured delays
of a CIR are sorted, so each expected component visits only the measured components
within ``CUTOFF_SIGMA`` σ of its delay (a binary search): a Gaussian term further out adds
less than ``e^{-CUTOFF_SIGMA²/2}`` of itself to an intensity that the clutter floor keeps
above ``μ_c / T_max`` — about 1e-20 relative for the defaults, far below round-off of the
sum. The intensity is summed linearly (it never underflows: the clutter floor).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.tracking.mpc_budget import TABLE_DEGREE

CUTOFF_SIGMA = 10.0
"""Gaussian terms beyond this many σ of a measured delay are skipped (see module doc)."""

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


@njit(cache=True, nogil=True)
def _first_at_or_after(z, lo, hi, value):
    """Smallest index in ``[lo, hi)`` with ``z[index] >= value`` (``hi`` if none); ``z`` sorted."""
    while lo < hi:
        mid = (lo + hi) // 2
        if z[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _add_component(acc, z, s2, l0, l1, tau, weight, extra2, cutoff2, max_s2):
    """``acc[l] += w N(z_l; τ, s_l² + extra²)`` for the measured ``l`` near ``τ``."""
    reach = math.sqrt(cutoff2 * (max_s2 + extra2))
    l = _first_at_or_after(z, l0, l1, tau - reach)
    while l < l1 and z[l] <= tau + reach:
        var = s2[l] + extra2
        r = z[l] - tau
        q = r * r / var
        if q < cutoff2:
            acc[l - l0] += weight * _INV_SQRT_2PI / math.sqrt(var) * math.exp(-0.5 * q)
        l += 1


@njit(cache=True, nogil=True)
def _sort_by_delay(tau, w, e2, k):
    """Insertion sort of the first ``k`` expected components by delay (k is a few dozen)."""
    for a in range(1, k):
        t, ww, ee = tau[a], w[a], e2[a]
        b = a - 1
        while b >= 0 and tau[b] > t:
            tau[b + 1], w[b + 1], e2[b + 1] = tau[b], w[b], e2[b]
            b -= 1
        tau[b + 1], w[b + 1], e2[b + 1] = t, ww, ee


@njit(cache=True, nogil=True)
def resolved_share(gap_s, resolution_s):
    """Share of a path's detection that is its own, ``gap_s`` after the direct path: a smoothstep of
    ``gap / resolution``, 0 inside the direct path's pulse, 1 a resolution after it."""
    x = np.minimum(np.maximum(gap_s / resolution_s, 0.0), 1.0)  # scalars in the kernel, arrays beside it
    return x * x * (3.0 - 2.0 * x)


@njit(cache=True, nogil=True)
def _merge_unresolved(tau, w, e2, start, k, resolution_s):
    """Merge runs of sorted components ``start..k−1`` less than ``resolution_s`` apart (in place, written
    from ``start`` on); returns the new end.

    A run is one component: detected when any of its paths is, ``P = 1 − Π(1 − P_k)``, at
    the ``P``-weighted mean delay, with the run's delay spread added to its model variance.
    Neighbours chain: a dense office CIR (a path every 0.1–0.4 m over 2 m) becomes one
    component at its mean. Runs cut at one resolution from their first instead score the
    office's line-of-sight epochs better (the truth's deficit to a grid's best 8.1 → 2.9
    nats) but move a run's boundary with every hypothesis, and tracked worse (L-corridor,
    all anchors, 30 s, seed 0: 0.21 → 1.10 m RMSE).
    """
    out = start
    a = start
    while a < k:
        b = a + 1
        while b < k and tau[b] - tau[b - 1] < resolution_s:
            b += 1
        if b == a + 1:
            tau[out], w[out], e2[out] = tau[a], w[a], e2[a]
        else:
            miss, sw, st, se = 1.0, 0.0, 0.0, 0.0
            for j in range(a, b):
                miss *= 1.0 - w[j]
                sw += w[j]
                st += w[j] * tau[j]
                se += w[j] * e2[j]
            mean = st / sw
            spread = 0.0
            for j in range(a, b):
                spread += w[j] * (tau[j] - mean) ** 2
            tau[out], w[out], e2[out] = mean, 1.0 - miss, (se + spread) / sw
        out += 1
        a = b
    return out


class KernelScene(NamedTuple):
    """What the epoch kernel reads of one multipath likelihood (built once).

    anchor_xy : (M, 2) float64
    dz2 : (M, J) float64
        Squared height differences of the vertical images (column 0 the plain path).
    va_xy : (V, 2) float64
        Virtual anchors sorted by anchor; ``va_start (M + 1,)`` their CSR offsets.
    va_normal : (V, 2) float64
        Unit normal of the reflector of each VA's last bounce (the one before the tag).
    va_power : (V, G) float64
        That reflector's ``|Γ|²`` on the uniform ``cos θ`` grid of [0, 1]; ``va_gain (V,)``
        the earlier bounces' power (order 2), 1 for order 1.
    mirror_power : (J, G) float64
        ``|Γ|²`` of each vertical image's horizontal mirror (row 0, the plain path: ones).
    weights : (4,) float64
        Without a budget: ``P`` of a clear direct path, a blocked one, a visible VA, and
        the factor of a vertical image (a blocked direct path has none).
    extra2 : (3,) float64
        Model variance added to a clear direct path, a blocked one and a reflection.
    budget : (5,) float64
        :meth:`~raytrack.tracking.mpc_budget.DetectionBudget.packed` (eq. 1 of that module
        gives every ``P``), or zeros: the constant ``weights``.
    detection_form : (5,) float64
        The budget's ``erfc_form()``, its ``kernel_table()``'s ``u0`` and ``1 / TABLE_STEP``
        (zeros without a budget).
    detection_table : (cells, TABLE_DEGREE + 1) float64
        That table's coefficients.
    settings : (5,) float64
        ``resolution_s`` (expected components closer than this are one, 0: never),
        ``μ_c / T_max``, ``μ_c``, ``CUTOFF_SIGMA²``, and 1 when the first arrival is
        explained (the earliest measured component of a CIR is the first-path density's:
        it and the direct path are left out, and each later path keeps the share
        :func:`resolved_share` of its ``P``; a CIR with no component still pays the direct
        path's miss).
    """

    anchor_xy: np.ndarray
    dz2: np.ndarray
    va_xy: np.ndarray
    va_start: np.ndarray
    va_normal: np.ndarray
    va_power: np.ndarray
    va_gain: np.ndarray
    mirror_power: np.ndarray
    weights: np.ndarray
    extra2: np.ndarray
    budget: np.ndarray
    detection_form: np.ndarray
    detection_table: np.ndarray
    settings: np.ndarray


class KernelEpoch(NamedTuple):
    """One epoch's hypotheses and components.

    px, py : (n,) float64
    visible : (n, V) bool
        Point-major: a hypothesis's virtual anchors are contiguous (VA-major rows, as
        :func:`~raytrack.tracking.virtual_anchors.visible_by_va` gives them, made every read a
        cache miss).
    blocked : (n, M) bool
        The direct path crosses a wall.
    cir_anchor : (C,) int64
    comp_start : (C + 1,) int64
        CSR offsets of each CIR's components in ``z``/``s2`` (sorted by delay within a CIR).
    z, s2 : (L,) float64
        Measured delays and their variances.
    """

    px: np.ndarray
    py: np.ndarray
    visible: np.ndarray
    blocked: np.ndarray
    cir_anchor: np.ndarray
    comp_start: np.ndarray
    z: np.ndarray
    s2: np.ndarray


@njit(cache=True, nogil=True)
def _table(table, row, cos_t):
    """Linear interpolation of row ``row`` of a uniform table on [0, 1] at ``cos_t``."""
    g = table.shape[1] - 1
    x = min(max(cos_t, 0.0), 1.0) * g
    a = min(int(x), g - 1)
    f = x - a
    return table[row, a] * (1.0 - f) + table[row, a + 1] * f


@njit(cache=True, nogil=True)
def _detection(snr, form, table):
    """Eq. (1) of :mod:`~raytrack.tracking.mpc_budget` of a linear SNR, ``P_max Φ(margin / σ_fade)``.

    From :meth:`~raytrack.tracking.mpc_budget.DetectionBudget.kernel_table`; ``form`` is
    ``slope, offset, P_max / 2`` (its ``erfc_form``), the table's ``u0`` and ``1 / TABLE_STEP``.
    """
    if snr <= 0.0:
        return 0.0
    u = math.log(snr)
    x = (u - form[3]) * form[4]
    if x < 0.0:
        return form[2] * math.erfc(form[0] * u + form[1])  # far below the threshold: eq. (1) itself
    if x >= table.shape[0]:
        return 2.0 * form[2]  # erfc(< −6.5) is 2 to round-off
    cell = int(x)
    t = x - cell - 0.5
    p = table[cell, TABLE_DEGREE]
    for d in range(TABLE_DEGREE - 1, -1, -1):
        p = p * t + table[cell, d]
    return p


@njit(cache=True, nogil=True)
def epoch_kernel(scene, epoch, out):
    """Eq. (2) summed over the CIRs of one epoch, for every hypothesis (adds to ``out (n,)``).

    ``scene`` is a :class:`KernelScene`, ``epoch`` a :class:`KernelEpoch`.

    With a budget and the first arrival explained, a CIR with components never uses the
    direct path's ``P``, so the components' ``P`` are evaluated after sorting, once the
    direct path is known: a component whose ``P`` is surely positive is kept as
    ``w = −SNR`` until then (eq. (1) is the costliest step of a component).
    """
    anchor_xy, dz2, va_xy, va_start = scene.anchor_xy, scene.dz2, scene.va_xy, scene.va_start
    va_normal, va_power, va_gain, mirror_power = scene.va_normal, scene.va_power, scene.va_gain, scene.mirror_power
    weights, extra2, budget = scene.weights, scene.extra2, scene.budget
    resolution_s, clutter_density, clutter_rate = scene.settings[0], scene.settings[1], scene.settings[2]
    cutoff2, explain_first = scene.settings[3], scene.settings[4] > 0.0
    px, py, visible, blocked = epoch.px, epoch.py, epoch.visible, epoch.blocked
    cir_anchor, comp_start, z, s2 = epoch.cir_anchor, epoch.comp_start, epoch.z, epoch.s2
    use_budget = budget[0] > 0.0
    snr_1m = budget[0]
    form, table = scene.detection_form, scene.detection_table
    # erfc(x) > 1e-300 for x < 26: P > 0 wherever form[0] ln SNR + form[1] < 25 (a margin for round-off)
    positive_snr = math.exp((25.0 - form[1]) / form[0]) if use_budget else 0.0
    n = px.shape[0]
    J = dz2.shape[1]
    C = cir_anchor.shape[0]
    inv_c = 1.0 / SPEED_OF_LIGHT_M_S
    height = np.sqrt(dz2)  # the vertical images' height differences (their mirror's cos θ = height / length)
    max_len, max_k = 1, 1
    max_s2 = np.zeros(C)
    for c in range(C):
        max_len = max(max_len, comp_start[c + 1] - comp_start[c])
        m = cir_anchor[c]
        max_k = max(max_k, J * (1 + va_start[m + 1] - va_start[m]))
        for l in range(comp_start[c], comp_start[c + 1]):
            max_s2[c] = max(max_s2[c], s2[l])
    acc = np.empty(max_len)
    tau, w, e2 = np.empty(max_k), np.empty(max_k), np.empty(max_k)
    for i in range(n):
        total = 0.0
        for c in range(C):
            m = cir_anchor[c]
            l0, l1 = comp_start[c], comp_start[c + 1]
            defer = use_budget and explain_first and l1 > l0  # the direct path is not scored (doc)
            # the expected components of this hypothesis and CIR
            if blocked[i, m]:
                w0, e0, through = weights[1], extra2[1], budget[4]
            else:
                w0, e0, through = weights[0], extra2[0], 1.0
            k = 0
            dx, dy = px[i] - anchor_xy[m, 0], py[i] - anchor_xy[m, 1]
            r2 = dx * dx + dy * dy
            for j in range(J):
                if j > 0 and blocked[i, m]:
                    continue  # a blocked direct path has no vertical images
                length = math.sqrt(r2 + dz2[m, j])
                if use_budget:
                    inv = 1.0 / length
                    power = through if j == 0 else _table(mirror_power, j, height[m, j] * inv)
                    snr = snr_1m * power * (inv * inv)
                    if defer and (j == 0 or snr > positive_snr):
                        wj = -max(snr, 1e-300)  # P later, unless it is the direct path
                    else:
                        wj = _detection(snr, form, table)
                else:
                    wj = w0 if j == 0 else w0 * weights[3]
                if j == 0 and explain_first and wj >= 0.0:
                    wj = max(wj, 1e-12)  # the direct path stays the first expected component
                if wj != 0.0:
                    tau[k], w[k], e2[k] = length * inv_c, wj, e0
                    k += 1
            for v in range(va_start[m], va_start[m + 1]):
                if not visible[i, v]:
                    continue
                dx, dy = px[i] - va_xy[v, 0], py[i] - va_xy[v, 1]
                r2 = dx * dx + dy * dy
                across = abs(dx * va_normal[v, 0] + dy * va_normal[v, 1])
                for j in range(J):
                    length = math.sqrt(r2 + dz2[m, j])
                    if use_budget:
                        inv = 1.0 / length
                        power = va_gain[v] * _table(va_power, v, across * inv)
                        if j > 0:
                            power *= _table(mirror_power, j, height[m, j] * inv)
                        snr = snr_1m * power * (inv * inv)
                        wj = -snr if defer and snr > positive_snr else _detection(snr, form, table)
                    else:
                        wj = weights[2] if j == 0 else weights[2] * weights[3]
                    if wj != 0.0:
                        tau[k], w[k], e2[k] = length * inv_c, wj, extra2[2]
                        k += 1
            a0 = 0
            if resolution_s > 0.0 and k > 1:
                _sort_by_delay(tau, w, e2, k)  # stable: the direct path stays first among equal delays
            if explain_first and l1 > l0:
                # the first measured component and the direct path are the first-path density's; a later
                # path keeps the share of its detection the direct path's pulse does not hold
                a0 = 1
                l0 += 1
                for a in range(a0, k):
                    if w[a] < 0.0:
                        w[a] = _detection(-w[a], form, table)
                    if resolution_s > 0.0:
                        w[a] *= resolved_share(tau[a] - tau[0], resolution_s)
            if resolution_s > 0.0 and k > a0 + 1:
                k = _merge_unresolved(tau, w, e2, a0, k, resolution_s)
            # eq. (2): the missed mass, then the intensity at each measured component
            wsum = 0.0
            for l in range(l1 - l0):
                acc[l] = clutter_density
            for a in range(a0, k):
                wsum += w[a]
                if l1 > l0:
                    _add_component(acc, z, s2, l0, l1, tau[a], w[a], e2[a], cutoff2, max_s2[c])
            total += -clutter_rate - wsum
            # Σ log λ_l as the log of a product (one log per CIR, not per component): every
            # λ_l ≥ the clutter floor, and the product is flushed before it could overflow
            prod = 1.0
            for l in range(l1 - l0):
                prod *= acc[l]
                if prod > 1e200 or prod < 1e-200:
                    total += math.log(prod)
                    prod = 1.0
            total += math.log(prod)
        out[i] += total


@njit(cache=True, nogil=True)
def merge_rows(tau, w, e2, resolution_s):
    """:func:`_merge_unresolved` on each row of dense ``(n, K)`` expected components (in place).

    Components of weight 0 are dropped first; a row's merged components come first, the
    rest of the row is padded with weight 0 (and delay 0).
    """
    n, K = tau.shape
    rt, rw, re = np.empty(K), np.empty(K), np.empty(K)
    for i in range(n):
        k = 0
        for a in range(K):
            if w[i, a] > 0.0:
                rt[k], rw[k], re[k] = tau[i, a], w[i, a], e2[i, a]
                k += 1
        if k > 1:
            _sort_by_delay(rt, rw, re, k)
            k = _merge_unresolved(rt, rw, re, 0, k, resolution_s)
        for a in range(K):
            if a < k:
                tau[i, a], w[i, a], e2[i, a] = rt[a], rw[a], re[a]
            else:
                tau[i, a], w[i, a], e2[i, a] = 0.0, 0.0, 0.0
