"""First-order edge diffraction (raytrack.tracing.wedges, raytrack.tracing.diffraction).

Oracles: the geometry of a box (12 edges of exterior angle 3π/2) and of a bundled map;
Keller's law of edge diffraction and Fermat's principle (the diffraction point makes the
path stationary, here shortest, along the edge); ITU-R P.526's single knife-edge loss J(ν)
(Fresnel–Kirchhoff, independent of UTD); continuity of the total field (the specular
tracer's direct and reflected paths + the diffracted ones) across the incident and the
reflection shadow boundaries, where geometric optics alone jumps; reciprocity.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import fresnel

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.em.interactions import DIFFRACTION
from raytrack.io import load_building
from raytrack.materials import itu_material
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracing.diffraction import find_diffraction_points, trace_diffraction
from raytrack.tracing.paths import concatenate
from raytrack.tracing.scene import build_trace_scene
from raytrack.tracing.wedges import COPLANAR_TOL_RAD, extract_wedges, wedges_of
from scenes import box_quads, quads_building, shoebox

MAPS = __import__("pathlib").Path(__file__).resolve().parents[1] / "maps"
F_HZ = 6.5e9
LAMBDA_M = SPEED_OF_LIGHT_M_S / F_HZ


def _box(material="concrete", lo=(0.0, 0.0, -5.0), hi=(4.0, 4.0, 5.0)):
    m = itu_material(material, 0.2)
    return quads_building(box_quads(lo, hi, inward=False), [m], wall_model="solid", parts=[0] * 6, frequency_hz=F_HZ)


def _total(paths, num_rx):
    """Σ a e^{−j2πfτ} per receiver: the received field (complex, relative to the TX)."""
    ph = paths.gain * np.exp(-2j * np.pi * paths.frequency_hz * paths.delay_s)
    return np.bincount(paths.rx_index, ph.real, num_rx) + 1j * np.bincount(paths.rx_index, ph.imag, num_rx)


def _total_db(paths, num_rx):
    return 20 * np.log10(np.abs(_total(paths, num_rx)))


# -- wedges ---------------------------------------------------------------------------------
def test_box_has_twelve_convex_right_angle_wedges():
    b = _box(hi=(1.0, 2.0, 3.0), lo=(0.0, 0.0, 0.0))
    w = extract_wedges(build_trace_scene(b))
    assert len(w) == 12
    np.testing.assert_allclose(w.n, 1.5)  # exterior angle 3π/2
    np.testing.assert_allclose(w.exterior_angle_rad, 1.5 * np.pi)
    np.testing.assert_allclose(np.sort(w.length_m), np.repeat([1.0, 2.0, 3.0], 4))
    # The edge-fixed frame: orthonormal, ê = t̂₀ × n̂₀, the n-face at φ = nπ, normals out of the box.
    np.testing.assert_allclose(np.cross(w.tangent0, w.normal0), w.edge, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", w.tangent0, w.edge), 0.0, atol=1e-12)
    tn = np.cos(1.5 * np.pi) * w.tangent0 + np.sin(1.5 * np.pi) * w.normal0  # direction of the n-face
    centre = np.array([0.5, 1.0, 1.5])
    mid = w.origin_m + 0.5 * w.length_m[:, None] * w.edge
    for normal in (w.normal0, w.normaln):
        assert np.all(np.einsum("ij,ij->i", normal, mid - centre) > 0)  # exterior normals point away
    np.testing.assert_allclose(np.einsum("ij,ij->i", tn, w.normaln), 0.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", w.tangent0 + tn, centre - mid) > 0)  # both faces lead into the box
    # Every box edge lies on two box faces, and all 8 corners are segment ends.
    ends = np.unique(np.round(np.vstack([w.origin_m, w.end_m]), 9), axis=0)
    assert len(ends) == 8
    assert not w.screen.any()


def test_edges_on_the_floor_do_not_diffract():
    """A block standing on a thin floor: its four bottom edges are junctions with the floor."""
    m = itu_material("concrete", 0.2)
    floor = np.array([[-5, -5, 0], [9, -5, 0], [9, 9, 0], [-5, 9, 0]], float)
    b = quads_building(box_quads((0.0, 0.0, 0.0), (4.0, 4.0, 3.0), inward=False) + [floor], [m, m],
                       wall_model="auto", parts=[0] * 6 + [1], frequency_hz=F_HZ)
    w = extract_wedges(build_trace_scene(b))
    block = ~w.screen
    assert block.sum() == 8  # 4 vertical + 4 top edges
    assert np.all(np.maximum(w.origin_m[block, 2], w.end_m[block, 2]) > 1.0)
    assert w.screen.sum() == 4 and np.all(np.abs(w.origin_m[w.screen, 2]) < 1e-12)  # the floor's free rim


def test_thin_sheet_edges_are_screens_and_a_closed_thin_room_has_only_concave_corners():
    m = itu_material("metal", 0.002)
    sheet = quads_building([np.array([[0, -1, 0], [0, 1, 0], [0, 1, 2], [0, -1, 2]], float)], [m], wall_model="thin")
    w = extract_wedges(build_trace_scene(sheet))
    assert len(w) == 4 and w.screen.all()
    np.testing.assert_allclose(w.n, 2.0)
    np.testing.assert_allclose(w.normal0, -w.normaln)
    # A closed thin room: its 12 edges are wedges whose material is the outside 90°; seen from
    # inside they are concave corners, so nothing diffracts between two inside points.
    room = build_trace_scene(shoebox())
    assert len(wedges_of(room)) == 12
    tx, rx = np.array([2.0, 3.0, 1.5]), np.array([[8.0, 6.0, 1.0], [5.0, 1.0, 2.0]])
    assert len(find_diffraction_points(room, wedges_of(room), tx, rx)) == 0


def test_bundled_map_wedges_have_no_coplanar_seams_and_no_junctions():
    b = load_building(MAPS / "lcorridor.obj")
    scene = build_trace_scene(b)
    w = wedges_of(scene)
    assert wedges_of(scene) is w  # cached per scene
    assert len(w) > 0
    n = scene.normal
    # Two distinct, non-coplanar planes per non-screen wedge.
    cross = np.linalg.norm(np.cross(n[w.surface0], n[w.surfacen]), axis=1)
    assert np.all(cross[~w.screen] > np.sin(COPLANAR_TOL_RAD))
    assert np.all(scene.plane_id[w.surface0[~w.screen]] != scene.plane_id[w.surfacen[~w.screen]])
    assert np.all((w.n > 1.0) & (w.n <= 2.0))
    # Seen from inside the corridor, nothing diffracts at the feet or heads of the walls (the
    # junctions with the floor and ceiling are dropped): only corners and the door's head do.
    walk = b.trajectories["walk"].waypoints_m
    t = np.linspace(0.0, 1.0, 12)[1:-1, None]
    rx = np.vstack([walk[i] + t * (walk[i + 1] - walk[i]) for i in range(len(walk) - 1)])
    rx[:, 2] = np.resize([0.4, 1.2, 2.6], len(rx))
    tx = b.anchors[0].position_m
    pts = find_diffraction_points(scene, w, tx, rx)
    assert len(pts) > 5
    z = pts.point_m[:, 2]
    assert np.all((z > 1e-6) & (z < 3.0 - 1e-6)), np.unique(np.round(z, 6))
    # Corners are vertical edges from the floor, whole: floor to ceiling (3 m) or to the door's head (2.1 m).
    vertical = np.abs(w.edge[:, 2]) > 1 - 1e-12
    assert vertical.sum() >= 4
    bottom = np.minimum(w.origin_m[:, 2], w.end_m[:, 2])
    np.testing.assert_allclose(bottom[vertical], 0.0, atol=1e-9)
    assert np.all(np.isin(np.round(w.length_m[vertical], 9), [2.1, 3.0])), w.length_m[vertical]
    # Collinear pieces are merged: no two wedges of one surface pair share a line and touch.
    key = [(int(a), int(c)) for a, c in zip(w.surface0, w.surfacen)]
    assert len(set(key)) == len(key) or all(
        np.linalg.norm(w.end_m[i] - w.origin_m[j]) > 1e-6
        for i in range(len(w)) for j in range(len(w)) if i != j and key[i] == key[j]
    )


# -- Keller's cone --------------------------------------------------------------------------
def test_keller_point_equal_angles_on_segment_and_stationary_length(rng):
    b = _box()
    scene = build_trace_scene(b)
    w = wedges_of(scene)
    tx = np.array([-3.0, 2.0, 0.7])
    rx = np.column_stack([rng.uniform(-6, 10, 60), rng.uniform(-6, -0.5, 60), rng.uniform(-4, 4, 60)])
    pts = find_diffraction_points(scene, w, tx, rx)
    assert len(pts) > 20
    e = w.edge[pts.wedge]
    s_in = (pts.point_m - tx) / pts.s_prime_m[:, None]
    s_out = (rx[pts.rx_index] - pts.point_m) / pts.s_m[:, None]
    np.testing.assert_allclose(np.einsum("ij,ij->i", s_in, e), np.einsum("ij,ij->i", s_out, e), atol=1e-12)
    t = np.einsum("ij,ij->i", pts.point_m - w.origin_m[pts.wedge], e)
    assert np.all((t >= -1e-9) & (t <= w.length_m[pts.wedge] + 1e-9))
    # Fermat: TX → Q → RX is the shortest polyline through the edge line (brute force).
    grid = np.linspace(-20.0, 20.0, 400_01)
    for i in range(0, len(pts), 7):
        line = w.origin_m[pts.wedge[i]] + grid[:, None] * e[i]
        lengths = np.linalg.norm(line - tx, axis=1) + np.linalg.norm(rx[pts.rx_index[i]] - line, axis=1)
        assert pts.s_prime_m[i] + pts.s_m[i] <= lengths.min() + 1e-9


def test_blocked_legs_have_no_diffraction_path():
    m = itu_material("concrete", 0.2)
    quads = box_quads((0.0, 0.0, -5.0), (4.0, 4.0, 5.0), inward=False)
    blocker = np.array([[-1.5, 0.5, -5], [-1.5, 3.0, -5], [-1.5, 3.0, 5], [-1.5, 0.5, 5]], float)
    tx, rx = np.array([-3.0, 2.0, 0.5]), np.array([[3.0, -1.5, -0.3]])
    open_ = trace_diffraction(_box(), tx, rx)
    assert np.any(np.all(np.abs(open_.vertices_m[:, 0, :2]) < 1e-9, axis=1))  # via the corner at the origin
    closed = quads_building(quads + [blocker], [m, m], wall_model="auto", parts=[0] * 6 + [1], frequency_hz=F_HZ)
    blocked = trace_diffraction(closed, tx, rx)
    assert not np.any(np.all(np.abs(blocked.vertices_m[:, 0, :2]) < 1e-9, axis=1))


# -- Paths columns ----------------------------------------------------------------------------
def test_diffracted_paths_columns_and_concatenation():
    b = _box()
    tracer = Tracer(b, TraceConfig(max_order=1, transmission="none", allow_outside=True))
    tx = np.array([-3.0, 2.0, 0.5])
    rx = np.array([[3.0, -1.5, -0.3], [-3.0, -2.5, 1.0]])
    d = trace_diffraction(tracer.scene, tx, rx, config=tracer.config)
    assert len(d) >= 2 and d.width == 1
    assert np.all(d.interaction[:, 0] == DIFFRACTION) and np.all(d.order == 1) and not d.los.any()
    q = d.vertices_m[:, 0]
    legs = np.linalg.norm(q - tx, axis=1) + np.linalg.norm(rx[d.rx_index] - q, axis=1)
    np.testing.assert_allclose(d.length_m, legs, rtol=1e-14)
    np.testing.assert_allclose(d.delay_s, d.length_m / SPEED_OF_LIGHT_M_S, rtol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(rx[d.rx_index] - d.virtual_tx_m, axis=1), d.length_m, rtol=1e-12)
    np.testing.assert_allclose(d.reflection_residual_rad, 0.0, atol=1e-7)
    dep = q - tx
    np.testing.assert_allclose(np.cos(d.aod_theta_rad), dep[:, 2] / np.linalg.norm(dep, axis=1), atol=1e-12)
    back = q - rx[d.rx_index]
    np.testing.assert_allclose(np.arctan2(back[:, 1], back[:, 0]), d.aoa_phi_rad, atol=1e-12)
    assert np.all(np.isfinite(d.gain)) and np.all(np.abs(d.gain) > 0)
    # Weaker than free space over the same length (an edge scatters into a cone).
    assert np.all(np.abs(d.gain) < LAMBDA_M / (4 * np.pi * d.length_m))
    spec = tracer.trace(tx, rx)
    both = concatenate([spec, d])
    assert len(both) == len(spec) + len(d) and both.width == max(spec.width, 1)
    assert np.all(np.diff(both.rx_index) >= 0)
    for r in range(len(rx)):
        assert np.all(np.diff(both.delay_s[both.rx_index == r]) >= 0)
    with pytest.raises(ValueError, match="another tx_m"):
        concatenate([spec, trace_diffraction(tracer.scene, tx + 0.1, rx)])


# -- ITU-R P.526 knife edge -------------------------------------------------------------------
@pytest.mark.parametrize("material", ["metal", "concrete"])
@pytest.mark.parametrize("pol", ["V", "H"])
def test_knife_edge_matches_itu_p526(material, pol):
    """A thin half-plane x = 0, z ≤ 0: LOS + the edge's diffraction vs J(ν) (P.526 eq. 26)."""
    m = itu_material(material, 0.002)
    screen = np.array([[0, -40, -40], [0, 40, -40], [0, 40, 0], [0, -40, 0]], float)
    b = quads_building([screen], [m], wall_model="thin", frequency_hz=F_HZ)
    cfg = TraceConfig(max_order=1, transmission="none", allow_outside=True, tx_polarization=pol,
                      rx_polarization=pol)
    tracer = Tracer(b, cfg)
    d1 = d2 = 20.0
    tx = np.array([-d1, 0.3, 0.0])
    z = np.linspace(-2.5, 1.0, 36) + 0.013  # ν from 2.6 (deep shadow) to −1 (lit), none on the boundary
    rx = np.column_stack([np.full_like(z, d2), np.full_like(z, 0.2), z])
    dif = trace_diffraction(tracer.scene, tx, rx, config=cfg)
    top = np.abs(dif.vertices_m[:, 0, 2]) < 1e-9  # the edge z = 0 (the screen's far edges are not P.526's)
    got = -(_total_db(concatenate([tracer.trace(tx, rx), dif.select(top)]), len(rx))
            - 20 * np.log10(LAMBDA_M / (4 * np.pi * np.linalg.norm(rx - tx, axis=1))))
    h = -(tx[2] + (z - tx[2]) * d1 / (d1 + d2))  # edge height above the TX–RX line
    nu = h * np.sqrt(2 / LAMBDA_M * (1 / d1 + 1 / d2))
    s, c = fresnel(nu)
    j_db = -20 * np.log10(np.sqrt((1 - c - s) ** 2 + (c - s) ** 2) / 2)
    err = got - j_db
    worst = np.argmax(np.abs(err))
    assert np.abs(err).max() < 1.0, f"UTD − J(ν): worst {err[worst]:+.2f} dB at ν = {nu[worst]:.2f}"
    assert j_db[nu > 2.5].min() > 19.0  # the check reaches the deep shadow


