"""The compiled field stage against the numpy reference of raytrack.em, on random and traced paths.

Oracles: :func:`path_transfer`, :func:`path_directions`, :func:`path_gain`,
:func:`direction_to_angles` and :func:`slab_excess_delay_s` (the documented reference API),
``np.lexsort`` for the row order, the reflection residual as atan2(|a × b|, a · b), and
the delay gradient as the unit vector from the virtual source over c. Agreement is to
1e-12 of each path's scale (|T|, |gain| bound); lengths and delays to 1e-14.
"""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.em.antenna import direction_to_angles, get_pattern
from raytrack.em.fresnel import slab_excess_delay_s
from raytrack.em.jones import REFLECTION, TRANSMISSION, path_directions, path_gain, path_transfer
from raytrack.errors import InputError, MaterialError
from raytrack.io import load_building
from raytrack.materials import itu_material, material_table
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracing.fieldkernel import field_columns

F_HZ = 6.5e9
RTOL = 1e-12
ETAS = np.array([itu_material(m).complex_relative_permittivity(F_HZ)
                 for m in ("concrete", "glass", "wood", "metal", "plasterboard", "ceiling_board")]
                + [4.0 + 0j, 1.0 + 0j, 2.5 - 1e-9j])  # lossless and vacuum-like slabs too


def _random_paths(rng, n, width, n_rx):
    """Padded random polylines: TX → k ≤ width interactions → RX, with random surfaces."""
    tx = rng.uniform(-5, 5, 3)
    rx_m = rng.uniform(-5, 5, (n_rx, 3))
    rx_index = rng.integers(0, n_rx, n)
    k = rng.integers(0, width + 1, n)
    real = np.arange(width)[None, :] < k[:, None]
    codes = np.where(real, rng.choice([REFLECTION, TRANSMISSION], (n, width)), 0).astype(np.int8)
    verts = np.where(real[..., None], rng.uniform(-5, 5, (n, width, 3)), np.nan)
    normal = rng.normal(size=(n, width, 3))
    # Some interactions at or near normal incidence: the fallback TE direction and its threshold.
    pts = np.concatenate([np.broadcast_to(tx, (n, 1, 3)), verts], axis=1)
    k_in = np.diff(pts, axis=1)
    near = real & (rng.random((n, width)) < 0.1)
    tilt = rng.choice([0.0, 1e-12, 1e-9, 1e-7, 1e-5], (n, width, 1)) * rng.normal(size=(n, width, 3))
    normal = np.where(near[..., None], k_in / np.linalg.norm(k_in, axis=2, keepdims=True) + tilt, normal)
    normal /= np.linalg.norm(normal, axis=2, keepdims=True)
    eta = ETAS[rng.integers(0, len(ETAS), (n, width))]
    thickness = np.where(rng.random((n, width)) < 0.1, 0.0, rng.uniform(0.01, 0.4, (n, width)))
    virtual = rng.uniform(-20, 20, (n, 3))
    return tx, rx_m, rx_index, k, codes, verts, normal, eta, thickness, virtual


