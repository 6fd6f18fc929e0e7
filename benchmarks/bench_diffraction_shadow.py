"""Where edge diffraction changes the first arrival, and what ``diffraction="shadow"`` costs against tracing it everywhere.

    python benchmarks/bench_diffraction_shadow.py [--maps office lcorridor mall] [--step 0.5]
                                                  [--shadow-db 10] [--track-maps lcorridor office]
                                                  [--seeds 0 1 2] [--simulate lcorridor] [--json]

Per map: every anchor as transmitter, the receivers on a ``--step`` grid over the free space
at the tracking height. Each link is traced three ways by the tracer, ``TraceConfig``
``diffraction=False`` ("off"), ``True`` ("on": every wedge to every receiver) and
``"shadow"`` (only to the receivers whose direct path a wall takes more than
``--shadow-db`` from, the reflection–diffraction paths only where the first-order ones are
strong), and its first arrival detected by ``raytrack simulate``'s receiver
(``RadioConfig()``: 500 MHz, threshold detector, the link budget's noise).

The three detections of a link see the same noise: a silent path far beyond the CIR is added
so that every trace has the same CIR length, and each detection draws from the same seed. A
link's first arrival *changes* when it is detected in one trace and not in the other, or
moves by more than 1 ns. Per map and mode: the share of links whose first arrival differs
from "on"'s, the mean |difference|, the share of links the diffraction stage ran for, and the
seconds of the diffraction stage (trace time minus "off"'s, one anchor after another).

Then, per ``--track-maps`` map and seed, ``raytrack simulate``'s default run (its walk, 30 s,
``pf`` and ``pf-free``, 4 000 particles) twice: with the radio's ``diffraction`` off and
"shadow" — the measurements *and* the pf's traced map follow it, as in ``simulate
--diffraction``. Per map and mode: mean RMSE and 95 % coverage over the seeds.

Last, per ``--simulate`` map: the wall time of the whole ``raytrack simulate MAP --no-rrd
--quiet --diffraction MODE`` process for off, shadow and on (one run each, in that order,
after one untimed run that fills the compiled kernels' cache).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np

from raytrack.channel.toa import measure_toa
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracing import Tracer
from raytrack.tracing.diffraction import shadowed_receivers
from raytrack.tracing.paths import concatenate

MODES = (False, "shadow", True)
CHANGE_S = 1e-9


def grid_receivers(building, plan, step_m: float) -> np.ndarray:
    """``(R, 3)`` grid points of the free space at the tracking height, 5 cm off any wall."""
    minx, miny, maxx, maxy = plan.free_space.bounds
    gx, gy = np.meshgrid(np.arange(minx + step_m / 2, maxx, step_m), np.arange(miny + step_m / 2, maxy, step_m))
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    xy = xy[plan.contains(xy) & (plan.distance_to_wall(xy) > 0.05)]
    return np.column_stack([xy, np.full(len(xy), building.tracking_height_m)])


def _silent_tail(paths, num_rx: int, delay_s: float):
    """One zero-gain path per receiver at ``delay_s``: every trace's CIR gets the same length."""
    base = paths.select(np.zeros(num_rx, dtype=np.int64))  # any path's columns, one per receiver
    return replace(base, rx_index=np.arange(num_rx), delay_s=np.full(num_rx, delay_s),
                   length_m=np.full(num_rx, delay_s * SPEED_OF_LIGHT_M_S), gain=np.zeros(num_rx, complex),
                   transfer=np.zeros_like(base.transfer))


def run_map(spec: str, step_m: float, shadow_db: float) -> dict:
    building = load_building(spec)
    plan = floor_plan(building)
    radio = RadioConfig()
    points = grid_receivers(building, plan, step_m)
    tracer = Tracer(building, radio.trace_config())
    noise = radio.noise_power_relative()
    detect = dict(bandwidth_hz=radio.bandwidth_hz, method=radio.detection, threshold_db=radio.threshold_db,
                  noise_power=noise)
    for mode in MODES:  # compile the kernels (and fill their disk cache) outside the timed calls
        tracer.trace(building.anchor_positions_m()[0], points[:8], diffraction=mode, diffraction_shadow_db=shadow_db)
    bias = {m: [] for m in MODES}
    seconds = dict.fromkeys(MODES, 0.0)
    shadowed = links = 0
    for m, anchor in enumerate(building.anchor_positions_m()):
        rx = points[np.linalg.norm(points - anchor, axis=1) > 0.05]
        traced = {}
        for mode in MODES:
            t0 = time.perf_counter()
            traced[mode] = tracer.trace(anchor, rx, diffraction=mode, diffraction_shadow_db=shadow_db)
            seconds[mode] += time.perf_counter() - t0
        tail = _silent_tail(traced[False], len(rx), 2.0 * float(max(p.delay_s.max() for p in traced.values())))
        distance_s = np.linalg.norm(rx - anchor, axis=1) / SPEED_OF_LIGHT_M_S
        for mode, paths in traced.items():
            toa = measure_toa(concatenate([paths, tail]), len(rx), rng=np.random.default_rng([m, 1]), **detect)
            bias[mode].append(toa.toa_s - distance_s)
        shadowed += len(shadowed_receivers(traced[False], shadow_db))
        links += len(rx)
    b = {mode: np.concatenate(v) for mode, v in bias.items()}
    ref = b[True]
    row = {"map": spec, "links": links, "shadowed_share": shadowed / links,
           "off_s": seconds[False]}
    for mode, name in ((False, "off"), ("shadow", "shadow")):
        x = b[mode]
        flip = np.isfinite(x) != np.isfinite(ref)
        both = np.isfinite(x) & np.isfinite(ref)
        moved = both & (np.abs(np.where(both, x - ref, 0.0)) > CHANGE_S)
        row[f"{name}_changed_share"] = float(np.mean(flip | moved))
        row[f"{name}_mean_abs_ns"] = float(np.mean(np.abs(np.where(both, x - ref, 0.0)))) * 1e9
    row["shadow_diffraction_s"] = seconds["shadow"] - seconds[False]
    row["on_diffraction_s"] = seconds[True] - seconds[False]
    return row


