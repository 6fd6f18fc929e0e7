"""Doppler per path against the tracer itself: −f dτ/dt by central differences of moved traces."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from raytrack.channel import baseband_cir
from raytrack.channel.doppler import Slabs, doppler_hz, sampling_times_s, time_varying_cir
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.io import load_building
from raytrack.tracing import TraceConfig, Tracer
from raytrack.tracing.diffraction import trace_diffraction
from raytrack.materials import itu_material
from raytrack.tracing.paths import NONE, REFLECTION, Paths
from tests.scenes import quads_building

DT_S = 1e-4
"""Half-step of the central difference (0.1 mm at 1 m/s): truncation and round-off both ~1e-10 relative."""

RTOL = 1e-6


@pytest.fixture(scope="module")
def office():
    return load_building("office")


def _free_points(tracer: Tracer, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` receivers at 1.2 m in the office, off every wall and surface."""
    pts = np.column_stack([rng.uniform(1.5, 18.5, 4 * n), rng.uniform(1.0, 11.0, 4 * n), np.full(4 * n, 1.2)])
    on, _ = tracer.scene.on_surface(pts, 0.05)
    pts = pts[~on & ~tracer.scene.inside_solid(pts)]
    assert len(pts) >= n
    return pts[:n]


def _keys(p: Paths) -> list[tuple]:
    """(receiver, surfaces, interaction codes) of every path: its identity across small moves."""
    m = p.interaction != NONE
    return [(int(p.rx_index[i]), tuple(p.surface[i][m[i]].tolist()), tuple(p.interaction[i][m[i]].tolist()))
            for i in range(len(p))]


def _match(p: Paths, q: Paths) -> np.ndarray:
    """For each path of ``p``, the path of ``q`` with the same key and the nearest interaction points (−1: none).

    Two paths may share a key (two edges of one wall diffract): the points tell them apart.
    """
    by_key: dict[tuple, list[int]] = {}
    for j, k in enumerate(_keys(q)):
        by_key.setdefault(k, []).append(j)
    out = np.full(len(p), -1)
    for i, k in enumerate(_keys(p)):
        cand = by_key.get(k, [])
        if cand:
            gap = [np.nansum(np.abs(q.vertices_m[j] - p.vertices_m[i])) for j in cand]
            if min(gap) < 1e-2:
                out[i] = cand[int(np.argmin(gap))]
    return out


def _finite_difference_doppler(trace, tx, rx, v_tx, v_rx):
    """Paths at (tx, rx), −f dτ/dt of each by a central difference, and which paths matched."""
    p0 = trace(tx, rx)
    plus, minus = trace(tx + v_tx * DT_S, rx + v_rx * DT_S), trace(tx - v_tx * DT_S, rx - v_rx * DT_S)
    ip, im = _match(p0, plus), _match(p0, minus)
    matched = (ip >= 0) & (im >= 0)
    ref = np.full(len(p0), np.nan)
    dtau = (plus.delay_s[ip[matched]] - minus.delay_s[im[matched]]) / (2 * DT_S)
    ref[matched] = -p0.frequency_hz * dtau
    return p0, ref, matched


def _relative_error(got: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.abs(got - ref) / np.abs(ref)


@pytest.fixture(scope="module")
def moved_traces(office):
    """Both ends moving, order 2, walls on every leg: LOS, reflections, through-wall paths of each kind."""
    rng = np.random.default_rng(7)
    tracer = Tracer(office, TraceConfig(max_order=2, transmission="all"))
    tx = np.array([1.0, 6.0, 2.5])
    rx = _free_points(tracer, rng, 12)
    v_tx = np.array([0.3, -0.7, 0.1])
    v_rx = rng.normal(size=(len(rx), 3))
    p0, ref, matched = _finite_difference_doppler(tracer.trace, tx, rx, v_tx, v_rx)
    return p0, ref, matched, v_tx, v_rx, Slabs.of_building(office, p0.frequency_hz)


@pytest.mark.parametrize("order, walls", [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)])
def test_doppler_is_minus_f_times_delay_rate(moved_traces, order, walls):
    p0, ref, matched, v_tx, v_rx, slabs = moved_traces
    kind = matched & (p0.order == order) & (p0.num_transmissions == walls) & (np.abs(ref) > 1.0)
    assert kind.sum() >= 2, f"only {kind.sum()} matched paths of order {order} through {walls} walls"
    err = _relative_error(doppler_hz(p0, v_tx, v_rx, slabs=slabs)[kind], ref[kind])
    assert err.max() < RTOL, f"order {order}, {walls} walls: worst relative error {err.max():.3g} of {kind.sum()}"


