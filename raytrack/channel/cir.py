"""Channel impulse and frequency responses from traced paths.

Convention (shared with NVIDIA Sionna RT): ``Paths.gain`` is the complex baseband
amplitude ``a_i`` *without* the propagation phase. The carrier phase enters here:

    discrete taps        h_i = a_i · exp(-j 2π f_c τ_i)                         (1)
    band-limited CIR     h(t) = Σ_i a_i · exp(-j 2π f_c τ_i) · p(t - τ_i)         (2)
    frequency response   H(f) = Σ_i a_i · exp(-j 2π f τ_i),   f absolute        (3)

``p`` is the receiver's band-limiting pulse, normalised to ``p(0) = 1`` so that an
isolated path's peak ``|h(τ_i)|`` equals ``|a_i|``. Its energy ``E_p = ∫|p|² dt`` is
known in closed form, and the CIR energy is defined as

    E = Σ_t |h[t]|² · Δt / E_p                                                 (4)

which equals ``Σ_i |a_i|²`` for well-separated paths (exactly, up to the truncated
pulse tails, when the sample rate is at least the bandwidth: Parseval on a
band-limited signal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from raytrack.errors import InputError
from raytrack.tracing.paths import Paths

Pulse = Literal["sinc", "raised_cosine"]

# Pulse tails kept on each side of the earliest/latest path, in pulse periods: the
# sinc's energy outside ±U periods is ≈ 1/(π² U) (0.3 % at 32); the raised cosine
# decays as 1/t³ and needs far less.
_TAIL_PERIODS = {"sinc": 32.0, "raised_cosine": 8.0}

# Largest number of complex elements one vectorised block may hold (≈ 64 MB).
_MAX_BLOCK = 1 << 22


def checked_num_rx(paths: Paths, num_rx: int | None) -> int:
    """The number of receivers to report for, validated against ``paths.rx_index``.

    Raises
    ------
    InputError
        ``paths`` is not a :class:`Paths`, or a path belongs to a receiver ≥ ``num_rx``.
    """
    if not isinstance(paths, Paths):
        raise InputError(f"expected raytrack.tracing.Paths, got {type(paths).__name__}")
    n = paths.num_rx if num_rx is None else int(num_rx)
    if n < 0:
        raise InputError(f"num_rx must be ≥ 0, got {num_rx}")
    if len(paths) and (paths.rx_index.min() < 0 or paths.rx_index.max() >= n):
        raise InputError(
            f"paths reference receivers {int(paths.rx_index.min())}..{int(paths.rx_index.max())} "
            f"but num_rx is {n}"
        )
    return n


def checked_positive(value: float, name: str) -> float:
    """``value`` as a float, or an InputError naming ``name`` unless it is positive and finite."""
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name} must be a positive finite number, got {value!r}")
    return v


def checked_count(value: int, name: str) -> int:
    """``value`` as an int, or an InputError naming ``name`` unless it is a positive integer."""
    k = int(value)
    if k < 1 or k != value:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return k


def pulse_period_s(bandwidth_hz: float, pulse: Pulse = "sinc", rolloff: float = 0.25) -> float:
    """Time scale of the pulse: its first zero crossing.

    ``bandwidth_hz`` is the *occupied* two-sided bandwidth: the sinc's spectrum is flat
    on ``|f| ≤ B/2``; the raised cosine's symbol period is ``(1 + β) / B`` so that its
    spectrum, too, ends at ``|f| = B/2``.
    """
    b = checked_positive(bandwidth_hz, "bandwidth_hz")
    if pulse == "sinc":
        return 1.0 / b
    if pulse == "raised_cosine":
        return (1.0 + _checked_rolloff(rolloff)) / b
    raise InputError(f"pulse must be 'sinc' or 'raised_cosine', got {pulse!r}")


def _checked_rolloff(rolloff: float) -> float:
    r = float(rolloff)
    if not 0.0 <= r <= 1.0:
        raise InputError(f"rolloff must lie in [0, 1], got {rolloff!r}")
    return r


def pulse_shape(t_s: np.ndarray, bandwidth_hz: float, pulse: Pulse = "sinc", rolloff: float = 0.25) -> np.ndarray:
    """Band-limiting pulse ``p(t)`` with ``p(0) = 1`` (real, even).

    Parameters
    ----------
    t_s : (...) float64
        Time relative to the pulse centre.
    bandwidth_hz : float
        Occupied two-sided bandwidth (see :func:`pulse_period_s`).
    pulse : {"sinc", "raised_cosine"}
    rolloff : float
        Raised-cosine roll-off β in [0, 1].

    Returns
    -------
    (...) float64
    """
    period = pulse_period_s(bandwidth_hz, pulse, rolloff)
    u = np.asarray(t_s, dtype=np.float64) / period
    if pulse == "sinc":
        return np.sinc(u)
    beta = _checked_rolloff(rolloff)
    if beta == 0.0:
        return np.sinc(u)
    return _raised_cosine(np.sinc(u), np.cos(np.pi * beta * u), u, beta)


def _raised_cosine(sinc_u: np.ndarray, cos_beta_u: np.ndarray, u: np.ndarray, beta: float) -> np.ndarray:
    """``p(u) = sinc(u) cos(πβu) / (1 − (2βu)²)`` from its parts; at ``|u| = 1/(2β)`` the limit ``(π/4) sinc(1/(2β))``."""
    den = 1.0 - (2.0 * beta * u) ** 2
    singular = np.abs(den) < 1e-10
    out = sinc_u * cos_beta_u / np.where(singular, 1.0, den)
    return np.where(singular, (np.pi / 4.0) * np.sinc(1.0 / (2.0 * beta)), out)


def _pulse_rows(phase: np.ndarray, offsets: np.ndarray, cycles: float, pulse: Pulse, rolloff: float) -> np.ndarray:
    """``(n, W)`` :func:`pulse_shape` at ``u = (offsets − phase) · cycles`` (``phase (n,)``, ``offsets (W,)``).

    The same values by the angle-difference identities: the sines and cosines of the offsets are
    taken once and those of each path's phase once, not once per sample (the CIR's pulses are
    most of a traced map's cost)."""
    u = (offsets[None, :] - phase[:, None]) * cycles
    a, b = np.pi * cycles * offsets, np.pi * cycles * phase
    sin_u = np.sin(a)[None, :] * np.cos(b)[:, None] - np.cos(a)[None, :] * np.sin(b)[:, None]  # sin(πu)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = sin_u / (np.pi * u)  # sinc(u), but at u = 0
    out[u == 0.0] = 1.0
    beta = 0.0 if pulse == "sinc" else _checked_rolloff(rolloff)
    if beta == 0.0:
        return out
    a, b = beta * a, beta * b
    cos_bu = np.cos(a)[None, :] * np.cos(b)[:, None] + np.sin(a)[None, :] * np.sin(b)[:, None]  # cos(πβu)
    return _raised_cosine(out, cos_bu, u, beta)


