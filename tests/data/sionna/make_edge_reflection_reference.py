"""Produce ``diffraction/reference_lcorridor_depth2.json``: Sionna RT 2.2's paths with a reflection
before or after an edge diffraction, on the thin-walled L corridor of ``make_diffraction_reference.py``.

Sionna RT is *not* a dependency of raytrack; the test-suite reads the JSON only. To regenerate::

    export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so
    <sionna-venv>/bin/python tests/data/sionna/make_edge_reflection_reference.py

The same scene, transmitters, receivers and solver settings as ``lcorridor`` there, with
``max_depth=2`` and V polarisation only; the paths stored are those of two interactions, one a
specular reflection and one a diffraction (in either order): interaction codes, both vertices,
primitives, length, delay and complex gain.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from make_diffraction_reference import (  # noqa: E402 - the sibling generator's scene and settings
    FREQUENCY_HZ, OUT, SCENES, lcorridor_mesh, sig, solver_settings, write_sionna_scene)


def run() -> dict:
    import drjit as dr
    import mitsuba as mi
    import sionna.rt
    from sionna.rt import PathSolver, PlanarArray, Receiver, Transmitter, load_scene
    from sionna.rt.constants import InteractionType as K

    spec = SCENES["lcorridor"]
    vertices, faces = lcorridor_mesh()
    settings = {**solver_settings(), "max_depth": 2}
    with tempfile.TemporaryDirectory() as tmp:
        xml = write_sionna_scene(Path(tmp), vertices, faces, spec["material"])
        scene = load_scene(str(xml), merge_shapes=False)
        scene.frequency = FREQUENCY_HZ
        scene.tx_array = PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
        scene.rx_array = PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
        for i, p in enumerate(spec["tx"]):
            scene.add(Transmitter(f"tx{i}", position=mi.Point3f(*map(float, p))))
        for i, p in enumerate(spec["rx"]):
            scene.add(Receiver(f"rx{i}", position=mi.Point3f(*map(float, p))))
        solver = PathSolver()
        solver(scene, **settings)  # compile
        t = time.perf_counter()
        paths = solver(scene, **settings)
        valid = np.asarray(paths.valid)
        elapsed = time.perf_counter() - t
        tau = np.asarray(paths.tau)
        a_re, a_im = (np.asarray(x)[:, 0, :, 0, :] for x in paths.a)
        inter = np.asarray(paths.interactions)  # (depth, rx, tx, path)
        verts = np.asarray(paths.vertices)  # (depth, rx, tx, path, 3)
        prims = np.asarray(paths.primitives)
    kinds = {(int(K.SPECULAR), int(K.DIFFRACTION)), (int(K.DIFFRACTION), int(K.SPECULAR))}
    out = []
    for rx, tx, k in zip(*np.nonzero(valid)):
        seq = (int(inter[0, rx, tx, k]), int(inter[1, rx, tx, k]))
        if seq not in kinds:
            continue
        out.append({
            "tx": int(tx), "rx": int(rx), "interactions": list(seq),
            "vertices_m": [[sig(c, 8) for c in verts[j, rx, tx, k]] for j in range(2)],
            "primitives": [int(prims[j, rx, tx, k]) for j in range(2)],
            "tau_s": sig(tau[rx, tx, k]), "length_m": sig(tau[rx, tx, k] * 299_792_458.0),
            "a_re": sig(a_re[rx, tx, k]), "a_im": sig(a_im[rx, tx, k]),
        })
    out.sort(key=lambda p: (p["tx"], p["rx"], p["length_m"]))
    header = {
        "sionna_rt": sionna.rt.__version__, "mitsuba": mi.__version__, "drjit": dr.__version__,
        "variant": mi.variant(), "frequency_hz": FREQUENCY_HZ, "solver": settings,
        "antennas": "iso, one element, V at both ends",
        "mesh": {"vertices_m": vertices.tolist(), "faces": faces.tolist(),
                 "itu_material": spec["material"][0], "thickness_m": spec["material"][1]},
        "tx_positions_m": [[float(c) for c in p] for p in spec["tx"]],
        "rx_positions_m": [[float(c) for c in p] for p in spec["rx"]],
        "solve_time_s": sig(elapsed, 4), "num_valid_paths": int(valid.sum()), "num_paths": len(out),
    }
    return {"header": header, "paths": out}


def main() -> None:
    ref = run()
    (OUT / "reference_lcorridor_depth2.json").write_text(json.dumps(ref, indent=1) + "\n", encoding="ascii")
    print(ref["header"]["num_paths"], "reflection-diffraction paths of", ref["header"]["num_valid_paths"],
          "valid, in", ref["header"]["solve_time_s"], "s")


if __name__ == "__main__":
    main()