# -- shadow boundaries --------------------------------------------------------------------------
@pytest.fixture(scope="module", params=["metal", "concrete"])
def corner(request):
    """A block's vertical corner at the origin, TX in front of its x = 0 face.

    The incident shadow boundary (TX → corner, continued) crosses the line x = 3 m at
    y = −2 m; the reflection shadow boundary of the x = 0 face (the TX image (3, 2) →
    corner) crosses x = −3 m at y = −2 m. TX and RX heights differ, so β₀ ≠ 90°.
    """
    cfg = TraceConfig(max_order=1, transmission="none", allow_outside=True)
    return Tracer(_box(request.param), cfg), np.array([-3.0, 2.0, 0.5])


def _across(x, dy=5e-4):
    return np.array([[x, -2.0 - dy, -0.3], [x, -2.0 + dy, -0.3]])


@pytest.mark.parametrize("boundary, x", [("incident", 3.0), ("reflection", -3.0)])
def test_total_field_continuous_across_shadow_boundaries(corner, boundary, x):
    tracer, tx = corner
    rx = _across(x)
    spec = tracer.trace(tx, rx)
    dif = trace_diffraction(tracer.scene, tx, rx, config=tracer.config)
    counts = np.bincount(spec.rx_index, minlength=2)
    assert counts[0] != counts[1], "the two receivers must straddle a geometric-optics boundary"
    go, total = _total(spec, 2), _total(concatenate([spec, dif]), 2)
    # Geometric optics jumps by a whole path (the direct one, or the face's reflection) ...
    go_jump = abs(go[1] - go[0]) / abs(total).mean()
    assert go_jump > 0.15, f"{boundary}: geometric optics jumps by only {go_jump:.2f} of the field"
    # ... which the diffracted field makes up for, to the field's own change over 1 mm.
    jump_db = 20 * np.log10(abs(total[1]) / abs(total[0]))
    assert abs(jump_db) < 1.0, f"{boundary}: total field jumps {jump_db:+.2f} dB"
    assert abs(abs(total[1]) - abs(total[0])) / abs(total).mean() < 0.05 * go_jump
    # Along a line of receivers across the boundary (1 mm apart) the field has no step either.
    line = np.column_stack([np.full(41, x), -2.0203 + 1e-3 * np.arange(41), np.full(41, -0.3)])
    g = _total_db(concatenate([tracer.trace(tx, line),
                               trace_diffraction(tracer.scene, tx, line, config=tracer.config)]), 41)
    assert np.abs(np.diff(g)).max() < 0.2, f"{boundary}: largest 1 mm step {np.abs(np.diff(g)).max():.2f} dB"


