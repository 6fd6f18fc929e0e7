"""raytrack's own datasets fed back through ``raytrack track``, as a user would.

    python benchmarks/bench_track_datasets.py [--maps office mall] [--episodes-per-map 3] [--seconds 20]
                                              [--particles 4000] [--pf-seeds 1] [--json]

Writes a dataset (``raytrack.datasets.run_dataset``, its default receiver), exports each
episode with ``raytrack.datasets.export_episode_csv`` and tracks it three ways:

* ``track --map``: ``raytrack track --map MAP --anchors --measurements --radio-from DIR``,
  otherwise the command's defaults (map-aware pf, the traced likelihood built for the
  dataset's receiver and cached; the first episode of each map pays for the trace);
* ``track (no map)``: ``raytrack track --anchors --measurements`` (the map-free pf);
* ``simulate pf``: the ``pf`` of ``raytrack simulate`` (:func:`~raytrack.simulation.scenario.scenario_tracker`
  with its own traced map) on the same measurements.

Every tracker is scored on its reported track as is (no post-processing for any) against
the episode's ``TRUTH.csv``. Columns: RMSE per episode, the ratios the issue names, and
``track --map``'s wall time per episode (first: including the trace). With ``--pf-seeds N``
each particle filter runs with N seeds (``track --seed``, the simulate pf's generator) and
the RMSE columns are their means: one 20 s run of a particle filter varies by tens of per
cent from seed to seed, which a ratio of two single runs doubles.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import tempfile
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np

from raytrack.cli import main as cli
from raytrack.datasets import DatasetConfig, export_episode_csv, load, run_dataset
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig
from raytrack.simulation.scenario import ScenarioConfig, scenario_bias_map, scenario_tracker
from raytrack.tracking.csvio import read_anchors, read_measurements
from raytrack.tracking.runner import run_filter


def _table(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _rmse(est_xy: np.ndarray, truth: dict[str, np.ndarray]) -> float:
    err = np.hypot(est_xy[:, 0] - truth["x_m"], est_xy[:, 1] - truth["y_m"])
    return float(np.sqrt(np.mean(err**2)))


def _track(argv: list[str]) -> float:
    t0 = time.perf_counter()
    sink = io.StringIO()
    with redirect_stdout(sink), redirect_stderr(sink):
        code = cli(["track", *argv])
    if code != 0:
        raise SystemExit(f"raytrack track {' '.join(argv)} failed:\n{sink.getvalue()}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=["office", "mall"])
    ap.add_argument("--episodes-per-map", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--particles", type=int, default=4000)
    ap.add_argument("--pf-seeds", type=int, default=1, help="particle-filter seeds per tracker and episode (means)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="raytrack-bench-track-"))
    root, cache = work / "dataset", work / "cache"
    n = len(args.maps) * args.episodes_per_map
    run_dataset(DatasetConfig(maps=tuple(args.maps), episodes=n, seconds=args.seconds), root, workers=1)
    ds = load(root)
    radio = RadioConfig(**ds.config["radio"])
    cfg = ScenarioConfig(radio=radio, particles=args.particles)
    rows, sim_maps = [], {}
    for ep in range(n):
        spec = args.maps[ep % len(args.maps)]
        files = export_episode_csv(root, ep, work / f"ep{ep}")
        truth = _table(files["truth"])
        base = ["--anchors", str(files["anchors"]), "--measurements", str(files["measurements"]),
                "--particles", str(args.particles)]
        r_map, r_free, r_sim, walls = [], [], [], []
        building = load_building(spec)
        plan = floor_plan(building)
        if spec not in sim_maps:
            sim_maps[spec] = scenario_bias_map(building, plan, cfg, np.random.default_rng(2024))
        table = read_anchors(files["anchors"], default_z_m=building.tracking_height_m)
        meas = read_measurements(files["measurements"], table.ids)
        for k in range(args.pf_seeds):
            est_map, est_free = work / f"ep{ep}" / f"est_map{k}.csv", work / f"ep{ep}" / f"est_free{k}.csv"
            seed = [] if k == 0 else ["--seed", str(k)]  # seed 0: the command's default
            walls.append(_track(["--map", spec, *base, *seed, "--radio-from", str(root), "--cache-dir", str(cache),
                                 "--out", str(est_map)]))
            _track([*base, *seed, "--out", str(est_free)])
            pf = scenario_tracker("pf", cfg, table.positions_m, building.tracking_height_m, plan, sim_maps[spec],
                                  np.random.default_rng(ep if k == 0 else [ep, k]))
            sim = run_filter(pf, meas.times_s, meas.toa_s)
            em, ef = _table(est_map), _table(est_free)
            r_map.append(_rmse(np.column_stack([em["x_m"], em["y_m"]]), truth))
            r_free.append(_rmse(np.column_stack([ef["x_m"], ef["y_m"]]), truth))
            r_sim.append(_rmse(sim.positions_m, truth))
        m_map, m_free, m_sim = (float(np.mean(v)) for v in (r_map, r_free, r_sim))
        rows.append({"episode": ep, "map": spec, "rmse_track_map_m": m_map, "rmse_track_free_m": m_free,
                     "rmse_simulate_pf_m": m_sim, "map_over_free": m_map / m_free, "map_over_simulate": m_map / m_sim,
                     "track_map_s": walls[0], "per_seed": {"track_map": r_map, "track_free": r_free, "simulate": r_sim}})
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{n} episodes of {args.seconds:g} s, {args.particles} particles, {args.pf_seeds} PF seed(s), "
          f"dataset radio {radio}")
    print("ep  map      track --map  track (no map)  simulate pf  map/free  map/sim  track --map s")
    for r in rows:
        print(f"{r['episode']:>2}  {r['map']:<8} {r['rmse_track_map_m']:>11.3f}  {r['rmse_track_free_m']:>14.3f}"
              f"  {r['rmse_simulate_pf_m']:>11.3f}  {r['map_over_free']:>8.2f}  {r['map_over_simulate']:>7.2f}"
              f"  {r['track_map_s']:>13.1f}")


if __name__ == "__main__":
    main()
