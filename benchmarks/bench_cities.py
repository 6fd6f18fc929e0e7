"""Sionna RT's city scenes: raytrack's first call for a new TX against Sionna RT's warm call.

    python benchmarks/bench_cities.py [--cities etoile munich] [--repeats 3] [--rays N] [--sionna-python PY]

Per city (tests/data/sionna/city_<city>.npz, reference_<city>.json: 1 TX, 12 street RX,
etoile at order 3, munich at order 2; see make_city_reference.py), in fresh processes:

* scene: loading the Mitsuba XML, and building the trace scene once into a private
  cache folder (``tracing.scenecache``);
* first call: a new process loads the building and the cached scene, then times
  ``Tracer.trace`` for the TX (its image tree built from nothing, the compiled kernels
  loaded from numba's cache), the same call again (warm: the tree cached), and a call for
  a TX 0.7 m away (a new TX in a process that has traced before). Peak memory is that
  process's maximum resident set size.
  Repeated ``--repeats`` times; medians reported;
* the path set against Sionna's (missing / extra per (receiver, objects met)), the
  completeness record, and Sionna's warm time as the fixture's header recorded it (on
  the machine and load it names), or, with ``--sionna-python``, as measured right after
  raytrack's runs on this machine (median of 3 warm calls after a compiling one).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data" / "sionna"
ORDERS = {"etoile": 3, "munich": 2}


def _child(city: str, folder: Path, rays: int | None) -> dict:
    """One measurement (runs in its own process): load, cached scene, first and warm trace."""
    sys.path.insert(0, str(DATA))
    from make_city_reference import unpack

    import raytrack.tracing.proposals as proposals
    from raytrack.io import load_building
    from raytrack.tracing import TraceConfig, Tracer
    from raytrack.tracing.scenecache import cached_trace_scene

    if rays is not None:
        proposals.RAYS = rays
    xml = folder / "scene" / f"{city}.xml"
    if not xml.exists():
        unpack(DATA / f"city_{city}.npz", folder / "scene")
    out: dict = {}
    t0 = time.perf_counter()
    building = load_building(xml)
    out["load_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    scene, out["scene_status"] = cached_trace_scene(building, folder / "cache")
    out["scene_s"] = time.perf_counter() - t0
    ref = json.loads((DATA / f"reference_{city}.json").read_text())
    h = ref["header"]
    tx, rx = np.array(h["tx_positions_m"][0]), np.array(h["rx_positions_m"])
    tracer = Tracer(building, TraceConfig(max_order=ORDERS[city], transmission="none"), scene=scene)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        paths = tracer.trace(tx, rx)
        out["first_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        tracer.trace(tx, rx)
        out["warm_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()  # another TX in this process: its tree from nothing, the kernels loaded
        tracer.trace(tx + np.array([0.5, 0.5, 0.0]), rx)
        out["new_tx_s"] = time.perf_counter() - t0
    out["rss_before_trace_mb"] = rss_before
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report = tracer.completeness(tx, rx)
    out["completeness"] = report.describe()
    part = [building.part_names[int(i)] for i in building.surfaces.part_index]
    expected, got = defaultdict(int), defaultdict(int)
    for p in ref["paths"]:
        expected[(p["rx"], tuple(p["objects"]))] += 1
    for i in range(len(paths)):
        k = int(paths.order[i])
        got[(int(paths.rx_index[i]), tuple(part[int(s)] for s in paths.surface[i, :k]))] += 1
    out["paths"] = len(paths)
    out["by_order"] = np.bincount(paths.order, minlength=ORDERS[city] + 1).tolist()
    out["sionna_paths"] = len(ref["paths"])
    out["sionna_by_order"] = [h["counts_by_order"][str(k)] for k in range(ORDERS[city] + 1)]
    out["missing"] = sum(max(n - got.get(k, 0), 0) for k, n in expected.items())
    out["extra"] = [[k[0], list(k[1]), n - expected.get(k, 0)] for k, n in got.items() if n > expected.get(k, 0)]
    out["sionna_timing"] = h["timing"]
    return out


def _run(city: str, folder: Path, rays: int | None) -> dict:
    cmd = [sys.executable, __file__, "--child", city, "--folder", str(folder)]
    if rays is not None:
        cmd += ["--rays", str(rays)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cities", nargs="+", default=list(ORDERS), choices=list(ORDERS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rays", type=int, default=None, help="rays proposing sampled orders (default: the module's)")
    ap.add_argument("--sionna-python", help="a Python with Sionna RT 2.2: time its warm call here too, same load "
                    "(needs DRJIT_LIBLLVM_PATH, see make_city_reference.py)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--folder", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.child, Path(args.folder), args.rays)))
        return
    print(f"cpus {os.cpu_count()}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for city in args.cities:
        with tempfile.TemporaryDirectory() as tmp:
            build = _run(city, Path(tmp), args.rays)  # builds and caches the scene
            runs = [_run(city, Path(tmp), args.rays) for _ in range(args.repeats)]
        med = {k: float(np.median([r[k] for r in runs])) for k in ("load_s", "scene_s", "first_s", "warm_s", "new_tx_s",
                                                                   "peak_rss_mb", "rss_before_trace_mb")}
        r, s = runs[-1], runs[-1]["sionna_timing"]
        if args.sionna_python:  # Sionna now, between raytrack's runs' load and the next city's
            done = subprocess.run([args.sionna_python, str(DATA / "make_city_reference.py"), "timing", city],
                                  capture_output=True, text=True, check=True)
            s = json.loads(done.stdout.strip().splitlines()[-1])
            s["load_average"] = f"{s['load_average']} (measured now)"
        print(f"\n{city} (order {ORDERS[city]}, 1 TX x 12 RX)")
        print(f"  load XML {med['load_s']:.1f} s; scene build {build['scene_s']:.1f} s "
              f"(peak {build['peak_rss_mb']:.0f} MB), cached {med['scene_s']:.1f} s")
        firsts = ", ".join(f"{x['first_s']:.2f}" for x in runs)
        print(f"  first call for a new TX {med['first_s']:.2f} s in a new process (runs {firsts}), "
              f"{med['new_tx_s']:.2f} s for a second TX in it, warm {med['warm_s']:.2f} s, "
              f"peak RSS {med['peak_rss_mb']:.0f} MB ({med['rss_before_trace_mb']:.0f} MB before the trace)")
        print(f"  Sionna RT warm {s['warm_s']:.2f} s (runs {s['warm_runs_s']}), first {s['first_call_s']:.1f} s; "
              f"recorded on {s['cpu_count']} CPUs at load {s['load_average']}")
        print(f"  speed-up over Sionna warm: {s['warm_s'] / med['first_s']:.1f}x")
        print(f"  paths {r['paths']} {r['by_order']} vs Sionna {r['sionna_paths']} {r['sionna_by_order']}: "
              f"missing {r['missing']}, extra {sum(e[2] for e in r['extra'])} {r['extra']}")
        print("  " + r["completeness"].replace("\n", "\n  "))


if __name__ == "__main__":
    main()
