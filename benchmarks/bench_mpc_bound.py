"""How much the CIRs can say about the tag's position along a walk: the bound, and ``pf-mpc`` against it.

    python benchmarks/bench_mpc_bound.py [--cases lcorridor:A3 office:A1 mall:all] [--bandwidths 1e9 5e8]
                                         [--seconds 60] [--seeds 0 1 2] [--goal-m 0.25] [--no-filter] [--json]

For each case (map and the one anchor) and bandwidth, the walk and its CIRs are
``bench_mpc.py``'s (:func:`raytrack.simulation.scenario.run_scenario`, ``--measurements mpc``):

* **Per CIR**, the Fisher information about the tag's horizontal position in its noisy
  band-limited CIR, every traced path's amplitude a nuisance, paths overlapping
  (:func:`raytrack.channel.position_information.link_position_information`; Shen & Win
  2010). Its inverse bounds a single epoch's error; ``snapshot worst σ`` is the square root
  of its largest eigenvalue (the direction the CIR says least about).
* **Along the walk**, the posterior CRLB of the CV motion model the filters assume (the
  scenario's acceleration density) with that information at each epoch
  (:func:`raytrack.tracking.bounds.posterior_bound`, evaluated on the true trajectory, prior
  σ 10 m and 2 m/s). It knows nothing of the walls: where it exceeds a corridor's
  half-width, only the walls (which a map-aware filter has) narrow that direction.
* **What the first path alone can say**: the same bound with only each CIR's earliest path
  moving with the tag (``first_path_only``; the later paths still overlap it), the
  information a first-path receiver has. ``bound first/all`` is the root mean square over
  the walk of each bound's position RMSE, and ``ratio`` all over first: below it no
  multipath-assisted filter can go, relative to a first-path one at its own bound.
* With the filter (default), ``pf-mpc`` of ``bench_mpc.py`` on the same epochs (one anchor:
  the term scores the direct path, lost-track prior; ``MAP:all``: bench_mpc's all-anchor
  settings), its RMSE where the bound's worst σ is within ``--goal-m`` and where it is not.

The bound is the simulator's own (its CIRs have only the traced paths and white noise):
what no unbiased use of these CIRs and this motion model does better than.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

from raytrack.channel.position_information import link_position_information
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig
from raytrack.simulation.scenario import ScenarioConfig, run_scenario
from raytrack.tracking.bounds import posterior_bound

PRIOR_COVARIANCE = np.diag([100.0, 100.0, 4.0, 4.0])


def worst_sigma_m(cov: np.ndarray) -> np.ndarray:
    """``(T,)`` square root of the largest eigenvalue of each ``(T, 2, 2)`` covariance (inf where singular)."""
    return np.sqrt(np.linalg.eigvalsh(cov)[:, -1])


def snapshot_worst_sigma_m(info: np.ndarray) -> np.ndarray:
    """``(T,)`` the worst direction's single-epoch bound: 1/√(smallest eigenvalue of the information)."""
    low = np.linalg.eigvalsh(info)[:, 0]
    with np.errstate(divide="ignore"):
        return np.where(low > 0, 1.0 / np.sqrt(np.maximum(low, 1e-300)), np.inf)


def walk_rms(values: np.ndarray) -> float:
    """The root mean square over the walk's epochs (a bound comparable with a filter's RMSE)."""
    return float(np.sqrt(np.mean(np.square(values))))


