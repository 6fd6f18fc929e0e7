"""Whole-process wall time of ``raytrack trace``: 1 TX × N RX, output to a file or /dev/null.

    python benchmarks/bench_trace_cli.py [--rx 1000] [--repeats 3] [--maps shoebox office]
                                         [--order 2] [--format json ndjson parquet]
                                         [--python PYTHON] [--pythonpath DIR]

Receivers are drawn uniformly in each map's free space at the tracking height (seeded,
the same draw as ``benchmarks/bench_trace.py``); the TX is the map's first anchor. Each
case runs ``PYTHON -m raytrack trace MAP --tx ... --rx ... (N times) --max-order K
--json`` (or ``--format F``) as a subprocess with stdout sent to /dev/null, and reports
the median and fastest wall time over the repeats — imports, the (cached) kernel load,
the trace and the encoding, everything a user waits for — and the median CPU time (user +
system) of the process, which a busy machine inflates less than the wall time. ``--floor``
adds a row (format ``none``) for the same imports, map load and trace in a bare process
without the CLI or any output: what the encoding adds is the difference. The first run of a case is a
warm-up (it may compile the kernels) and is not counted.

``--python``/``--pythonpath`` time another checkout, e.g. an older commit::

    git clone /path/to/repo /tmp/trace_old && git -C /tmp/trace_old checkout OLD
    python benchmarks/bench_trace_cli.py --pythonpath /tmp/trace_old
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

import numpy as np

from raytrack.geometry.floorplan import floor_plan, free_space_points
from raytrack.io import load_building

MAPS = {"shoebox": "maps/shoebox.xml", "office": "maps/office.glb"}

# The same work without any output, for reference: imports, map, cold trace.
FLOOR = """\
import sys
import numpy as np
from raytrack.io import load_building
from raytrack.tracing import Tracer, TraceConfig
a = sys.argv[1:]
tx, rx = np.array(a[2:5], float), np.array(a[5:], float).reshape(-1, 3)
Tracer(load_building(a[0]), TraceConfig(max_order=int(a[1]))).trace(tx, rx)
"""
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def receivers(building, n: int, rng: np.random.Generator) -> np.ndarray:
    xy = free_space_points(floor_plan(building), n, rng, clearance_m=0.05)
    return np.column_stack([xy, np.full(n, building.tracking_height_m)])


def command(python: str, map_arg: str, tx, rx, order: int, fmt: str, out: str | None) -> list[str]:
    cmd = [python, "-m", "raytrack", "trace", map_arg, "--tx", *(repr(float(v)) for v in tx)]
    for p in rx:
        cmd += ["--rx", *(repr(float(v)) for v in p)]
    cmd += ["--max-order", str(order)]
    cmd += ["--json"] if fmt == "json" else ["--format", fmt]
    if out:
        cmd += ["--out", out]
    return cmd


def time_run(cmd: list[str], env: dict, cwd: str) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        sys.exit(f"failed ({res.returncode}): {res.stderr.decode(errors='replace')[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rx", type=int, default=1000, help="receivers per run (default 1000)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per case (default 3)")
    ap.add_argument("--maps", nargs="*", default=list(MAPS), help="bundled maps (default shoebox office)")
    ap.add_argument("--order", type=int, default=2, help="--max-order (default 2)")
    ap.add_argument("--format", nargs="*", default=["json"], dest="formats",
                    help="json (as --json, to stdout), ndjson, parquet (to a file); default json")
    ap.add_argument("--floor", action="store_true",
                    help="also time the same imports, map load and trace without the CLI or any output (format none)")
    ap.add_argument("--python", default=sys.executable, help="interpreter to run (default this one)")
    ap.add_argument("--pythonpath", default=None, help="put this checkout first on PYTHONPATH")
    args = ap.parse_args()

    env, cwd = dict(os.environ), ROOT
    if args.pythonpath:  # `python -m` puts the working folder first on sys.path: run from there
        cwd = os.path.abspath(args.pythonpath)
        env["PYTHONPATH"] = cwd + os.pathsep + env.get("PYTHONPATH", "")
    print(f"{'map':<9}{'K':>2}{'rx':>6}{'format':>8}{'wall median s':>15}{'wall min s':>12}{'CPU median s':>14}")
    for name in args.maps:
        building = load_building(name)
        rng = np.random.default_rng(7)
        rx = receivers(building, args.rx, rng)
        tx = building.anchors[0].position_m
        map_arg = os.path.join(ROOT, MAPS.get(name, name))
        if args.floor:
            cmd = [args.python, "-c", FLOOR, map_arg, str(args.order), *(repr(float(v)) for v in [*tx, *rx.ravel()])]
            time_run(cmd, env, cwd)
            runs = np.array([time_run(cmd, env, cwd) for _ in range(args.repeats)])
            print(f"{name:<9}{args.order:>2}{args.rx:>6}{'none':>8}{np.median(runs[:, 0]):>15.2f}"
                  f"{runs[:, 0].min():>12.2f}{np.median(runs[:, 1]):>14.2f}", flush=True)
        for fmt in args.formats:
            out = None if fmt == "json" else os.path.join("/tmp", f"bench_trace_cli.{name}.{fmt}")
            cmd = command(args.python, map_arg, tx, rx, args.order, fmt, out)
            time_run(cmd, env, cwd)  # warm-up: kernel compilation / disk caches
            runs = np.array([time_run(cmd, env, cwd) for _ in range(args.repeats)])
            print(f"{name:<9}{args.order:>2}{args.rx:>6}{fmt:>8}{np.median(runs[:, 0]):>15.2f}"
                  f"{runs[:, 0].min():>12.2f}{np.median(runs[:, 1]):>14.2f}", flush=True)
            if out and os.path.exists(out):
                os.unlink(out)


if __name__ == "__main__":
    main()
