"""Reflection → diffraction and diffraction → reflection paths against NVIDIA Sionna RT 2.2.0.

Fixture from ``tests/data/sionna/make_edge_reflection_reference.py``: the thin-walled L corridor
of the first-order fixture, ``max_depth=2``, V polarisation; Sionna's paths of one reflection and
one diffraction, in either order. The path sets are the same (408 of them, none missing, none
extra), the lengths within 1e-6 relative. Most points agree within 1e-4 m; some of Sionna's
reflection points sit up to 6.2e-4 m along the wall from ours, where moving the reflection
point changes the length only to second order (float32 in Sionna's image solve). Gains are not
compared: Sionna's diffraction coefficient differs from Kouyoumjian–Pathak–Luebbers
(``test_tracing_diffraction_sionna.py``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raytrack.geometry.building import make_building
from raytrack.materials import itu_material
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracing.edge_reflection import edge_reflection_paths, find_edge_reflections
from raytrack.tracing.wedges import wedges_of

FIXTURE = Path(__file__).parent / "data" / "sionna" / "diffraction" / "reference_lcorridor_depth2.json"
SIONNA_TO_OURS = {1: 1, 8: 8}  # SPECULAR, DIFFRACTION: the same codes


@pytest.fixture(scope="module")
def case():
    ref = json.loads(FIXTURE.read_text())
    h, m = ref["header"], ref["header"]["mesh"]
    faces = np.array(m["faces"])
    b = make_building(np.array(m["vertices_m"]), faces, np.zeros(len(faces), dtype=np.int64), ["walls"],
                      [itu_material(m["itu_material"], m["thickness_m"])], name="lcorridor", wall_model="thin",
                      frequency_hz=h["frequency_hz"])
    # Sionna drops paths with a segment under 1 cm; walls are opaque (no refraction).
    tracer = Tracer(b, TraceConfig(max_order=2, transmission="none", allow_outside=True, min_segment_m=0.01))
    w = wedges_of(tracer.scene)
    rx = np.array(h["rx_positions_m"])
    ours = {}
    for t, tx in enumerate(h["tx_positions_m"]):
        tx = np.array(tx)
        pts = find_edge_reflections(tracer.scene, w, tx, rx, 0.01)
        ours[t] = edge_reflection_paths(tracer.scene, w, pts, tx, rx, h["frequency_hz"], tracer.config)
    return ref, ours


def test_the_same_paths_as_sionna(case):
    ref, ours = case
    h = ref["header"]
    assert h["sionna_rt"] == "2.2.0" and h["num_paths"] == len(ref["paths"]) == 408
    used = {t: np.zeros(len(p), dtype=bool) for t, p in ours.items()}
    for s in ref["paths"]:
        p = ours[s["tx"]]
        code = [SIONNA_TO_OURS[c] for c in s["interactions"]]
        sel = np.flatnonzero((p.rx_index == s["rx"]) & np.all(p.interaction == code, axis=1))
        assert len(sel), f"Sionna path {s} has no counterpart"
        d = np.linalg.norm(p.vertices_m[sel] - np.array(s["vertices_m"]), axis=2).max(axis=1)
        i = sel[np.argmin(d)]
        assert d.min() < 1e-3, f"tx {s['tx']} rx {s['rx']}: nearest path's points {d.min():.2e} m away"
        assert not used[s["tx"]][i], "two Sionna paths matched one of ours"
        used[s["tx"]][i] = True
        np.testing.assert_allclose(p.length_m[i], s["length_m"], rtol=1e-6)
    extra = {t: int((~u).sum()) for t, u in used.items()}
    assert not any(extra.values()), f"paths Sionna does not have: {extra}"
