"""Channel responses in NVIDIA Sionna RT 2.x's conventions: ``(a, tau)``, baseband frequencies.

raytrack's own functions (:mod:`raytrack.channel.cir`) keep absolute delays and absolute
frequencies: ``taps`` returns ``(delay_s, amplitude)`` and ``cfr`` takes ``f_c + δ``.
Sionna RT's ``Paths.cir(normalize_delays=True)`` returns ``(a, tau)`` and its ``Paths.cfr``
takes baseband offsets δ (``subcarrier_frequencies(num_subcarriers, spacing)``). The
functions here follow Sionna:

    τ'_i = τ_i − min_{j of the same receiver} τ_j   (normalize_delays; else τ'_i = τ_i)  (1)
    a^b_i = a_i · exp(−j 2π f_c τ'_i)                                                   (2)
    H_r(δ) = Σ_{i of receiver r} a^b_i · exp(−j 2π δ τ'_i)                               (3)

As in Sionna, the carrier phase of eq. (2) uses the shifted delays, so normalising
multiplies receiver r's response by ``exp(+j 2π (f_c + δ) min τ)``; magnitudes do not
change. Without normalising, ``baseband_cfr(paths, δ) == cfr(paths, f_c + δ)``. A shifted
delay is not a time of arrival: use ``Paths.delay_s`` or ``taps`` for ranging. Arrays stay
flat (one entry per path, receiver in ``paths.rx_index``), not Sionna's padded tensors.
"""

from __future__ import annotations


import numpy as np

from raytrack.channel.cir import checked_count, checked_num_rx, checked_positive, frequency_response
from raytrack.errors import InputError
from raytrack.tracing.paths import Paths


def _delays(paths: Paths, normalize_delays: bool) -> np.ndarray:
    """Eq. (1): ``(N,)`` delays, shifted so that each receiver's first path is at 0."""
    tau = np.array(paths.delay_s, dtype=np.float64)
    if normalize_delays and len(tau):
        first = np.full(int(paths.rx_index.max()) + 1, np.inf)
        np.minimum.at(first, paths.rx_index, tau)
        tau -= first[paths.rx_index]
    return tau


def baseband_cir(paths: Paths, rx: int | None = None, *, normalize_delays: bool = True
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Baseband CIR of all paths (or of receiver ``rx``) in Sionna's order, ``(a, tau)``.

    Parameters
    ----------
    paths : Paths
    rx : int, optional
        Only this receiver's paths.
    normalize_delays : bool
        Sionna's default True: each receiver's first path arrives at ``tau = 0`` (eq. 1).
        False: absolute delays, and ``(a, tau)`` is :func:`~raytrack.channel.cir.taps`
        reversed.

    Returns
    -------
    a : (N,) complex128
        ``a_i · exp(-j 2π f_c τ'_i)`` (eq. 2), ``f_c = paths.frequency_hz``.
    tau : (N,) float64
        Delays τ'_i in seconds (eq. 1), in the order of ``paths``.
    """
    checked_num_rx(paths, None)
    if rx is not None:
        if not 0 <= int(rx) < paths.num_rx:
            raise InputError(f"rx must lie in 0..{paths.num_rx - 1}, got {rx}")
        paths = paths.for_rx(int(rx))
    tau = _delays(paths, normalize_delays)
    a = paths.gain * np.exp(-2j * np.pi * paths.frequency_hz * tau)  # eq. (2)
    return a, tau


def baseband_subcarrier_frequencies(num_subcarriers: int, subcarrier_spacing_hz: float) -> np.ndarray:
    """``(K,)`` baseband subcarrier offsets ``(k − ⌊K/2⌋) · Δf``, k = 0..K−1, in Hz.

    Sionna's ``subcarrier_frequencies(num_subcarriers, subcarrier_spacing)``: K even gives
    ``−K/2 … K/2 − 1``, K odd ``−(K−1)/2 … (K−1)/2`` spacings. Add the carrier for the
    absolute grid of :func:`~raytrack.channel.cir.subcarrier_frequencies` (Δf = B/K).
    """
    k = checked_count(num_subcarriers, "num_subcarriers")
    return (np.arange(k) - k // 2) * checked_positive(subcarrier_spacing_hz, "subcarrier_spacing_hz")


def baseband_cfr(paths: Paths, frequencies_hz: np.ndarray, *, normalize_delays: bool = True,
                 num_rx: int | None = None) -> np.ndarray:
    """Channel frequency response at baseband offsets, eq. (3), as Sionna's ``Paths.cfr``.

    Parameters
    ----------
    paths : Paths
    frequencies_hz : (K,) float64
        Offsets δ **from the carrier** ``paths.frequency_hz`` (e.g. from
        :func:`baseband_subcarrier_frequencies`); :func:`~raytrack.channel.cir.cfr` takes
        absolute frequencies instead.
    normalize_delays : bool
        Sionna's default True: delays shifted per receiver (eq. 1). False:
        ``cfr(paths, paths.frequency_hz + frequencies_hz)``.
    num_rx : int, optional
        Default ``paths.num_rx``; receivers without a path get a zero row.

    Returns
    -------
    (R, K) complex128
    """
    r = checked_num_rx(paths, num_rx)
    a, tau = baseband_cir(paths, normalize_delays=normalize_delays)
    return frequency_response(paths.rx_index, a, tau, frequencies_hz, r)  # eq. (3)
