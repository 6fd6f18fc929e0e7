"""Make ``<map>.npz``: the propagation paths NVIDIA Sionna RT 2.2 finds along raytrack's walks.

These files are the *other simulator's* world for ``benchmarks/bench_sionna_logs.py``: the
trackers keep raytrack's map, while the channel every measurement comes from is Sionna RT's
— its shooting-and-bouncing path search, its ITU-R P.2040 slab coefficients, its UTD
diffraction, and its thin-surface refraction (a straight ray with no delay inside a wall,
where raytrack adds the slab's group delay). Sionna is not a dependency of raytrack and is
never imported by the benchmark; the files are checked in. To regenerate::

    python3 -m venv /tmp/sionna-venv && /tmp/sionna-venv/bin/pip install 'sionna-rt==2.2.*'
    apt-get install -y libllvm19   # Dr.Jit's LLVM backend; LLVM 15 aborts on "fmaximum"
    export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so
    python benchmarks/data/sionna/make_logs.py --sionna-python /tmp/sionna-venv/bin/python [MAP ...]

Run with raytrack's Python, the script writes each map's scene as Mitsuba XML (one PLY per
part, ``raytrack.io.save_mitsuba_xml``) and the walk's positions into a temporary folder, then
runs itself under ``--sionna-python`` with ``--trace`` (that stage needs only numpy and Sionna).

Scene conversion: thin parts (glass panes, floor, ceiling) keep their thickness. Sionna RT
treats every triangle as a thin slab, so each face of a *solid* wall gets half the wall's
thickness: a ray through the wall crosses two faces, and their slabs add up to the wall.

Solver: ``PathSolver`` (deterministic, seed 42) at the map's carrier with line of sight,
specular reflection, refraction and diffraction (wedges, not free edges) up to
``max_depth`` interactions, isotropic V-polarised antennas, ``synthetic_array=True``. Each
anchor is a transmitter and each walk position a receiver (the channel is reciprocal).

Layout (flat arrays over the paths, numpy ``.npz``, float32 as Sionna computes):
``time_s (T,)``, ``position_m (T, 3)`` and ``velocity_m_s (T, 3)`` (the truth), ``anchor_ids (M,)``, ``anchors_m (M, 3)``,
``epoch (N,)`` and ``anchor (N,)`` index of every path, ``tau_s (N,)``, ``a_re``/``a_im (N,)``
(Sionna's ``a``, without e^{-j2πfτ}), ``num_reflections``, ``num_refractions``,
``num_diffractions (N,)`` (the paths within :data:`KEEP_DB` of their link's strongest), and ``header`` (JSON: versions, solver settings, materials as
Sionna evaluated them, timings).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
MAPS = {"office": 4, "lcorridor": 4, "shoebox": 4}
"""Bundled map -> Sionna ``max_depth`` (interactions; a solid wall costs two refractions)."""
SECONDS, RATE_HZ, SEED = 30.0, 10.0, 42
SAMPLES_PER_SRC = 300_000
KEEP_DB = 50.0
"""Paths more than this below their link's strongest are dropped: a detector that searches
12 dB below the peak (and a noise floor 13 dB above the noise) never sees them."""
MAX_NUM_PATHS_PER_SRC = 2_000_000


# ----------------------------------------------------------------------------- raytrack side

def write_inputs(name: str, folder: Path, seconds: float = SECONDS) -> dict:
    """The map as Sionna's scene (solid faces at half thickness) and the walk, into ``folder``."""
    sys.path.insert(0, str(ROOT))
    import xml.etree.ElementTree as ET

    from raytrack.geometry.floorplan import floor_plan
    from raytrack.io import load_building, save_mitsuba_xml
    from raytrack.simulation.scenario import ScenarioConfig, make_truth

    building = load_building(name)
    plan = floor_plan(building)
    cfg = ScenarioConfig(seconds=seconds, rate_hz=RATE_HZ, seed=0)
    truth = make_truth(building, plan, cfg, np.random.default_rng(0))
    xml = save_mitsuba_xml(building, folder / f"{name}.xml")
    s = building.surfaces
    solid = {building.materials[int(k)].name + f"@{building.materials[int(k)].thickness_m!r}"
             for k in np.unique(s.material_index[~s.two_sided])}
    tree = ET.parse(xml)
    halved = []
    for bsdf in tree.getroot().iter("bsdf"):
        name_el = bsdf.find("string[@name='type']")
        thick = bsdf.find("float[@name='thickness']")
        key = (name_el.get("value") if name_el is not None else bsdf.get("id")) + f"@{float(thick.get('value'))!r}"
        if key in solid:
            thick.set("value", repr(float(thick.get("value")) / 2))
            halved.append(bsdf.get("id"))
    tree.write(xml, encoding="utf-8", xml_declaration=True)
    inputs = {"xml": str(xml), "frequency_hz": building.frequency_hz, "max_depth": MAPS[name],
              "anchor_ids": [a.id for a in building.anchors],
              "anchors_m": building.anchor_positions_m().tolist(), "positions_m": truth.position_m.tolist(),
              "velocity_m_s": truth.velocity_m_s.tolist(),
              "time_s": truth.time_s.tolist(), "trajectory": truth.name, "halved_bsdfs": halved}
    (folder / "inputs.json").write_text(json.dumps(inputs))
    return inputs


# ----------------------------------------------------------------------------- Sionna side

