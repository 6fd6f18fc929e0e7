"""Tracer throughput: 1 TX × N RX on the bundled maps, valid paths per second.

    python benchmarks/bench_trace.py [--rx 1000] [--repeats 3] [--maps shoebox office mall office_furnished]

Receivers are drawn uniformly in each map's free space at the tracking height (seeded);
the TX is the map's first anchor. Reports the time to build the tracer's per-building
scene, the median over repeats of a warm tracer (image tree cached: it depends only on
the TX and the map), the cold first call, and the peak traced memory of a warm call
(tracemalloc sees numpy's allocations). ``office_furnished`` (the office with ~22 k
triangles of furniture, not bundled) is generated into the cache folder on first use
by ``maps/build_maps.py``; it is left out of the default set.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

from raytrack.geometry.floorplan import floor_plan, free_space_points
from raytrack.io import load_building
from raytrack.tracing import Tracer, TraceConfig

CASES = {"shoebox": (2, 3), "office": (2, 3), "mall": (2, 3)}
GENERATED = {"office_furnished": (1, 2)}


def map_source(name: str):
    """A bundled map's name, or the path of a generated one (built on first use)."""
    if name not in GENERATED:
        return name
    script = Path(__file__).resolve().parent.parent / "maps" / "build_maps.py"
    spec = importlib.util.spec_from_file_location("build_maps", script)
    module = importlib.util.module_from_spec(spec)
    sys.modules["build_maps"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module.furnished_path(0)


def receivers(building, n: int, rng: np.random.Generator) -> np.ndarray:
    xy = free_space_points(floor_plan(building), n, rng, clearance_m=0.05)
    return np.column_stack([xy, np.full(n, building.tracking_height_m)])


def bench(name: str, order: int, n_rx: int, repeats: int, rng: np.random.Generator) -> dict:
    building = load_building(map_source(name))
    rx = receivers(building, n_rx, rng)
    tx = building.anchors[0].position_m
    t0 = time.perf_counter()
    tracer = Tracer(building, TraceConfig(max_order=order))
    scene = time.perf_counter() - t0
    t0 = time.perf_counter()
    tracer.trace(tx, rx)
    cold = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        paths = tracer.trace(tx, rx)
        times.append(time.perf_counter() - t0)
    tracemalloc.start()
    tracer.trace(tx, rx)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    med = float(np.median(times))
    return {
        "map": name, "order": order, "rx": n_rx, "surfaces": len(building.surfaces),
        "images": tracer.image_tree(tx, order).count, "paths": len(paths),
        "scene_s": scene, "median_s": med, "cold_s": cold, "paths_per_s": len(paths) / med, "s_per_rx": med / n_rx,
        "peak_mib": peak / 2**20,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rx", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--maps", nargs="*", default=list(CASES), choices=[*CASES, *GENERATED])
    ap.add_argument("--orders", nargs="*", type=int, default=None, help="reflection orders (default per map)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(7)
    rows = [bench(m, k, args.rx, args.repeats, rng) for m in args.maps for k in (args.orders or {**CASES, **GENERATED}[m])]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{'map':<17}{'K':>2}{'surf':>6}{'images':>9}{'paths':>9}{'scene s':>9}{'median s':>10}{'cold s':>9}"
          f"{'paths/s':>10}{'ms/rx':>8}{'peak MiB':>10}")
    for r in rows:
        print(f"{r['map']:<17}{r['order']:>2}{r['surfaces']:>6}{r['images']:>9}{r['paths']:>9}{r['scene_s']:>9.3f}"
              f"{r['median_s']:>10.3f}{r['cold_s']:>9.3f}{r['paths_per_s']:>10.0f}{r['s_per_rx'] * 1e3:>8.3f}{r['peak_mib']:>10.1f}")


if __name__ == "__main__":
    main()