def test_most_paths_survive_the_move(moved_traces):
    p0, _, matched, *_ = moved_traces
    assert matched.mean() > 0.95, f"only {matched.mean():.1%} of {len(p0)} paths matched across the move"


def test_sionna_shift_misses_the_slab_delay_rate(moved_traces):
    """Without the walls, a through-wall path gets eq. (1): right for air-only paths, off for slabs."""
    p0, ref, matched, v_tx, v_rx, slabs = moved_traces
    geometric = doppler_hz(p0, v_tx, v_rx)
    air = matched & (p0.excess_delay_s == 0) & (np.abs(ref) > 1.0)
    assert _relative_error(geometric[air], ref[air]).max() < RTOL
    walls = matched & (p0.excess_delay_s > 0) & (np.abs(ref) > 1.0)
    assert np.median(_relative_error(geometric[walls], ref[walls])) > 1e-3


def test_direct_transmission_paths_and_a_static_transmitter(office):
    """The default trace (walls on the direct segment only), the anchor still, per-receiver velocities."""
    rng = np.random.default_rng(3)
    tracer = Tracer(office, TraceConfig(max_order=1))
    tx = np.array([16.5, 2.0, 2.5])
    rx = _free_points(tracer, rng, 10)
    v_rx = rng.normal(size=(len(rx), 3))
    p0, ref, matched = _finite_difference_doppler(tracer.trace, tx, rx, np.zeros(3), v_rx)
    ok = matched & (np.abs(ref) > 1.0)
    assert (ok & (p0.num_transmissions > 0)).sum() >= 3
    err = _relative_error(doppler_hz(p0, np.zeros(3), v_rx, slabs=Slabs.of_building(office))[ok], ref[ok])
    assert err.max() < RTOL, f"worst relative error {err.max():.3g}"


def test_diffracted_paths(office):
    """Keller's point stays on its edge: eq. (1) is exact for diffracted paths."""
    rng = np.random.default_rng(5)
    tracer = Tracer(office, TraceConfig(max_order=0))
    tx = np.array([1.0, 6.0, 2.5])
    rx = _free_points(tracer, rng, 10)
    v_tx, v_rx = np.array([0.2, 0.5, -0.1]), rng.normal(size=(len(rx), 3))
    p0, ref, matched = _finite_difference_doppler(lambda a, b: trace_diffraction(tracer.scene, a, b), tx, rx,
                                                  v_tx, v_rx)
    ok = matched & (np.abs(ref) > 1.0)
    assert ok.sum() >= 20, f"{ok.sum()} diffracted paths matched"
    err = _relative_error(doppler_hz(p0, v_tx, v_rx)[ok], ref[ok])
    assert err.max() < RTOL, f"worst relative error {err.max():.3g}"


