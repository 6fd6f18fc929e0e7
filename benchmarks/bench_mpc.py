"""Multipath-assisted particle filter (``pf-mpc``) against the first-path map-aware one (``pf``).

With all anchors ``pf-mpc`` is ``pf`` itself (the traced first-path density, walls, motion,
particles, constraints) with the reflections' term of
:func:`raytrack.tracking.reflection_term.reflection_term` added (link-budget detection
probabilities, tempered): the multipath components can only add to what ``pf`` weighs.

    python benchmarks/bench_mpc.py [--seconds 60] [--rate-hz 10] [--particles 5000]
                                   [--single-maps office lcorridor] [--anchor A1]
                                   [--bandwidths 1e9 5e8] [--all-maps mall lcorridor]
                                   [--all-bandwidth 5e8] [--step-steps 100] [--seeds 0]
                                   [--lost-probability 1e-4] [--single-first-path scored]
                                   [--tempering 0.5] [--json] [--figure PNG]

Three parts; the measurements, CIRs and ``pf`` through :func:`raytrack.simulation.scenario.run_scenario`
(as ``raytrack simulate --measurements mpc`` makes them), ``pf-mpc`` on the same epochs:

1. **One anchor** (``--anchor`` on each ``--single-maps`` map, each ``--bandwidths``):
   ``pf-mpc`` and ``pf`` with that anchor only. ``pf`` has one first-path range per epoch
   (a circle; only the motion model and the map's walls and traced bias narrow it);
   ``pf-mpc`` has the multipath components of the same CIR, scored with the direct path
   (``--single-first-path scored``: the term in place of the TOA density; measured 60 s,
   seeds 0-2, it beat the traced density plus the reflections on all four cases: office
   1 GHz 2.04 against 3.29 m), and the lost-track prior of
   :mod:`raytrack.tracking.reacquisition` (``--lost-probability`` per epoch): a track lost
   where the anchor does not see the tag is found again where it does (60 s, seeds 0-2,
   office 1 GHz: 1.39 m without, 1.41 m at ε = 1e-4, 2.04 m at 0.01; 500 MHz: 3.94 m
   without, one seed lost for good, 1.13 m at 1e-4, 1.97 m at 0.01).
2. **All anchors** (each ``--all-maps`` map, ``--all-bandwidth``): ``pf-mpc`` vs ``pf``
   (no lost-track prior: the first paths alone keep the track; measured on the L-corridor,
   30 s, seed 0, it cost RMSE: 0.21 m without, 0.27 m with ε = 0.01).
3. **Step time**: ``pf-mpc`` and ``pf`` at ``--particles`` on the office's 6 anchors
   (order-1 virtual anchors, floor and ceiling images), the median of ``--step-steps``
   warm steps (compilation excluded), wall-clock on this machine; the two filters step
   in turn on each epoch, so that a shared machine's slower spells fall on both.

Both filters get the same anchors, particles, motion model and constraints, and no
post-processing. The map's default trajectory (capped at ``--seconds``); each of ``--seeds``
(measurement noise and particles; the one-anchor runs vary most between seeds: a track
lost in a room the anchor does not see may not be found again), the mean RMSE reported.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace

import numpy as np

from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig, simulate_measurements
from raytrack.simulation.scenario import (
    ScenarioConfig,
    make_truth,
    receiver_constraints,
    run_scenario,
    scenario_bias_map,
    scenario_tracker,
    vertical_mirrors_m,
)
from raytrack.simulation.mpcfilter import LOST_PROBABILITY, epoch_mode, make_mpc_filter
from raytrack.tracking.metrics import track_metrics
from raytrack.tracking.multipath import split_epochs
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.reflection_term import TEMPERING
from raytrack.tracking.results import TrackResult


def mpc_tracker(cfg: ScenarioConfig, building, plan, anchors_m: np.ndarray, bias_map, rng: np.random.Generator,
                lost_probability: float = 0.0, first_path: str = "explained", tempering: float = TEMPERING):
    """``raytrack simulate``'s ``pf-mpc`` (:func:`~raytrack.simulation.mpcfilter.make_mpc_filter`) with this
    benchmark's choices of first-path treatment, lost-track prior and tempering."""
    return make_mpc_filter(building, plan, anchors_m, cfg.radio, ToaModel(sigma_s=cfg.toa_sigma_s), bias_map,
                           limits=cfg.limits, num_particles=cfg.particles, accel_psd_m2_s3=cfg.accel_psd_m2_s3,
                           constraints=receiver_constraints(cfg.radio, cfg.toa_sigma_s), rng=rng, robust=cfg.robust,
                           first_path=first_path, lost_probability=lost_probability, tempering=tempering,
                           vertical_mirrors_m=vertical_mirrors_m(building))