def _reference(tx, rx_m, rx_index, k, codes, verts, normal, eta, thickness, virtual, slab, tx_pat, rx_pat):
    """Every column by the numpy reference, in input order."""
    n, width = codes.shape
    rx = rx_m[rx_index]
    real = codes != 0
    pts = np.concatenate([np.broadcast_to(tx, (n, 1, 3)), np.where(real[..., None], verts, rx[:, None]),
                          rx[:, None]], axis=1)
    transfer, length = path_transfer(pts, codes, normal, eta, thickness, F_HZ, slab=slab)
    dep, arr = path_directions(pts, codes)
    legs = np.diff(pts, axis=1)
    unit = legs / np.maximum(np.linalg.norm(legs, axis=2, keepdims=True), 1e-300)
    cos_i = np.abs(np.einsum("nwj,nwj->nw", unit[:, :width], normal))
    is_t = codes == TRANSMISSION
    excess = np.zeros(n)
    np.add.at(excess, np.nonzero(is_t)[0], slab_excess_delay_s(eta.real[is_t], cos_i[is_t], thickness[is_t]))
    mirrored = unit[:, :width] - 2 * np.einsum("nwj,nwj->nw", unit[:, :width], normal)[..., None] * normal
    out = unit[:, 1:width + 1]
    angle = np.arctan2(np.linalg.norm(np.cross(out, mirrored), axis=2), np.einsum("nwj,nwj->nw", out, mirrored))
    grad = (rx - virtual) / np.linalg.norm(rx - virtual, axis=1, keepdims=True) / C
    aod, aoa = direction_to_angles(dep), direction_to_angles(-arr)
    return {
        "length_m": length, "excess_delay_s": excess, "delay_s": length / C + excess, "transfer": transfer,
        "gain": path_gain(transfer, dep, arr, tx_pat, rx_pat), "aod_theta_rad": aod[0], "aod_phi_rad": aod[1],
        "aoa_theta_rad": aoa[0], "aoa_phi_rad": aoa[1], "delay_gradient_s_m": grad,
        "reflection_residual_rad": np.where(codes == REFLECTION, angle, 0.0).max(axis=1),
        "num_transmissions": is_t.sum(axis=1), "los": k == 0,
    }


def _kernel(tx, rx_m, rx_index, k, codes, verts, normal, eta, thickness, virtual, slab, tx_pat, rx_pat):
    """The kernel with one surface (and material) per interaction slot."""
    n, width = codes.shape
    surface = np.arange(n * width).reshape(n, width)
    return field_columns(tx, rx_m, rx_index, np.zeros(n, np.int64), codes, surface, verts, virtual,
                         surface_normal=normal.reshape(-1, 3), surface_material=np.arange(n * width),
                         surface_thickness_m=thickness.reshape(-1), material_eta=eta.reshape(-1),
                         frequency_hz=F_HZ, slab=slab, tx_pattern=tx_pat, rx_pattern=rx_pat)


def _compare(got, ref, order, label):
    """Kernel rows ``got`` against reference rows ``ref[order]``, each to its path's scale."""
    scale = np.maximum(np.abs(ref["transfer"][order]).max(axis=(1, 2)), 1e-300)  # 0 through metal
    for name in ("length_m", "delay_s"):
        np.testing.assert_allclose(got[name], ref[name][order], rtol=1e-14, atol=0, err_msg=f"{label}: {name}")
    np.testing.assert_allclose(got["excess_delay_s"], ref["excess_delay_s"][order], rtol=1e-12, atol=1e-24,
                               err_msg=f"{label}: excess_delay_s")
    t_err = np.abs(got["transfer"] - ref["transfer"][order]).max(axis=(1, 2)) / scale
    assert t_err.max() < RTOL, f"{label}: transfer differs by {t_err.max():.2e} of |T| (path {t_err.argmax()})"
    g_err = np.abs(got["gain"] - ref["gain"][order]) / (2.0 * scale)  # |f_tx|, |f_rx| ≤ √1.643 < √2
    assert g_err.max() < RTOL, f"{label}: gain differs by {g_err.max():.2e} of its bound (path {g_err.argmax()})"
    for name in ("aod_theta_rad", "aod_phi_rad", "aoa_theta_rad", "aoa_phi_rad", "reflection_residual_rad"):
        np.testing.assert_allclose(got[name], ref[name][order], rtol=0, atol=1e-12, err_msg=f"{label}: {name}")
    np.testing.assert_allclose(got["delay_gradient_s_m"], ref["delay_gradient_s_m"][order], rtol=0, atol=1e-12 / C)
    np.testing.assert_array_equal(got["num_transmissions"], ref["num_transmissions"][order], err_msg=label)
    np.testing.assert_array_equal(got["los"], ref["los"][order], err_msg=label)