def trace(folder: Path) -> None:
    """Run Sionna RT on ``folder/inputs.json``; write ``folder/paths.npz``."""
    import drjit as dr
    import mitsuba as mi
    import sionna.rt
    from sionna.rt import PathSolver, PlanarArray, Receiver, Transmitter, load_scene
    from sionna.rt.constants import InteractionType

    inputs = json.loads((folder / "inputs.json").read_text())
    scene = load_scene(inputs["xml"], merge_shapes=False)
    scene.frequency = inputs["frequency_hz"]
    scene.tx_array = PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    scene.rx_array = PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    for i, p in enumerate(inputs["anchors_m"]):
        scene.add(Transmitter(f"tx{i}", position=mi.Point3f(*p)))
    for i, p in enumerate(inputs["positions_m"]):
        scene.add(Receiver(f"rx{i}", position=mi.Point3f(*p)))
    settings = dict(max_depth=inputs["max_depth"], max_num_paths_per_src=MAX_NUM_PATHS_PER_SRC,
                    samples_per_src=SAMPLES_PER_SRC, synthetic_array=True, los=True, specular_reflection=True,
                    diffuse_reflection=False, refraction=True, diffraction=True, edge_diffraction=False, seed=SEED)
    solver = PathSolver()
    t0 = time.perf_counter()
    paths = solver(scene, **settings)
    valid = np.asarray(paths.valid)                                  # [num_rx, num_tx, P]
    call_s = time.perf_counter() - t0  # includes Dr.Jit's compilation (a few s)
    tau = np.asarray(paths.tau)
    a_re, a_im = (np.asarray(x)[:, 0, :, 0, :] for x in paths.a)    # drop the 1 x 1 antenna axes
    inter = np.asarray(paths.interactions)                           # [D, num_rx, num_tx, P]
    rx, tx, k = np.nonzero(valid)
    kinds = inter[:, rx, tx, k]
    materials = {}
    for obj in scene.objects.values():
        rm = obj.radio_material
        materials[rm.name] = {"itu_type": rm.itu_type, "relative_permittivity": float(rm.relative_permittivity[0]),
                              "conductivity_s_m": float(rm.conductivity[0]), "thickness_m": float(rm.thickness[0])}
    header = {
        "versions": {"sionna-rt": sionna.rt.__version__, "mitsuba": mi.__version__, "drjit": dr.__version__},
        "variant": mi.variant(), "frequency_hz": inputs["frequency_hz"], "solver": settings,
        "antennas": "iso, V, 1 x 1 at TX and RX", "materials": materials, "halved_bsdfs": inputs["halved_bsdfs"],
        "trajectory": inputs["trajectory"], "call_s": round(call_s, 1),
        "num_paths": int(len(rx)),
    }
    np.savez_compressed(
        folder / "paths.npz", epoch=rx.astype(np.int32), anchor=tx.astype(np.int8),
        tau_s=tau[rx, tx, k].astype(np.float32), a_re=a_re[rx, tx, k].astype(np.float32),
        a_im=a_im[rx, tx, k].astype(np.float32),
        num_reflections=(kinds == InteractionType.SPECULAR).sum(0).astype(np.int8),
        num_refractions=(kinds == InteractionType.REFRACTION).sum(0).astype(np.int8),
        num_diffractions=(kinds == InteractionType.DIFFRACTION).sum(0).astype(np.int8),
        header=np.array(json.dumps(header)))


def prune(paths: dict, keep_db: float = KEEP_DB) -> dict:
    """Only the paths within ``keep_db`` of their link's strongest (``paths`` as in ``paths.npz``)."""
    power = paths["a_re"].astype(np.float64) ** 2 + paths["a_im"].astype(np.float64) ** 2
    link = paths["epoch"].astype(np.int64) * 256 + paths["anchor"].astype(np.int64)
    _, inverse = np.unique(link, return_inverse=True)
    strongest = np.zeros(inverse.max() + 1 if len(inverse) else 0)
    np.maximum.at(strongest, inverse, power)
    keep = power >= strongest[inverse] * 10.0 ** (-keep_db / 10.0)
    return {k: v[keep] for k, v in paths.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("maps", nargs="*", default=list(MAPS))
    ap.add_argument("--sionna-python", help="the Python of a venv with sionna-rt 2.2")
    ap.add_argument("--seconds", type=float, default=SECONDS, help="walk length (default %(default)s)")
    ap.add_argument("--max-depth", type=int, help="override the map's max_depth")
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: beside this script)")
    ap.add_argument("--trace", metavar="FOLDER", help=argparse.SUPPRESS)  # the Sionna stage
    args = ap.parse_args()
    if args.trace:
        trace(Path(args.trace))
        return
    if not args.sionna_python:
        ap.error("--sionna-python is required")
    for name in args.maps:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            inputs = write_inputs(name, folder, args.seconds)
            if args.max_depth is not None:
                inputs["max_depth"] = args.max_depth
                (folder / "inputs.json").write_text(json.dumps(inputs))
            subprocess.run([args.sionna_python, __file__, "--trace", tmp], check=True, env=dict(os.environ))
            got = dict(np.load(folder / "paths.npz"))
            header = json.loads(str(got.pop("header")))
            got = prune(got)
            header.update(map=name, kept_within_db=KEEP_DB, num_paths_kept=int(len(got["tau_s"])))
            out = args.out / f"{name}.npz"
            tmp_out = out.with_suffix(".tmp.npz")
            np.savez_compressed(tmp_out, time_s=np.asarray(inputs["time_s"]),
                                position_m=np.asarray(inputs["positions_m"]),
                                velocity_m_s=np.asarray(inputs["velocity_m_s"]),
                                anchor_ids=np.asarray(inputs["anchor_ids"]),
                                anchors_m=np.asarray(inputs["anchors_m"]), header=np.array(json.dumps(header)), **got)
            os.replace(tmp_out, out)
            print(f"{name}: {header['num_paths']} paths ({header['num_paths_kept']} kept) in {header['call_s']} s -> {out} "
                  f"({out.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
