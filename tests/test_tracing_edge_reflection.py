"""Paths with a reflection before or after an edge diffraction (raytrack.tracing.edge_reflection).

Oracles: image theory (over a metal ground, reflect → diffract equals the first-order
diffraction of the mirrored transmitter, diffract → reflect that of the mirrored receiver:
geometry, length and gain); the laws of reflection and of edge diffraction at every point
found on a bundled map, each reflection point inside its wall; reciprocity (one kind is the
other with TX and RX swapped); continuity of the total field across the shadow boundary of
a wall's reflection at a corner, where without these paths it jumps.
"""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.em.interactions import DIFFRACTION, REFLECTION
from raytrack.io import load_building
from raytrack.materials import itu_material
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracing.diffraction import trace_diffraction
from raytrack.tracing.edge_reflection import edge_reflection_paths, find_edge_reflections
from raytrack.tracing.paths import concatenate
from raytrack.tracing.scene import build_trace_scene
from raytrack.tracing.wedges import wedges_of
from scenes import box_quads, quads_building

F_HZ = 6.5e9
H_M = 2.0  # height of the screen's top edge
METAL = itu_material("metal", 0.002)
GROUND = np.array([[-30, -30, 0], [30, -30, 0], [30, 30, 0], [-30, 30, 0]], float)
SCREEN = np.array([[0, -30, 0], [0, 30, 0], [0, 30, H_M], [0, -30, H_M]], float)


def _combos(scene, tx, rx, cfg):
    w = wedges_of(scene)
    pts = find_edge_reflections(scene, w, tx, rx, cfg.min_segment_m)
    return edge_reflection_paths(scene, w, pts, tx, rx, F_HZ, cfg)


def _at_top(paths, i):
    """Rows whose interaction ``i`` is a diffraction on the screen's top edge near y = 0."""
    v = paths.vertices_m[:, i]
    return (paths.interaction[:, i] == DIFFRACTION) & (np.abs(v[:, 2] - H_M) < 1e-9) & (np.abs(v[:, 1]) < 1.0)


@pytest.mark.parametrize("pol", ["V", "H"])
def test_over_a_metal_ground_each_kind_is_the_diffraction_of_an_image(pol):
    ground_and_screen = build_trace_scene(quads_building([GROUND, SCREEN], [METAL, METAL], frequency_hz=F_HZ))
    screen_only = build_trace_scene(quads_building([SCREEN], [METAL], frequency_hz=F_HZ))
    cfg = TraceConfig(allow_outside=True, tx_polarization=pol, rx_polarization=pol)
    tx = np.array([-6.0, 0.3, 1.1])
    rx = np.array([[7.0, -0.2, 0.6], [5.0, 0.4, 1.5], [9.0, 0.1, 0.3]])
    mirror = np.array([1.0, 1.0, -1.0])
    got = _combos(ground_and_screen, tx, rx, cfg)
    for first, kind in ((True, [REFLECTION, DIFFRACTION]), (False, [DIFFRACTION, REFLECTION])):
        mine = got.select(np.all(got.interaction == kind, axis=1) & _at_top(got, 1 if first else 0))
        assert np.array_equal(mine.rx_index, np.arange(len(rx))), f"reflect first={first}: {mine.rx_index}"
        for r in range(len(rx)):
            src, dst = (tx * mirror, rx[r]) if first else (tx, rx[r] * mirror)
            ref = trace_diffraction(screen_only, src, dst[None], frequency_hz=F_HZ, config=cfg)
            ref = ref.select(_at_top(ref, 0))
            assert len(ref) == 1
            q = mine.vertices_m[r, 1 if first else 0]
            np.testing.assert_allclose(q, ref.vertices_m[0, 0], atol=1e-9)
            np.testing.assert_allclose(mine.length_m[r], ref.length_m[0], rtol=1e-12)
            # A perfect mirror (metal: |r| = 1 within 4e-4) of a V or H field is its image's field.
            np.testing.assert_allclose(abs(mine.gain[r]), abs(ref.gain[0]), rtol=2e-3,
                                       err_msg=f"reflect first={first}, rx {r}")
            assert np.all(mine.reflection_residual_rad < 1e-9)