@pytest.mark.parametrize("slab", [True, False])
@pytest.mark.parametrize("antennas", [("iso", "V", "iso", "V"), ("dipole", "H", "hw_dipole", "V"),
                                      ("hw_dipole", "V", "iso", "H"), ("iso", "H", "dipole", "H")])
def test_random_paths_match_the_numpy_reference(rng, slab, antennas):
    tx_pat, rx_pat = get_pattern(antennas[0], antennas[1]), get_pattern(antennas[2], antennas[3])
    args = _random_paths(rng, 3000, 3, 40)
    got = _kernel(*args, slab, tx_pat, rx_pat)
    ref = _reference(*args, slab, tx_pat, rx_pat)
    rx_index, codes, verts = args[2], args[4], args[5]
    order = np.lexsort((ref["delay_s"], rx_index))
    np.testing.assert_array_equal(got["rx_index"], rx_index[order])
    np.testing.assert_array_equal(got["interaction"], codes[order])
    np.testing.assert_array_equal(got["vertices_m"], verts[order])  # NaN padding included
    slot = np.arange(codes.size).reshape(codes.shape)
    np.testing.assert_array_equal(got["surface"], np.where(codes != 0, slot, -1)[order])
    _compare(got, ref, order, f"slab={slab} {antennas}")


def test_wide_paths_match_the_numpy_reference(rng):
    # Eight or more legs: the length is summed in numpy's pairwise order.
    args = _random_paths(rng, 500, 9, 5)
    iso = get_pattern("iso", "V")
    got = _kernel(*args, True, iso, iso)
    ref = _reference(*args, True, iso, iso)
    order = np.lexsort((ref["delay_s"], args[2]))
    _compare(got, ref, order, "width 9")


def test_equal_delays_keep_their_input_order(rng):
    args = list(_random_paths(rng, 50, 2, 3))
    for a in (2, 3, 4, 5, 6, 7, 8, 9):  # every path three times: identical delays
        args[a] = np.concatenate([args[a]] * 3)
    iso = get_pattern("iso", "V")
    got = _kernel(*args, True, iso, iso)
    ref = _reference(*args, True, iso, iso)
    order = np.lexsort((ref["delay_s"], args[2]))  # stable: copies in input order
    np.testing.assert_array_equal(got["delay_s"], ref["delay_s"][order])
    gain = ref["gain"][order]
    copies = np.flatnonzero(np.diff(got["delay_s"]) == 0)
    assert len(copies) >= 100, f"only {len(copies)} ties"
    np.testing.assert_allclose(got["gain"], gain, rtol=1e-12, atol=1e-15)


def test_vertical_line_of_sight_is_continuous_with_its_neighbours():
    # On a pole the reference's antenna frame flips with atan2(±0, ±0); the kernel keeps the
    # implicit basis (φ = 0), i.e. the limit of near-vertical paths: a = +λ/(4πd) for V–V.
    iso = get_pattern("iso", "V")
    tx = np.array([1.0, 2.0, 0.5])
    rx = np.array([[1.0, 2.0, 2.5], [1.0 + 1e-7, 2.0, 2.5]])
    got = field_columns(tx, rx, np.array([0, 1]), np.zeros(2, np.int64), np.zeros((2, 1), np.int8),
                        np.full((2, 1), -1), np.full((2, 1, 3), np.nan), np.broadcast_to(tx, (2, 3)),
                        surface_normal=np.zeros((0, 3)), surface_material=np.zeros(0, np.int64),
                        surface_thickness_m=np.zeros(0), material_eta=np.zeros(0, complex), frequency_hz=F_HZ,
                        slab=True, tx_pattern=iso, rx_pattern=iso)
    friis = C / F_HZ / (4 * np.pi * 2.0)
    np.testing.assert_allclose(got["gain"], [friis, friis], rtol=1e-12)
    np.testing.assert_allclose(got["transfer"][0], friis * np.eye(2), atol=1e-15 * friis)


