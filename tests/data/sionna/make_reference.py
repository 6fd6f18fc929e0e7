"""Produce ``reference_<scene>.json``: specular paths found by NVIDIA Sionna RT 2.x.

This script documents how the reference fixtures were made. It needs Sionna RT, which is
*not* a dependency of raytrack and is never imported by the test-suite. To regenerate::

    python3 -m venv /tmp/sionna-venv && /tmp/sionna-venv/bin/pip install 'sionna-rt==2.2.*'
    apt-get install -y libllvm19   # Dr.Jit's LLVM backend; LLVM 15 aborts on "fmaximum"
    export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so
    python tests/data/sionna/make_scenes.py            # the XML + PLY scenes (numpy only)
    /tmp/sionna-venv/bin/python tests/data/sionna/make_reference.py [SCENE ...]

What is computed: for every scene, ``PathSolver(deterministic=True)`` runs once per
``max_depth`` in 0..D with line of sight and specular reflection only (no refraction, diffuse
reflection or diffraction), single isotropic V-polarised antennas at TX and RX and
``synthetic_array=True``, at 6.5 GHz, a frequency inside every used ITU-R P.2040 material's
validity range (concrete, plasterboard, metal: 1–100 GHz; glass: 0.1–100 GHz). The run at
``max_depth = D`` is stored path by path; the path counts of every run are stored in the header,
together with a check that each shallower run found the same paths as the deepest one.

For the closed boxes (``shoebox``, Sionna's ``box``) the closed-form image lattice
(order = |n_x| + |n_y| + |n_z|) gives every specular path independently; the script records
which of them Sionna missed, if any.

``box``, ``box_one_screen``, ``simple_reflector``, ``floor_wall`` and ``simple_wedge`` are Sionna RT's own bundled
scenes (``sionna/rt/scenes/<name>`` in the ``sionna-rt`` 2.2 wheel, Apache-2.0), copied
unchanged into this folder.

JSON layout
-----------
``header``: versions, variant, frequency, wavelength, speed of light, solver settings, antennas,
materials as Sionna evaluated them (ε_r', σ, thickness), ``tx_positions_m``, ``rx_positions_m``,
``counts_by_max_depth`` {max_depth: {order: n}}, ``lattice_check`` (closed boxes only).
``paths``: one entry per valid path of the deepest run::

    tx, rx          indices into tx_positions_m / rx_positions_m
    order           number of interactions (0 = line of sight)
    interactions    per interaction: "specular" (Sionna's InteractionType name, lower case)
    objects         per interaction: the shape name (PLY file stem)
    primitives      per interaction: triangle index within that shape's PLY
    vertices_m      per interaction: [x, y, z] of the reflection point
    tau_s           delay (float32 in Sionna)
    length_m        tau_s × c, c = 299 792 458 m/s
    a_re, a_im      channel coefficient a for the single TX/RX antenna pair: λ/(4πL) × the Jones
                    products × antenna patterns, *without* e^{-j2πfτ} (Sionna applies that in cir/cfr)
"""

from __future__ import annotations

import itertools
import json
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FREQUENCY_HZ = 6.5e9
SEED = 42
SAMPLES_PER_SRC = 1_000_000
MAX_NUM_PATHS_PER_SRC = 1_000_000
VARIANT = "llvm_ad_mono_polarized"