def pulse_energy_s(bandwidth_hz: float, pulse: Pulse = "sinc", rolloff: float = 0.25) -> float:
    """``E_p = ∫ |p(t)|² dt`` of :func:`pulse_shape`, in seconds.

    sinc: ``1 / B`` (Parseval on its flat spectrum of height 1/B over B);
    raised cosine of period T: ``T (1 − β/4)`` (flat part T²·(1−β)/T plus the two
    cos² tapers, mean 3T²/8 over 2β/T).
    """
    period = pulse_period_s(bandwidth_hz, pulse, rolloff)
    if pulse == "sinc":
        return period
    return period * (1.0 - _checked_rolloff(rolloff) / 4.0)


def taps(paths: Paths, rx: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Discrete CIR taps of all paths (or of receiver ``rx``), **delay first**.

    The order is the reverse of Sionna RT's ``Paths.cir()``, which returns ``(a, tau)``:
    :func:`~raytrack.channel.baseband.baseband_cir` returns them in that order, with
    Sionna's ``normalize_delays``; ``baseband_cir(paths, normalize_delays=False)`` is
    ``taps(paths)`` reversed. (Sionna's ``Paths.taps`` is something else: the
    sinc-filtered discrete-time channel.)

    Returns
    -------
    delay_s : (N,) float64
    amplitude : (N,) complex128
        ``a_i · exp(-j 2π f_c τ_i)``, eq. (1), with ``f_c = paths.frequency_hz``.
    """
    checked_num_rx(paths, None)
    if rx is not None:
        if not 0 <= int(rx) < paths.num_rx:
            raise InputError(f"rx must lie in 0..{paths.num_rx - 1}, got {rx}")
        paths = paths.for_rx(int(rx))
    delay = np.asarray(paths.delay_s, dtype=np.float64)
    amplitude = paths.gain * np.exp(-2j * np.pi * paths.frequency_hz * delay)  # eq. (1)
    return delay, amplitude


@dataclass(frozen=True, slots=True)
class BandLimitedCIR:
    """Sampled band-limited channel impulse response of every receiver.

    Attributes
    ----------
    time_s : (T,) float64
        Sample times ``k / sample_rate_hz`` (integer k); may start before 0 so that the
        leading tail of the earliest (non-causal, centred) pulse is kept.
    h : (R, T) complex128
        Eq. (2) at ``time_s``.
    bandwidth_hz, sample_rate_hz, carrier_hz : float
    pulse : str
    rolloff : float
    pulse_energy_s : float
        ``∫|p|² dt`` of the pulse used (eq. 4's normaliser).
    """

    time_s: np.ndarray
    h: np.ndarray
    bandwidth_hz: float
    sample_rate_hz: float
    carrier_hz: float
    pulse: str
    rolloff: float
    pulse_energy_s: float

    def __post_init__(self) -> None:
        if self.h.ndim != 2 or self.h.shape[1] != self.time_s.shape[0]:
            raise InputError(f"BandLimitedCIR.h must be (R, {self.time_s.shape[0]}), got {self.h.shape}")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.sample_rate_hz

    def energy(self) -> np.ndarray:
        """``(R,)`` eq. (4): ``Σ|h|² Δt / E_p`` — the sum of path powers for separated paths."""
        return np.sum(np.abs(self.h) ** 2, axis=1) * self.dt_s / self.pulse_energy_s


def band_limited_cir(
    paths: Paths,
    *,
    bandwidth_hz: float,
    sample_rate_hz: float | None = None,
    pulse: Pulse = "sinc",
    rolloff: float = 0.25,
    duration_s: float | None = None,
    num_rx: int | None = None,
) -> BandLimitedCIR:
    """Sample eq. (2) for every receiver on one shared time grid.

    Parameters
    ----------
    paths : Paths
    bandwidth_hz : float
        Occupied two-sided bandwidth B of the receiver (see :func:`pulse_period_s`).
    sample_rate_hz : float, optional
        Complex sample rate; default ``2 B`` (oversampled by two). Must be ≥ B, the
        Nyquist rate of a complex signal of bandwidth B, for eq. (4) to hold.
    pulse : {"sinc", "raised_cosine"}
    rolloff : float
        Raised-cosine roll-off β.
    duration_s : float, optional
        Length of the grid from its first sample. Default: from the earliest delay minus
        the pulse tail to the latest delay plus the tail (32 periods for sinc, 8 for
        raised cosine). With no path at all the grid covers ± one tail around 0. Each
        pulse is truncated to ± one tail around its centre.
    num_rx : int, optional
        Number of receivers R (default ``paths.num_rx``); receivers without a path get
        a zero row.

    Returns
    -------
    BandLimitedCIR
    """
    r = checked_num_rx(paths, num_rx)
    b = checked_positive(bandwidth_hz, "bandwidth_hz")
    fs = 2.0 * b if sample_rate_hz is None else checked_positive(sample_rate_hz, "sample_rate_hz")
    if fs < b * (1.0 - 1e-12):
        raise InputError(f"sample_rate_hz ({fs:g}) must be at least bandwidth_hz ({b:g})")
    period = pulse_period_s(b, pulse, rolloff)
    tail = _TAIL_PERIODS[pulse] * period
    delay = np.asarray(paths.delay_s, dtype=np.float64)
    if len(delay) and not np.all(np.isfinite(delay)):
        raise InputError("paths.delay_s contains NaN/inf")
    t_first = float(delay.min()) if len(delay) else 0.0
    t_last = float(delay.max()) if len(delay) else 0.0
    k0 = math.floor((t_first - tail) * fs)
    if duration_s is None:
        num_t = math.ceil((t_last + tail) * fs) - k0 + 1
    else:
        num_t = max(1, math.ceil(checked_positive(duration_s, "duration_s") * fs))
    time_s = (k0 + np.arange(num_t)) / fs

    _, amplitude = taps(paths)
    # Each pulse is evaluated only within ± tail of its centre (the truncation eq. 4's
    # tolerance accounts for), then scattered into its receiver's row.
    half = math.ceil(tail * fs)
    offsets = np.arange(-half, half + 1)
    offsets_f = offsets.astype(np.float64)
    flat_h = np.zeros(r * num_t, dtype=np.complex128)
    step = max(1, _MAX_BLOCK // len(offsets))
    for start in range(0, len(delay), step):  # chunks of paths bound the (n, 2W+1) block
        sl = slice(start, start + step)
        centre = np.rint(delay[sl] * fs)
        k = centre.astype(np.int64)[:, None] - k0 + offsets  # sample indices (n, 2W+1)
        keep = (k >= 0) & (k < num_t)
        # the pulse at t = (centre + offset)/fs − delay, i.e. u = (offset − phase)/(fs·period)
        contrib = amplitude[sl, None] * _pulse_rows(delay[sl] * fs - centre, offsets_f, 1.0 / (fs * period),
                                                    pulse, rolloff)
        flat = (paths.rx_index[sl, None] * num_t + k)[keep]
        # eq. (2): sum over each receiver's paths (bincount: real and imaginary parts)
        flat_h += np.bincount(flat, weights=contrib.real[keep], minlength=r * num_t)
        flat_h += 1j * np.bincount(flat, weights=contrib.imag[keep], minlength=r * num_t)
    h = flat_h.reshape(r, num_t)
    return BandLimitedCIR(
        time_s=time_s, h=h, bandwidth_hz=b, sample_rate_hz=fs, carrier_hz=float(paths.frequency_hz),
        pulse=pulse, rolloff=float(rolloff), pulse_energy_s=pulse_energy_s(b, pulse, rolloff),
    )


def subcarrier_frequencies(carrier_hz: float, bandwidth_hz: float, num_subcarriers: int) -> np.ndarray:
    """``(K,)`` **absolute** subcarrier frequencies ``f_c + (k − ⌊K/2⌋) · B/K``, k = 0..K−1.

    Spacing ``B / K``; the carrier itself is subcarrier ``⌊K/2⌋`` (as an FFT-shifted
    OFDM grid). Sionna's ``subcarrier_frequencies(num_subcarriers, subcarrier_spacing)``
    returns the same grid *without* ``f_c`` (baseband):
    :func:`~raytrack.channel.baseband.baseband_subcarrier_frequencies`.
    """
    fc = checked_positive(carrier_hz, "carrier_hz")
    b = checked_positive(bandwidth_hz, "bandwidth_hz")
    k = checked_count(num_subcarriers, "num_subcarriers")
    return fc + (np.arange(k) - k // 2) * (b / k)


def cfr(paths: Paths, frequencies_hz: np.ndarray, num_rx: int | None = None) -> np.ndarray:
    """Channel frequency response, eq. (3), of every receiver.

    Parameters
    ----------
    paths : Paths
    frequencies_hz : (K,) float64
        **Absolute** frequencies (carrier plus baseband offset, e.g. from
        :func:`subcarrier_frequencies`). ``H(f_c + δ)`` is the equivalent-baseband
        response at offset δ; ``H(f_c)`` is the sum of :func:`taps`. The path gains are
        used as given: their own frequency dependence across the band is not modelled.
        Sionna's ``Paths.cfr`` takes baseband offsets δ and by default shifts the delays
        (``normalize_delays``): :func:`~raytrack.channel.baseband.baseband_cfr`.
    num_rx : int, optional
        Default ``paths.num_rx``.

    Returns
    -------
    (R, K) complex128
    """
    r = checked_num_rx(paths, num_rx)
    return frequency_response(paths.rx_index, paths.gain, paths.delay_s, frequencies_hz, r)  # eq. (3)


def frequency_response(rx_index: np.ndarray, amplitude: np.ndarray, delay_s: np.ndarray,
                       frequencies_hz: np.ndarray, num_rx: int) -> np.ndarray:
    """``(R, K)`` ``H_r(f) = Σ_{i: rx_index_i = r} amplitude_i · exp(-j 2π f delay_i)``."""
    f = np.asarray(frequencies_hz, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(f)):
        raise InputError("frequencies_hz contains NaN/inf")
    out = np.zeros((num_rx, len(f)), dtype=np.complex128)
    step = max(1, _MAX_BLOCK // max(len(f), 1))
    for start in range(0, len(delay_s), step):  # chunks of paths bound the (n, K) block
        sl = slice(start, start + step)
        contrib = amplitude[sl, None] * np.exp(-2j * np.pi * delay_s[sl, None] * f[None, :])
        np.add.at(out, rx_index[sl], contrib)
    return out
