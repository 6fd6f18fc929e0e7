"""Sionna RT's city scenes (``etoile``, ``munich``): a compact copy and the specular paths Sionna finds.

Two steps, both documenting how the checked-in files were made::

    python tests/data/sionna/make_city_reference.py pack SIONNA_SCENES_DIR   # numpy only
    export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so
    /tmp/sionna-venv/bin/python tests/data/sionna/make_city_reference.py reference [CITY ...]
    /tmp/sionna-venv/bin/python tests/data/sionna/make_city_reference.py timing [CITY ...]  # times only

``pack`` reads ``SIONNA_SCENES_DIR/<city>/<city>.xml`` and its binary PLY meshes (the
``sionna-rt`` 2.2.0 wheel's ``sionna/rt/scenes``) and writes ``city_<city>.npz``: the XML text,
and per shape its PLY file name, float32 vertices and int32 triangles, exactly as stored, so
:func:`unpack` writes back a scene folder that loads to the same geometry (the PLY files of
munich take 11 MB; the archive under 2 MB). ``reference`` runs Sionna RT on that unpacked
copy (``merge_shapes=False``, so the hit shape can be named) and writes
``reference_<city>.json`` in the layout of ``make_reference.py`` (compact JSON), with the
time of Sionna's first and warm calls in the header.

TX and RX positions were picked in the streets (``pick`` below): open sky above, no wall
within 3 m horizontally, the ground within 5 m below; the RX 30–250 m from the TX at
1.5 m, the TX at 3 m. Settings as make_reference.py: line of sight and specular
reflection only, isotropic V-polarised antennas, ``synthetic_array=True``, 6.5 GHz,
``samples_per_src`` Sionna's default 10^6, ``max_num_paths_per_src`` raised to 4·10^6 so
hash collisions lose no candidates.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CITIES = {
    "etoile": {
        "max_depth": 3,
        "tx": [(-151.88, 151.67, 3.0)],
        "rx": [(-239.26, 197.36, 1.5), (-330.39, 266.22, 1.5), (-342.06, 105.2, 1.5), (-200.69, 185.69, 1.5),
               (-157.66, 226.21, 1.5), (-189.99, -86.87, 1.5), (-176.95, 298.62, 1.5), (-87.7, 139.4, 1.5),
               (-44.73, 247.18, 1.5), (-123.99, -13.15, 1.5), (-8.78, 69.81, 1.5), (-189.97, 144.75, 1.5)],
    },
    "munich": {
        "max_depth": 2,
        "tx": [(39.92, 94.89, 3.0)],
        "rx": [(130.22, 219.27, 1.5), (-42.47, 3.55, 1.5), (-65.93, 87.52, 1.5), (-6.31, -30.46, 1.5),
               (95.57, 45.48, 1.5), (-103.08, 190.06, 1.5), (-163.38, 178.08, 1.5), (70.47, 236.66, 1.5),
               (90.55, 107.42, 1.5), (155.96, -100.8, 1.5), (55.89, -64.57, 1.5), (68.32, 156.45, 1.5)],
    },
}
MAX_NUM_PATHS_PER_SRC = 4_000_000
SAMPLES_PER_SRC = 1_000_000
WARM_REPEATS = 3


def _read_ply(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(n, 3) float32`` and triangles ``(f, 3) int32`` of Sionna's binary PLY
    (float vertex properties ``x, y, z`` first, texture coordinates ``u, v`` after them in
    some files (dropped: no radio quantity reads them); ``list uchar int vertex_indices``,
    all triangles)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").split("\n")
    counts = {ln.split()[1]: int(ln.split()[2]) for ln in header if ln.startswith("element")}
    props = [ln for ln in header if ln.startswith("property")]
    per_vertex = len(props) - 1
    assert props[:3] == ["property float x", "property float y", "property float z"], props
    assert all(p.startswith("property float ") for p in props[3:-1]), props
    assert props[-1] == "property list uchar int vertex_indices", props
    nv, nf = counts["vertex"], counts["face"]
    verts = np.frombuffer(data, dtype="<f4", count=per_vertex * nv, offset=end).reshape(nv, per_vertex)[:, :3]
    faces = np.frombuffer(data, dtype=np.dtype([("n", "u1"), ("i", "<i4", 3)]), count=nf,
                          offset=end + 4 * per_vertex * nv)
    assert np.all(faces["n"] == 3), f"{path}: not all faces are triangles"
    return verts.copy(), faces["i"].astype(np.int32)


def _write_ply(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(verts)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(faces)}\n"
            "property list uchar int vertex_indices\nend_header\n").encode("ascii")
    rec = np.zeros(len(faces), dtype=np.dtype([("n", "u1"), ("i", "<i4", 3)]))
    rec["n"], rec["i"] = 3, faces
    path.write_bytes(head + np.ascontiguousarray(verts, dtype="<f4").tobytes() + rec.tobytes())


def pack(scenes_dir: Path, city: str) -> Path:
    """Write ``city_<city>.npz`` from Sionna's scene folder."""
    import xml.etree.ElementTree as ET

    folder = scenes_dir / city
    xml_text = (folder / f"{city}.xml").read_text(encoding="utf-8")
    files = [e.get("value") for e in ET.fromstring(xml_text).iter("string") if e.get("name") == "filename"]
    verts, faces, nv, nf = [], [], [], []
    for f in files:
        v, t = _read_ply(folder / f)
        verts.append(v)
        faces.append(t)
        nv.append(len(v))
        nf.append(len(t))
    out = HERE / f"city_{city}.npz"
    np.savez_compressed(out, xml=np.str_(xml_text), files=np.array(files), vertex_count=np.array(nv, np.int64),
                        face_count=np.array(nf, np.int64), vertices=np.concatenate(verts),
                        faces=np.concatenate(faces))
    return out


