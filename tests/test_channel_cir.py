"""Oracles for taps, the band-limited CIR and the CFR."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

import raytrack.channel.cir as cir_module
from raytrack.channel.cir import (
    band_limited_cir,
    cfr,
    pulse_energy_s,
    pulse_shape,
    subcarrier_frequencies,
    taps,
)
from raytrack.errors import InputError
from tests.test_channel_support import make_paths

FC = 6.5e9
B = 500e6


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


def test_taps_apply_the_carrier_phase():
    delay = np.array([10e-9, 23.7e-9])
    gain = np.array([0.3 + 0.1j, -0.05j])
    p = make_paths(delay, gain, frequency_hz=FC)
    d, amp = taps(p)
    np.testing.assert_allclose(d, delay)
    np.testing.assert_allclose(amp, gain * np.exp(-2j * np.pi * FC * delay), rtol=1e-12)
    np.testing.assert_allclose(np.sum(np.abs(amp) ** 2), np.sum(np.abs(gain) ** 2), rtol=1e-12,
                               err_msg="discrete taps must carry exactly the path powers")


def test_taps_of_one_receiver():
    p = make_paths([10e-9, 20e-9, 30e-9], [1, 2, 3], [0, 1, 1])
    d, amp = taps(p, rx=1)
    np.testing.assert_allclose(d, [20e-9, 30e-9])
    assert amp.shape == (2,)
    with pytest.raises(InputError):
        taps(p, rx=2)


def test_cfr_of_one_path_is_a_times_phase():
    a, tau = 0.02 - 0.01j, 37.3e-9
    p = make_paths([tau], [a], frequency_hz=FC)
    f = subcarrier_frequencies(FC, B, 33)
    h = cfr(p, f)
    assert h.shape == (1, 33)
    np.testing.assert_allclose(h[0], a * np.exp(-2j * np.pi * f * tau), rtol=1e-12)


def test_cfr_at_the_carrier_is_the_sum_of_taps():
    p = make_paths([5e-9, 7e-9, 12e-9, 8e-9], [1, 0.5j, -0.2, 0.3], [0, 0, 0, 1])
    h = cfr(p, [FC])[:, 0]
    for r in range(2):
        np.testing.assert_allclose(h[r], taps(p, r)[1].sum(), rtol=1e-12)


def test_subcarriers_are_centred_on_the_carrier():
    f = subcarrier_frequencies(FC, 100e6, 4)
    np.testing.assert_allclose(f - FC, [-50e6, -25e6, 0.0, 25e6])
    with pytest.raises(InputError):
        subcarrier_frequencies(FC, 100e6, 0)


@pytest.mark.parametrize("pulse,rolloff", [("sinc", 0.0), ("raised_cosine", 0.25), ("raised_cosine", 1.0)])
def test_pulse_energy_closed_form(pulse, rolloff):
    period = 1 / B if pulse == "sinc" else (1 + rolloff) / B
    # integrate over ±400 periods; the sinc's remaining tail energy ≈ 1/(π²·400) of E_p.
    t = np.linspace(-400 * period, 400 * period, 800_001)
    numeric = integrate.trapezoid(pulse_shape(t, B, pulse, rolloff) ** 2, t)
    expected = pulse_energy_s(B, pulse, rolloff)
    np.testing.assert_allclose(numeric, expected, rtol=1e-3, err_msg=f"{pulse} β={rolloff}")


def test_raised_cosine_is_continuous_at_its_removable_singularity():
    beta = 0.3  # singular at u = 1/(2β) = 5/3, where sinc(u) ≠ 0
    t_sing = (1 + beta) / B / (2 * beta)
    v = pulse_shape(np.array([t_sing * (1 - 1e-7), t_sing, t_sing * (1 + 1e-7)]), B, "raised_cosine", beta)
    assert abs(v[1]) > 0.01
    np.testing.assert_allclose(v, v[1], rtol=1e-5)
    assert pulse_shape(np.array([0.0]), B, "raised_cosine", beta)[0] == pytest.approx(1.0)


@pytest.mark.parametrize("pulse,spacing_s", [("sinc", 80e-9), ("raised_cosine", 25e-9)])
def test_cir_energy_equals_sum_of_path_powers(pulse, spacing_s, rng):
    # Separated: beyond the sinc's ±32-period tails (64 ns); 10 periods for the
    # raised cosine, whose 1/t³ tails overlap by < 1e-3. Off-grid delays, random phases.
    delay = 15e-9 + np.arange(6) * spacing_s + rng.uniform(0, 1e-9, 6)
    gain = rng.uniform(0.1, 1.0, 6) * np.exp(1j * rng.uniform(0, 2 * np.pi, 6))
    p = make_paths(delay, gain)
    h = band_limited_cir(p, bandwidth_hz=B, pulse=pulse)
    expected = np.sum(np.abs(gain) ** 2)
    np.testing.assert_allclose(h.energy()[0], expected, rtol=0.01,
                               err_msg=f"{pulse}: CIR energy {h.energy()[0]:.5f} vs Σ|a|² {expected:.5f}")


def test_cir_energy_of_overlapping_paths_follows_the_pulse_autocorrelation(rng):
    """∫ sinc(B(t−τi)) sinc(B(t−τj)) dt = sinc(B(τi−τj))/B: E = Σij ci cj* sinc(BΔτij)."""
    delay = 30e-9 + rng.uniform(0, 6e-9, 5)
    p = make_paths(delay, rng.normal(size=5) + 1j * rng.normal(size=5), frequency_hz=FC)
    _, c = taps(p)
    gram = np.sinc(B * (delay[:, None] - delay[None, :]))
    expected = np.real(c @ gram @ c.conj())
    got = band_limited_cir(p, bandwidth_hz=B).energy()[0]
    np.testing.assert_allclose(got, expected, rtol=0.01, err_msg=f"E={got:.5f}, Gram form {expected:.5f}")
    assert abs(expected - np.sum(np.abs(c) ** 2)) > 0.05 * expected, "the paths must overlap for this test"


@pytest.mark.parametrize("pulse,rolloff,fs", [("sinc", 0.25, 2 * B), ("raised_cosine", 0.3, 2 * B),
                                              ("raised_cosine", 0.5, 3.7 * B), ("sinc", 0.25, 1.3 * B)])
def test_cir_samples_are_eq_2_summed_pulse_by_pulse(pulse, rolloff, fs, rng):
    """Eq. (2) at every sample from :func:`pulse_shape` itself (the CIR takes the pulses' sines by the
    angle-difference identities): equal to 1e-12 of the strongest tap, delays on and off the grid."""
    delay = np.concatenate([[20e-9, 20e-9 + 1 / fs], 10e-9 + rng.uniform(0, 40e-9, 40)])
    p = make_paths(delay, rng.normal(size=len(delay)) + 1j * rng.normal(size=len(delay)), frequency_hz=FC)
    h = band_limited_cir(p, bandwidth_hz=B, sample_rate_hz=fs, pulse=pulse, rolloff=rolloff)
    _, c = taps(p)
    t = h.time_s[:, None] - delay[None, :]
    tail = cir_module._TAIL_PERIODS[pulse] * cir_module.pulse_period_s(B, pulse, rolloff)
    inside = np.abs(np.rint(delay * fs)[None, :] / fs - h.time_s[:, None]) <= np.ceil(tail * fs) / fs + 1e-15
    expected = np.sum(np.where(inside, pulse_shape(t, B, pulse, rolloff) * c[None, :], 0.0), axis=1)
    np.testing.assert_allclose(h.h[0], expected, rtol=0, atol=1e-12 * np.max(np.abs(c)))


def test_cir_peak_equals_tap_amplitude_on_grid():
    a, tau = 0.7 * np.exp(0.3j), 20e-9  # 20 ns is sample 20 at fs = 1 GHz
    h = band_limited_cir(make_paths([tau], [a], frequency_hz=FC), bandwidth_hz=B)
    k = np.argmin(np.abs(h.time_s - tau))
    assert h.time_s[k] == pytest.approx(tau, abs=1e-15)
    np.testing.assert_allclose(h.h[0, k], a * np.exp(-2j * np.pi * FC * tau), rtol=1e-12)
    assert h.sample_rate_hz == 2 * B and h.carrier_hz == FC


def test_cir_spectrum_matches_cfr_in_the_flat_band(rng):
    """DTFT of the sampled CIR × Δt = H(f_c + δ) × P(δ); the raised cosine's P is flat = T there."""
    beta = 0.25
    delay = np.array([12e-9, 13.1e-9, 19.4e-9, 40e-9])
    gain = rng.normal(size=4) + 1j * rng.normal(size=4)
    p = make_paths(delay, gain, frequency_hz=FC)
    h = band_limited_cir(p, bandwidth_hz=B, pulse="raised_cosine", rolloff=beta)
    period = (1 + beta) / B
    offsets = np.linspace(-0.9, 0.9, 7) * (1 - beta) / (2 * period)
    dtft = np.exp(-2j * np.pi * offsets[:, None] * h.time_s[None, :]) @ h.h[0] * h.dt_s
    expected = cfr(p, FC + offsets)[0] * period
    np.testing.assert_allclose(dtft, expected, rtol=2e-3, atol=2e-3 * np.abs(expected).max())