# Placements were searched so that, for every image-source candidate up to the scene's max_depth,
# each reflection point (inside its wall or not) and each crossing of the interior wall's plane
# keeps a margin from every edge (wall boundary, door edges): >= 4.6 cm in the shoebox,
# >= 1.9 cm in two_rooms, >= 20 cm for single_wall. No path is then an edge or corner case,
# and float32 (Sionna) and float64 tracers must agree on which paths exist.
SCENES = {
    "shoebox": {
        "max_depth": 3,
        "tx": [(2.28, 3.21, 1.75), (7.9, 5.7, 2.33)],
        "rx": [(7.92, 1.96, 0.67), (5.71, 6.73, 0.74), (1.0, 7.08, 2.38), (6.26, 4.38, 1.46)],
    },
    "two_rooms": {
        "max_depth": 3,
        # tx0 in the west room (x < 5), tx1 in the east room.
        "tx": [(2.24, 2.94, 1.62), (8.3, 6.2, 2.0)],
        # rx0 west room; rx1 east room, seen from tx0 through the door; rx2, rx3 east room
        # behind the interior wall; rx4 west room behind the wall for tx1.
        "rx": [(3.39, 6.05, 1.51), (7.84, 4.28, 1.42), (8.17, 1.45, 1.49), (6.48, 7.35, 2.31),
               (1.36, 2.02, 1.51)],
    },
    "single_wall": {
        "max_depth": 2,
        # The plate is x = 0, y∈[-2,2], z∈[0,3], metal.
        "tx": [(3.0, -0.5, 1.5), (1.5, 0.3, 2.4)],
        # rx3: specular point off the plate for tx0; rx4: behind the plate.
        "rx": [(2.0, 1.0, 1.2), (4.5, 0.8, 2.0), (1.0, -1.5, 0.7), (3.0, 6.0, 1.5),
               (-2.0, 0.5, 1.5)],
    },
    # The scenes below are Sionna RT 2.2's own (sionna/rt/scenes/<name>, Apache-2.0), copied
    # unchanged. Margins of every reflection point and plane crossing from an edge: >= 2 cm
    # in box (a closed metal shell, 10 x 10 x 5 m, thickness 1 m), >= 15 cm for
    # simple_reflector, >= 7 cm for floor_wall, >= 33 cm for simple_wedge.
    "box": {
        "max_depth": 3,
        "tx": [(1.3, -2.1, 1.7), (-3.2, 2.6, 3.4)],
        "rx": [(3.6, 2.7, 1.1), (-1.9, -3.4, 2.3), (0.8, 1.7, 3.9)],
    },
    "simple_reflector": {
        "max_depth": 1,
        # The metal plate is z = 0, x, y in [-0.5, 0.5]; tx1 below it; rx2's specular point is
        # off the plate for tx0, rx0/rx1 are behind the plate for tx1.
        "tx": [(0.2, -0.1, 1.0), (-0.3, 0.25, -0.8)],
        "rx": [(-0.3, 0.2, 0.6), (0.5, 0.6, 2.0), (2.5, 1.0, 1.0), (0.1, -0.3, -1.2)],
    },
    "floor_wall": {
        "max_depth": 2,
        # Concrete floor z = 0, x, y in [-2, 2]; brick wall x = 0, y in [-1.75, 1.75],
        # z in [0.9, 2.9]; rx2 is behind the wall.
        "tx": [(1.2, -0.6, 1.5), (0.8, 1.1, 2.2)],
        "rx": [(1.6, 0.9, 1.1), (0.5, 1.3, 2.0), (-1.2, 0.4, 1.6), (2.6, -0.4, 0.7)],
    },
    "simple_wedge": {
        "max_depth": 2,
        # Concrete faces x = 0 (y in [-30, 0]) and y = 0 (x in [0, 30]), z in [-15, 15],
        # meeting at the z axis; every TX outside the 90-degree wedge, rx4 inside it.
        "tx": [(-4.0, 3.0, 1.0), (3.0, 6.0, -2.0)],
        "rx": [(-6.0, -8.0, 2.0), (5.0, 6.0, -1.0), (-2.0, 10.0, 0.5), (10.0, 2.0, 3.0), (8.0, -5.0, 0.0)],
    },
    "box_one_screen": {
        "max_depth": 2,
        # Sionna's box with a glass screen x = 0, y in [-3, 3], z in [-0.01, 5.01] (opaque here:
        # no refraction); tx0 and rx0 west of it, the others east. Margins >= 6 cm.
        "tx": [(-3.68, -0.65, 1.7), (1.06, -1.69, 3.45)],
        "rx": [(-1.06, -2.68, 1.86), (2.6, -1.1, 3.8), (1.62, -3.77, 3.44)],
    },
}
BOXES_M = {"shoebox": ((0.0, 0.0, 0.0), (10.0, 8.0, 3.0)), "box": ((-5.0, -5.0, 0.0), (10.0, 10.0, 5.0))}
"""Closed convex rooms, ``(lower corner, size)``: their paths are checked against the image lattice."""


def sig(x: float, digits: int = 9) -> float:
    """Round to ``digits`` significant digits (Sionna computes in float32)."""
    return float(f"{float(x):.{digits}g}")


def setup(name: str):
    from sionna.rt import load_scene

    spec = SCENES[name]
    # merge_shapes=False keeps one object per PLY so that the hit shape can be named.
    scene = load_scene(str(HERE / name / f"{name}.xml"), merge_shapes=False)
    return equip(scene, spec["tx"], spec["rx"])


