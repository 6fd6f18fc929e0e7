"""Fisher information about the position in one band-limited CIR (Shen & Win 2010), against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.channel.cir import pulse_energy_s
from raytrack.channel.mpc import delay_crlb_s
from raytrack.channel.position_information import (
    cir_position_information,
    link_position_information,
)
from raytrack.errors import InputError
from raytrack.tracking.bounds import posterior_bound, posterior_crlb, toa_fim
from raytrack.tracking.measurement import MeasurementModel, ToaModel

C = 299_792_458.0
B = 1e9
NOISE = 1e-3


def info(delay_s, amplitude, gradient, **kw):
    return cir_position_information(np.asarray(delay_s), np.asarray(amplitude), np.asarray(gradient) / C,
                                    bandwidth_hz=B, noise_power=NOISE, **kw)


def single_path_information(amplitude, gradient) -> np.ndarray:
    """A lone path: eq. (4)'s delay bound along its delay gradient, ``∇τ ∇τᵀ / σ_τ²``."""
    snr = abs(amplitude) ** 2 * pulse_energy_s(B, "raised_cosine", 0.5) * B / NOISE
    g = np.asarray(gradient, dtype=float)[None, :] / C
    return g.T @ g / delay_crlb_s(snr, B) ** 2


def test_a_lone_path_carries_the_delay_bound_along_its_gradient():
    a, g = 0.05 + 0.02j, [0.8, 0.6]
    np.testing.assert_allclose(info([40e-9], [a], [g]), single_path_information(a, g), rtol=1e-4)
    # along the path only: nothing across it
    assert np.linalg.eigvalsh(info([40e-9], [a], [g]))[0] == pytest.approx(0.0, abs=1e-6)


def test_paths_a_pulse_apart_add_and_overlap_only_takes_away():
    a = [0.05, 0.03j]
    g = np.array([[1.0, 0.3], [0.7, -0.7]])
    apart = info([40e-9, 60e-9], a, g)
    np.testing.assert_allclose(apart, single_path_information(a[0], g[0]) + single_path_information(a[1], g[1]),
                               rtol=1e-3)
    for gap in (0.2e-9, 0.5e-9, 1e-9):  # an overlapping pair never knows more than the two apart
        close = info([40e-9, 40e-9 + gap], a, g)
        assert np.all(np.linalg.eigvalsh(apart - close) > -1e-6 * np.trace(apart))
        assert np.trace(close) < np.trace(apart)


def test_overlapping_paths_keep_only_what_their_amplitudes_cannot_mimic():
    """Independently: the energy of ∂s/∂x (finite differences of the sampled CIR in position) outside
    the complex span of the paths' pulses (what re-fitting the amplitudes absorbs), over N0."""
    from raytrack.channel.cir import pulse_shape

    tau0 = np.array([40e-9, 40.6e-9, 41.5e-9])
    a = np.array([0.05, -0.03 + 0.02j, 0.02j])
    g = np.array([[1.0, 0.2], [0.6, -0.8], [-0.3, 0.95]]) / C
    dt = 0.05e-9
    t = np.arange(30e-9, 52e-9, dt)

    def signal(x):
        tau = tau0 + g @ x
        return (pulse_shape(t[:, None] - tau[None], B, "raised_cosine", 0.5) * a).sum(axis=1)

    h = 1e-4
    ds = np.column_stack([(signal(e * h) - signal(-e * h)) / (2 * h) for e in np.eye(2)])
    q, _ = np.linalg.qr(pulse_shape(t[:, None] - tau0[None], B, "raised_cosine", 0.5).astype(complex))
    free = ds - q @ (q.conj().T @ ds)
    want = 2.0 / (NOISE / B) * dt * np.real(free.conj().T @ free)
    np.testing.assert_allclose(info(tau0, a, g * C), want, rtol=2e-3)


def test_two_paths_arriving_together_say_nothing_about_where_they_part():
    # the two side walls' reflections to a tag on a corridor's axis, the anchor on it: equal
    # amplitudes and delays, gradients mirrored across the axis
    g = np.array([[0.98, 0.2], [0.98, -0.2]])
    on_axis = info([40e-9, 40e-9], [0.04, 0.04], g)
    assert on_axis[1, 1] == pytest.approx(0.0, abs=1e-9 * on_axis[0, 0])
    # unequal amplitudes move the merged pulse when the tag leaves the axis: information again
    assert info([40e-9, 40e-9], [0.04, 0.02], g)[1, 1] > 1e-3 * on_axis[0, 0]


def test_a_line_of_sight_link_is_the_toa_bound_of_its_range():
    """The tracer's lone direct paths: the CIR's information is the classic TOA FIM with eq. (4)'s σ."""
    from raytrack.io import load_building
    from raytrack.tracing import TraceConfig, Tracer

    tracer = Tracer(load_building("office"), TraceConfig(max_order=0))
    tx = np.array([1.0, 6.0, 2.5])
    rng = np.random.default_rng(3)
    rx = np.column_stack([rng.uniform(2.0, 9.0, 12), rng.uniform(5.2, 6.8, 12), np.full(12, 1.2)])
    paths = tracer.trace(tx, rx)
    got = link_position_information(paths, len(rx), bandwidth_hz=B, noise_power=NOISE)
    lone = [k for k in range(len(rx)) if np.sum(paths.rx_index == k) == 1 and paths.los[paths.rx_index == k][0]]
    assert len(lone) >= 6
    for k in lone:
        gain = paths.gain[paths.rx_index == k][0]
        snr = abs(gain) ** 2 * pulse_energy_s(B, "raised_cosine", 0.5) * B / NOISE
        want = toa_fim(rx[k, :2], tx[None], 1.2, C * float(delay_crlb_s(snr, B)))
        np.testing.assert_allclose(got[k], want, rtol=1e-3)
    assert np.all(got[np.setdiff1d(np.arange(len(rx)), paths.rx_index)] == 0)  # no path: no information