def run_mpc(result, cfg: ScenarioConfig, lost_probability: float, first_path: str,
            tempering: float = TEMPERING) -> tuple[object, float, np.ndarray]:
    """``pf-mpc`` over the scenario's epochs: its metrics, ms per step and ``(T,)`` position errors (m)."""
    meas, building = result.measurements, result.building
    epochs = split_epochs(meas.components, meas.num_epochs, len(meas.anchor_ids), first_paths=epoch_mode(first_path))
    seeds = np.random.SeedSequence(cfg.seed).spawn(4 + len(cfg.filters) + 1)
    tracker = mpc_tracker(cfg, building, result.floor_plan, meas.anchors_m, result.bias_map,
                          np.random.default_rng(seeds[-2]), lost_probability, first_path, tempering)
    steps, elapsed = [], 0.0
    for k in range(meas.num_epochs):
        t0 = time.perf_counter()
        steps.append(tracker.step(float(meas.time_s[k]), meas.toa_s[k], components=epochs[k]))
        elapsed += time.perf_counter() - t0
    track = TrackResult.from_steps(steps)
    metrics = track_metrics(track.states, result.truth.state, result.truth.time_s, v_max_m_s=cfg.limits.v_max_m_s,
                            wall_map=result.floor_plan, covariances=track.covariances)
    errors = np.linalg.norm(track.states[:, :2] - result.truth.state[:, :2], axis=1)
    return metrics, 1e3 * elapsed / max(meas.num_epochs, 1), errors


def accuracy(map_name: str, anchors: tuple[str, ...] | None, bandwidth_hz: float, args: argparse.Namespace,
             seed: int) -> tuple[dict, dict]:
    """One case and seed: its row of numbers, and its per-epoch errors of both filters (for ``--figure``)."""
    building = load_building(map_name)
    cfg = ScenarioConfig(seconds=args.seconds, rate_hz=args.rate_hz, filters=("pf",), particles=args.particles,
                         measurements="mpc", anchors=anchors, seed=seed,
                         radio=replace(RadioConfig(), bandwidth_hz=bandwidth_hz))
    t0 = time.perf_counter()
    result = run_scenario(building, cfg)
    comps = result.measurements.components
    row = {"map": map_name, "anchors": "all" if anchors is None else ",".join(anchors), "bandwidth_hz": bandwidth_hz,
           "seed": seed,
           "epochs": result.measurements.num_epochs, "components_per_cir": float(np.mean(comps.counts())),
           "nlos_links": float(np.mean(~result.measurements.los))}
    single = anchors is not None
    *mpc, errors = run_mpc(result, cfg, args.lost_probability if single else 0.0,
                           args.single_first_path if single else "explained", args.tempering)
    # where the anchors see the tag (one anchor: it does) and where they do not
    sees = np.mean(result.measurements.los, axis=1) >= 0.5
    for key, part in (("los", sees), ("nlos", ~sees)):
        row[f"pf_mpc_rmse_{key}_m"] = float(np.sqrt(np.mean(errors[part] ** 2))) if part.any() else float("nan")
    pf_errors = np.linalg.norm(result.runs["pf"].result.states[:, :2] - result.truth.state[:, :2], axis=1)
    curve = {"label": f"{map_name}, {row['anchors']}, {bandwidth_hz / 1e6:.0f} MHz, seed {seed}",
             "time_s": result.truth.time_s - result.truth.time_s[0], "pf": pf_errors, "pf_mpc": errors, "sees": sees}
    for key, (metrics, ms) in {"pf": (result.runs["pf"].metrics, result.runs["pf"].ms_per_step),
                               "pf_mpc": tuple(mpc)}.items():
        row[f"{key}_rmse_m"] = metrics.rmse_m
        row[f"{key}_median_m"] = metrics.median_m
        row[f"{key}_p95_m"] = metrics.p95_m
        row[f"{key}_nees"] = metrics.nees_mean
        row[f"{key}_coverage"] = metrics.coverage_95
        row[f"{key}_ms_per_step"] = ms
    row["wall_s"] = time.perf_counter() - t0
    return row, curve