def equip(scene, tx_m, rx_m):
    """The carrier, one isotropic V-polarised antenna at each end, and transmitters ``tx{i}`` / receivers ``rx{i}``."""
    import mitsuba as mi
    from sionna.rt import PlanarArray, Receiver, Transmitter

    scene.frequency = FREQUENCY_HZ
    scene.tx_array = PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    scene.rx_array = PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    for i, p in enumerate(tx_m):
        scene.add(Transmitter(f"tx{i}", position=mi.Point3f(*p)))
    for i, p in enumerate(rx_m):
        scene.add(Receiver(f"rx{i}", position=mi.Point3f(*p)))
    return scene


def solver_settings(max_depth: int) -> dict:
    return dict(max_depth=max_depth, max_num_paths_per_src=MAX_NUM_PATHS_PER_SRC,
                samples_per_src=SAMPLES_PER_SRC, synthetic_array=True, los=True,
                specular_reflection=True, diffuse_reflection=False, refraction=False,
                diffraction=False, edge_diffraction=False, seed=SEED)


def extract(paths, scene) -> list[dict]:
    """Flatten Sionna's [max_depth, num_rx, num_tx, num_paths] tensors into one dict per path."""
    from scipy.constants import speed_of_light
    from sionna.rt.constants import InteractionType

    type_names = {getattr(InteractionType, k): k.lower() for k in
                  ("NONE", "SPECULAR", "DIFFUSE", "REFRACTION", "DIFFRACTION")}
    shape_names = {int(o.object_id): n for n, o in scene.objects.items()}
    valid = np.asarray(paths.valid)                      # [num_rx, num_tx, P]
    tau = np.asarray(paths.tau)                          # [num_rx, num_tx, P]
    a_re, a_im = (np.asarray(x)[:, 0, :, 0, :] for x in paths.a)  # drop the 1×1 antenna axes
    inter = np.asarray(paths.interactions)               # [D, num_rx, num_tx, P]
    objs = np.asarray(paths.objects)
    prims = np.asarray(paths.primitives)
    verts = np.asarray(paths.vertices)                   # [D, num_rx, num_tx, P, 3]
    out = []
    for rx, tx, k in zip(*np.nonzero(valid)):
        hit = [d for d in range(inter.shape[0]) if inter[d, rx, tx, k] != InteractionType.NONE]
        out.append({
            "tx": int(tx), "rx": int(rx), "order": len(hit),
            "interactions": [type_names[int(inter[d, rx, tx, k])] for d in hit],
            "objects": [shape_names[int(objs[d, rx, tx, k])] for d in hit],
            "primitives": [int(prims[d, rx, tx, k]) for d in hit],
            "vertices_m": [[sig(c, 8) for c in verts[d, rx, tx, k]] for d in hit],
            "tau_s": sig(tau[rx, tx, k]),
            "length_m": sig(tau[rx, tx, k] * speed_of_light),
            "a_re": sig(a_re[rx, tx, k]), "a_im": sig(a_im[rx, tx, k]),
        })
    out.sort(key=lambda p: (p["tx"], p["rx"], p["order"], p["length_m"]))
    return out


def path_key(p: dict) -> tuple:
    return (p["tx"], p["rx"], tuple(p["objects"]))


def lattice_check(paths: list[dict], tx_m, rx_m, max_order: int, corner_m, size_m) -> dict:
    """Compare Sionna's paths in a closed box with the closed-form image lattice of the box.

    Along an axis of length L (coordinates from the box's lower corner) the image of index
    n is ``n·L + t`` for even n and ``(n + 1)·L − t`` for odd n, reached after |n|
    reflections; in a convex box every lattice image with |n_x| + |n_y| + |n_z| ≤ max_order
    is a valid specular path.
    """
    size = np.asarray(size_m, dtype=np.float64)
    corner = np.asarray(corner_m, dtype=np.float64)
    span = range(-max_order, max_order + 1)
    lattice = np.array([n for n in itertools.product(span, repeat=3)
                        if sum(map(abs, n)) <= max_order])           # (M, 3)
    missing, errors = [], []
    for ti, ri in itertools.product(range(len(tx_m)), range(len(rx_m))):
        t, r = np.asarray(tx_m[ti]) - corner, np.asarray(rx_m[ri]) - corner
        images = np.where(lattice % 2 == 0, lattice * size + t, (lattice + 1) * size - t)
        expected = np.linalg.norm(images - r, axis=1)
        got = np.array(sorted(p["length_m"] for p in paths if (p["tx"], p["rx"]) == (ti, ri)))
        for n, length in zip(lattice, expected):
            err = np.min(np.abs(got - length)) if got.size else np.inf
            if err > 1e-4 * length:
                missing.append({"tx": ti, "rx": ri, "order": int(np.abs(n).sum()),
                                "image_index": n.tolist(), "length_m": sig(length)})
            else:
                errors.append(err)
    return {"expected_paths": len(lattice) * len(tx_m) * len(rx_m),
            "expected_per_pair_by_order": {str(o): int((np.abs(lattice).sum(1) == o).sum())
                                           for o in range(max_order + 1)},
            "missing": missing,
            "max_abs_length_error_m": sig(max(errors) if errors else 0.0, 4)}


