"""Produce ``diffraction/reference_<scene>.json``: first-order diffracted paths of NVIDIA Sionna RT 2.2.

Sionna RT is *not* a dependency of raytrack; the test-suite reads the JSON only. To regenerate
(see ``make_reference.py`` for the venv and Dr.Jit's LLVM)::

    export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so
    <sionna-venv>/bin/python tests/data/sionna/make_diffraction_reference.py

Scenes, each one Mitsuba mesh with shared vertices (Sionna finds wedges between adjacent
triangles of one mesh, and free edges of a mesh with ``edge_diffraction=True``):

``simple_wedge``
    Sionna's bundled scene: two 30 m × 30 m concrete (0.1 m) squares, x = 0 (y ≤ 0) and
    y = 0 (x ≥ 0), meeting at the z axis (exterior angle 3π/2); their other edges are free.
``lcorridor``
    An L-shaped corridor of thin concrete (0.2 m) walls 3 m high, no floor or ceiling:
    outer walls (0,0)→(10,0)→(10,10), inner walls (0,2.5)→(7.5,2.5)→(7.5,10); the inner
    corner (7.5, 2.5) is the wedge between the arms.

Solver: ``PathSolver(deterministic)`` at 6.5 GHz, ``max_depth=1``, ``diffraction=True``,
``edge_diffraction=True``, ``refraction=False``, ``diffuse_reflection=False``,
``synthetic_array=True``, isotropic antennas, V and H polarisation (one run each). Only the
paths whose interaction is DIFFRACTION are stored.

JSON: ``header`` (versions, frequency, solver settings, the mesh as vertices/faces with its
ITU material and thickness, TX/RX positions, run times, valid paths of every kind) and ``paths``
(per diffracted path: tx, rx, pol, vertex_m (the diffraction point), primitive, length_m, tau_s,
a_re, a_im). For ``simple_wedge`` also ``boundaries``: Sionna's total field (line of sight +
reflections + diffraction, Σ a e^{−j2πfτ}, V) at receivers 1e-3° either side of the incident
(220°) and the reflection (140°) shadow boundary, 8 m from the edge at the TX's height.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT = HERE / "diffraction"
sys.path.insert(0, str(HERE))
FREQUENCY_HZ = 6.5e9
SEED = 42
SAMPLES_PER_SRC = 1_000_000
MAX_NUM_PATHS_PER_SRC = 1_000_000


def sig(x: float, digits: int = 9) -> float:
    return float(f"{float(x):.{digits}g}")


def lcorridor_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Vertical thin walls along two polylines, shared vertices along each polyline."""
    verts, faces = [], []
    for line in ([(0, 0), (10, 0), (10, 10)], [(0, 2.5), (7.5, 2.5), (7.5, 10)]):
        base = len(verts)
        for x, y in line:
            verts += [(x, y, 0.0), (x, y, 3.0)]
        for i in range(len(line) - 1):
            a, b = base + 2 * i, base + 2 * i + 2  # bottom vertices of the segment's ends
            faces += [(a, b, b + 1), (a, b + 1, a + 1)]
    return np.array(verts, dtype=np.float64), np.array(faces, dtype=np.int64)


def ring(center, radius, angles_deg, heights):
    a = np.deg2rad(np.asarray(angles_deg, dtype=np.float64))
    return [(center[0] + radius * np.cos(t), center[1] + radius * np.sin(t), h) for t, h in zip(a, heights)]


SCENES = {
    "simple_wedge": {
        "material": ("concrete", 0.1),
        # TX at 40° about the edge; RX around it through the exterior (0°–270°), off the
        # incident (220°) and reflection (140°) shadow boundaries by ≥ 2°.
        "tx": [(10 * np.cos(np.deg2rad(40)), 10 * np.sin(np.deg2rad(40)), 1.0)],
        "rx": ring((0, 0), 8.0, np.arange(12, 263, 10), np.resize([-2.0, 0.5, 1.0, 3.0], 26)),
    },
    "lcorridor": {
        "material": ("concrete", 0.2),
        "tx": [(1.5, 1.2, 1.5), (8.8, 8.5, 2.0)],
        "rx": [(8.8, y, z) for y, z in zip(np.linspace(3.3, 9.3, 7), np.resize([0.8, 1.5, 2.4], 7))]
              + [(x, 1.3, z) for x, z in zip(np.linspace(2.0, 9.0, 5), np.resize([1.1, 2.2], 5))],
    },
}


def scene_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    if name == "lcorridor":
        return lcorridor_mesh()
    import mitsuba as mi
    from sionna.rt import load_scene, scene as bundled

    sc = load_scene(bundled.simple_wedge, merge_shapes=False)
    mesh = next(iter(sc.objects.values())).mi_mesh
    assert isinstance(mesh, mi.Mesh)
    return (np.array(mesh.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3),
            np.array(mesh.faces_buffer(), dtype=np.int64).reshape(-1, 3))


def write_sionna_scene(folder: Path, vertices: np.ndarray, faces: np.ndarray, material: tuple[str, float]) -> Path:
    from make_scenes import write_ply  # the same PLY layout as the specular fixtures

    write_ply(folder / "meshes" / "walls.ply", vertices, faces)
    xml = folder / "scene.xml"
    xml.write_text(
        '<scene version="2.1.0">\n'
        f'\t<bsdf type="itu-radio-material" id="mat">\n\t\t<string name="type" value="{material[0]}"/>\n'
        f'\t\t<float name="thickness" value="{material[1]}"/>\n\t</bsdf>\n'
        '\t<shape type="ply" id="mesh-walls">\n\t\t<string name="filename" value="meshes/walls.ply"/>\n'
        '\t\t<boolean name="face_normals" value="true"/>\n\t\t<ref id="mat" name="bsdf"/>\n\t</shape>\n'
        '</scene>\n', encoding="ascii")
    return xml