def test_shadow_boundaries_jump_without_the_transition_function(corner, monkeypatch):
    """With F ≡ 1 (GTD) the diffracted field is singular at both boundaries: the checks above fail."""
    import raytrack.em.utd as utd

    tracer, tx = corner
    for x in (3.0, -3.0):
        rx = _across(x)
        spec = tracer.trace(tx, rx)
        uniform = _total(concatenate([spec, trace_diffraction(tracer.scene, tx, rx, config=tracer.config)]), 2)
        with monkeypatch.context() as m:
            m.setattr(utd, "transition_function", lambda x: np.ones(np.shape(x), dtype=np.complex128))
            gtd = _total(concatenate([spec, trace_diffraction(tracer.scene, tx, rx, config=tracer.config)]), 2)
        assert np.all(np.abs(gtd) > 10 * np.abs(uniform)), (x, np.abs(gtd), np.abs(uniform))


# -- reciprocity ------------------------------------------------------------------------------------
@pytest.mark.parametrize("pol", ["V", "H"])
def test_reciprocity(pol):
    a, c = np.array([-3.0, 2.0, 0.5]), np.array([3.0, -1.2, -0.3])
    for material, rtol in (("metal", 1e-3), ("concrete", 0.06)):
        scene = build_trace_scene(_box(material))
        cfg = TraceConfig(tx_antenna="dipole", rx_antenna="dipole", tx_polarization=pol, rx_polarization=pol)
        ab = trace_diffraction(scene, a, c[None], config=cfg)
        ba = trace_diffraction(scene, c, a[None], config=cfg)
        assert len(ab) == len(ba) >= 1
        np.testing.assert_allclose(ba.vertices_m, ab.vertices_m, atol=1e-12)
        np.testing.assert_allclose(ba.length_m, ab.length_m, rtol=1e-14)
        # A perfect conductor's UTD is reciprocal (metal: to its |r| ≈ 1 − 4e-4); Luebbers' lossy
        # faces only approximately (R₀, R_n follow the incident and diffracted rays' angles).
        np.testing.assert_allclose(ba.gain, ab.gain, rtol=rtol)