def test_a_first_path_receiver_knows_the_first_path_only():
    """``first_path_only`` on the tracer's office CIRs (direct path, floor, ceiling and wall reflections):
    the later paths' gradients do not enter it; the floor and ceiling reflections within a pulse of the
    direct path take most of its information; moved a pulse tail away they take none (eq. 4 along the
    direct path's gradient); the whole CIR knows more."""
    from dataclasses import replace

    from raytrack.channel.cir import pulse_period_s
    from raytrack.io import load_building
    from raytrack.tracing import TraceConfig, Tracer

    tracer = Tracer(load_building("office"), TraceConfig(max_order=1))
    tx = np.array([1.0, 6.0, 2.5])
    rng = np.random.default_rng(5)
    rx = np.column_stack([rng.uniform(2.0, 9.0, 16), rng.uniform(5.2, 6.8, 16), np.full(16, 1.2)])
    paths = tracer.trace(tx, rx)
    kw = dict(bandwidth_hz=B, noise_power=NOISE)
    first = link_position_information(paths, len(rx), first_path_only=True, **kw)
    earliest = np.zeros(len(paths.delay_s), dtype=bool)
    for sel in paths.receiver_rows(len(rx)):
        earliest[sel[np.argmin(paths.delay_s[sel])]] = True
    lone = [single_path_information(paths.gain[i], C * paths.delay_gradient_s_m[i, :2]) for i in np.flatnonzero(earliest)]
    ratio = np.array([np.trace(f) / np.trace(w) for f, w in zip(first, lone)])
    assert np.all(ratio <= 1 + 1e-6) and np.median(ratio) < 0.5, ratio
    later = np.where(earliest[:, None], 1.0, 3.0)  # the later paths' gradients, tripled
    moved = replace(paths, delay_gradient_s_m=later * paths.delay_gradient_s_m)
    np.testing.assert_allclose(link_position_information(moved, len(rx), first_path_only=True, **kw), first)
    tail = 9 * pulse_period_s(B, "raised_cosine", 0.5)  # beyond the simulator's truncated pulse
    apart = replace(paths, delay_s=np.where(earliest, paths.delay_s, paths.delay_s + tail))
    for got, want in zip(link_position_information(apart, len(rx), first_path_only=True, **kw), lone):
        np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-9 * np.trace(want))
    whole = link_position_information(paths, len(rx), **kw)
    assert np.trace(whole.sum(axis=0)) > np.trace(first.sum(axis=0))


def test_posterior_bound_is_posterior_crlb_of_the_same_information():
    anchors = np.array([[0.0, 0.0, 2.0], [10.0, 0.0, 2.0], [0.0, 8.0, 2.0]])
    model = MeasurementModel(anchors, 1.0, ToaModel(sigma_s=1e-9))
    t = np.arange(20) * 0.1
    xy = np.column_stack([2 + t, 3 + 0.5 * t])
    p0 = np.diag([100.0, 100.0, 4.0, 4.0])
    direct = posterior_bound(toa_fim(xy, anchors, 1.0, model.toa.sigma_m), t, 0.5, p0)
    np.testing.assert_allclose(direct.covariance_bound, posterior_crlb(xy, t, model, 0.5, p0).covariance_bound)
    # no information at all: the bound is the CV prediction of the prior, growing
    blind = posterior_bound(np.zeros((len(t), 2, 2)), t, 0.5, p0)
    assert np.all(np.diff(blind.position_rmse_m) > 0) and blind.position_rmse_m[0] == pytest.approx(np.sqrt(200.0))
    with pytest.raises(InputError, match="position_information"):
        posterior_bound(np.zeros((3, 2, 2)), t, 0.5, p0)


def test_bad_input_is_a_clear_error():
    with pytest.raises(InputError, match="same K paths"):
        info([40e-9, 41e-9], [0.1], [[1.0, 0.0]])
    with pytest.raises(InputError, match="noise_power"):
        cir_position_information(np.array([1e-8]), np.array([1.0]), np.array([[1.0, 0.0]]), bandwidth_hz=B,
                                 noise_power=0.0)
    assert np.all(info([], [], np.zeros((0, 2))) == 0)


def test_one_anchor_on_a_corridors_axis_hardly_sees_across_it():
    """The L corridor's A3 stands on its long leg's axis: a traced CIR from a tag on the axis says nothing
    about the offset from it; half a metre off it says little far away and much near the anchor."""
    from raytrack.io import load_building
    from raytrack.simulation.measurements import RadioConfig
    from raytrack.tracing import Tracer

    radio = RadioConfig()
    tracer = Tracer(load_building("lcorridor"), radio.trace_config())
    rx = np.array([[10.0, 1.25, 1.2], [10.0, 1.75, 1.2], [16.0, 1.75, 1.2]])
    paths = tracer.trace(np.array([18.75, 1.25, 2.5]), rx, **radio.trace_fields())
    j = link_position_information(paths, len(rx), bandwidth_hz=1e9, noise_power=radio.noise_power_relative())
    assert j[0, 1, 1] < 1e-9 * j[0, 0, 0]  # on the axis: the side walls' reflections mirror each other
    sigma_across = 1.0 / np.sqrt(j[1:, 1, 1])
    assert sigma_across[0] > 1.0  # 8.75 m from the anchor (2.1 m measured)
    assert sigma_across[1] < 0.1  # 2.75 m from it (0.05 m measured)