def plot_curves(curves: list[dict], path: str) -> None:
    """One panel per case: each filter's position error along the walk, the epochs where fewer than
    half the anchors see the tag shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(curves), 1, figsize=(8, 2.6 * len(curves)), squeeze=False)
    for ax, c in zip(axes[:, 0], curves):
        t = c["time_s"]
        ax.fill_between(t, 0, 1, where=~c["sees"], transform=ax.get_xaxis_transform(), color="0.88", step="mid",
                        label="fewer than half the anchors see the tag")
        for key, name, colour in (("pf", "first-path PF", "tab:blue"), ("pf_mpc", "pf-mpc", "tab:red")):
            e = c[key]
            ax.plot(t, e, color=colour, lw=1.0, label=f"{name} (RMSE {np.sqrt(np.mean(e**2)):.2f} m)")
        ax.set_yscale("log")
        ax.set_ylabel("position error (m)")
        ax.set_title(c["label"], fontsize=10)
        ax.legend(fontsize=8, loc="upper left")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def mean_over_seeds(rows: list[dict]) -> dict:
    """One row: the numbers averaged over the seeds, the RMSEs of each seed kept as lists."""
    out = {k: v for k, v in rows[0].items() if isinstance(v, str) or k == "bandwidth_hz"}
    for k in rows[0]:
        if k not in out and k != "seed":
            out[k] = float(np.mean([r[k] for r in rows]))
    out["seeds"] = [r["seed"] for r in rows]
    for key in ("pf_rmse_m", "pf_mpc_rmse_m"):
        out[f"{key}_each"] = [round(r[key], 3) for r in rows]
    return out


def step_time(args: argparse.Namespace) -> dict:
    building = load_building("office")
    plan = floor_plan(building)
    cfg = ScenarioConfig(seconds=(args.step_steps + 10) / args.rate_hz, rate_hz=args.rate_hz, particles=args.particles,
                         filters=("pf",), measurements="mpc", seed=args.seed)
    truth = make_truth(building, plan, cfg, np.random.default_rng(args.seed))
    meas = simulate_measurements(building, truth.time_s, truth.position_m, np.random.default_rng(args.seed + 1),
                                 radio=cfg.radio, multipath=True)
    epochs = split_epochs(meas.components, meas.num_epochs, len(meas.anchor_ids), first_paths="kept")
    bias = scenario_bias_map(building, plan, cfg, np.random.default_rng(args.seed + 2))
    out = {"map": "office", "anchors": len(meas.anchor_ids), "particles": args.particles}
    trackers = {
        "pf": scenario_tracker("pf", cfg, meas.anchors_m, building.tracking_height_m, plan, bias,
                               np.random.default_rng(args.seed + 3)),
        "pf-mpc": mpc_tracker(cfg, building, plan, meas.anchors_m, bias, np.random.default_rng(args.seed + 3)),
    }
    times: dict[str, list[float]] = {name: [] for name in trackers}
    for k in range(meas.num_epochs):  # the two filters epoch by epoch: a shared machine's drift hits both
        for name, tracker in trackers.items():
            t0 = time.perf_counter()
            tracker.step(float(meas.time_s[k]), meas.toa_s[k], components=epochs[k] if name == "pf-mpc" else None)
            times[name].append(time.perf_counter() - t0)
    for name, t in times.items():
        out[f"{name.replace('-', '_')}_ms_per_step"] = 1e3 * float(np.median(t[10:]))
    out["load_average_1min"] = os.getloadavg()[0]  # a shared machine: compare the ratio, not the times
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate-hz", type=float, default=10.0)
    ap.add_argument("--particles", type=int, default=5000)
    ap.add_argument("--single-maps", nargs="*", default=["office", "lcorridor"])
    ap.add_argument("--anchor", default="A1", help="the one anchor of part 1")
    ap.add_argument("--bandwidths", type=float, nargs="*", default=[1e9, 5e8])
    ap.add_argument("--all-maps", nargs="*", default=["mall", "lcorridor"])
    ap.add_argument("--all-bandwidth", type=float, default=5e8)
    ap.add_argument("--step-steps", type=int, default=100, help="timed steps of part 3 (0: skip it)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--lost-probability", type=float, default=LOST_PROBABILITY,
                    help="one-anchor pf-mpc's lost-track prior per epoch (raytrack.tracking.reacquisition; 0: off)")
    ap.add_argument("--tempering", type=float, default=TEMPERING, help="pf-mpc's term weight (MultipathLikelihood)")
    ap.add_argument("--single-first-path", choices=("explained", "scored"), default="scored",
                    help="one-anchor pf-mpc: the traced first-path density plus the reflections (explained), "
                         "or the term scoring the direct path too (scored)")
    ap.add_argument("--json", action="store_true", help="print JSON lines instead of tables")
    ap.add_argument("--figure", help="also draw each case's errors along the walk (first seed) to this PNG "
                                     "(needs matplotlib)")
    args = ap.parse_args()

    cases = [(m, (args.anchor,), b) for m in args.single_maps for b in args.bandwidths]
    cases += [(m, None, args.all_bandwidth) for m in args.all_maps]
    runs = [[accuracy(m, a, b, args, seed) for seed in args.seeds] for m, a, b in cases]
    rows = [mean_over_seeds([row for row, _ in case]) for case in runs]
    args.seed = args.seeds[0]
    if args.figure is not None:
        plot_curves([case[0][1] for case in runs], args.figure)  # the first seed of each case
    step = step_time(args) if args.step_steps > 0 else None
    if args.json:
        for r in rows + ([step] if step else []):
            print(json.dumps(r))
        return
    print(f"{args.seconds:g} s at {args.rate_hz:g} Hz, {args.particles} particles, seeds {args.seeds} "
          "(RMSE and median: means over the seeds)")
    print(f"{'map':10} {'anchors':8} {'B MHz':>6} {'MPC/CIR':>7} {'NLOS':>5} {'pf RMSE':>8} {'pf-mpc RMSE':>11} "
          f"{'pf med':>7} {'mpc med':>7} {'ratio':>6} {'NEES pf/mpc':>12} {'cov95 pf/mpc':>12}")
    for r in rows:
        print(f"{r['map']:10} {r['anchors']:8} {r['bandwidth_hz'] / 1e6:6.0f} {r['components_per_cir']:7.1f} "
              f"{100 * r['nlos_links']:4.0f}% {r['pf_rmse_m']:8.3f} {r['pf_mpc_rmse_m']:11.3f} {r['pf_median_m']:7.3f} "
              f"{r['pf_mpc_median_m']:7.3f} {r['pf_mpc_rmse_m'] / r['pf_rmse_m']:6.2f} "
              f"{r['pf_nees']:5.1f}/{r['pf_mpc_nees']:<6.1f} {r['pf_coverage']:5.2f}/{r['pf_mpc_coverage']:<6.2f} "
              f"pf {r['pf_rmse_m_each']} pf-mpc {r['pf_mpc_rmse_m_each']} "
              f"pf-mpc where the anchors see the tag / not {r['pf_mpc_rmse_los_m']:.3f}/{r['pf_mpc_rmse_nlos_m']:.3f}")
    if step:
        print(f"step time, office, {step['anchors']} anchors, {step['particles']} particles (median of warm steps): "
              f"pf {step['pf_ms_per_step']:.1f} ms, pf-mpc {step['pf_mpc_ms_per_step']:.1f} ms "
              f"(ratio {step['pf_mpc_ms_per_step'] / step['pf_ms_per_step']:.2f}, load average {step['load_average_1min']:.2f})")


if __name__ == "__main__":
    main()