def test_reciprocity_swapping_ends_and_velocities(office):
    """Every path traced the other way, with the velocities swapped, has the same shift."""
    tracer = Tracer(office, TraceConfig(max_order=2, transmission="all"))
    a, b = np.array([1.0, 6.0, 2.5]), np.array([12.3, 4.4, 1.2])
    v_a, v_b = np.array([0.4, -0.2, 0.05]), np.array([-1.1, 0.6, 0.0])
    slabs = Slabs.of_building(office)
    ab, ba = tracer.trace(a, b[None]), tracer.trace(b, a[None])
    f_ab = doppler_hz(ab, v_a, v_b, slabs=slabs)
    f_ba = doppler_hz(ba, v_b, v_a, slabs=slabs)
    # A solid wall counts at its entry face, another surface each way: match by the reflections.
    def reflections(p: Paths) -> list[tuple]:
        return [(tuple(p.surface[i][p.interaction[i] == REFLECTION].tolist()), int(p.num_transmissions[i]))
                for i in range(len(p))]

    fwd, rev = reflections(ab), [(s[::-1], t) for s, t in reflections(ba)]
    pairs = [(i, rev.index(k)) for i, k in enumerate(fwd) if fwd.count(k) == 1 and rev.count(k) == 1]
    assert len(pairs) >= 0.8 * len(ab), f"{len(pairs)} of {len(ab)} paths matched"
    # Only where the traced delay itself is reciprocal: a solid's faces may carry different
    # thicknesses (its entry face differs each way), and then so do the delays.
    pairs = [(i, j) for i, j in pairs if abs(ab.delay_s[i] - ba.delay_s[j]) <= 1e-6 * ab.delay_s[i]]
    assert len(pairs) >= 0.8 * len(ab)
    assert (ab.num_transmissions[[i for i, _ in pairs]] > 0).sum() >= 5
    i, j = np.array(pairs).T
    np.testing.assert_allclose(f_ab[i], f_ba[j], rtol=1e-9, atol=1e-9 * np.abs(f_ab).max())


def test_los_sees_relative_motion_only(office):
    """LOS: a TX moving with v equals the RX moving with −v, and moving together gives 0; a reflection
    off a fixed wall sees the common motion."""
    tracer = Tracer(office, TraceConfig(max_order=1))
    tx, rx = np.array([3.5, 2.5, 2.5]), np.array([[6.2, 3.9, 1.2]])
    p = tracer.trace(tx, rx)
    v = np.array([0.8, -0.3, 0.2])
    los = p.los
    assert los.sum() == 1 and (p.order == 1).any()
    f_tx = doppler_hz(p, v, np.zeros(3))
    np.testing.assert_allclose(f_tx[los], doppler_hz(p, np.zeros(3), -v)[los], rtol=1e-12)
    together = doppler_hz(p, v, v)
    assert abs(together[los][0]) < 1e-9 * abs(f_tx[los][0])
    assert np.abs(together[p.order == 1]).max() > 1.0


def test_sionna_form_from_the_angles(moved_traces):
    """Eq. (1) with Sionna's k̂_0 = r̂(AoD), k̂_n = −r̂(AoA), from the paths' angle columns."""
    p0, _, _, v_tx, v_rx, _ = moved_traces

    def r_hat(theta, phi):
        return np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])

    k_0, k_n = r_hat(p0.aod_theta_rad, p0.aod_phi_rad), -r_hat(p0.aoa_theta_rad, p0.aoa_phi_rad)
    sionna = (k_0 @ v_tx - np.einsum("nj,nj->n", v_rx[p0.rx_index], k_n)) * p0.frequency_hz / SPEED_OF_LIGHT_M_S
    np.testing.assert_allclose(doppler_hz(p0, v_tx, v_rx), sionna, rtol=1e-9, atol=1e-9 * np.abs(sionna).max())


def test_linear_in_velocities_and_frequency(moved_traces):
    p0, _, _, v_tx, v_rx, slabs = moved_traces
    both = doppler_hz(p0, v_tx, v_rx, slabs=slabs)
    parts = doppler_hz(p0, v_tx, np.zeros(3), slabs=slabs) + doppler_hz(p0, np.zeros(3), v_rx, slabs=slabs)
    np.testing.assert_allclose(both, parts, rtol=1e-9, atol=1e-9 * np.abs(both).max())
    np.testing.assert_allclose(doppler_hz(p0, v_tx, v_rx, 2 * p0.frequency_hz), 2 * doppler_hz(p0, v_tx, v_rx),
                               rtol=1e-12)


