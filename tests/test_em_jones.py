"""Oracles for raytrack.em.jones: free space, closed-form reflections, reciprocity, losslessness,
and the path coefficients NVIDIA Sionna RT 2.2 computed on the reference scenes in tests/data/sionna."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raytrack.constants import SPEED_OF_LIGHT_M_S, VACUUM_PERMITTIVITY_F_M
from raytrack.em.antenna import get_pattern
from raytrack.em.fresnel import half_space_coefficients, slab_coefficients
from raytrack.em.interactions import InteractionType
from raytrack.em.jones import REFLECTION, TRANSMISSION, path_directions, path_gain, path_transfer
from raytrack.errors import InputError
from raytrack.materials import itu_material

F_HZ = 3.5e9
LAMBDA_M = SPEED_OF_LIGHT_M_S / F_HZ
CONCRETE = itu_material("concrete").complex_relative_permittivity(F_HZ)
GLASS = itu_material("glass").complex_relative_permittivity(F_HZ)
METAL = itu_material("metal").complex_relative_permittivity(F_HZ)
PEC = 1.0 - 1e20j  # |r| = 1 to ~1e-10 / cos θ
ISO_V = get_pattern("iso", "V")
ISO_H = get_pattern("iso", "H")
DIPOLE_V = get_pattern("dipole", "V")
R, T = REFLECTION, TRANSMISSION


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def _batch(paths, width=None, pad="rx"):
    """Stack paths given as (points (k+2, 3), codes (k,), normals (k, 3), etas (k,), thicknesses (k,))."""
    width = max(len(p[1]) for p in paths) if width is None else width
    n = len(paths)
    pts = np.full((n, width + 2, 3), np.nan)
    codes = np.zeros((n, width), np.int8)
    normal = np.full((n, width, 3), np.nan)
    eta = np.full((n, width), np.nan, np.complex128)
    thk = np.full((n, width), np.nan)
    for i, (p, c, nr, e, t) in enumerate(paths):
        k = len(c)
        pts[i, : k + 2] = p
        if pad == "rx":
            pts[i, k + 2 :] = p[-1]
        codes[i, :k], normal[i, :k], eta[i, :k], thk[i, :k] = c, nr, e, t
    return pts, codes, normal, eta, thk


def _mirror(point, plane_point, plane_normal):
    n = plane_normal / np.linalg.norm(plane_normal)
    return point - 2 * np.dot(point - plane_point, n) * n


def _reflection_point(tx, rx, plane_point, plane_normal):
    image = _mirror(tx, plane_point, plane_normal)
    n = plane_normal / np.linalg.norm(plane_normal)
    s = np.dot(plane_point - image, n) / np.dot(rx - image, n)
    return image + s * (rx - image)


def _transfer(paths, **kw):
    pts, codes, normal, eta, thk = _batch(paths)
    return path_transfer(pts, codes, normal, eta, thk, F_HZ, **kw)


def _gain(paths, tx_pattern=ISO_V, rx_pattern=ISO_V, **kw):
    pts, codes, normal, eta, thk = _batch(paths)
    transfer, length = path_transfer(pts, codes, normal, eta, thk, F_HZ, **kw)
    dep, arr = path_directions(pts, codes)
    return path_gain(transfer, dep, arr, tx_pattern, rx_pattern), length


def test_free_space_transfer_is_scaled_identity(rng):
    tx = rng.normal(size=(6, 3))
    rx = tx + rng.normal(size=(6, 3)) * 5
    rx[0] = tx[0] + [0.0, 0.0, 3.0]  # straight up: a pole of the spherical frame
    paths = [(np.stack([a, b]), [], np.zeros((0, 3)), [], []) for a, b in zip(tx, rx)]
    transfer, length = _transfer(paths)
    np.testing.assert_allclose(length, np.linalg.norm(rx - tx, axis=1), rtol=1e-14)
    expected = (LAMBDA_M / (4 * np.pi * length))[:, None, None] * np.eye(2)
    np.testing.assert_allclose(transfer, expected, atol=1e-15, err_msg="LOS transfer = λ/(4πd)·I")
    gain, _ = _gain(paths[1:])
    np.testing.assert_allclose(gain, LAMBDA_M / (4 * np.pi * length[1:]), rtol=1e-12, err_msg="Friis amplitude")


def test_metal_reflection_at_normal_incidence():
    # TX → wall at x = 5 → RX between them: exact normal incidence (the fallback basis).
    tx, hit, rx = np.array([0.0, 0.0, 1.0]), np.array([5.0, 0.0, 1.0]), np.array([1.0, 0.0, 1.0])
    path = (np.stack([tx, hit, rx]), [REFLECTION], [[-1.0, 0.0, 0.0]], [METAL], [0.1])
    gain, length = _gain([path])
    assert abs(length[0] - 9.0) < 1e-14
    friis = LAMBDA_M / (4 * np.pi * 9.0)
    assert abs(abs(gain[0]) - friis) < 1e-3 * friis, f"|a| = {abs(gain[0]):.6e}, λ/(4πL) = {friis:.6e}"
    # A conductor reverses the tangential field: a = −λ/(4πL) for co-polarised antennas.
    assert abs(gain[0] / friis + 1) < 1e-3, f"a / (λ/4πL) = {gain[0] / friis}"
    for pol in ("H",):
        g, _ = _gain([path], get_pattern("iso", pol), get_pattern("iso", pol))
        assert abs(g[0] / friis + 1) < 1e-3, f"{pol}-{pol}: a / (λ/4πL) = {g[0] / friis}"


def test_normal_incidence_fallback_is_continuous():
    tx, rx = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 1.0])
    transfers = []
    for tilt in (0.0, 1e-7):
        normal = np.array([-1.0, tilt, 0.0])
        hit = _reflection_point(tx, rx, np.array([5.0, 0.0, 1.0]), normal)
        path = (np.stack([tx, hit, rx]), [REFLECTION], [normal], [CONCRETE], [0.2])
        transfers.append(_transfer([path])[0][0])
    np.testing.assert_allclose(transfers[0], transfers[1], atol=1e-6 * np.abs(transfers[0]).max())


def test_floor_reflection_matches_closed_form():
    # Plane of incidence xz, floor z = 0: θ̂ is the TM and φ̂ the (−)TE direction on both legs.
    tx, rx = np.array([0.0, 0.0, 1.5]), np.array([6.0, 0.0, 2.5])
    hit = _reflection_point(tx, rx, np.zeros(3), np.array([0.0, 0.0, 1.0]))
    cos_i = (tx - hit)[2] / np.linalg.norm(tx - hit)
    for slab, coeffs in ((True, slab_coefficients(CONCRETE, cos_i, 0.2, F_HZ)), (False, half_space_coefficients(CONCRETE, cos_i))):
        path = (np.stack([tx, hit, rx]), [REFLECTION], [[0.0, 0.0, 1.0]], [CONCRETE], [0.2])
        transfer, length = _transfer([path], slab=slab)
        assert abs(length[0] - np.linalg.norm(rx - _mirror(tx, np.zeros(3), np.array([0.0, 0.0, 1.0])))) < 1e-12
        expected = LAMBDA_M / (4 * np.pi * length[0]) * np.diag([coeffs[1], coeffs[0]])
        np.testing.assert_allclose(transfer[0], expected, atol=1e-15, err_msg=f"slab={slab}")


def test_brewster_reflection_kills_vertical_polarisation():
    eps = 5.24
    theta_b = np.arctan(np.sqrt(eps))
    tx = np.array([0.0, 0.0, 2.0])
    hit = np.array([2.0 * np.tan(theta_b), 0.0, 0.0])
    rx = hit + 3.0 * np.array([np.sin(theta_b), 0.0, np.cos(theta_b)])
    path = (np.stack([tx, hit, rx]), [REFLECTION], [[0.0, 0.0, 1.0]], [eps + 0j], [0.1])
    g_v, _ = _gain([path])
    g_h, _ = _gain([path], ISO_H, ISO_H)
    assert abs(g_v[0]) < 1e-15, f"V-V gain at Brewster {abs(g_v[0]):.2e}"
    assert abs(g_h[0]) > 1e-5, f"H-H gain at Brewster {abs(g_h[0]):.2e}"


def test_normal_transmission_is_scaled_identity():
    tx, hit, rx = np.array([0.0, 0.0, 1.0]), np.array([2.0, 0.0, 1.0]), np.array([7.0, 0.0, 1.0])
    path = (np.stack([tx, hit, rx]), [TRANSMISSION], [[1.0, 0.0, 0.0]], [CONCRETE], [0.2])
    transfer, length = _transfer([path])
    t = slab_coefficients(CONCRETE, 1.0, 0.2, F_HZ)[2]
    np.testing.assert_allclose(transfer[0], LAMBDA_M / (4 * np.pi * 7.0) * t * np.eye(2), atol=1e-16)


def _random_multibounce(rng, codes, materials):
    """A polyline TX → interactions → RX with random (not necessarily specular) geometry.

    The operators only need k̂_in and n̂; for reflections k̂_out is the mirror of k̂_in, so
    the geometry is made consistent by building each leg from the previous one.
    """
    pts = [rng.normal(size=3)]
    normals = []
    k = rng.normal(size=3)
    k /= np.linalg.norm(k)
    for code in codes:
        pts.append(pts[-1] + rng.uniform(1.0, 4.0) * k)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        normals.append(n)
        if code == REFLECTION:
            k = k - 2 * np.dot(k, n) * n
    pts.append(pts[-1] + rng.uniform(1.0, 4.0) * k)
    return (np.array(pts), list(codes), np.array(normals).reshape(-1, 3), list(materials), [0.15] * len(codes))


def _reverse(path):
    pts, codes, normals, etas, thk = path
    return (pts[::-1], codes[::-1], normals[::-1], etas[::-1], thk[::-1])


@pytest.mark.parametrize("codes", [[R], [R, R], [R, T, R], [T, R, R, T]])
def test_reciprocity(rng, codes):
    materials = [CONCRETE, GLASS, METAL, CONCRETE][: len(codes)]
    paths = [_random_multibounce(rng, codes, materials) for _ in range(5)]
    for tx_p, rx_p in ((ISO_V, ISO_V), (DIPOLE_V, ISO_H), (ISO_H, DIPOLE_V)):
        forward, _ = _gain(paths, tx_p, rx_p)
        backward, _ = _gain([_reverse(p) for p in paths], rx_p, tx_p)
        np.testing.assert_allclose(backward, forward, rtol=1e-10, atol=1e-18, err_msg=f"codes {codes}")
        assert np.all(np.abs(forward) > 0)


def test_perfect_conductor_paths_are_lossless(rng):
    # With |r| = 1 every operator is an isometry of transverse fields: T·4πL/λ is unitary.
    paths = [_random_multibounce(rng, [R] * k, [PEC] * k) for k in (1, 2, 3, 4) for _ in range(3)]
    pts, codes, normal, eta, thk = _batch(paths)
    transfer, length = path_transfer(pts, codes, normal, eta, thk, F_HZ)
    u = transfer * (4 * np.pi * length / LAMBDA_M)[:, None, None]
    gram = np.conj(np.swapaxes(u, 1, 2)) @ u
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(2), gram.shape), atol=1e-6)


def test_batch_with_mixed_depths_matches_single_paths(rng):
    paths = [_random_multibounce(rng, c, [CONCRETE] * len(c)) for c in ([], [R], [T, R], [R, R, T])]
    batch_rx, _ = _transfer(paths)
    for pad in ("rx", "nan"):
        pts, codes, normal, eta, thk = _batch(paths, width=5, pad=pad)
        wide, length = path_transfer(pts, codes, normal, eta, thk, F_HZ)
        np.testing.assert_allclose(wide, batch_rx, rtol=1e-13, atol=1e-18, err_msg=f"padding {pad}")
    for i, p in enumerate(paths):
        single, single_len = _transfer([p])
        np.testing.assert_allclose(single[0], batch_rx[i], rtol=1e-13, atol=1e-18)
        assert abs(single_len[0] - length[i]) < 1e-12


def test_path_directions():
    tx, hit, rx = np.array([0.0, 0.0, 1.0]), np.array([3.0, 4.0, 1.0]), np.array([3.0, 4.0, 3.0])
    pts, codes, *_ = _batch([(np.stack([tx, hit, rx]), [REFLECTION], [[0.0, 0.0, 1.0]], [CONCRETE], [0.1])], width=2)
    dep, arr = path_directions(pts, codes)
    np.testing.assert_allclose(dep, [[0.6, 0.8, 0.0]], atol=1e-15)
    np.testing.assert_allclose(arr, [[0.0, 0.0, 1.0]], atol=1e-15)


def test_invalid_paths_raise_input_error():
    tx, hit, rx = np.array([0.0, 0.0, 1.0]), np.array([3.0, 0.0, 1.0]), np.array([5.0, 0.0, 1.0])
    good = (np.stack([tx, hit, rx]), [TRANSMISSION], [[1.0, 0.0, 0.0]], [CONCRETE], [0.1])
    pts, codes, normal, eta, thk = _batch([good], width=2)
    gap = codes.copy()
    gap[0] = [0, TRANSMISSION]
    with pytest.raises(InputError, match="padding"):
        path_transfer(pts, gap, normal, eta, thk, F_HZ)
    with pytest.raises(InputError, match="codes"):
        path_transfer(pts, np.full_like(codes, 3), normal, eta, thk, F_HZ)
    for kind in (InteractionType.DIFFUSE, InteractionType.DIFFRACTION):  # Sionna's, not traced here
        with pytest.raises(InputError, match=f"{kind.name}, not traced"):
            path_transfer(pts, np.full_like(codes, kind), normal, eta, thk, F_HZ)
    coincident = pts.copy()
    coincident[0, 1] = tx
    with pytest.raises(InputError, match="zero length"):
        path_transfer(coincident, codes, normal, eta, thk, F_HZ)
    with pytest.raises(InputError, match="shape"):
        path_transfer(pts[:, :-1], codes, normal, eta, thk, F_HZ)
    bad_normal = normal.copy()
    bad_normal[0, 0] = 0.0
    with pytest.raises(InputError, match="normal"):
        path_transfer(pts, codes, bad_normal, eta, thk, F_HZ)
    missing_rx = pts.copy()
    missing_rx[0, 2] = np.nan
    with pytest.raises(InputError, match="finite"):
        path_transfer(missing_rx, codes, normal, eta, thk, F_HZ)
    with pytest.raises(InputError, match="transfer"):
        path_gain(np.zeros((1, 2)), np.ones((1, 3)), np.ones((1, 3)), ISO_V, ISO_V)


SIONNA_DATA = Path(__file__).resolve().parent / "data" / "sionna"


def _sionna_reference_batch(scene):
    """The stored Sionna RT paths of ``scene`` as path_transfer inputs, with Sionna's ``a``."""
    import trimesh

    ref = json.loads((SIONNA_DATA / f"reference_{scene}.json").read_text())
    head, paths = ref["header"], ref["paths"]
    f = head["frequency_hz"]
    normals = {p.stem: np.asarray(trimesh.load(p, process=False).face_normals)
               for p in (SIONNA_DATA / scene / "meshes").glob("*.ply")}
    omega = 2 * np.pi * f
    materials = {name: (m["relative_permittivity"] - 1j * m["conductivity_s_m"] / (VACUUM_PERMITTIVITY_F_M * omega),
                        m["thickness_m"]) for name, m in head["materials"].items()}
    width = max(p["order"] for p in paths)
    n = len(paths)
    pts = np.zeros((n, width + 2, 3))
    codes = np.zeros((n, width), np.int8)
    normal = np.zeros((n, width, 3))
    eta = np.ones((n, width), np.complex128)
    thk = np.zeros((n, width))
    for i, p in enumerate(paths):
        k = p["order"]
        pts[i, 0] = head["tx_positions_m"][p["tx"]]
        pts[i, 1 : k + 1] = np.reshape(p["vertices_m"], (-1, 3))
        pts[i, k + 1 :] = head["rx_positions_m"][p["rx"]]
        for j, (kind, obj, prim) in enumerate(zip(p["interactions"], p["objects"], p["primitives"])):
            codes[i, j] = InteractionType[kind.upper()]  # Sionna's name → the same code
            normal[i, j] = normals[obj][prim]
            eta[i, j], thk[i, j] = materials[head["shape_material"][obj]]
    a_ref = np.array([p["a_re"] + 1j * p["a_im"] for p in paths])
    length_ref = np.array([p["length_m"] for p in paths])
    return (pts, codes, normal, eta, thk, f), a_ref, length_ref


@pytest.mark.parametrize("scene", ["single_wall", "shoebox", "two_rooms"])
def test_gains_match_sionna_rt_reference(scene):
    # Sionna RT 2.2 (llvm_ad_mono_polarized, float32), ITU materials with thickness, iso V antennas.
    (pts, codes, normal, eta, thk, f), a_ref, length_ref = _sionna_reference_batch(scene)
    transfer, length = path_transfer(pts, codes, normal, eta, thk, f)
    dep, arr = path_directions(pts, codes)
    gain = path_gain(transfer, dep, arr, ISO_V, ISO_V)
    rel = np.abs(gain - a_ref) / np.abs(a_ref)
    worst = int(np.argmax(rel))
    assert rel[worst] < 1e-3, (f"{scene}: path {worst} (order {np.count_nonzero(codes[worst])}) a = {gain[worst]:.6e}, "
                               f"Sionna {a_ref[worst]:.6e}, relative error {rel[worst]:.2e}")
    np.testing.assert_allclose(length, length_ref, rtol=1e-6, err_msg=f"{scene}: unfolded lengths")