def run_tracking(spec: str, seeds: list[int]) -> list[dict]:
    """``simulate``'s default run per seed with diffraction off and "shadow" (measurements and map)."""
    from raytrack.simulation.scenario import ScenarioConfig, run_scenario

    building = load_building(spec)
    rows = []
    for mode in (False, "shadow"):
        for seed in seeds:
            cfg = ScenarioConfig(seconds=30.0, filters=("pf", "pf-free"), particles=4000, seed=seed,
                                 radio=replace(RadioConfig(), diffraction=mode))
            for r in run_scenario(building, cfg).table():
                rows.append({"map": spec, "diffraction": mode or "off", "seed": seed, "tracker": r["tracker"],
                             "rmse_m": r["rmse_m"], "coverage_95": r["coverage_95"]})
    return rows


def simulate_seconds(spec: str) -> dict:
    """Wall seconds of ``raytrack simulate spec`` per diffraction mode (the whole process)."""
    base = [sys.executable, "-m", "raytrack", "simulate", spec, "--no-rrd", "--quiet"]
    subprocess.run([*base, "--seconds", "1"], check=True, capture_output=True)  # warm the kernel cache
    out = {}
    for mode in ("off", "shadow", "on"):
        t0 = time.perf_counter()
        subprocess.run([*base, "--diffraction", mode], check=True, capture_output=True)
        out[mode] = time.perf_counter() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", nargs="+", default=["office", "lcorridor", "mall"])
    ap.add_argument("--step", type=float, default=0.5, help="receiver grid step (m)")
    ap.add_argument("--shadow-db", type=float, default=10.0, help="TraceConfig.diffraction_shadow_db")
    ap.add_argument("--track-maps", nargs="*", default=["lcorridor", "office"],
                    help="maps of the tracking part (none: skip it)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds of the tracking part")
    ap.add_argument("--simulate", nargs="*", default=["lcorridor"], help="maps of the simulate timing (none: skip it)")
    ap.add_argument("--json", action="store_true", help="one JSON object per row instead of the tables")
    args = ap.parse_args(argv)
    if not args.json:
        print("| map | links | in shadow | first arrival differs from `on`: off | shadow | "
              "mean abs diff ns: off | shadow | diffraction s: shadow | on | specular trace s |")
        print("|---|---|---|---|---|---|---|---|---|---|")
    for spec in args.maps:
        r = run_map(spec, args.step, args.shadow_db)
        if args.json:
            print(json.dumps(r), flush=True)
        else:
            print(f"| {r['map']} | {r['links']} | {r['shadowed_share']:.0%} | {r['off_changed_share']:.2%} | "
                  f"{r['shadow_changed_share']:.2%} | {r['off_mean_abs_ns']:.3f} | {r['shadow_mean_abs_ns']:.3f} | "
                  f"{r['shadow_diffraction_s']:.1f} | {r['on_diffraction_s']:.1f} | {r['off_s']:.1f} |", flush=True)
    if args.track_maps and not args.json:
        print("\n| map | diffraction | pf RMSE m | pf cov | pf-free RMSE m | pf-free cov |")
        print("|---|---|---|---|---|---|")
    for spec in args.track_maps or ():
        rows = run_tracking(spec, args.seeds)
        if args.json:
            for r in rows:
                print(json.dumps(r), flush=True)
            continue
        for mode in ("off", "shadow"):
            def mean(tracker, key):
                return float(np.mean([r[key] for r in rows if r["diffraction"] == mode and r["tracker"] == tracker]))
            print(f"| {spec} | {mode} | {mean('pf', 'rmse_m'):.3f} | {mean('pf', 'coverage_95'):.2f} | "
                  f"{mean('pf-free', 'rmse_m'):.3f} | {mean('pf-free', 'coverage_95'):.2f} |", flush=True)
    for spec in args.simulate or ():
        t = simulate_seconds(spec)
        if args.json:
            print(json.dumps({"map": spec, "simulate_s": t}), flush=True)
        else:
            print(f"\nraytrack simulate {spec}: off {t['off']:.1f} s, shadow {t['shadow']:.1f} s "
                  f"({t['shadow'] / t['off']:.2f}x), on {t['on']:.1f} s ({t['on'] / t['off']:.2f}x)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