def test_zero_velocity_gives_zero(moved_traces):
    p0, *_, slabs = moved_traces
    assert np.array_equal(doppler_hz(p0, np.zeros(3), np.zeros((p0.num_rx, 3)), slabs=slabs), np.zeros(len(p0)))


def test_los_shift_in_closed_form():
    """Free space: f_D = (v_tx − v_rx) · û / λ with û from TX to RX."""
    building = load_building("shoebox")
    tx, rx = np.array([2.0, 3.0, 2.0]), np.array([[7.0, 5.0, 1.2]])
    p = Tracer(building, TraceConfig(max_order=0)).trace(tx, rx)
    v_tx, v_rx = np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0])
    u = (rx[0] - tx) / np.linalg.norm(rx[0] - tx)
    expected = (v_tx - v_rx) @ u * p.frequency_hz / SPEED_OF_LIGHT_M_S
    np.testing.assert_allclose(doppler_hz(p, v_tx, v_rx), [expected], rtol=1e-13)


def test_bad_input_is_refused(moved_traces, office):
    p0, *_ = moved_traces
    with pytest.raises(InputError, match="tx_velocity_m_s"):
        doppler_hz(p0, np.zeros(2), np.zeros(3))
    with pytest.raises(InputError, match=r"rx_velocity_m_s must be \(3,\) or \(12, 3\)"):
        doppler_hz(p0, np.zeros(3), np.zeros((13, 3)))
    with pytest.raises(InputError, match="receiver 4 is not finite"):
        doppler_hz(p0, np.zeros(3), np.where(np.arange(12)[:, None] == 4, np.nan, 0.0) * np.ones((12, 3)))
    with pytest.raises(InputError, match="frequency_hz"):
        doppler_hz(p0, np.zeros(3), np.zeros(3), 0.0)
    with pytest.raises(InputError, match="slabs"):
        doppler_hz(p0, np.zeros(3), np.zeros(3), slabs=Slabs.of_building(load_building("shoebox")))
    walls = Slabs.of_building(office)
    thicker = Slabs(walls.normal, 1.5 * walls.thickness_m, walls.permittivity)
    with pytest.raises(InputError, match="slabs do not describe"):
        doppler_hz(p0, np.zeros(3), np.zeros(3), slabs=thicker)
    with pytest.raises(InputError, match="Slabs"):
        Slabs(np.zeros((3, 3)), np.zeros(3), np.zeros(2))


def test_empty_paths_keep_their_shape():
    p = Paths.empty(np.zeros(3), np.ones((2, 3)), 6.5e9, 2)
    assert doppler_hz(p, np.zeros(3), np.zeros(3)).shape == (0,)
    a, tau = time_varying_cir(p, np.zeros(0), sampling_times_s(4, 1e3))
    assert a.shape == (0, 4) and tau.shape == (0,)


def test_time_varying_cir_follows_the_moving_receiver(office):
    """The CIR a millisecond later from eq. (2) matches a trace at the moved receiver, in phase."""
    tracer = Tracer(office, TraceConfig(max_order=2))
    tx, rx = np.array([1.0, 6.0, 2.5]), np.array([[6.2, 3.9, 1.2], [11.0, 8.3, 1.2]])
    v_rx = np.array([[1.2, -0.4, 0.0], [-0.5, -1.0, 0.0]])
    p0 = tracer.trace(tx, rx)
    f_d = doppler_hz(p0, np.zeros(3), v_rx, slabs=Slabs.of_building(office))
    times = sampling_times_s(3, 1e3)  # 0, 1, 2 ms: at most 2.6 mm of motion
    a, tau = time_varying_cir(p0, f_d, times, normalize_delays=False)
    a0, tau0 = baseband_cir(p0, normalize_delays=False)
    np.testing.assert_array_equal(a[:, 0], a0)
    np.testing.assert_array_equal(tau, tau0)
    moved = tracer.trace(tx, rx + v_rx * times[-1])
    index = {k: i for i, k in enumerate(_keys(moved))}
    keys = _keys(p0)
    pairs = np.array([(i, index[k]) for i, k in enumerate(keys) if k in index])
    assert len(pairs) >= 0.9 * len(p0)
    i, j = pairs.T
    a1, _ = baseband_cir(moved, normalize_delays=False)
    # The gains' own phase (slab and Fresnel coefficients) drifts with the angles too and is not a
    # Doppler shift: divide it out, leaving the propagation phase −2π f τ(t).
    propagation = (a1[j] / moved.gain[j]) / (a0[i] / p0.gain[i])
    phase = np.angle(a[i, -1] / a0[i] / propagation)
    held = np.angle(propagation)  # the CIR without the shift, for scale
    assert np.abs(phase).max() < 1e-3, f"phase error {np.abs(phase).max():.3g} rad"
    assert np.abs(held).max() > 0.1
    # one receiver only: its rows, in order
    a_r, tau_r = time_varying_cir(p0, f_d, times, rx=1, normalize_delays=False)
    np.testing.assert_array_equal(a_r, a[p0.rx_index == 1])


