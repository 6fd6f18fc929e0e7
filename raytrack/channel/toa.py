"""Time of arrival as a band-limited, noisy receiver measures it, and its ground truth.

Receiver model, per receiver r:

1. the band-limited CIR ``h_r(t)`` of :func:`raytrack.channel.cir.band_limited_cir`
   (pulse ``p(0) = 1``, occupied bandwidth B, sampled at ``f_s`` = 2B by default);
2. plus complex Gaussian noise, white inside the receiver band ``|f| ≤ B/2`` and zero
   outside, of per-sample power ``σ_r²``. Either ``noise_power`` gives ``σ²`` directly
   (linear, in the unit of ``|gain|²``), or ``snr_db`` sets it relative to the
   receiver's own signal::

       σ_r² = P_ref,r / 10^(SNR/10),  P_ref = max_i |a_i|² ("peak", default)
                                       or Σ_i |a_i|² ("energy")            (1)

   Since ``p(0) = 1``, "peak" is the SNR at the peak of the strongest isolated path;
3. search-back detection on ``|y|²``: the first sample above

       η_r = max(k · σ_r², max_t |y_r|² · 10^(−threshold_db/10)),  k = 10^(noise_threshold_db/10)   (2)

   (noise term: false alarm e^{−k} per sample; peak term: the first path must be
   within ``threshold_db`` of the strongest; the 10-dB default stays above one pulse's
   own sidelobes, −13.3 dB for a sinc); then the first local maximum of ``|y|²`` at or
   after that sample is the first-path lobe;
4. sub-sample refinement on a band-limited reconstruction of the samples (a
   raised-cosine interpolator, flat over the signal band, so exact on the signal):

   * ``"threshold"``: the maximum of the first-path lobe (fine grid of 1/64 sample plus a
     parabola) — unbiased on an isolated path;
   * ``"leading_edge"``: the instant the lobe crosses η, plus the time an isolated pulse
     of the lobe's peak power takes from η to its peak — less pulled late by a strong
     path overlapping the first one.

The NLOS bias is not modelled separately: a direct path that is missing, or too weak
for eq. (2), leaves the detector locked on the first reflection (or on the slower
through-wall direct path), and ``toa − d/c`` shows it.

Pulse: the default is a raised cosine of roll-off 0.5 (occupied bandwidth B, period
1.5/B). An ideal brick-wall (sinc) receiver has 1/t precursor tails set by the channel's
response at the band edges; with dense multipath they build up to within 10 dB of the
peak several periods before the first path, and a search-back detector fires there
(observed 2.6 periods early). The raised cosine's 1/t³ tails do not.

Causality: every path has ``τ_i ≥ d/c``, yet a band-limited detector can fire a little
early. Noise on the leading edge of an isolated path moves the estimate by a fraction
of a period (at the 13-dB detection floor: standard deviation ≈ 0.1 period, worst of
5000 draws −0.4); two overlapping paths in antiphase make a difference lobe up to about
one period before the first one. The measurements satisfy

    toa ≥ d/c − margin,   margin = 1 pulse period (1.5/B for the default pulse)       (3)

over random indoor-like multipath draws (worst of 9·10⁴ draws: −0.88 period); see
:func:`causality_margin_s` and the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from raytrack.channel.cir import band_limited_cir, checked_num_rx, pulse_period_s, pulse_shape
from raytrack.channel.metrics import first_delay_s
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.tracing.paths import Paths

CAUSALITY_MARGIN_PERIODS = 1.0
"""``toa ≥ d/c − CAUSALITY_MARGIN_PERIODS × pulse period``, eq. (3)."""

_INTERP_HALF_WIDTH = 24  # samples each side used by the reconstruction kernel
_FINE_STEPS = 64  # fine-grid points per sample in the refinement


def causality_margin_s(bandwidth_hz: float, pulse: str = "raised_cosine", rolloff: float = 0.5) -> float:
    """How far before ``d/c`` a measured TOA may fall, eq. (3): one pulse period."""
    return CAUSALITY_MARGIN_PERIODS * pulse_period_s(bandwidth_hz, pulse, rolloff)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class ToaMeasurement:
    """One TOA measurement per receiver, with the labels needed to study its error.

    Attributes
    ----------
    toa_s : (R,) float64
        Measured time of arrival; NaN where nothing was detected.
    detected : (R,) bool
    first_path_snr_db : (R,) float64
        Power of the detected first-path lobe over ``σ²`` (+inf without noise, NaN if
        not detected).
    noise_power : (R,) float64
        ``σ_r²`` used.
    true_first_delay_s : (R,) float64
        Earliest path delay (NaN with no path).
    los : (R,) bool
        Some path of the receiver is line of sight.
    distance_m : (R,) float64
        ``|rx − tx|``.
    nlos_bias_s : (R,) float64
        ``toa_s − distance_m / c`` (NaN where not detected).
    bandwidth_hz : float
    margin_s : float
        :func:`causality_margin_s` for this receiver.
    method : str
    """

    toa_s: np.ndarray
    detected: np.ndarray
    first_path_snr_db: np.ndarray
    noise_power: np.ndarray
    true_first_delay_s: np.ndarray
    los: np.ndarray
    distance_m: np.ndarray
    nlos_bias_s: np.ndarray
    bandwidth_hz: float
    margin_s: float
    method: str

    @property
    def range_m(self) -> np.ndarray:
        """``(R,)`` ``c · toa_s``."""
        return SPEED_OF_LIGHT_M_S * self.toa_s


def _per_rx(values: np.ndarray | float | None, r: int, name: str) -> np.ndarray | None:
    if values is None:
        return None
    v = np.broadcast_to(np.asarray(values, dtype=np.float64), (r,)) if np.ndim(values) == 0 else np.asarray(
        values, dtype=np.float64
    )
    if v.shape != (r,):
        raise InputError(f"{name} must be a scalar or have shape ({r},), got {np.shape(values)}")
    return v


def _noise_power(paths: Paths, r: int, snr_db, noise_power, reference: str) -> np.ndarray:
    if (snr_db is None) == (noise_power is None):
        raise InputError("give exactly one of snr_db or noise_power")
    if noise_power is not None:
        sigma2 = _per_rx(noise_power, r, "noise_power")
        if np.any(~np.isfinite(sigma2) | (sigma2 < 0)):
            raise InputError("noise_power must be finite and ≥ 0")
        return np.array(sigma2)
    snr = _per_rx(snr_db, r, "snr_db")
    if np.any(np.isnan(snr)) or np.any(snr == -np.inf):
        raise InputError("snr_db must not be NaN or -inf (+inf means no noise)")
    if reference == "peak":
        ref = paths.peak_power  # r == paths.num_rx (measure_toa checks it)
    elif reference == "energy":
        ref = np.bincount(paths.rx_index, weights=paths.power, minlength=r)[:r]
    else:
        raise InputError(f"snr_reference must be 'peak' or 'energy', got {reference!r}")
    return ref / 10.0 ** (snr / 10.0)  # eq. (1)


def _band_noise(rng: np.random.Generator, r: int, t: int, fs: float, bandwidth: float) -> np.ndarray:
    """``(r, t)`` unit-power complex Gaussian noise, white on ``|f| ≤ B/2``, zero outside."""
    w = (rng.standard_normal((r, t)) + 1j * rng.standard_normal((r, t))) / np.sqrt(2.0)
    mask = np.abs(np.fft.fftfreq(t, d=1.0 / fs)) <= bandwidth / 2.0
    # E|n|² = Σmask / t after the filter: rescale to unit power.
    return np.fft.ifft(np.fft.fft(w, axis=1) * mask, axis=1) * np.sqrt(t / max(int(mask.sum()), 1))


def _reconstruct(y: np.ndarray, centre: np.ndarray, u: np.ndarray, beta: float) -> np.ndarray:
    """Band-limited interpolation of row r of ``y`` at sample positions ``centre[r] + u``.

    Raised-cosine kernel of one-sample period and roll-off ``beta``: its response is flat
    on ``|f| ≤ (1 − β) f_s / 2``, exact for signals confined there; it is 1 at 0 and 0 at
    the other integers, so it passes through the samples. Samples off the grid are 0.
    The kernel depends on ``u`` only, so the interpolation is one matrix product.

    Parameters
    ----------
    y : (R, T) complex128
    centre : (R,) int64
    u : (G,) float64
        Offsets in samples, within [−1, 1].
    """
    r, t = y.shape
    j = np.arange(-_INTERP_HALF_WIDTH, _INTERP_HALF_WIDTH + 2)
    m = centre[:, None] + j[None, :]  # (R, J)
    inside = (m >= 0) & (m < t)
    window = y[np.arange(r)[:, None], np.clip(m, 0, t - 1)] * inside
    # pulse_shape with bandwidth (1 + β): a raised cosine of period exactly one sample
    kernel = pulse_shape(u[None, :] - j[:, None], 1.0 + beta, "raised_cosine", beta)  # (J, G)
    return window @ kernel


def _leading_edge_offset_s(rho: np.ndarray, bandwidth: float, pulse: str, rolloff: float) -> np.ndarray:
    """Time an isolated pulse needs to rise from ``rho`` × its peak power to its peak."""
    period = pulse_period_s(bandwidth, pulse, rolloff)  # type: ignore[arg-type]
    t = np.linspace(-period, 0.0, 4097)  # main-lobe leading edge: |p|² rises 0 → 1
    q = pulse_shape(t, bandwidth, pulse, rolloff) ** 2  # type: ignore[arg-type]
    return -np.interp(rho, q, t)


def measure_toa(
    paths: Paths,
    num_rx: int | None = None,
    *,
    bandwidth_hz: float,
    rng: np.random.Generator | None,
    snr_db: float | np.ndarray | None = None,
    noise_power: float | np.ndarray | None = None,
    snr_reference: Literal["peak", "energy"] = "peak",
    method: Literal["threshold", "leading_edge"] = "threshold",
    threshold_db: float = 10.0,
    noise_threshold_db: float = 13.0,
    pulse: Literal["sinc", "raised_cosine"] = "raised_cosine",
    rolloff: float = 0.5,
    sample_rate_hz: float | None = None,
) -> ToaMeasurement:
    """Measure the TOA at every receiver (see module doc for the model).

    Parameters
    ----------
    paths : Paths
    num_rx : int, optional
        Must equal ``paths.num_rx`` (distances come from ``paths.rx_m``).
    bandwidth_hz : float
        Receiver bandwidth B.
    rng : numpy.random.Generator
        The only source of randomness; may be None only when the noise is zero.
    snr_db : float or (R,) float64
        Eq. (1); ``np.inf`` disables noise. Exclusive with ``noise_power``.
    noise_power : float or (R,) float64
        ``σ²`` per sample (linear, unit of ``|gain|²``).
    snr_reference : {"peak", "energy"}
    method : {"threshold", "leading_edge"}
    threshold_db : float
        Search-back window below the strongest sample, eq. (2).
    noise_threshold_db : float
        Detection level above the noise floor, eq. (2).
    pulse, rolloff, sample_rate_hz
        Passed to :func:`raytrack.channel.cir.band_limited_cir` (default: raised cosine,
        β = 0.5, see module doc).

    Returns
    -------
    ToaMeasurement
    """
    r = checked_num_rx(paths, num_rx)
    if r != paths.num_rx:
        raise InputError(f"num_rx ({r}) must equal the number of receiver positions in paths ({paths.num_rx})")
    if method not in ("threshold", "leading_edge"):
        raise InputError(f"method must be 'threshold' or 'leading_edge', got {method!r}")
    for name, value in (("threshold_db", threshold_db), ("noise_threshold_db", noise_threshold_db)):
        if not np.isfinite(value):
            raise InputError(f"{name} must be finite, got {value!r}")
    sigma2 = _noise_power(paths, r, snr_db, noise_power, snr_reference)
    cir = band_limited_cir(
        paths, bandwidth_hz=bandwidth_hz, sample_rate_hz=sample_rate_hz, pulse=pulse, rolloff=rolloff, num_rx=r
    )
    b, fs = cir.bandwidth_hz, cir.sample_rate_hz
    y = cir.h
    t = y.shape[1]
    if np.any(sigma2 > 0):
        if not isinstance(rng, np.random.Generator):
            raise InputError("measure_toa with noise needs rng=numpy.random.Generator")
        y = y + np.sqrt(sigma2)[:, None] * _band_noise(rng, r, t, fs, b)

    # Detection, eq. (2): first sample above η, then the first local maximum after it.
    pw = np.abs(y) ** 2
    peak = pw.max(axis=1)
    eta = np.maximum(10.0 ** (noise_threshold_db / 10.0) * sigma2, peak * 10.0 ** (-threshold_db / 10.0))
    above = pw > eta[:, None]
    detected = above.any(axis=1) & (peak > 0)
    n0 = np.argmax(above, axis=1)
    not_rising = np.ones_like(above)
    not_rising[:, :-1] = pw[:, :-1] >= pw[:, 1:]
    n1 = np.argmax(not_rising & (np.arange(t) >= n0[:, None]), axis=1)

    # Refinement on the band-limited reconstruction (kernel flat up to B/2 = (1 − β) fs/2).
    beta = min(max(1.0 - b / fs, 0.0), 1.0)
    u = np.linspace(-1.0, 1.0, 2 * _FINE_STEPS + 1)
    fine = np.abs(_reconstruct(y, n1, u, beta)) ** 2
    g = np.clip(np.argmax(fine, axis=1), 1, len(u) - 2)
    rows = np.arange(r)
    f_m, f_0, f_p = fine[rows, g - 1], fine[rows, g], fine[rows, g + 1]
    curv = f_m - 2.0 * f_0 + f_p
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where(curv < 0, 0.5 * (f_m - f_p) / curv, 0.0)  # vertex of the parabola through 3 points
    delta = np.clip(delta, -1.0, 1.0)
    lobe_power = f_0 - 0.25 * (f_m - f_p) * delta
    s_peak = n1 + u[g] + delta * (u[1] - u[0])
    toa = cir.time_s[0] + s_peak / fs

    if method == "leading_edge":
        u2 = np.linspace(-1.0, 0.0, _FINE_STEPS + 1)
        edge = np.abs(_reconstruct(y, n0, u2, beta)) ** 2
        g2 = np.clip(np.argmax(edge > eta[:, None], axis=1), 1, len(u2) - 1)
        e_lo, e_hi = edge[rows, g2 - 1], edge[rows, g2]
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.clip(np.where(e_hi > e_lo, (eta - e_lo) / (e_hi - e_lo), 0.0), 0.0, 1.0)
        s_cross = n0 + u2[g2 - 1] + frac * (u2[1] - u2[0])
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = np.clip(eta / lobe_power, 0.0, 1.0)
        toa = cir.time_s[0] + s_cross / fs + _leading_edge_offset_s(np.nan_to_num(rho), b, pulse, rolloff)

    distance = np.linalg.norm(paths.rx_m - paths.tx_m, axis=1)
    toa = np.where(detected, toa, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr_first = 10.0 * np.log10(lobe_power / sigma2)
    los = np.bincount(paths.rx_index, weights=paths.los.astype(np.float64), minlength=r)[:r] > 0
    return ToaMeasurement(
        toa_s=toa,
        detected=detected,
        first_path_snr_db=np.where(detected, snr_first, np.nan),
        noise_power=sigma2,
        true_first_delay_s=first_delay_s(paths, r),
        los=los,
        distance_m=distance,
        nlos_bias_s=toa - distance / SPEED_OF_LIGHT_M_S,
        bandwidth_hz=b,
        margin_s=causality_margin_s(b, pulse, rolloff),
        method=method,
    )


@dataclass(frozen=True, slots=True)
class ToaLabels:
    """Ground truth of a TOA measurement per receiver.

    Attributes
    ----------
    los : (R,) bool
        A line-of-sight path exists.
    distance_m : (R,) float64
        ``|rx − tx|``.
    first_path_excess_delay_s : (R,) float64
        Earliest path delay minus ``d/c`` (NaN with no path): what a perfect detector's
        bias would be.
    walls_crossed : (R,) int64
        Walls penetrated by the direct (order-0) path, 0 when LOS; −1 when no order-0
        path reaches the receiver.
    num_paths : (R,) int64
    """

    los: np.ndarray
    distance_m: np.ndarray
    first_path_excess_delay_s: np.ndarray
    walls_crossed: np.ndarray
    num_paths: np.ndarray


def toa_labels(paths: Paths, rx_m: np.ndarray | None = None, tx_m: np.ndarray | None = None) -> ToaLabels:
    """Ground-truth labels for the receivers ``rx_m`` (default ``paths.rx_m``).

    Parameters
    ----------
    paths : Paths
    rx_m : (R, 3) float64, optional
    tx_m : (3,) float64, optional
        Default ``paths.tx_m``.
    """
    rx = paths.rx_m if rx_m is None else np.asarray(rx_m, dtype=np.float64)
    tx = paths.tx_m if tx_m is None else np.asarray(tx_m, dtype=np.float64)
    if rx.ndim != 2 or rx.shape[1] != 3 or tx.shape != (3,):
        raise InputError(f"rx_m must be (R, 3) and tx_m (3,), got {rx.shape} and {tx.shape}")
    r = checked_num_rx(paths, len(rx))
    distance = np.linalg.norm(rx - tx, axis=1)
    direct = paths.order == 0
    walls = np.full(r, np.iinfo(np.int64).max)
    np.minimum.at(walls, paths.rx_index[direct], paths.num_transmissions[direct])
    walls = np.where(walls == np.iinfo(np.int64).max, -1, walls)
    return ToaLabels(
        los=np.bincount(paths.rx_index, weights=paths.los.astype(np.float64), minlength=r)[:r] > 0,
        distance_m=distance,
        first_path_excess_delay_s=first_delay_s(paths, r) - distance / SPEED_OF_LIGHT_M_S,
        walls_crossed=walls.astype(np.int64),
        num_paths=np.bincount(paths.rx_index, minlength=r)[:r].astype(np.int64),
    )
