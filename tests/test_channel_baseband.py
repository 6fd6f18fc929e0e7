"""Sionna-convention CIR/CFR against hand computations and raytrack's absolute-frequency ones."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.channel import (
    baseband_cfr,
    baseband_cir,
    baseband_subcarrier_frequencies,
    cfr,
    subcarrier_frequencies,
    taps,
)
from raytrack.errors import InputError
from tests.test_channel_support import make_paths

FC = 3.5e9


def test_cir_is_a_then_tau_with_the_first_path_at_zero():
    # By hand: τ = (35, 20) ns → τ' = (15, 0) ns; a^b = a·exp(−j2π f_c τ').
    p = make_paths([35e-9, 20e-9], [0.1 + 0.2j, -0.05j], frequency_hz=FC)
    a, tau = baseband_cir(p)
    np.testing.assert_allclose(tau, [15e-9, 0.0], rtol=0, atol=1e-21)
    phase = 2 * np.pi * FC * 15e-9  # 105 π: a^b_0 = −a_0
    np.testing.assert_allclose(a, [(0.1 + 0.2j) * np.exp(-1j * phase), -0.05j], rtol=1e-12)
    np.testing.assert_allclose(a[0], -(0.1 + 0.2j), rtol=1e-9)


def test_cir_without_normalising_is_taps_reversed():
    p = make_paths([12e-9, 30e-9, 18e-9], [1.0, 0.5j, -0.2], [0, 1, 1], frequency_hz=FC)
    a, tau = baseband_cir(p, normalize_delays=False)
    d, amp = taps(p)
    np.testing.assert_array_equal(tau, d)
    np.testing.assert_array_equal(a, amp)


def test_delays_are_normalised_per_receiver():
    p = make_paths([30e-9, 12e-9, 18e-9, 25e-9], [1.0, 0.5j, -0.2, 0.1], [1, 0, 1, 0], frequency_hz=FC)
    _, tau = baseband_cir(p)
    np.testing.assert_allclose(tau, [12e-9, 0.0, 0.0, 13e-9], rtol=0, atol=1e-21)
    a1, tau1 = baseband_cir(p, rx=1)
    np.testing.assert_allclose(tau1, [12e-9, 0.0], rtol=0, atol=1e-21)
    assert a1.shape == (2,)
    with pytest.raises(InputError):
        baseband_cir(p, rx=2)


def test_baseband_subcarriers_are_sionnas():
    # Sionna: K even → [−K/2, …, K/2 − 1]·Δf; K odd → [−(K−1)/2, …, (K−1)/2]·Δf.
    np.testing.assert_allclose(baseband_subcarrier_frequencies(4, 25e6), [-50e6, -25e6, 0.0, 25e6])
    np.testing.assert_allclose(baseband_subcarrier_frequencies(5, 1e3), [-2e3, -1e3, 0.0, 1e3, 2e3])
    np.testing.assert_allclose(baseband_subcarrier_frequencies(64, 100e6 / 64) + FC,
                               subcarrier_frequencies(FC, 100e6, 64), rtol=1e-15)
    for bad in ((0, 1e3), (2.5, 1e3), (4, 0.0), (4, float("nan"))):
        with pytest.raises(InputError):
            baseband_subcarrier_frequencies(*bad)


def test_cfr_by_hand():
    # H(δ) = Σ a_i exp(−j2π (f_c + δ) τ'_i), τ' = τ − min τ.
    delay, gain = np.array([40e-9, 25e-9, 31e-9]), np.array([0.3 - 0.1j, 0.2j, -0.05])
    p = make_paths(delay, gain, frequency_hz=FC)
    d = np.array([-2e6, 0.0, 0.5e6, 7e6])
    expected = [sum(g * np.exp(-2j * np.pi * (FC + x) * (t - 25e-9)) for g, t in zip(gain, delay)) for x in d]
    np.testing.assert_allclose(baseband_cfr(p, d)[0], expected, rtol=1e-10)


def test_cfr_against_the_absolute_one():
    p = make_paths([12e-9, 30e-9, 18e-9, 25e-9], [1.0, 0.5j, -0.2, 0.1], [1, 0, 1, 0], frequency_hz=FC, num_rx=3)
    d = baseband_subcarrier_frequencies(16, 5e6)
    absolute = cfr(p, FC + d, num_rx=3)
    np.testing.assert_allclose(baseband_cfr(p, d, normalize_delays=False, num_rx=3), absolute, rtol=1e-12)
    shifted = baseband_cfr(p, d, num_rx=3)
    first = np.array([25e-9, 12e-9])  # receivers 0 and 1; receiver 2 has no path
    np.testing.assert_allclose(shifted[:2], absolute[:2] * np.exp(2j * np.pi * (FC + d) * first[:, None]),
                               rtol=1e-9, err_msg="normalising is a per-receiver phase ramp")
    np.testing.assert_array_equal(shifted[2], 0.0)
    np.testing.assert_allclose(baseband_cfr(p, [0.0], num_rx=3)[:2, 0],
                               [baseband_cir(p, r)[0].sum() for r in range(2)], rtol=1e-12)


def test_empty_paths():
    p = make_paths([], [], num_rx=2)
    a, tau = baseband_cir(p)
    assert a.shape == tau.shape == (0,)
    np.testing.assert_array_equal(baseband_cfr(p, [0.0, 1e6]), np.zeros((2, 2)))
