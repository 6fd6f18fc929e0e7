"""First-order diffraction against NVIDIA Sionna RT 2.2.0 on identical meshes.

Fixtures from ``tests/data/sionna/make_diffraction_reference.py`` (Sionna RT 2.2.0,
``llvm_ad_mono_polarized``, float32; ``diffraction=True``, ``edge_diffraction=True``, max depth 1,
isotropic V and H antennas): Sionna's ``simple_wedge`` and an L-shaped corridor of thin walls.

* The path sets are the same: every Sionna diffraction point is one of ours within 1e-4 m
  (in fact ~3e-6 m, Sionna's float32), none missing, none extra.
* Gains agree where both reduce to the incident-field term of Kouyoumjian–Pathak, next to the
  incident shadow boundary. Elsewhere they differ systematically (median ~8 dB): the shipped
  Sionna 2.2.0 coefficient is not the one its primer documents (it weights D₁ − D₄ and D₂ − D₃
  by face reflection matrices, the latter replaced by −I when nπ > π + φ'), and its own total
  field jumps by ~10 dB across the reflection shadow boundary of ``simple_wedge`` (the
  ``boundaries`` record), where ours — checked against Sommerfeld's half-plane, ITU-R P.526 and
  the specular tracer's reflections — is continuous.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raytrack.geometry.building import make_building
from raytrack.materials import itu_material
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracing.diffraction import find_diffraction_points, trace_diffraction
from raytrack.tracing.paths import concatenate
from raytrack.tracing.wedges import wedges_of
from raytrack.em.utd import wedge_angles

DATA = Path(__file__).parent / "data" / "sionna" / "diffraction"
SCENES = ["simple_wedge", "lcorridor"]


def _load(scene: str):
    ref = json.loads((DATA / f"reference_{scene}.json").read_text())
    h = ref["header"]
    m = h["mesh"]
    faces = np.array(m["faces"])
    b = make_building(np.array(m["vertices_m"]), faces, np.zeros(len(faces), dtype=np.int64), ["walls"],
                      [itu_material(m["itu_material"], m["thickness_m"])], name=scene, wall_model="thin",
                      frequency_hz=h["frequency_hz"])
    # Sionna drops paths with a segment under 1 cm; walls are opaque (no refraction).
    tracer = Tracer(b, TraceConfig(max_order=1, transmission="none", allow_outside=True, min_segment_m=0.01))
    return ref, tracer


@pytest.fixture(scope="module", params=SCENES)
def case(request):
    return (request.param, *_load(request.param))


def _matched(ref, tracer, pol):
    """(ours index, Sionna path, distance, angular distance from the ISB) per Sionna path."""
    h = ref["header"]
    rx = np.array(h["rx_positions_m"])
    cfg = TraceConfig(tx_polarization=pol, rx_polarization=pol, min_segment_m=0.01)
    out, ours = [], {}
    w = wedges_of(tracer.scene)
    for t, tx in enumerate(h["tx_positions_m"]):
        tx = np.array(tx)
        ours[t] = trace_diffraction(tracer.scene, tx, rx, config=cfg)
        pts = find_diffraction_points(tracer.scene, w, tx, rx, 0.01)
        s_in = (pts.point_m - tx) / pts.s_prime_m[:, None]
        s_out = (rx[pts.rx_index] - pts.point_m) / pts.s_m[:, None]
        phi_p, phi, _ = wedge_angles(s_in, s_out, w.edge[pts.wedge], w.tangent0[pts.wedge], w.normal0[pts.wedge])
        isb = np.abs(np.abs(phi - phi_p) - np.pi)
        for p in (q for q in ref["paths"] if q["pol"] == pol and q["tx"] == t):
            sel = np.flatnonzero(ours[t].rx_index == p["rx"])
            d = np.linalg.norm(ours[t].vertices_m[sel, 0] - np.array(p["vertex_m"]), axis=1)
            i = sel[np.argmin(d)] if len(sel) else -1
            k = np.flatnonzero((pts.rx_index == p["rx"])
                               & (np.linalg.norm(pts.point_m - np.array(p["vertex_m"]), axis=1) < 1e-3))
            out.append((t, i, p, d.min() if len(d) else np.inf, isb[k[0]] if len(k) else np.nan))
    return out, ours


@pytest.mark.parametrize("pol", ["V", "H"])
def test_same_diffraction_points_as_sionna(case, pol):
    scene, ref, tracer = case
    matched, ours = _matched(ref, tracer, pol)
    n_ref = sum(1 for p in ref["paths"] if p["pol"] == pol)
    assert len(matched) == n_ref > 20
    worst = max(m[3] for m in matched)
    assert worst < 1e-4, f"{scene} {pol}: a Sionna diffraction point is {worst:.2e} m from ours"
    used = {(m[0], m[1]) for m in matched}
    assert len(used) == n_ref, f"{scene} {pol}: two Sionna paths matched one of ours"
    assert sum(len(p) for p in ours.values()) == n_ref, f"{scene} {pol}: we find paths Sionna does not"


@pytest.mark.parametrize("pol", ["V", "H"])
def test_gains_agree_next_to_the_incident_shadow_boundary(case, pol):
    scene, ref, tracer = case
    matched, ours = _matched(ref, tracer, pol)
    near = [(ours[t].gain[i], complex(p["a_re"], p["a_im"])) for t, i, p, _, isb in matched
            if isb < np.deg2rad(2.0)]
    assert len(near) >= 1
    err_db = np.array([20 * np.log10(abs(a) / abs(b)) for a, b in near])
    assert np.abs(err_db).max() < 2.0, f"{scene} {pol}: {np.round(err_db, 2)} dB off Sionna next to the ISB"


def test_total_field_at_the_shadow_boundaries_of_simple_wedge():
    ref, tracer = _load("simple_wedge")
    tx = np.array(ref["header"]["tx_positions_m"][0])
    for name, rec in ref["boundaries"].items():
        rx = np.array(rec["rx_positions_m"])
        paths = concatenate([tracer.trace(tx, rx), trace_diffraction(tracer.scene, tx, rx, config=tracer.config)])
        ph = paths.gain * np.exp(-2j * np.pi * paths.frequency_hz * paths.delay_s)
        ours = np.bincount(paths.rx_index, ph.real, 2) + 1j * np.bincount(paths.rx_index, ph.imag, 2)
        sionna = np.array(rec["total_re"]) + 1j * np.array(rec["total_im"])
        ours_jump = 20 * np.log10(abs(ours[1]) / abs(ours[0]))
        sionna_jump = 20 * np.log10(abs(sionna[1]) / abs(sionna[0]))
        assert abs(ours_jump) < 1.0, f"{name}: our total field jumps {ours_jump:+.2f} dB over 2e-3°"
        if name == "incident":  # both continuous, and the same field
            assert abs(sionna_jump) < 1.0
            np.testing.assert_allclose(20 * np.log10(np.abs(ours)), 20 * np.log10(np.abs(sionna)), atol=0.1)
        else:  # Sionna 2.2.0's reflection shadow boundary is where its coefficient departs
            assert abs(sionna_jump) > 3.0, f"Sionna's jump at the RSB is now {sionna_jump:+.2f} dB: re-examine"