def test_cir_covers_every_receiver_and_keeps_empty_ones_zero():
    p = make_paths([10e-9, 80e-9], [1.0, 0.5], [0, 2], num_rx=3)
    h = band_limited_cir(p, bandwidth_hz=B)
    assert h.h.shape[0] == 3
    assert np.all(h.h[1] == 0)
    assert h.time_s[0] < 10e-9 and h.time_s[-1] > 80e-9
    np.testing.assert_allclose(h.energy(), [1.0, 0.0, 0.25], rtol=0.01, atol=1e-12)


def test_cir_chunking_does_not_change_the_result(monkeypatch, rng):
    n = 40
    p = make_paths(rng.uniform(5e-9, 60e-9, n), rng.normal(size=n) + 1j * rng.normal(size=n), rng.integers(0, 5, n),
                   num_rx=5)
    whole = band_limited_cir(p, bandwidth_hz=B)
    monkeypatch.setattr(cir_module, "_MAX_BLOCK", 300)  # a few paths per block
    chunked = band_limited_cir(p, bandwidth_hz=B)
    np.testing.assert_allclose(chunked.h, whole.h, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cfr(p, [FC, FC + 1e8]), cfr(p, [FC, FC + 1e8]), rtol=1e-12)


def test_empty_paths_give_a_zero_cir():
    p = make_paths([], [], num_rx=2)
    h = band_limited_cir(p, bandwidth_hz=B)
    assert h.h.shape[0] == 2 and np.all(h.h == 0)
    assert cfr(p, [FC]).shape == (2, 1)


def test_fixed_duration_grid():
    h = band_limited_cir(make_paths([10e-9], [1.0]), bandwidth_hz=B, duration_s=50e-9)
    assert len(h.time_s) == 50


def test_bad_inputs_raise_input_error():
    p = make_paths([10e-9], [1.0])
    with pytest.raises(InputError, match="sample_rate_hz"):
        band_limited_cir(p, bandwidth_hz=B, sample_rate_hz=0.5 * B)
    with pytest.raises(InputError, match="pulse"):
        band_limited_cir(p, bandwidth_hz=B, pulse="gauss")
    with pytest.raises(InputError, match="bandwidth_hz"):
        band_limited_cir(p, bandwidth_hz=-1.0)
    with pytest.raises(InputError, match="rolloff"):
        band_limited_cir(p, bandwidth_hz=B, pulse="raised_cosine", rolloff=1.5)
    with pytest.raises(InputError, match="num_rx"):
        cfr(make_paths([1e-9, 2e-9], [1, 1], [0, 3]), [FC], num_rx=2)
    with pytest.raises(InputError, match="Paths"):
        cfr("not paths", [FC])
