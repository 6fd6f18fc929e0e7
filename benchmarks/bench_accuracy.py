"""Tracking accuracy on the mall: LOS against the posterior CRLB, heavy NLOS between trackers.

    python benchmarks/bench_accuracy.py [--seconds 40] [--particles 4000] [--seeds 0 1 2]

LOS case — the seed's figure 11 circle, 10 Hz, TOA = d/c + N(0, 1 ns) from every anchor
(no walls in the measurement): the particle filter's RMSE against the posterior CRLB
(Tichavský recursion) of the same CV model and measurement noise, after a 2 s burn-in.

NLOS case — traced measurements (exact image method, first path detected on the noisy
500 MHz CIR, plus 1 ns receiver jitter) along the mall's walk through the shops' doors
and along the circle: the map-aware constrained PF against a robust EKF and the
map-free robust PF on the same data. Prints RMSE, p95, wall crossings, share of steps
over v_max and 95 %-ellipse coverage per tracker and seed. The traced bias map the PF
uses is built once (its own seed) and shared by every run. For scale, the posterior
CRLB of the same trajectory with every link line-of-sight and only the 1 ns jitter —
what a tracker that knew each link's bias exactly could at best reach — is printed too.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig
from raytrack.simulation.report import format_table
from raytrack.simulation.scenario import ScenarioConfig, run_scenario, scenario_bias_map
from raytrack.simulation.trajectory import circle, largest_circle
from raytrack.tracking.bounds import posterior_crlb
from raytrack.tracking.measurement import MeasurementModel, ToaModel
from raytrack.tracking.motion import PEDESTRIAN
from raytrack.tracking.runner import make_tracker, run_filter

SIGMA_S = 1e-9
MAP_SEED = 2024  # the bias map's own draws, independent of every run's
BURN_IN_S = 2.0


def los_case(building, seconds: float, particles: int, seed: int) -> dict:
    plan = floor_plan(building)
    centre, radius = largest_circle(plan)
    truth = circle(centre, min(radius, 6.0), speed_m_s=1.2, rate_hz=10.0, seconds=seconds,
                   height_m=building.tracking_height_m)
    anchors = building.anchor_positions_m()
    rng = np.random.default_rng(seed)
    d = np.linalg.norm(truth.position_m[:, None, :] - anchors[None], axis=2)
    toa = d / SPEED_OF_LIGHT_M_S + rng.normal(0.0, SIGMA_S, d.shape)
    model = MeasurementModel(anchors_m=anchors, height_m=building.tracking_height_m, toa=ToaModel(sigma_s=SIGMA_S, p_los=1.0))
    q = 0.5
    pf = make_tracker("pf", model, wall_map=plan, limits=PEDESTRIAN, num_particles=particles,
                      accel_psd_m2_s3=q, rng=np.random.default_rng(seed + 1000))
    res = run_filter(pf, truth.time_s, toa)
    bound = posterior_crlb(truth.position_m[:, :2], truth.time_s, model, q, np.diag([100.0, 100.0, 4.0, 4.0]))
    keep = truth.time_s >= BURN_IN_S
    err = np.linalg.norm(res.states[keep, :2] - truth.position_m[keep, :2], axis=1)
    rmse = float(np.sqrt(np.mean(err**2)))
    pcrlb = float(np.sqrt(np.mean(bound.position_rmse_m[keep] ** 2)))
    return {"seed": seed, "rmse_m": rmse, "pcrlb_m": pcrlb, "ratio": rmse / pcrlb}


def nlos_config(trajectory: str | None, seconds: float, particles: int, seed: int) -> ScenarioConfig:
    radio = replace(RadioConfig(), toa_jitter_s=SIGMA_S)
    return ScenarioConfig(trajectory=trajectory, seconds=seconds, filters=("pf", "pf-free", "ekf"), particles=particles,
                          toa_sigma_s=1.4 * SIGMA_S, radio=radio, seed=seed)


def all_los_bound_m(building, truth, q: float = 0.5) -> float:
    """PCRLB position RMSE (after the burn-in) with every anchor LOS at the jitter σ alone."""
    model = MeasurementModel(anchors_m=building.anchor_positions_m(), height_m=building.tracking_height_m,
                             toa=ToaModel(sigma_s=SIGMA_S, p_los=1.0))
    bound = posterior_crlb(truth.position_m[:, :2], truth.time_s, model, q, np.diag([100.0, 100.0, 4.0, 4.0]))
    keep = truth.time_s >= BURN_IN_S
    return float(np.sqrt(np.mean(bound.position_rmse_m[keep] ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", default="mall")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--particles", type=int, default=4000)
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    args = ap.parse_args()
    building = load_building(args.map)

    print(f"== LOS: circle, TOA σ = {SIGMA_S * 1e9:g} ns, PF vs posterior CRLB (after {BURN_IN_S:g} s)")
    ratios = []
    for seed in args.seeds:
        r = los_case(building, args.seconds, args.particles, seed)
        ratios.append(r["ratio"])
        print(f"seed {seed}: PF RMSE {r['rmse_m']:.3f} m, PCRLB {r['pcrlb_m']:.3f} m, ratio {r['ratio']:.3f}")
    print(f"mean ratio {np.mean(ratios):.3f}")

    t0 = time.perf_counter()
    cfg = nlos_config(None, args.seconds, args.particles, 0)
    bias_map = scenario_bias_map(building, floor_plan(building), cfg, np.random.default_rng(MAP_SEED))
    print(f"\ntraced bias map: {bias_map.bias_s.shape[1]} x {bias_map.bias_s.shape[2]} cells of {cfg.bias_map_cell_m} m, "
          f"{bias_map.bias_samples_s.shape[2]} samples each, {bias_map.num_anchors} anchors ({time.perf_counter() - t0:.0f} s)")
    for traj in ("loop", "circle"):
        print(f"\n== NLOS: traced measurements, {traj}, receiver jitter {SIGMA_S * 1e9:g} ns")
        agg: dict[str, list] = {}
        bounds = []
        for seed in args.seeds:
            t0 = time.perf_counter()
            res = run_scenario(building, nlos_config(traj, args.seconds, args.particles, seed), bias_map=bias_map)
            bounds.append(all_los_bound_m(building, res.truth))
            m = res.measurements
            print(f"seed {seed}: {len(res.truth)} epochs, {100 * np.mean(~m.los):.0f} % links NLOS, "
                  f"{100 * np.mean(~np.isfinite(m.toa_s)):.0f} % undetected, "
                  f"median NLOS bias {1e9 * np.nanmedian(m.nlos_bias_s[~m.los]):.2f} ns ({time.perf_counter() - t0:.0f} s)")
            print(format_table(res.table()))
            for row in res.table():
                agg.setdefault(row["tracker"], []).append(row)
        print("mean over seeds:")
        for name, rows in agg.items():
            keys = ("rmse_m", "p95_m", "over_v_max", "wall_crossings", "coverage_95")
            print(f"  {name:<8}" + "  ".join(f"{k} {np.mean([r[k] for r in rows]):.3f}" for k in keys))
        pf = np.mean([r["rmse_m"] for r in agg["pf"]])
        print(f"  RMSE ratio ekf/pf {np.mean([r['rmse_m'] for r in agg['ekf']]) / pf:.2f}, "
              f"pf-free/pf {np.mean([r['rmse_m'] for r in agg['pf-free']]) / pf:.2f}; "
              f"all-LOS PCRLB {np.mean(bounds):.3f} m (pf/bound {pf / np.mean(bounds):.2f})")


if __name__ == "__main__":
    main()
