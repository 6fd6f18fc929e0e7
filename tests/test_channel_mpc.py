"""Multipath components from band-limited CIRs: traced paths, the CRLB, false alarms, MPC files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scenes import shoebox

from raytrack.channel.cir import BandLimitedCIR, band_limited_cir, pulse_energy_s, pulse_period_s, pulse_shape, taps
from raytrack.channel.mpc import (
    MultipathComponents,
    delay_crlb_s,
    detection_threshold,
    extract_mpc,
    read_mpc,
    rms_bandwidth_hz,
)
from raytrack.errors import InputError
from raytrack.tracing.tracer import TraceConfig, Tracer
from raytrack.tracking.csvio import CsvWarning

B, FS, PULSE, BETA = 1e9, 2e9, "raised_cosine", 0.5
T = 200
TIME_S = (np.arange(T) - 40) / FS


def synthetic(h: np.ndarray) -> BandLimitedCIR:
    return BandLimitedCIR(time_s=TIME_S, h=np.atleast_2d(h), bandwidth_hz=B, sample_rate_hz=FS, carrier_hz=6e9,
                          pulse=PULSE, rolloff=BETA, pulse_energy_s=pulse_energy_s(B, PULSE, BETA))


def band_noise(rng: np.random.Generator, rows: int) -> np.ndarray:
    """Unit-power complex Gaussian noise, white on |f| <= B/2 and zero outside."""
    w = (rng.standard_normal((rows, T)) + 1j * rng.standard_normal((rows, T))) / np.sqrt(2.0)
    mask = np.abs(np.fft.fftfreq(T, 1.0 / FS)) <= B / 2
    return np.fft.ifft(np.fft.fft(w, axis=1) * mask, axis=1) * np.sqrt(T / mask.sum())


def test_rms_bandwidth_closed_forms():
    # sinc: flat spectrum on |f| <= B/2; raised cosine with roll-off 0 is the sinc
    assert rms_bandwidth_hz(1e9, "sinc") == pytest.approx(1e9 / np.sqrt(12))
    assert rms_bandwidth_hz(1e9, "raised_cosine", 0.0) == pytest.approx(1e9 / np.sqrt(12))
    # the derivative's energy in the time domain: ∫|p'|² = (2π β)² ∫|p|²
    t = np.linspace(-40, 40, 400_001) * pulse_period_s(B, PULSE, BETA)
    p = pulse_shape(t, B, PULSE, BETA)
    beta_t = np.sqrt(np.trapezoid(np.gradient(p, t) ** 2, t) / np.trapezoid(p**2, t)) / (2 * np.pi)
    assert rms_bandwidth_hz(B, PULSE, BETA) == pytest.approx(beta_t, rel=1e-3)


def test_noise_free_traced_paths_are_recovered():
    tracer = Tracer(shoebox(), TraceConfig(max_order=1))
    rng = np.random.default_rng(1)
    rx = np.column_stack([rng.uniform(0.5, 9.5, 40), rng.uniform(0.5, 7.5, 40), rng.uniform(0.5, 2.5, 40)])
    paths = tracer.trace(np.array([2.0, 3.0, 1.5]), rx)
    cir = band_limited_cir(paths, bandwidth_hz=B, pulse=PULSE, rolloff=BETA)
    mpc = extract_mpc(cir, 0.0)
    period = pulse_period_s(B, PULSE, BETA)
    delay, amp = taps(paths)
    errors, amp_errors = [], []
    for r in range(len(rx)):
        mine = paths.rx_index == r
        d, a = delay[mine], amp[mine]
        others = np.abs(d[:, None] - d[None, :]) + np.eye(len(d)) * 1e9
        got = mpc.of(r)
        for k in np.flatnonzero(others.min(axis=1) > 2 * period):  # resolved: 2 periods from every other path
            j = np.argmin(np.abs(got.delay_s - d[k]))
            errors.append(abs(got.delay_s[j] - d[k]) * FS)
            amp_errors.append(abs(got.amplitude[j] - a[k]) / abs(a[k]))
    assert len(errors) > 80, f"only {len(errors)} resolved paths"
    assert max(errors) < 0.02, f"worst delay error {max(errors):.4f} samples"
    assert max(amp_errors) < 0.02, f"worst relative amplitude error {max(amp_errors):.4f}"
    assert np.all(mpc.delay_sigma_s == 0) and np.all(np.isinf(mpc.snr_db))
    # the batch is the rows one by one
    one = extract_mpc(dataclasses.replace(cir, h=cir.h[3:4]), 0.0)
    np.testing.assert_allclose(one.delay_s, mpc.of(3).delay_s, rtol=0, atol=1e-15)


def test_unresolved_pair_is_one_component_between_them():
    period = pulse_period_s(B, PULSE, BETA)
    tau = np.array([30e-9, 30e-9 + 0.1 * period])  # in phase, a tenth of a period apart
    h = pulse_shape(TIME_S[None, :] - tau[:, None], B, PULSE, BETA).sum(axis=0)
    mpc = extract_mpc(synthetic(h), 0.0)
    assert len(mpc) == 1, f"{len(mpc)} components: {mpc.delay_s}"
    assert mpc.delay_s[0] == pytest.approx(tau.mean(), abs=0.005 * period)
    assert abs(mpc.amplitude[0]) == pytest.approx(2.0, rel=0.01)


@pytest.mark.parametrize("snr_db", [16.0, 30.0])
def test_delay_error_follows_the_crlb(rng, snr_db):
    n = 300
    snr = 10 ** (snr_db / 10)
    a = np.sqrt(snr / (pulse_energy_s(B, PULSE, BETA) * B))  # SNR = |a|² E_p B / σ², σ² = 1
    tau = TIME_S[0] + rng.uniform(60, 80, n) / FS
    phase = np.exp(2j * np.pi * rng.uniform(size=n))
    h = a * phase[:, None] * pulse_shape(TIME_S[None, :] - tau[:, None], B, PULSE, BETA) + band_noise(rng, n)
    mpc = extract_mpc(synthetic(h), 1.0, false_alarm_probability=0.01)
    assert np.all(mpc.counts() >= 1), "a path at this SNR was missed"
    err = np.array([mpc.of(r).delay_s[np.argmin(np.abs(mpc.of(r).delay_s - tau[r]))] - tau[r] for r in range(n)])
    crlb = float(delay_crlb_s(snr, B, PULSE, BETA))
    ratio = np.sqrt(np.mean(err**2)) / crlb
    assert 0.85 < ratio < 1.25, f"RMSE / CRLB = {ratio:.3f} at {snr_db} dB"
    first = mpc.cir_index != np.r_[-1, mpc.cir_index[:-1]]
    reported = np.median(mpc.delay_sigma_s[first]) / crlb
    assert 0.9 < reported < 1.1, f"reported sigma / CRLB = {reported:.3f}"


def test_false_alarms_on_pure_noise_at_the_stated_rate(rng):
    n, pfa = 1500, 0.05
    mpc = extract_mpc(synthetic(3.0 * band_noise(rng, n)), 9.0, false_alarm_probability=pfa)
    rate = np.mean(mpc.counts() > 0)
    # eq. (3) is an upper bound (Rice's up-crossings) that is tight at these levels
    assert 0.5 * pfa < rate < pfa + 3 * np.sqrt(pfa / n), f"false-alarm rate {rate:.4f} for P_FA = {pfa}"
    kappa = detection_threshold(pfa, T / FS, rms_bandwidth_hz(B, PULSE, BETA))
    assert np.all(mpc.snr_db > 10 * np.log10(kappa * 0.9))


def test_bad_input_is_refused():
    good = synthetic(np.zeros(T))
    with pytest.raises(InputError, match="BandLimitedCIR"):
        extract_mpc(np.zeros((1, T)), 1.0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="NaN"):
        extract_mpc(dataclasses.replace(good, h=np.full((1, T), np.nan + 0j)), 1.0)
    with pytest.raises(InputError, match="noise_power"):
        extract_mpc(good, -1.0)
    with pytest.raises(InputError, match="noise_power"):
        extract_mpc(good, np.ones(3))
    with pytest.raises(InputError, match="false_alarm_probability"):
        extract_mpc(good, 1.0, false_alarm_probability=1.5)
    with pytest.raises(InputError, match="max_components"):
        extract_mpc(good, 1.0, max_components=0)
    with pytest.raises(InputError, match="dynamic_range_db"):
        extract_mpc(good, 1.0, dynamic_range_db=-3)
    with pytest.raises(InputError, match="delay_s"):
        MultipathComponents(np.zeros(2, np.int64), np.zeros(3), np.zeros(2, complex), np.zeros(2), np.zeros(2), 1)
    assert len(extract_mpc(good, 1.0)) == 0  # silence: nothing


def test_read_mpc(tmp_path):
    f = tmp_path / "mpc.csv"
    f.write_text("time_s,anchor_id,delay_s,amplitude_db,delay_sigma_s\n"
                 "0.0,A,2.0e-8,-60,1e-10\n0.0,A,1.0e-8,-50,\n0.0,B,3e-8,-70,2e-10\n0.1,B,4e-8,nan,\n")
    table = read_mpc(f, ["A", "B"])
    c = table.components
    np.testing.assert_array_equal(table.times_s, [0.0, 0.1])
    assert c.num_cirs == 4
    np.testing.assert_array_equal(c.cir_index, [0, 0, 1, 3])
    np.testing.assert_allclose(c.delay_s, [1e-8, 2e-8, 3e-8, 4e-8])
    np.testing.assert_allclose(np.abs(c.amplitude[:3]), [10 ** -2.5, 1e-3, 10 ** -3.5])
    assert np.isnan(c.delay_sigma_s[0]) and c.delay_sigma_s[1] == 1e-10 and np.isnan(c.amplitude[3].real)
    np.testing.assert_array_equal(table.rows, [3, 2, 4, 5])


@pytest.mark.parametrize("body, message", [
    ("0.0,A,1e-8\n", "missing column"),
    ("0.0,C,1e-8,-50\n", "row 2: unknown anchor id 'C'"),
    ("0.0,A,x,-50\n", "row 2: delay_s 'x' is not a number"),
    ("0.1,A,1e-8,-50\n0.0,A,1e-8,-50\n", "row 3: time_s 0.0 goes back"),
    ("0.0,A,1e-8,-50,0\n", "row 2: delay_sigma_s 0.0 must be a positive"),
    ("0.0,A,,-50\n", "row 2: delay_s is empty"),
    ("0.0,A,1e-8,inf\n", "row 2: amplitude_db inf is not finite"),
    ("", "no multipath components"),
])
def test_read_mpc_errors_name_the_row_and_column(tmp_path, body, message):
    f = tmp_path / "mpc.csv"
    header = "time_s,anchor_id,delay_s\n" if message == "missing column" else "time_s,anchor_id,delay_s,amplitude_db,delay_sigma_s\n"
    f.write_text(header + body)
    with pytest.raises(InputError, match=message):
        read_mpc(f, ["A", "B"])


def test_read_mpc_drops_impossible_delays_with_a_warning(tmp_path):
    f = tmp_path / "mpc.csv"
    f.write_text("time_s,anchor_id,delay_s,amplitude_db\n0.0,A,-1e-8,-50\n0.0,A,1e-8,-50\n")
    with pytest.warns(CsvWarning, match="row 2: delay -1e-08"):
        table = read_mpc(f, ["A"])
    assert len(table.components) == 1