def case(map_name: str, anchor: str, bandwidth_hz: float, args: argparse.Namespace, seed: int) -> dict:
    building = load_building(map_name)
    single = anchor != "all"
    cfg = ScenarioConfig(seconds=args.seconds, rate_hz=args.rate_hz, filters=("pf",), particles=args.particles,
                         measurements="mpc", anchors=(anchor,) if single else None, seed=seed,
                         radio=replace(RadioConfig(), bandwidth_hz=bandwidth_hz))
    t0 = time.perf_counter()
    result = run_scenario(building, cfg)
    meas, truth = result.measurements, result.truth
    kw = dict(bandwidth_hz=bandwidth_hz, noise_power=cfg.radio.noise_power_relative())
    # the anchors' CIRs are independent: their information adds
    info = sum(link_position_information(p, meas.num_epochs, **kw) for p in meas.paths)
    first = sum(link_position_information(p, meas.num_epochs, first_path_only=True, **kw) for p in meas.paths)
    bound = posterior_bound(info, truth.time_s, cfg.accel_psd_m2_s3, PRIOR_COVARIANCE)
    bound_first = posterior_bound(first, truth.time_s, cfg.accel_psd_m2_s3, PRIOR_COVARIANCE)
    worst = worst_sigma_m(bound.covariance_bound[:, :2, :2])
    within = worst <= args.goal_m
    sees = meas.los[:, 0] if single else np.mean(meas.los, axis=1) >= 0.5
    snap = snapshot_worst_sigma_m(info)
    row = {"map": map_name, "anchor": anchor, "bandwidth_hz": bandwidth_hz,
           "epochs": meas.num_epochs, "sees": float(np.mean(sees)),
           "snapshot_worst_sigma_median_m": float(np.median(snap)),
           "snapshot_worst_sigma_median_sees_m": float(np.median(snap[sees])) if sees.any() else float("nan"),
           "bound_rmse_median_m": float(np.median(bound.position_rmse_m)),
           "bound_rmse_walk_m": walk_rms(bound.position_rmse_m),
           "bound_first_path_rmse_walk_m": walk_rms(bound_first.position_rmse_m),
           "bound_worst_sigma_median_m": float(np.median(worst)),
           "bound_within_goal": float(np.mean(within)),
           "bound_within_goal_sees": float(np.mean(within[sees])) if sees.any() else float("nan")}
    row["pf_rmse_m"] = result.runs["pf"].metrics.rmse_m
    if args.filter:
        from bench_mpc import (  # the benchmark's pf-mpc, on the same epochs
            LOST_PROBABILITY,
            run_mpc,
        )

        # bench_mpc's settings: one anchor scores the direct path in the term, with the lost-track prior
        metrics, _, errors = run_mpc(result, cfg, LOST_PROBABILITY if single else 0.0,
                                     "scored" if single else "explained")
        row["pf_mpc_rmse_m"] = metrics.rmse_m
        for key, part in (("within", within), ("beyond", ~within)):
            row[f"pf_mpc_rmse_{key}_m"] = float(np.sqrt(np.mean(errors[part] ** 2))) if part.any() else float("nan")
    row["wall_s"] = time.perf_counter() - t0
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=["lcorridor:A3", "office:A1"],
                    help="MAP:ANCHOR, one anchor each, or MAP:all for all the map's anchors")
    ap.add_argument("--bandwidths", type=float, nargs="+", default=[1e9, 5e8])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate-hz", type=float, default=10.0)
    ap.add_argument("--particles", type=int, default=5000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                    help="measurement noise and particles (the walk and its bound are the same for each)")
    ap.add_argument("--goal-m", type=float, default=0.25, help="the error the bound is compared with")
    ap.add_argument("--no-filter", dest="filter", action="store_false", help="the bound only, no pf-mpc run")
    ap.add_argument("--json", action="store_true", help="print JSON lines instead of a table")
    args = ap.parse_args()
    rows = []
    for spec in args.cases:
        map_name, sep, anchor = spec.partition(":")
        if not sep or not anchor:
            ap.error(f"--cases takes MAP:ANCHOR, got {spec!r}")
        for b in args.bandwidths:  # the mean over the seeds
            each = [case(map_name, anchor, b, args, seed) for seed in args.seeds]
            row = {k: v if isinstance(v, str) else float(np.mean([e[k] for e in each])) for k, v in each[0].items()}
            row["pf_mpc_rmse_m_each"] = [round(e["pf_mpc_rmse_m"], 3) for e in each if "pf_mpc_rmse_m" in e]
            rows.append(row)
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return
    print(f"{args.seconds:g} s at {args.rate_hz:g} Hz, seeds {args.seeds} (means); goal {args.goal_m:g} m; "
          "bound = posterior CRLB of the CIRs and the CV model (no walls)")
    print(f"{'map':10} {'anchor':6} {'B MHz':>6} {'sees':>5} {'snap worst σ med':>16} {'bound RMSE med':>14} "
          f"{'bound worst σ med':>17} {'≤ goal':>7} {'≤ goal (sees)':>13} {'bound first/all':>16} {'ratio':>6} "
          f"{'pf':>7} {'pf-mpc':>7} {'mpc ≤goal/beyond':>17}")
    for r in rows:
        mpc = (f"{r['pf_mpc_rmse_m']:7.3f} {r['pf_mpc_rmse_within_m']:8.3f}/{r['pf_mpc_rmse_beyond_m']:<8.3f} "
               f"pf-mpc each seed {r['pf_mpc_rmse_m_each']}"
               if "pf_mpc_rmse_m" in r else "")
        print(f"{r['map']:10} {r['anchor']:6} {r['bandwidth_hz'] / 1e6:6.0f} {100 * r['sees']:4.0f}% "
              f"{r['snapshot_worst_sigma_median_m']:16.3f} {r['bound_rmse_median_m']:14.3f} "
              f"{r['bound_worst_sigma_median_m']:17.3f} {100 * r['bound_within_goal']:6.0f}% "
              f"{100 * r['bound_within_goal_sees']:12.0f}% {r['bound_first_path_rmse_walk_m']:7.3f}/"
              f"{r['bound_rmse_walk_m']:<8.3f} {r['bound_rmse_walk_m'] / r['bound_first_path_rmse_walk_m']:6.2f} "
              f"{r['pf_rmse_m']:7.3f} {mpc}")


if __name__ == "__main__":
    main()