def test_time_varying_cir_refuses_bad_shapes(moved_traces):
    p0, *_ = moved_traces
    with pytest.raises(InputError, match="one per path"):
        time_varying_cir(p0, np.zeros(len(p0) + 1), np.zeros(2))
    with pytest.raises(InputError, match="times_s"):
        time_varying_cir(p0, np.zeros(len(p0)), np.zeros((2, 2)))
    with pytest.raises(InputError, match="num_time_steps"):
        sampling_times_s(0, 1.0)
    np.testing.assert_allclose(sampling_times_s(4, 2.0), [0.0, 0.5, 1.0, 1.5])


def test_slab_term_follows_the_refracted_ray():
    """A concrete slab 0.3 m thick between the ends: the exact refracted ray (Snell at both faces, the slab
    leg at c/n) shifts as eq. (2) says to O((d/L)²); eq. (1) is off by O(d/L)."""
    d = 0.3
    corners = np.array([[5, -20, -20], [5, 20, -20], [5, 20, 20], [5, -20, 20]], dtype=np.float64)
    wall = quads_building([corners], [itu_material("concrete", d)], wall_model="thin")
    tracer = Tracer(wall, TraceConfig(max_order=0, allow_outside=True))
    slabs = Slabs.of_building(wall)
    n = float(np.sqrt(slabs.permittivity[0]))
    tx, v = np.zeros(3), np.array([0.6, -1.0, 0.3])

    def refracted_delay_s(rx):
        # plane-parallel slab across x: air over x − d, the slab over d; s = sin θ in air
        x, y = rx[0], np.hypot(rx[1], rx[2])
        lateral = lambda s: (x - d) * s / np.sqrt(1 - s * s) + d * (s / n) / np.sqrt(1 - (s / n) ** 2) - y
        s = brentq(lateral, 0.0, 1 - 1e-15, xtol=1e-15)
        return ((x - d) / np.sqrt(1 - s * s) + n * d / np.sqrt(1 - (s / n) ** 2)) / SPEED_OF_LIGHT_M_S

    for y in (0.5, 3.0, 6.0, 10.0):
        rx = np.array([10.0, y, 0.7])
        p = tracer.trace(tx, rx[None])
        assert len(p) == 1 and p.num_transmissions[0] == 1
        exact = -p.frequency_hz * (refracted_delay_s(rx + v * DT_S) - refracted_delay_s(rx - v * DT_S)) / (2 * DT_S)
        scale = np.linalg.norm(v) * p.frequency_hz / SPEED_OF_LIGHT_M_S  # the largest shift |v| / λ
        with_slab = abs(doppler_hz(p, np.zeros(3), v, slabs=slabs)[0] - exact) / scale
        geometric = abs(doppler_hz(p, np.zeros(3), v)[0] - exact) / scale
        assert with_slab < 1e-3 and with_slab < geometric / 20, (
            f"rx y = {y}: eq. (2) off the refracted ray by {with_slab:.2e} of |v|/λ, eq. (1) by {geometric:.2e}")
