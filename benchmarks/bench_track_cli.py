"""``raytrack track --map`` as a whole process on a 60 s, 10 Hz, 6-anchor log: with the traced map built, then cached.

    python benchmarks/bench_track_cli.py [--map office] [--seconds 60] [--particles 5000]

The log is traced in the map itself (``simulate_measurements`` along the map's default
trajectory, the default receiver) and written in the ``raytrack track`` layout. The
command then runs twice as a subprocess with a fresh ``--cache-dir``: the first run
traces the map for the log's anchors (and caches it), the second reads the cache.
Wall times include start-up, reading, the filter and writing EST.csv.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import simulate_measurements
from raytrack.simulation.scenario import ScenarioConfig, make_truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="office")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--particles", type=int, default=5000)
    args = ap.parse_args()
    building = load_building(args.map)
    anchors = building.anchors[:6]
    plan = floor_plan(building)
    truth = make_truth(building, plan, ScenarioConfig(seconds=args.seconds), np.random.default_rng(0))
    meas = simulate_measurements(building, truth.time_s, truth.position_m, np.random.default_rng(1), anchors=anchors)
    work = Path(tempfile.mkdtemp(prefix="raytrack-bench-track-cli-"))
    with open(work / "ANCHORS.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["anchor_id", "x_m", "y_m", "z_m"])
        w.writerows([a.id, *map(repr, map(float, a.position_m))] for a in anchors)
    with open(work / "MEAS.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "anchor_id", "toa_s", "rss_dbm"])
        for k, t in enumerate(meas.time_s):
            for m, a in enumerate(anchors):
                v = meas.toa_s[k, m]
                w.writerow([repr(float(t)), a.id, repr(float(v)) if np.isfinite(v) else "", ""])
    cmd = [str(Path(sys.executable).with_name("raytrack")), "track", "--map", args.map, "--anchors", str(work / "ANCHORS.csv"),
           "--measurements", str(work / "MEAS.csv"), "--out", str(work / "EST.csv"), "--particles",
           str(args.particles), "--cache-dir", str(work / "cache")]
    print(f"{args.map}: {len(meas.time_s)} epochs × {len(anchors)} anchors, {args.particles} particles")
    for label in ("traced map built", "traced map cached"):
        t0 = time.perf_counter()
        run = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if run.returncode != 0:
            raise SystemExit(run.stderr)
        status = [ln for ln in run.stderr.splitlines() if "traced map" in ln and "(" in ln]
        print(f"{label:>18}: {wall:6.1f} s   ({status[-1].split(': ', 1)[-1] if status else ''})")


if __name__ == "__main__":
    main()