@pytest.fixture(scope="module")
def lcorridor():
    b = load_building("lcorridor")
    tracer = Tracer(b, TraceConfig(max_order=2))
    rng = np.random.default_rng(7)
    rx = np.column_stack([rng.uniform(15.5, 19.5, 40), rng.uniform(0.5, 14.5, 40), rng.uniform(0.5, 2.5, 40)])
    rx = rx[~tracer.scene.inside_solid(rx)]
    return tracer, np.array([10.0, 1.25, 2.5]), rx


def test_reflection_and_edge_laws_hold_at_every_point_found(lcorridor):
    tracer, tx, rx = lcorridor
    p = _combos(tracer.scene, tx, rx, tracer.config)
    first = p.interaction[:, 0] == REFLECTION
    assert first.sum() > 20 and (~first).sum() > 20, (first.sum(), (~first).sum())
    scene = tracer.scene
    refl_col = np.where(first, 0, 1)
    r_pt = p.vertices_m[np.arange(len(p)), refl_col]
    surf = p.surface[np.arange(len(p)), refl_col]
    assert np.all(scene.contains(surf, r_pt)), "a reflection point outside its wall"
    np.testing.assert_allclose(np.einsum("ij,ij->i", r_pt, scene.normal[surf]), scene.offset_m[surf], atol=1e-9)
    assert p.reflection_residual_rad.max() < 1e-9, p.reflection_residual_rad.max()
    # The unfolded length is |RX − TX'| along the polyline; order 2, no LOS, width 2.
    poly = [np.linalg.norm(np.diff(p.interaction_points(i), axis=0), axis=1).sum() for i in range(len(p))]
    np.testing.assert_allclose(p.length_m, poly, rtol=1e-12)
    np.testing.assert_allclose(p.length_m, np.linalg.norm(p.rx_m[p.rx_index] - p.virtual_tx_m, axis=1), rtol=1e-12)
    assert np.all(p.order == 2) and not p.los.any() and p.width == 2


@pytest.fixture(scope="module")
def corner_and_wall():
    """A metal block's corner at the origin and a thin metal wall x = −6 m (facing it)."""
    block = box_quads((0.0, 0.0, -5.0), (4.0, 4.0, 5.0), inward=False)
    wall = np.array([[-6, -20, -10], [-6, 20, -10], [-6, 20, 10], [-6, -20, 10]], float)
    return quads_building(block + [wall], [METAL, METAL], wall_model="auto", parts=[0] * 6 + [1], frequency_hz=F_HZ)


def test_reciprocity_swaps_the_two_kinds(corner_and_wall, lcorridor):
    scene = build_trace_scene(corner_and_wall)
    cfg = TraceConfig(tx_antenna="dipole", rx_antenna="dipole", allow_outside=True)
    a = np.array([-3.0, 2.0, 0.5])
    for c in ([3.0, -1.2, -0.3], [2.0, -3.0, 1.0], [-2.0, -2.0, 0.2]):
        ab, ba = _combos(scene, a, np.array([c]), cfg), _combos(scene, np.array(c), a[None], cfg)
        assert len(ab) == len(ba) >= 4, (len(ab), len(ba))
        i, j = np.argsort(ab.length_m), np.argsort(ba.length_m)
        np.testing.assert_allclose(ba.length_m[j], ab.length_m[i], rtol=1e-12)
        np.testing.assert_array_equal(ba.interaction[j, ::-1], ab.interaction[i])  # the kinds swap
        np.testing.assert_allclose(ba.vertices_m[j, ::-1], ab.vertices_m[i], atol=1e-9)
        # Metal faces (|r| = 1 within 4e-4): UTD and the reflection are reciprocal.
        np.testing.assert_allclose(np.abs(ba.gain[j]), np.abs(ab.gain[i]), rtol=2e-3)
    # On a map the same paths are found both ways (concrete: Luebbers' gains are not reciprocal).
    tracer, tx, rx = lcorridor
    ab = _combos(tracer.scene, tx, rx[:6], tracer.config)
    for r in range(6):
        ba = _combos(tracer.scene, rx[r], tx[None], tracer.config)
        np.testing.assert_allclose(np.sort(ba.length_m), np.sort(ab.for_rx(r).length_m), rtol=1e-12)