def run_scene(name: str) -> dict:
    import drjit as dr
    import mitsuba as mi
    import sionna.rt
    from scipy.constants import speed_of_light
    from sionna.rt import PathSolver

    spec = SCENES[name]
    scene = setup(name)
    solver = PathSolver(deterministic=True)
    runs = {}
    for depth in range(spec["max_depth"] + 1):
        runs[depth] = extract(solver(scene, **solver_settings(depth)), scene)
    deepest = runs[spec["max_depth"]]
    counts = {str(d): {str(o): sum(p["order"] == o for p in r) for o in range(d + 1)}
              for d, r in runs.items()}
    deep_keys = {path_key(p): p["order"] for p in deepest}
    nested = all({path_key(p) for p in r} == {k for k, o in deep_keys.items() if o <= d}
                 for d, r in runs.items())
    materials = {}
    for obj in scene.objects.values():
        rm = obj.radio_material
        materials[rm.name] = {"itu_type": rm.itu_type,
                              "relative_permittivity": sig(rm.relative_permittivity[0], 7),
                              "conductivity_s_m": sig(rm.conductivity[0], 7),
                              "thickness_m": sig(rm.thickness[0], 7)}
    header = {
        "scene": name,
        "scene_xml": f"{name}/{name}.xml",
        "generator": "tests/data/sionna/make_reference.py",
        "sionna_rt_version": sionna.rt.__version__,
        "mitsuba_version": mi.__version__,
        "drjit_version": dr.__version__,
        "variant": mi.variant(),
        "frequency_hz": FREQUENCY_HZ,
        "wavelength_m": sig(speed_of_light / FREQUENCY_HZ),
        "speed_of_light_m_s": speed_of_light,
        "solver": {"class": "PathSolver", "deterministic": True,
                   **solver_settings(spec["max_depth"]),
                   "max_depth_runs": list(range(spec["max_depth"] + 1))},
        "antennas": {"tx_array": "PlanarArray(num_rows=1, num_cols=1, pattern='iso', "
                                 "polarization='V')",
                     "rx_array": "PlanarArray(num_rows=1, num_cols=1, pattern='iso', "
                                 "polarization='V')",
                     "orientation_rad": [0.0, 0.0, 0.0]},
        "a_convention": "a = lambda/(4*pi*L) * f_rx^H (prod Jones) f_tx; excludes exp(-j*2*pi*f*tau)",
        "materials": dict(sorted(materials.items())),
        "shape_material": {n: o.radio_material.name for n, o in sorted(scene.objects.items())},
        "tx_positions_m": [list(p) for p in spec["tx"]],
        "rx_positions_m": [list(p) for p in spec["rx"]],
        "counts_by_max_depth": counts,
        "shallower_runs_match_deepest": bool(nested),
    }
    if name in BOXES_M:
        header["lattice_check"] = lattice_check(deepest, spec["tx"], spec["rx"],
                                                spec["max_depth"], *BOXES_M[name])
    return {"header": header, "paths": deepest}


def main() -> None:
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        sys.exit("set DRJIT_LIBLLVM_PATH to libLLVM 19 (see this file's docstring)")
    import mitsuba as mi
    mi.set_variant(VARIANT)
    for name in sys.argv[1:] or SCENES:
        result = run_scene(name)
        out = HERE / f"reference_{name}.json"
        out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
        h = result["header"]
        print(f"{name}: {len(result['paths'])} paths, counts {h['counts_by_max_depth']}, "
              f"nested={h['shallower_runs_match_deepest']}, {out.stat().st_size / 1e3:.0f} kB")
        if "lattice_check" in h:
            lc = h["lattice_check"]
            print(f"  lattice: expected {lc['expected_paths']}, missing {len(lc['missing'])}, "
                  f"max length error {lc['max_abs_length_error_m']} m")


if __name__ == "__main__":
    main()