def test_kernel_errors_are_the_reference_errors(rng):
    tx, rx_m, rx_index, k, codes, verts, normal, eta, thickness, virtual = _random_paths(rng, 20, 2, 2)
    iso = get_pattern("iso", "V")
    i = int(np.flatnonzero(k == 2)[0])
    bad = verts.copy()
    bad[i, 1] = bad[i, 0]
    with pytest.raises(InputError, match=f"path {i}: leg 1 has zero length"):
        _kernel(tx, rx_m, rx_index, k, codes, bad, normal, eta, thickness, virtual, True, iso, iso)
    with pytest.raises(InputError, match="surface normal"):
        _kernel(tx, rx_m, rx_index, k, codes, verts, normal * 0.0, eta, thickness, virtual, True, iso, iso)
    with pytest.raises(MaterialError, match="Im\\(eta\\) must be <= 0"):
        _kernel(tx, rx_m, rx_index, k, codes, verts, normal, eta + 1j, thickness, virtual, True, iso, iso)
    with pytest.raises(MaterialError, match="thickness"):
        _kernel(tx, rx_m, rx_index, k, codes, verts, normal, eta, thickness - 1.0, virtual, True, iso, iso)
    through = np.where(codes != 0, TRANSMISSION, 0).astype(np.int8)
    with pytest.raises(MaterialError, match=">= 1"):
        _kernel(tx, rx_m, rx_index, k, through, verts, normal, np.full_like(eta, 0.5), thickness, virtual, True,
                iso, iso)
    gap = codes.copy()
    gap[i] = [0, REFLECTION]
    with pytest.raises(InputError, match="padding"):
        _kernel(tx, rx_m, rx_index, k, gap, verts, normal, eta, thickness, virtual, True, iso, iso)


TRACED = [
    ("shoebox", dict(max_order=3)),
    ("shoebox", dict(max_order=2, slab=False, tx_antenna="dipole", tx_polarization="H", rx_antenna="dipole")),
    ("office", dict(max_order=2, transmission="all", rx_antenna="hw_dipole", rx_polarization="H")),
    ("office", dict(max_order=1, tx_antenna="hw_dipole", tx_polarization="H", rx_polarization="H", slab=False)),
]


@pytest.mark.parametrize("name, config", TRACED)
def test_traced_paths_match_the_numpy_reference(name, config, rng):
    building = load_building(name)
    tracer = Tracer(building, TraceConfig(**config))
    lo, hi = building.bounds_m
    tx = building.anchors[0].position_m
    rx = rng.uniform(lo + 0.3, hi - 0.3, (60, 3))
    rx = rx[~tracer.scene.inside_solid(rx) & (np.linalg.norm(rx - tx, axis=1) > 0.1)]
    p = tracer.trace(tx, rx)
    assert len(p) > 100 and set(np.unique(p.order)) == set(range(config["max_order"] + 1)), (len(p), np.unique(p.order))
    real = p.interaction != 0
    surf = np.maximum(p.surface, 0)
    table = material_table(building.materials, p.frequency_hz)
    k = real.sum(axis=1)
    args = (p.tx_m, p.rx_m, p.rx_index, k, p.interaction, p.vertices_m, tracer.scene.normal[surf],
            table["eta"][np.maximum(p.material, 0)], building.surfaces.thickness_m[surf], p.virtual_tx_m)
    cfg = tracer.config
    ref = _reference(*args, cfg.slab, get_pattern(cfg.tx_antenna, cfg.tx_polarization),
                     get_pattern(cfg.rx_antenna, cfg.rx_polarization))
    order = np.lexsort((ref["delay_s"], p.rx_index))
    np.testing.assert_array_equal(order, np.arange(len(p)), err_msg="rows sorted by receiver, then delay")
    got = {f: getattr(p, f) for f in p.__dataclass_fields__}
    _compare(got, ref, order, f"{name} {config}")
    assert p.reflection_residual_rad.max() < 1e-9, p.reflection_residual_rad.max()
    np.testing.assert_array_equal(p.material, np.where(real, building.surfaces.material_index[surf], -1))