def test_total_field_continuous_across_a_reflected_shadow_boundary(corner_and_wall):
    """The wall's image of the TX, (−9, 2), sees past the block's corner up to the line
    y = −2x/9: receivers at x = 3 m straddling y = −2/3 m lose the wall's reflection. Only
    the path wall → corner → RX makes up for it.
    """
    tracer = Tracer(corner_and_wall, TraceConfig(max_order=1, transmission="none", allow_outside=True))
    tx = np.array([-3.0, 2.0, 0.5])
    line = np.column_stack([np.full(41, 3.0), -2 / 3 - 0.0203 + 1e-3 * np.arange(41), np.full(41, -0.3)])

    def field_db(paths):
        ph = paths.gain * np.exp(-2j * np.pi * F_HZ * paths.delay_s)
        f = np.bincount(paths.rx_index, ph.real, len(line)) + 1j * np.bincount(paths.rx_index, ph.imag, len(line))
        return 20 * np.log10(np.abs(f))

    spec = tracer.trace(tx, line)
    first_order = concatenate([spec, trace_diffraction(tracer.scene, tx, line, config=tracer.config)])
    with_combos = tracer.trace(tx, line, diffraction=True)
    assert len(np.unique(np.bincount(spec.rx_index, minlength=len(line)))) == 2, "the line must cross the boundary"
    step_without = np.abs(np.diff(field_db(first_order))).max()
    step_with = np.abs(np.diff(field_db(with_combos))).max()
    assert step_without > 1.0, f"first-order diffraction alone steps by only {step_without:.2f} dB"
    assert step_with < 0.2, f"with reflection-diffraction paths the field still steps {step_with:.2f} dB per mm"


def test_delay_gradient_and_doppler_follow_the_moved_geometry(lcorridor):
    """Q and R are stationary: moving the ends changes the delay by the end legs' directions only."""
    from raytrack.channel import doppler_hz

    tracer, tx, rx = lcorridor
    rx = rx[:8]
    p = _combos(tracer.scene, tx, rx, tracer.config)
    v_tx, v_rx, h = np.array([0.7, -0.3, 0.1]), np.array([-1.1, 0.9, 0.2]), 1e-5
    plus = _combos(tracer.scene, tx + h * v_tx, rx + h * v_rx, tracer.config)
    minus = _combos(tracer.scene, tx - h * v_tx, rx - h * v_rx, tracer.config)
    assert len(plus) == len(minus) == len(p) > 10
    np.testing.assert_array_equal(plus.rx_index, p.rx_index)
    rate = (plus.delay_s - minus.delay_s) / (2 * h)  # dτ/dt
    np.testing.assert_allclose(-p.frequency_hz * rate, doppler_hz(p, v_tx, v_rx), atol=1e-6 * np.abs(rate).max()
                               * p.frequency_hz)
    # with the TX still: dτ/dt = ∇_rx τ · v_rx
    still = (_combos(tracer.scene, tx, rx + h * v_rx, tracer.config).delay_s
             - _combos(tracer.scene, tx, rx - h * v_rx, tracer.config).delay_s) / (2 * h)
    np.testing.assert_allclose(still, p.delay_gradient_s_m @ v_rx, rtol=1e-6, atol=1e-15)
