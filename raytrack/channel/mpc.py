"""Multipath components (MPCs) of a band-limited, noisy CIR: delays, amplitudes, uncertainties.

Model of one CIR row (the receiver of :func:`raytrack.channel.cir.band_limited_cir`, plus
complex Gaussian noise white in the receiver band ``|f| ≤ B/2``, per-sample power σ²)::

    y[n] = Σ_k a_k p(t_n − τ_k) + w[n]                                               (1)

with the known pulse ``p`` of the CIR (truncated, as the simulator truncates it, to ± 32
periods for a sinc and ± 8 for a raised cosine around its centre sample).

Extraction, per row and vectorised over rows, is search-and-subtract (CLEAN / matching
pursuit) with cyclic re-estimation (RELAX, Li & Stoica 1996):

1. matched filter of the residual on the sample grid, ``c(τ) = <r, p_τ>``; the candidate
   is its largest normalised power, at least ``min_separation_s`` (one pulse period by
   default) from every component found so far;
2. sub-sample refinement: iterated parabolic (Newton) steps on
   ``J(τ) = |<r, p_τ>|² / <p_τ, p_τ>``, the single-path least-squares fit, with steps of
   1/2 … 1/250 sample; ``a = <r, p_τ> / <p_τ, p_τ>``;
3. detection test (model order) on the normalised statistic

       s(τ) = J(τ) / (σ² f_s / B)          (Exp(1) at any fixed τ on noise alone)      (2)

   accepted when ``s ≥ κ`` and ``|a|²`` is within ``dynamic_range_db`` of the strongest
   component of the row; otherwise the row stops;
4. the new component is subtracted and every earlier component of the row is re-fitted
   on the residual plus itself (one RELAX sweep); four more sweeps at the end.

False-alarm rule: κ is chosen so that noise alone yields a component with probability
``false_alarm_probability`` per CIR (per stopping test). The maximum of the envelope of
the matched-filter output (a complex Gaussian process of rms bandwidth β, the pulse's)
over a record of duration D exceeds κ with probability at most (Rice's up-crossing rate)

    P_FA(κ) = e^{−κ} (1 + 2 √(π κ) β D)                                             (3)

Uncertainty: the Cramér–Rao bound of the delay of one pulse of unknown complex amplitude
in white noise (Fisher information ``(2/N0) |a|² ∫|p'|² dt``)::

    σ_τ = 1 / (2π β √(2 SNR)),   SNR = |a|² E_p / N0 = |a|² E_p B / σ²,
    β² = ∫ f² |P(f)|² df / ∫ |P(f)|² df                                               (4)

(``β = B / √12`` for the sinc). ``SNR`` is also ``|a|² / var(â)``; the reported
``delay_sigma_s`` plugs the estimated ``|â|²`` into eq. (4).

Resolution: two paths closer than about one pulse period come out as one component (at
a delay between them for paths in phase: at a tenth of a period, the midpoint and twice
the amplitude). What a one-pulse fit leaves of such a pair can be picked up as weaker
"ghost" components about a period either side (10–30 dB down, so below the detection
threshold unless the SNR is high or there is no noise). Paths further than two periods
from every other path are recovered to 1/50 of a sample and 2 % in amplitude without
noise (traced shoebox, raised cosine); between one and two periods their error grows to
about a tenth of a sample. A sinc CIR keeps 1/t pulse tails cut at 32 periods: components
below about −40 dB of the strongest are unreliable there.

Receiver noise of model (1): :func:`add_receiver_noise` draws it for a CIR (what a
simulator hands to :func:`extract_mpc`).

MPC files: :func:`read_mpc` reads ``time_s,anchor_id,delay_s,amplitude_db[,delay_sigma_s]``
(one row per component; rows in time order; the conventions of
:mod:`raytrack.tracking.csvio`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from raytrack.channel.cir import _TAIL_PERIODS, BandLimitedCIR, checked_count, pulse_period_s, pulse_shape
from raytrack.errors import InputError

_STEPS = (0.5, 0.1, 0.02, 0.004)  # parabolic refinement steps, in samples


@dataclass(frozen=True, slots=True)
class MultipathComponents:
    """Multipath components of a batch of CIRs, flat (ragged) with an index column.

    Rows are sorted by ``cir_index``, then by delay. ``counts()`` gives the number per CIR;
    a CIR without a component simply has no row.

    Attributes
    ----------
    cir_index : (N,) int64
        CIR (row of ``BandLimitedCIR.h``, or epoch × anchors + anchor for a file) of each.
    delay_s : (N,) float64
    amplitude : (N,) complex128
        ``a_k`` of eq. (1) (carrier phase included, as in the CIR); from a file, the
        magnitude with phase 0 (the format has none).
    delay_sigma_s : (N,) float64
        Eq. (4); 0 without noise; NaN when unknown (a file without the column).
    snr_db : (N,) float64
        ``10 log10(|a|² E_p B / σ²)``; +inf without noise, NaN when unknown.
    num_cirs : int
    """

    cir_index: np.ndarray
    delay_s: np.ndarray
    amplitude: np.ndarray
    delay_sigma_s: np.ndarray
    snr_db: np.ndarray
    num_cirs: int

    def __post_init__(self) -> None:
        n = np.shape(self.cir_index)
        for name in ("delay_s", "amplitude", "delay_sigma_s", "snr_db"):
            if np.shape(getattr(self, name)) != n or len(n) != 1:
                raise InputError(f"MultipathComponents.{name} must have shape {n}, got {np.shape(getattr(self, name))}")
        if len(self.cir_index) and (self.cir_index.min() < 0 or self.cir_index.max() >= self.num_cirs):
            raise InputError(f"MultipathComponents.cir_index must lie in 0..{self.num_cirs - 1}")

    def __len__(self) -> int:
        return len(self.delay_s)

    def counts(self) -> np.ndarray:
        """``(num_cirs,)`` int64: components per CIR."""
        return np.bincount(self.cir_index, minlength=self.num_cirs).astype(np.int64)

    def of(self, cir: int) -> "MultipathComponents":
        """The components of one CIR (``cir_index`` kept)."""
        keep = self.cir_index == int(cir)
        return MultipathComponents(self.cir_index[keep], self.delay_s[keep], self.amplitude[keep],
                                   self.delay_sigma_s[keep], self.snr_db[keep], self.num_cirs)


def rms_bandwidth_hz(bandwidth_hz: float, pulse: str = "raised_cosine", rolloff: float = 0.5) -> float:
    """β of eq. (4) for :func:`~raytrack.channel.cir.pulse_shape`'s pulse.

    sinc: ``B/√12`` (flat spectrum on ``|f| ≤ B/2``); raised cosine of period T: flat to
    ``(1 − β)/2T`` then a cosine taper to ``(1 + β)/2T``, integrated on a fine grid.
    """
    period = pulse_period_s(bandwidth_hz, pulse, rolloff)  # type: ignore[arg-type]  (validates)
    if pulse == "sinc" or rolloff == 0.0:
        return float(bandwidth_hz) / math.sqrt(12.0)
    f1, f2 = (1.0 - rolloff) / (2.0 * period), (1.0 + rolloff) / (2.0 * period)
    f = np.linspace(0.0, f2, 200_001)
    spectrum = np.where(f <= f1, 1.0, 0.5 * (1.0 + np.cos(np.pi * period / rolloff * (f - f1))))
    return float(np.sqrt(np.trapezoid(f**2 * spectrum**2, f) / np.trapezoid(spectrum**2, f)))


def delay_crlb_s(snr: np.ndarray | float, bandwidth_hz: float, pulse: str = "raised_cosine",
                 rolloff: float = 0.5) -> np.ndarray:
    """Eq. (4): ``σ_τ = 1 / (2π β √(2 SNR))`` for a linear ``SNR = |a|² E_p B / σ²``."""
    beta = rms_bandwidth_hz(bandwidth_hz, pulse, rolloff)
    with np.errstate(divide="ignore"):
        return 1.0 / (2.0 * np.pi * beta * np.sqrt(2.0 * np.asarray(snr, dtype=np.float64)))


def detection_threshold(false_alarm_probability: float, duration_s: float, rms_bandwidth: float) -> float:
    """κ solving eq. (3), ``P_FA(κ) = false_alarm_probability`` (bisection; P_FA falls with κ)."""
    pfa = float(false_alarm_probability)
    if not 0.0 < pfa < 1.0:
        raise InputError(f"false_alarm_probability must lie in (0, 1), got {false_alarm_probability!r}")
    rate = 2.0 * math.sqrt(math.pi) * rms_bandwidth * duration_s
    lo, hi = 0.0, 50.0 + math.log(1.0 + rate)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if math.exp(-mid) * (1.0 + rate * math.sqrt(mid)) > pfa:  # eq. (3)
            lo = mid
        else:
            hi = mid
    return hi


class _Fit:
    """Evaluates ``<r, p_τ>`` and ``<p_τ, p_τ>`` of truncated pulses on one CIR grid."""

    def __init__(self, cir: BandLimitedCIR) -> None:
        self.b, self.fs = cir.bandwidth_hz, cir.sample_rate_hz
        self.t0, self.num_t = float(cir.time_s[0]), cir.h.shape[1]
        self.pulse, self.rolloff = cir.pulse, cir.rolloff
        self.offsets = np.arange(-(w := math.ceil(_TAIL_PERIODS[cir.pulse] * self.period * self.fs)), w + 1)

    @property
    def period(self) -> float:
        return pulse_period_s(self.b, self.pulse, self.rolloff)  # type: ignore[arg-type]

    def window(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sample indices ``(..., 2W+1)`` (clipped) and pulse values (0 off the record)."""
        k = np.rint((tau - self.t0) * self.fs).astype(np.int64)[..., None] + self.offsets
        inside = (k >= 0) & (k < self.num_t)
        p = pulse_shape(self.t0 + k / self.fs - tau[..., None], self.b, self.pulse, self.rolloff)  # type: ignore[arg-type]
        return np.clip(k, 0, self.num_t - 1), np.where(inside, p, 0.0)

    def project(self, res: np.ndarray, rows: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``<r, p_τ>`` and ``<p_τ, p_τ>`` for residual rows ``rows`` (n,) at delays ``tau`` (n, G)."""
        k, p = self.window(tau)
        c = np.einsum("ngw,ngw->ng", res[rows[:, None, None], k], p)
        return c, np.einsum("ngw,ngw->ng", p, p)

    def refine(self, res: np.ndarray, rows: np.ndarray, tau: np.ndarray, steps) -> np.ndarray:
        """Iterated three-point parabolic maximisation of ``J(τ) = |<r,p_τ>|²/<p_τ,p_τ>``."""
        for h in steps:
            grid = tau[:, None] + np.array([-h, 0.0, h]) / self.fs
            c, pp = self.project(res, rows, grid)
            j = np.abs(c) ** 2 / np.maximum(pp, 1e-300)
            jm, j0, jp = j[:, 0], j[:, 1], j[:, 2]
            curv = jm - 2.0 * j0 + jp
            with np.errstate(invalid="ignore", divide="ignore"):
                step = np.where(curv < 0, 0.5 * (jm - jp) / curv, np.sign(jp - jm))  # parabola vertex
            tau = tau + np.clip(np.nan_to_num(step), -1.0, 1.0) * h / self.fs
        return tau

    def subtract(self, res: np.ndarray, rows: np.ndarray, tau: np.ndarray, amp: np.ndarray, sign: float) -> None:
        """``r ← r − sign · a p_τ`` on rows ``rows`` (in place)."""
        k, p = self.window(tau)
        np.add.at(res, (np.broadcast_to(rows[:, None], k.shape), k), -sign * amp[:, None] * p)


def add_receiver_noise(cir: BandLimitedCIR, noise_power: float | np.ndarray, rng: np.random.Generator) -> BandLimitedCIR:
    """``cir`` plus the complex Gaussian noise of eq. (1): white on ``|f| ≤ B/2``, ``noise_power`` per sample.

    Parameters
    ----------
    cir : BandLimitedCIR
    noise_power : float or (R,) float64
        σ² per sample, linear, in the unit of ``|h|²``.
    rng : numpy.random.Generator
    """
    r, t = cir.h.shape
    sigma2 = np.broadcast_to(np.asarray(noise_power, dtype=np.float64), (r,))
    if not np.all(np.isfinite(sigma2) & (sigma2 >= 0)):
        raise InputError("noise_power must be finite and >= 0")
    w = (rng.standard_normal((r, t)) + 1j * rng.standard_normal((r, t))) / math.sqrt(2.0)
    mask = np.abs(np.fft.fftfreq(t, d=1.0 / cir.sample_rate_hz)) <= cir.bandwidth_hz / 2.0
    # the in-band part keeps sum(mask)/t of the power: rescale to σ² per sample
    w = np.fft.ifft(np.fft.fft(w, axis=1) * mask, axis=1) * math.sqrt(t / max(int(mask.sum()), 1))
    return replace(cir, h=cir.h + np.sqrt(sigma2)[:, None] * w)


def extract_mpc(
    cir: BandLimitedCIR,
    noise_power: float | np.ndarray,
    *,
    false_alarm_probability: float = 1e-2,
    max_components: int = 20,
    dynamic_range_db: float = 40.0,
    min_separation_s: float | None = None,
    sweeps: int = 4,
) -> MultipathComponents:
    """Multipath components of every row of a (noisy) band-limited CIR (see module doc).

    Parameters
    ----------
    cir : BandLimitedCIR
        ``h`` of shape (R, T): one row per CIR (anchor, epoch), e.g.
        ``dataclasses.replace(cir, h=cir.h + noise)``.
    noise_power : float or (R,) float64
        σ² per sample of the in-band white noise, linear, in the unit of ``|h|²``; 0 for a
        noise-free CIR (the model order then comes from ``dynamic_range_db`` and
        ``max_components`` only).
    false_alarm_probability : float
        Probability per CIR that noise alone yields a component, eq. (3).
    max_components : int
        Most components per CIR.
    dynamic_range_db : float
        Components weaker than the strongest of their CIR by more than this are not kept.
    min_separation_s : float, optional
        Closest a new component may be found to an earlier one (default: one pulse period).
    sweeps : int
        Final RELAX sweeps over all components.

    Returns
    -------
    MultipathComponents
    """
    if not isinstance(cir, BandLimitedCIR):
        raise InputError(f"extract_mpc needs a raytrack.channel.BandLimitedCIR, got {type(cir).__name__}")
    y = np.asarray(cir.h)
    if not np.all(np.isfinite(y)):
        raise InputError("the CIR contains NaN/inf samples")
    r, t = y.shape
    sigma2 = np.broadcast_to(np.asarray(noise_power, dtype=np.float64), (r,)).copy() if np.ndim(noise_power) == 0 \
        else np.asarray(noise_power, dtype=np.float64)
    if sigma2.shape != (r,) or not np.all(np.isfinite(sigma2) & (sigma2 >= 0)):
        raise InputError(f"noise_power must be finite, >= 0, a scalar or of shape ({r},); got {np.shape(noise_power)}")
    checked_count(max_components, "max_components")
    if not (math.isfinite(dynamic_range_db) and dynamic_range_db > 0):
        raise InputError(f"dynamic_range_db must be positive and finite, got {dynamic_range_db!r}")
    if int(sweeps) != sweeps or sweeps < 0:
        raise InputError(f"sweeps must be a non-negative integer, got {sweeps!r}")
    fit = _Fit(cir)
    sep = fit.period if min_separation_s is None else float(min_separation_s)
    if not (math.isfinite(sep) and sep >= 0):
        raise InputError(f"min_separation_s must be finite and >= 0, got {min_separation_s!r}")
    beta = rms_bandwidth_hz(fit.b, fit.pulse, fit.rolloff)
    kappa = detection_threshold(false_alarm_probability, t / fit.fs, beta)
    scale = sigma2 * fit.fs / fit.b  # var<w, p_τ> / <p_τ, p_τ>, eq. (2)
    floor = 10.0 ** (-dynamic_range_db / 10.0)

    from scipy.signal import fftconvolve  # here: scipy.signal costs 0.6 s to import, and raytrack.channel loads this module

    # Matched filter on the sample grid: the pulse is even, so correlation = convolution.
    q = pulse_shape(fit.offsets / fit.fs, fit.b, fit.pulse, fit.rolloff)  # type: ignore[arg-type]
    norm = np.maximum(fftconvolve(np.ones(t), q**2, mode="same"), 1e-300)  # <p_m, p_m> of the truncated pulses
    grid_s = fit.t0 + np.arange(t) / fit.fs
    res = y.astype(np.complex128, copy=True)
    tau = np.full((r, int(max_components)), np.nan)
    amp = np.zeros((r, int(max_components)), dtype=np.complex128)
    strongest = np.zeros(r)
    go = np.ones(r, dtype=bool)
    for k in range(int(max_components)):
        rows = np.flatnonzero(go)
        if len(rows) == 0:
            break
        power = np.abs(fftconvolve(res[rows], q[None, :], mode="same", axes=1)) ** 2 / norm
        if k:  # exclude the neighbourhood of earlier components (resolution)
            near = np.abs(grid_s[None, None, :] - tau[rows, :k, None]) < sep
            power[near.any(axis=1)] = 0.0
        tk = fit.refine(res, rows, grid_s[np.argmax(power, axis=1)], _STEPS)
        cc, pp = fit.project(res, rows, tk[:, None])
        a, j = cc[:, 0] / np.maximum(pp[:, 0], 1e-300), np.abs(cc[:, 0]) ** 2 / np.maximum(pp[:, 0], 1e-300)
        with np.errstate(divide="ignore", invalid="ignore"):
            stat = np.where(scale[rows] > 0, j / scale[rows], np.inf)  # eq. (2)
        strongest[rows] = np.maximum(strongest[rows], np.abs(a) ** 2)
        ok = (stat >= kappa) & (np.abs(a) ** 2 >= floor * strongest[rows]) & (j > 0)
        go[rows[~ok]] = False
        rows, tk, a = rows[ok], tk[ok], a[ok]
        if len(rows) == 0:
            break
        tau[rows, k], amp[rows, k] = tk, a
        fit.subtract(res, rows, tk, a, 1.0)
        _relax(fit, res, tau, amp, rows, k + 1)
    n_found = np.sum(np.isfinite(tau), axis=1)
    for _ in range(int(sweeps)):
        _relax(fit, res, tau, amp, np.flatnonzero(n_found > 0), tau.shape[1])

    found = np.isfinite(tau)
    cir_index = np.broadcast_to(np.arange(r)[:, None], tau.shape)[found]
    delay, a = tau[found], amp[found]
    _, p_fit = fit.window(delay)
    var_a = scale[cir_index] / np.maximum(np.sum(p_fit**2, axis=1), 1e-300)  # var(â): eq. (4)'s SNR = |a|²/var(â)
    with np.errstate(divide="ignore"):
        snr = np.where(var_a > 0, np.abs(a) ** 2 / np.where(var_a > 0, var_a, 1.0), np.inf)
        snr_db = 10.0 * np.log10(snr)
    order = np.lexsort((delay, cir_index))
    return MultipathComponents(
        cir_index=cir_index[order].astype(np.int64), delay_s=delay[order], amplitude=a[order],
        delay_sigma_s=delay_crlb_s(snr, fit.b, fit.pulse, fit.rolloff)[order], snr_db=snr_db[order], num_cirs=r,
    )


def _relax(fit: _Fit, res: np.ndarray, tau: np.ndarray, amp: np.ndarray, rows: np.ndarray, upto: int) -> None:
    """One RELAX sweep: each component re-fitted on the residual plus itself (in place)."""
    for j in range(upto):
        sel = rows[np.isfinite(tau[rows, j])]
        if len(sel) == 0:
            continue
        fit.subtract(res, sel, tau[sel, j], amp[sel, j], -1.0)  # add it back
        tj = fit.refine(res, sel, tau[sel, j], _STEPS)
        c, pp = fit.project(res, sel, tj[:, None])
        aj = c[:, 0] / np.maximum(pp[:, 0], 1e-300)
        tau[sel, j], amp[sel, j] = tj, aj
        fit.subtract(res, sel, tj, aj, 1.0)


@dataclass(frozen=True, slots=True)
class MpcTable:
    """Multipath components read from an MPC file.

    Attributes
    ----------
    times_s : (E,) float64
        Epochs, in file order.
    anchor_ids : tuple of str, length M
    components : MultipathComponents
        ``cir_index = epoch × M + anchor``; ``num_cirs = E × M``.
    rows : (N,) int64
        File line of each component (in the order of ``components``).
    """

    times_s: np.ndarray
    anchor_ids: tuple[str, ...]
    components: MultipathComponents
    rows: np.ndarray


def read_mpc(path: str | Path, anchor_ids: Sequence[str]) -> MpcTable:
    """Read an MPC file: ``time_s,anchor_id,delay_s,amplitude_db[,delay_sigma_s]``.

    One row per component; rows in time order; several rows per (epoch, anchor). Row
    numbers are file lines (the header is row 1). ``amplitude_db`` is ``20 log10 |a|``;
    empty or ``nan`` for an unknown amplitude. ``delay_sigma_s`` empty or absent: unknown.

    Raises
    ------
    InputError
        Missing columns, unknown anchor ids, unparseable numbers, non-finite times or
        amplitudes, times going back, a ``delay_sigma_s`` ≤ 0, an empty ``delay_s``, no rows.

    Warns
    -----
    raytrack.tracking.csvio.CsvWarning
        A negative or infinite delay (the row is dropped).
    """
    # The row and number conventions of the tracker's CSV files; imported here so that
    # importing raytrack.channel does not load the trackers.
    from raytrack.tracking.csvio import CsvWarning, _number, _open_rows, _row_errors, _time_and_anchor

    path = Path(path)
    index = {a: m for m, a in enumerate(anchor_ids)}
    reader, fh = _open_rows(path, ("time_s", "anchor_id", "delay_s", "amplitude_db"), "multipath components")
    times: list[float] = []
    cols: dict[str, list] = {"cir": [], "delay": [], "db": [], "sigma": [], "row": []}
    with fh, _row_errors(path, reader):  # type: ignore[attr-defined]
        for rec in reader:
            row = reader.line_num
            t, aid = _time_and_anchor(rec, path, row, anchor_ids, index)
            if not times or t != times[-1]:
                if times and t < times[-1]:
                    raise InputError(f"{path}: row {row}: time_s {t} goes back from {times[-1]}; "
                                     "rows must be in time order")
                times.append(t)
            tau = _number(rec.get("delay_s"), path, row, "delay_s", allow_missing=False)
            db = _number(rec.get("amplitude_db"), path, row, "amplitude_db", allow_missing=True)
            sigma = _number(rec.get("delay_sigma_s"), path, row, "delay_sigma_s", allow_missing=True)
            if math.isinf(db):
                raise InputError(f"{path}: row {row}: amplitude_db {db} is not finite")
            if not math.isnan(sigma) and not (math.isfinite(sigma) and sigma > 0):
                raise InputError(f"{path}: row {row}: delay_sigma_s {sigma} must be a positive finite number")
            if not (math.isfinite(tau) and tau >= 0):
                warnings.warn(f"{path}: row {row}: delay {tau} s for anchor {aid!r} is impossible (delays are "
                              "finite and >= 0); the component is dropped", CsvWarning, stacklevel=2)
                continue
            for key, v in (("cir", (len(times) - 1) * len(index) + index[aid]), ("delay", tau), ("db", db),
                           ("sigma", sigma), ("row", row)):
                cols[key].append(v)
    if not times:
        raise InputError(f"{path}: no multipath components (only a header)")
    cir = np.array(cols["cir"], dtype=np.int64)
    delay = np.array(cols["delay"], dtype=np.float64)
    order = np.lexsort((delay, cir))
    amplitude = (10.0 ** (np.array(cols["db"], dtype=np.float64) / 20.0)).astype(np.complex128)
    components = MultipathComponents(
        cir_index=cir[order], delay_s=delay[order], amplitude=amplitude[order],
        delay_sigma_s=np.array(cols["sigma"], dtype=np.float64)[order], snr_db=np.full(len(cir), np.nan),
        num_cirs=len(times) * len(index),
    )
    return MpcTable(np.array(times), tuple(anchor_ids), components, np.array(cols["row"], dtype=np.int64)[order])