BOUNDARY_ANGLES_DEG = {"incident": 220.0, "reflection": 140.0}
BOUNDARY_OFFSETS_DEG = (-1e-3, 1e-3)


def boundary_receivers() -> list[tuple[float, float, float]]:
    out = []
    for centre in BOUNDARY_ANGLES_DEG.values():
        out += ring((0, 0), 8.0, [centre + d for d in BOUNDARY_OFFSETS_DEG], [1.0, 1.0])
    return out


def solver_settings() -> dict:
    return dict(max_depth=1, max_num_paths_per_src=MAX_NUM_PATHS_PER_SRC, samples_per_src=SAMPLES_PER_SRC,
                synthetic_array=True, los=True, specular_reflection=True, diffuse_reflection=False,
                refraction=False, diffraction=True, edge_diffraction=True, seed=SEED)


def run(name: str) -> dict:
    import drjit as dr
    import mitsuba as mi
    import sionna.rt
    from sionna.rt import PathSolver, PlanarArray, Receiver, Transmitter, load_scene
    from sionna.rt.constants import InteractionType

    spec = SCENES[name]
    vertices, faces = scene_mesh(name)
    paths_out, timings, counts, boundaries = [], {}, {}, {}
    runs = [("V", spec["rx"]), ("H", spec["rx"])]
    if name == "simple_wedge":
        runs.append(("boundaries", boundary_receivers()))
    with tempfile.TemporaryDirectory() as tmp:
        xml = write_sionna_scene(Path(tmp), vertices, faces, spec["material"])
        for run_name, rx_positions in runs:
            pol = "V" if run_name == "boundaries" else run_name
            scene = load_scene(str(xml), merge_shapes=False)
            scene.frequency = FREQUENCY_HZ
            scene.tx_array = PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization=pol)
            scene.rx_array = PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization=pol)
            for i, p in enumerate(spec["tx"]):
                scene.add(Transmitter(f"tx{i}", position=mi.Point3f(*map(float, p))))
            for i, p in enumerate(rx_positions):
                scene.add(Receiver(f"rx{i}", position=mi.Point3f(*map(float, p))))
            solver = PathSolver()
            solver(scene, **solver_settings())  # compile
            t = time.perf_counter()
            paths = solver(scene, **solver_settings())
            valid = np.asarray(paths.valid)
            elapsed = time.perf_counter() - t
            tau = np.asarray(paths.tau)
            a_re, a_im = (np.asarray(x)[:, 0, :, 0, :] for x in paths.a)
            inter = np.asarray(paths.interactions)
            verts = np.asarray(paths.vertices)
            prims = np.asarray(paths.primitives)
            if run_name == "boundaries":
                field = (a_re + 1j * a_im) * np.exp(-2j * np.pi * FREQUENCY_HZ * tau) * valid
                total = field.sum(axis=-1)[:, 0]  # one TX
                for j, key in enumerate(BOUNDARY_ANGLES_DEG):
                    boundaries[key] = {
                        "angle_deg": BOUNDARY_ANGLES_DEG[key], "offsets_deg": list(BOUNDARY_OFFSETS_DEG),
                        "rx_positions_m": [list(map(float, p)) for p in rx_positions[2 * j:2 * j + 2]],
                        "total_re": [sig(v.real) for v in total[2 * j:2 * j + 2]],
                        "total_im": [sig(v.imag) for v in total[2 * j:2 * j + 2]],
                    }
                continue
            timings[pol] = elapsed
            counts[pol] = int(valid.sum())
            for rx, tx, k in zip(*np.nonzero(valid)):
                if inter[0, rx, tx, k] != InteractionType.DIFFRACTION:
                    continue
                paths_out.append({
                    "tx": int(tx), "rx": int(rx), "pol": pol,
                    "vertex_m": [sig(c, 8) for c in verts[0, rx, tx, k]],
                    "primitive": int(prims[0, rx, tx, k]),
                    "tau_s": sig(tau[rx, tx, k]), "length_m": sig(tau[rx, tx, k] * 299_792_458.0),
                    "a_re": sig(a_re[rx, tx, k]), "a_im": sig(a_im[rx, tx, k]),
                })
    paths_out.sort(key=lambda p: (p["pol"], p["tx"], p["rx"], p["length_m"]))
    header = {
        "sionna_rt": sionna.rt.__version__, "mitsuba": mi.__version__, "drjit": dr.__version__,
        "variant": mi.variant(), "frequency_hz": FREQUENCY_HZ, "solver": solver_settings(),
        "antennas": "iso, one element, V or H at both ends",
        "mesh": {"vertices_m": vertices.tolist(), "faces": faces.tolist(),
                 "itu_material": spec["material"][0], "thickness_m": spec["material"][1]},
        "tx_positions_m": [[float(c) for c in p] for p in spec["tx"]],
        "rx_positions_m": [[float(c) for c in p] for p in spec["rx"]],
        "solve_time_s": {k: sig(v, 4) for k, v in timings.items()},
        "num_valid_paths": counts,
        "num_diffracted_paths": len(paths_out),
    }
    out = {"header": header, "paths": paths_out}
    if boundaries:
        out["boundaries"] = boundaries
    return out


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name in SCENES:
        ref = run(name)
        (OUT / f"reference_{name}.json").write_text(json.dumps(ref, indent=1) + "\n", encoding="ascii")
        print(name, ref["header"]["num_diffracted_paths"], "diffracted paths", ref["header"]["solve_time_s"])


if __name__ == "__main__":
    main()
