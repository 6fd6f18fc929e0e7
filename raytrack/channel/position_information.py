"""Fisher information about the tag's position in one band-limited CIR, its paths overlapping.

Shen & Win, "Fundamental limits of wideband localization — Part I: a general framework",
IEEE Trans. Inf. Theory 56(10), 2010: the receiver sees
``r(t) = Σ_k a_k p(t − τ_k(x)) + w(t)``, ``w`` complex white noise of spectral density
``N0`` on the band, and ``θ = (x, Re a_1, Im a_1, …)``: the position and every path's complex
amplitude (its carrier phase included, so no carrier-phase ranging is counted). Then

``J(θ) = (2 / N0) Re ∫ (∂s/∂θ)ᴴ (∂s/∂θ) dt``, ``∂s/∂x = −Σ_k a_k p'(t − τ_k) ∇τ_k``,

and the position's equivalent information is the Schur complement of the amplitudes' block.
Paths further apart than a pulse add ``8π²β² SNR_k ∇τ_k ∇τ_kᵀ`` each (a range from each
path's virtual anchor: :func:`~raytrack.channel.mpc.delay_crlb_s`); paths that overlap
carry less, and two that arrive together with equal amplitudes and move in opposite senses
carry nothing about the direction in which they part (a tag on a corridor's axis, the
anchor on it: the two side walls' reflections).

The noise is the simulator's (:func:`~raytrack.channel.mpc.add_receiver_noise`): ``σ²``
per sample, white on ``|f| ≤ B/2``, so ``N0 = σ² / B``. Only the traced paths are in the
model (no diffuse multipath): on the simulator's own CIRs the information is exact.
"""

from __future__ import annotations

import numpy as np

from raytrack.channel.cir import _TAIL_PERIODS, Pulse, pulse_period_s, pulse_shape, taps
from raytrack.errors import InputError
from raytrack.tracing.paths import Paths


def cir_position_information(delay_s: np.ndarray, amplitude: np.ndarray, delay_gradient_s_m: np.ndarray, *,
                             bandwidth_hz: float, noise_power: float, pulse: Pulse = "raised_cosine",
                             rolloff: float = 0.5, oversampling: int = 16) -> np.ndarray:
    """Equivalent Fisher information about the position in one CIR (module doc).

    Parameters
    ----------
    delay_s : (K,) float64
    amplitude : (K,) complex128
        Each path's complex amplitude, in the unit of the CIR's samples.
    delay_gradient_s_m : (K, d) float64
        ``∇τ_k`` with respect to the ``d`` position coordinates (s/m).
    bandwidth_hz : float
    noise_power : float
        ``σ²`` per sample of the CIR, white on ``|f| ≤ B/2``.
    pulse, rolloff
        :func:`~raytrack.channel.cir.pulse_shape`'s.
    oversampling : int
        Quadrature points per pulse period.

    Returns
    -------
    (d, d) float64, in 1/m².
    """
    tau = np.asarray(delay_s, dtype=np.float64).reshape(-1)
    a = np.asarray(amplitude, dtype=np.complex128).reshape(-1)
    grad = np.asarray(delay_gradient_s_m, dtype=np.float64)
    if grad.ndim != 2 or len(grad) != len(tau) or len(a) != len(tau):
        raise InputError(f"delay_s {tau.shape}, amplitude {a.shape} and delay_gradient_s_m {grad.shape} "
                         "must describe the same K paths")
    if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(a)) and np.all(np.isfinite(grad))):
        raise InputError("delays, amplitudes and gradients must be finite")
    if not (np.isfinite(noise_power) and noise_power > 0):
        raise InputError(f"noise_power must be finite and > 0, got {noise_power!r}")
    d = grad.shape[1]
    if len(tau) == 0:
        return np.zeros((d, d))
    period = pulse_period_s(bandwidth_hz, pulse, rolloff)
    dt = period / max(int(oversampling), 4)
    tail = _TAIL_PERIODS[pulse] * period  # the simulator's truncation of the pulse
    t = np.arange(tau.min() - tail, tau.max() + tail + dt, dt)
    u = t[:, None] - tau[None, :]  # (T, K)
    g = pulse_shape(u, bandwidth_hz, pulse, rolloff)
    h = 1e-4 * period  # p' by central difference: p is smooth, the error ~h²
    dg = (pulse_shape(u + h, bandwidth_hz, pulse, rolloff) - pulse_shape(u - h, bandwidth_hz, pulse, rolloff)) / (2 * h)
    cut = np.abs(u) > tail  # the simulator's truncated pulse
    g[cut], dg[cut] = 0.0, 0.0
    ds_dx = -(dg * a[None, :]) @ grad  # (T, d)
    columns = np.concatenate([ds_dx, g, 1j * g], axis=1)  # θ = (x, Re a, Im a)
    n0 = float(noise_power) / float(bandwidth_hz)
    fim = (2.0 / n0) * dt * np.real(columns.conj().T @ columns)
    jxx, jxa, jaa = fim[:d, :d], fim[:d, d:], fim[d:, d:]
    # the amplitudes of paths that coincide are not identifiable apart: the pseudo-inverse
    # is the Schur complement of the identifiable combinations
    efim = jxx - jxa @ np.linalg.pinv(jaa, rcond=1e-10, hermitian=True) @ jxa.T
    return 0.5 * (efim + efim.T)


def link_position_information(paths: Paths, num_rx: int, *, bandwidth_hz: float, noise_power: float,
                              pulse: Pulse = "raised_cosine", rolloff: float = 0.5,
                              first_path_only: bool = False) -> np.ndarray:
    """``(R, 2, 2)`` information about each receiver's horizontal position in its CIR from ``paths.tx_m``.

    The gradients are the tracer's (``Paths.delay_gradient_s_m``, the receiver's x and y);
    a receiver without a path gets zero information. ``first_path_only``: what a first-path
    receiver can know — only the earliest path's delay is a function of the position; the
    later paths are still in the CIR (their amplitudes unknown, their delays known), where
    they overlap it.
    """
    delay, amplitude = taps(paths)
    grad = np.array(paths.delay_gradient_s_m, dtype=np.float64)[:, :2]
    rows = paths.receiver_rows(num_rx)
    if first_path_only:
        keep = np.zeros(len(grad), dtype=bool)
        for sel in rows:
            if len(sel):
                keep[sel[np.argmin(delay[sel])]] = True
        grad[~keep] = 0.0
    out = np.zeros((int(num_rx), 2, 2))
    for k, sel in enumerate(rows):  # one small dense problem per CIR
        if len(sel):
            out[k] = cir_position_information(delay[sel], amplitude[sel], grad[sel], bandwidth_hz=bandwidth_hz,
                                              noise_power=noise_power, pulse=pulse, rolloff=rolloff)
    return out