def unpack(npz: Path, folder: Path) -> Path:
    """Write the scene stored by :func:`pack` into ``folder``; returns its XML file."""
    with np.load(npz, allow_pickle=False) as z:
        files, nv, nf = z["files"], z["vertex_count"], z["face_count"]
        verts, faces, xml_text = z["vertices"], z["faces"], str(z["xml"])
    city = Path(npz).stem.removeprefix("city_")
    v0 = np.concatenate([[0], np.cumsum(nv)])
    f0 = np.concatenate([[0], np.cumsum(nf)])
    for i, f in enumerate(files):
        path = folder / str(f)
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_ply(path, verts[v0[i]:v0[i + 1]], faces[f0[i]:f0[i + 1]])
    xml = folder / f"{city}.xml"
    xml.write_text(xml_text, encoding="utf-8")
    return xml


def pick(xml: Path, n_rx: int, seed: int) -> dict:  # pragma: no cover - how the positions were chosen
    """Street-level TX and RX: open sky, no wall within 3 m horizontally, ground within 5 m below."""
    from raytrack.io import load_building
    from raytrack.tracing.scene import occlusion_parts

    b = load_building(xml)
    center, emb, _ = occlusion_parts(b)
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(b.bounds_m)
    dirs = np.array([(0, 0, 1.0)] + [(np.cos(a), np.sin(a), 0) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)])

    def free(p):
        up = emb.run(np.repeat(p[None] - center, 9, 0).astype(np.float32), dirs.astype(np.float32),
                     dists=np.array([1e4] + [3.0] * 8, np.float32))
        down = emb.run((p - center)[None].astype(np.float32), np.array([[0, 0, -1.0]], np.float32),
                       dists=np.array([5.0], np.float32))
        return bool(np.all(up < 0) and down[0] >= 0)

    tx = None
    while tx is None:
        c = np.array([*rng.uniform(lo[:2] * 0.5, hi[:2] * 0.5), 3.0])
        tx = c if free(c) else None
    rx = []
    while len(rx) < n_rx:
        r, a = rng.uniform(30, 250), rng.uniform(0, 2 * np.pi)
        p = tx + np.array([r * np.cos(a), r * np.sin(a), 0.0])
        p[2] = 1.5
        if np.all(p > lo) and np.all(p < hi) and free(p):
            rx.append(p)
    return {"tx": [tx.round(2).tolist()], "rx": [p.round(2).tolist() for p in rx]}


def reference(city: str, write: bool = True) -> Path | dict:
    """Write ``reference_<city>.json`` (or, with ``write=False``, only return Sionna's call times)."""
    import drjit as dr
    import mitsuba as mi
    import sionna.rt
    from scipy.constants import speed_of_light
    from sionna.rt import PathSolver, load_scene

    sys.path.insert(0, str(HERE))
    from make_reference import FREQUENCY_HZ, SEED, equip, extract, sig

    spec = CITIES[city]
    with tempfile.TemporaryDirectory() as tmp:
        xml = unpack(HERE / f"city_{city}.npz", Path(tmp))
        scene = load_scene(str(xml), merge_shapes=False)
    equip(scene, spec["tx"], spec["rx"])
    settings = dict(max_depth=spec["max_depth"], max_num_paths_per_src=MAX_NUM_PATHS_PER_SRC,
                    samples_per_src=SAMPLES_PER_SRC, synthetic_array=True, los=True, specular_reflection=True,
                    diffuse_reflection=False, refraction=False, diffraction=False, edge_diffraction=False, seed=SEED)
    solver = PathSolver(deterministic=True)
    times = []
    for _ in range(1 + WARM_REPEATS):  # the first call compiles its kernels
        t0 = time.perf_counter()
        paths = solver(scene, **settings)
        dr.eval(paths.a, paths.tau, paths.valid, paths.vertices)
        dr.sync_thread()
        times.append(time.perf_counter() - t0)
    timing = {"first_call_s": round(times[0], 3), "warm_s": round(float(np.median(times[1:])), 3),
              "warm_runs_s": [round(t, 3) for t in times[1:]], "cpu_count": os.cpu_count(),
              "load_average": [round(x, 2) for x in os.getloadavg()],
              "what": "PathSolver call on the loaded scene, all receivers, until its outputs are evaluated"}
    if not write:
        return timing
    found = extract(paths, scene)
    materials = {o.radio_material.name: {"itu_type": o.radio_material.itu_type,
                                         "relative_permittivity": sig(o.radio_material.relative_permittivity[0], 7),
                                         "conductivity_s_m": sig(o.radio_material.conductivity[0], 7),
                                         "thickness_m": sig(o.radio_material.thickness[0], 7)}
                 for o in scene.objects.values()}
    header = {
        "scene": city, "scene_npz": f"city_{city}.npz", "generator": "tests/data/sionna/make_city_reference.py",
        "sionna_rt_version": sionna.rt.__version__, "mitsuba_version": mi.__version__,
        "drjit_version": dr.__version__, "variant": mi.variant(), "frequency_hz": FREQUENCY_HZ,
        "wavelength_m": sig(speed_of_light / FREQUENCY_HZ), "speed_of_light_m_s": speed_of_light,
        "solver": {"class": "PathSolver", "deterministic": True, **settings},
        "materials": dict(sorted(materials.items())),
        "tx_positions_m": [list(p) for p in spec["tx"]], "rx_positions_m": [list(p) for p in spec["rx"]],
        "counts_by_order": {str(o): sum(p["order"] == o for p in found) for o in range(spec["max_depth"] + 1)},
        "timing": timing,
    }
    out = HERE / f"reference_{city}.json"
    out.write_text(json.dumps({"header": header, "paths": found}, separators=(",", ":")) + "\n", encoding="utf-8")
    return out


def main() -> None:
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "pack":
        for city in args[1:] or CITIES:
            out = pack(Path(args[0]), city)
            print(f"{out.name}: {out.stat().st_size / 1e6:.2f} MB")
    elif cmd in ("reference", "timing"):
        if "DRJIT_LIBLLVM_PATH" not in os.environ:
            sys.exit("set DRJIT_LIBLLVM_PATH to libLLVM 19 (see make_reference.py)")
        import mitsuba as mi
        mi.set_variant("llvm_ad_mono_polarized")
        for city in args or CITIES:
            if cmd == "timing":  # Sionna's call times now, as one JSON line (benchmarks/bench_cities.py)
                print(json.dumps({"city": city, **reference(city, write=False)}))
                continue
            out = reference(city)
            h = json.loads(out.read_text())["header"]
            print(f"{city}: counts {h['counts_by_order']}, timing {h['timing']}, {out.stat().st_size / 1e6:.2f} MB")
    else:
        sys.exit(f"unknown command {cmd!r}: pack, reference or timing")


if __name__ == "__main__":
    main()
