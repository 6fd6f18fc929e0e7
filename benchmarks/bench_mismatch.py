"""Trackers on a world that is not their map: perturbed materials, clutter, a door, another receiver.

    python benchmarks/bench_mismatch.py [--maps office lcorridor shoebox] [--seconds 30] [--particles 4000]
                                        [--seeds 0] [--cases ...] [--diffraction on|shadow|off] [--json]

Per map, one ground-truth walk (``raytrack simulate``'s default trajectory) is measured
in a *world* building by the ray tracer, while every tracker keeps the *map* — the
bundled mesh with its nominal materials, the default receiver, and (``pf``) the traced
first-arrival map of the map, not of the world. Cases:

* ``exact``     world = map (the inverse crime, for reference);
* ``materials`` every part's ε_r × U(0.7, 1.3) and thickness × U(0.5, 1.5);
* ``clutter``   metal cabinets (0.6 × 0.5 × 1.9 m) and people-sized absorbers the map
                lacks; the people move to new places every 5 s;
* ``door``      (office) a door the map has closed stands open in the world;
* ``receiver``  the world's receiver has 250 MHz instead of 500 MHz, a 6 dB worse noise
                figure and 0.3 ns of clock jitter;
* ``all``       materials + clutter + receiver together;
* ``receiver-known``  (only when ``--cases`` names it) the ``receiver`` log, with ``pf``'s
                map traced for the world's receiver — what ``raytrack track`` does when
                the user gives the radio flags of the receiver they have.

Trackers, with the same information (anchors, the receiver the map assumes, the TOA σ)
and the same settings as ``raytrack simulate``: ``pf`` (traced likelihood, adaptive
outlier weight, missed detections, walls), ``pf-free`` (the map-free robust mixture),
``ekf`` (innovation-gated); and, when Stone Soup imports, ``stonesoup``: an outside peer,
a Stone Soup bootstrap PF with a Gaussian-plus-uniform TOA likelihood (``peer_stonesoup.py``;
same σ, process noise and particle count, no map). No post-processing for any of them: the reported tracks as
estimated, so ``> v_max`` is unprojected. Wall crossings count the world's walls.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import shapely

from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import simulate_measurements
from raytrack.simulation.scenario import (
    ScenarioConfig,
    make_truth,
    scenario_bias_map,
    scenario_tracker,
    vertical_mirrors_m,
)
from raytrack.simulation.world import BODY, METAL, WOOD, Box, perturb_materials, with_boxes
from raytrack.tracking.metrics import track_metrics
from raytrack.tracking.multipath import split_epochs
from raytrack.tracking.results import TrackResult

sys.path.insert(0, str(Path(__file__).resolve().parent))  # peer_stonesoup beside this script
try:
    import stonesoup  # noqa: F401 - the outside peer, optional

    from peer_stonesoup import run_stonesoup_pf
except ImportError:  # pragma: no cover - depends on the machine
    run_stonesoup_pf = None
TRACKERS = ("pf", "pf-free", "ekf") + (("stonesoup",) if run_stonesoup_pf is not None else ())
OFFICE_DOORS = [(3.0, 4.85, 4.0, 5.15), (9.5, 4.85, 10.5, 5.15), (15.5, 4.85, 16.5, 5.15), (4.0, 6.85, 5.0, 7.15)]
SEGMENT_S = 5.0


def _free_boxes(plan, truth_xy, anchors_xy, rng, count, size, clearance_m) -> list[tuple]:
    """``count`` footprints of ``size`` in free space, ``clearance_m`` from the walk and the anchors."""
    keep_out = shapely.buffer(shapely.MultiPoint(np.vstack([truth_xy, anchors_xy])), clearance_m)
    free = plan.free_space.difference(keep_out)
    out, tries = [], 0
    lo, hi = np.array(free.bounds[:2]), np.array(free.bounds[2:])
    while len(out) < count and tries < 2000:
        tries += 1
        c = rng.uniform(lo, hi)
        fp = shapely.box(c[0] - size[0] / 2, c[1] - size[1] / 2, c[0] + size[0] / 2, c[1] + size[1] / 2)
        if free.contains(fp) and not any(fp.intersects(shapely.box(*o)) for o in out):
            out.append(fp.bounds)
    return out


def _joined(parts, num_epochs: int, num_anchors: int):
    """``(toa (T, M), components or None)`` of per-segment measurements ``[(epochs, Measurements)]``."""
    toa = np.full((num_epochs, num_anchors), np.nan)
    for idx, m in parts:
        toa[idx] = m.toa_s
    if parts[0][1].components is None:
        return toa, None
    from raytrack.channel.mpc import MultipathComponents

    cs = [(idx, m.components) for idx, m in parts]
    cir = np.concatenate([idx[c.cir_index // num_anchors] * num_anchors + c.cir_index % num_anchors for idx, c in cs])
    pick = lambda k: np.concatenate([getattr(c, k) for _, c in cs])  # noqa: E731
    return toa, MultipathComponents(cir, pick("delay_s"), pick("amplitude"), pick("delay_sigma_s"), pick("snr_db"),
                                    num_epochs * num_anchors)


def _clutter_measurements(building, plan, truth, radio, rng, cabinets: int, people: int, multipath: bool = False):
    """Measurements ``(toa, components or None)`` in a world with cabinets fixed and people re-placed every
    SEGMENT_S."""
    xy = truth.position_m[:, :2]
    anchors_xy = building.anchor_positions_m()[:, :2]
    fixed = [Box(b[:2], b[2:], 1.9, METAL, f"cabinet_{i}")
             for i, b in enumerate(_free_boxes(plan, xy, anchors_xy, rng, cabinets, (0.6, 0.5), 0.6))]
    parts = []
    seg = np.floor((truth.time_s - truth.time_s[0]) / SEGMENT_S).astype(int)
    for s in np.unique(seg):
        idx = np.flatnonzero(seg == s)
        here = xy[idx]
        boxes = fixed + [Box(b[:2], b[2:], 1.8, BODY, f"person_{i}")
                         for i, b in enumerate(_free_boxes(plan, here, anchors_xy, rng, people, (0.45, 0.3), 0.5))]
        world = with_boxes(building, boxes, name=f"{building.name}-clutter-{s}")
        parts.append((idx, simulate_measurements(world, truth.time_s[idx], truth.position_m[idx], rng, radio=radio,
                                                 multipath=multipath)))
    return _joined(parts, len(truth.time_s), len(anchors_xy))


def _door(building, plan, truth):
    """A door leaf closing the first office doorway the walk does not pass."""
    walk = shapely.LineString(truth.position_m[:, :2])
    for x0, y0, x1, y1 in OFFICE_DOORS:
        if not walk.intersects(shapely.box(x0, y0, x1, y1).buffer(0.3)):
            horizontal = (x1 - x0) > (y1 - y0)
            cy, cx = 0.5 * (y0 + y1), 0.5 * (x0 + x1)
            lo = (x0, cy - 0.02) if horizontal else (cx - 0.02, y0)
            hi = (x1, cy + 0.02) if horizontal else (cx + 0.02, y1)
            return Box(lo, hi, 2.1, WOOD, "closed_door")
    return None


def run_map(spec: str, seconds: float, particles: int, seed: int, only: tuple[str, ...] | None = None,
            diffraction: bool | str = "shadow", mpc: bool = False) -> list[dict]:
    building = load_building(spec)
    plan = floor_plan(building)
    cfg = ScenarioConfig(seconds=seconds, particles=particles, seed=seed,
                         radio=replace(ScenarioConfig().radio, diffraction=diffraction))
    rng = np.random.default_rng([seed, 7])
    truth = make_truth(building, plan, cfg, rng)
    assumed = cfg.radio
    maps = {"map": (building, plan, scenario_bias_map(building, plan, cfg, np.random.default_rng([seed, 8])))}
    other_rx = replace(assumed, bandwidth_hz=250e6, noise_figure_db=assumed.noise_figure_db + 6, toa_jitter_s=0.3e-9)
    cases: dict[str, tuple] = {}  # case -> ((toa (T, M), components or None), map key, world plan)
    M = len(building.anchors)
    meas = lambda world, radio: _joined([(np.arange(len(truth.time_s)), simulate_measurements(  # noqa: E731
        world, truth.time_s, truth.position_m, rng, radio=radio, multipath=mpc))], len(truth.time_s), M)
    cases["exact"] = (meas(building, assumed), "map", plan)
    cases["materials"] = (meas(perturb_materials(building, rng), assumed), "map", plan)
    cases["clutter"] = (_clutter_measurements(building, plan, truth, assumed, rng, cabinets=4, people=3, multipath=mpc),
                        "map", plan)
    if spec == "office":
        door = _door(building, plan, truth)
        if door is not None:
            closed = with_boxes(building, [door], name=f"{spec}-door-closed")
            closed_plan = floor_plan(closed)
            maps["door"] = (closed, closed_plan, scenario_bias_map(closed, closed_plan, cfg,
                                                                  np.random.default_rng([seed, 8])))
            cases["door"] = (meas(building, assumed), "door", plan)
    cases["receiver"] = (meas(building, other_rx), "map", plan)
    cluttered_rx = _clutter_measurements(perturb_materials(building, rng), plan, truth, other_rx, rng, 4, 3, mpc)
    cases["all"] = (cluttered_rx, "map", plan)

    rows = []
    for case, ((toa, components), key, world_plan) in cases.items():
        if only and case not in only:
            continue
        map_building, map_plan, traced = maps[key]
        rows += track_case(spec, case, seed, building, truth, toa, map_plan, traced, world_plan, cfg, particles,
                           components, map_building)
    if only and "receiver-known" in only:  # the receiver case's log, pf's map traced for the world's receiver
        told = scenario_bias_map(building, plan, replace(cfg, radio=other_rx), np.random.default_rng([seed, 8]))
        rows += [r for r in track_case(spec, "receiver-known", seed, building, truth, cases["receiver"][0][0], plan,
                                       told, plan, cfg, particles) if r["tracker"] in ("pf", "pf-free")]
    return rows


def track_case(spec, case, seed, building, truth, toa, map_plan, traced, world_plan, cfg, particles,
               components=None, map_building=None) -> list[dict]:
    """Every tracker of :data:`TRACKERS` on one ``(T, M)`` TOA log; one row of metrics each. With the
    log's multipath ``components`` (and the ``map_building`` whose walls it knows) also ``pf-mpc``."""
    rows = []
    blocked = np.mean(~np.isfinite(toa))
    names = TRACKERS + (("pf-mpc",) if components is not None else ())
    for i, name in enumerate(names):
        if name == "pf-mpc":  # pf's filter with the reflections' term, on the same first paths
            mb = building if map_building is None else map_building
            tracker = scenario_tracker(name, cfg, building.anchor_positions_m(), building.tracking_height_m, map_plan,
                                       traced, np.random.default_rng([seed, 100 + i]), vertical_mirrors_m(mb), mb)
            epochs = split_epochs(components, len(truth.time_s), len(building.anchors), first_paths="kept")
            res = TrackResult.from_steps([tracker.step(float(t), z, components=c)
                                          for t, z, c in zip(truth.time_s, toa, epochs)])
            states, covs = res.states, res.covariances
        elif name == "stonesoup":
            box = np.reshape(map_plan.free_space.bounds, (2, 2))
            states, covs = run_stonesoup_pf(truth.time_s, toa, building.anchor_positions_m(),
                                            building.tracking_height_m, sigma_s=cfg.toa_sigma_s,
                                            accel_psd=cfg.accel_psd_m2_s3, num_particles=particles, box_xy=box,
                                            seed=seed)
        else:
            tracker = scenario_tracker(name, cfg, building.anchor_positions_m(), building.tracking_height_m,
                                       map_plan, traced, np.random.default_rng([seed, 100 + i]))
            res = TrackResult.from_steps([tracker.step(float(t), z) for t, z in zip(truth.time_s, toa)])
            states, covs = res.states, res.covariances
        m = track_metrics(states, truth.state, truth.time_s, v_max_m_s=cfg.limits.v_max_m_s,
                          wall_map=world_plan, covariances=covs)
        rows.append({"map": spec, "case": case, "seed": seed, "tracker": name, "rmse_m": m.rmse_m, "p95_m": m.p95_m,
                     "over_v_max": m.frac_over_speed, "wall_crossings": m.wall_crossings,
                     "coverage_95": m.coverage_95, "missing": float(blocked)})
    return rows


def print_table(rows: list[dict], maps, trackers=TRACKERS) -> None:
    """Rows averaged over seeds, per map, case and tracker, with the pf / pf-free RMSE ratio."""
    print("map        case             tracker      RMSE m  p95 m  > v_max  wall x  95% cov  missing  pf/pf-free")
    for spec in maps:
        for case in dict.fromkeys(r["case"] for r in rows if r["map"] == spec):
            sel = [r for r in rows if r["map"] == spec and r["case"] == case]
            present = [t for t in trackers if any(r["tracker"] == t for r in sel)]
            agg = {t: {k: float(np.mean([r[k] for r in sel if r["tracker"] == t]))
                       for k in ("rmse_m", "p95_m", "over_v_max", "wall_crossings", "coverage_95", "missing")}
                   for t in present}
            ratio = agg["pf"]["rmse_m"] / agg["pf-free"]["rmse_m"]
            for t in present:
                a = agg[t]
                print(f"{spec:<10} {case:<16} {t:<12} {a['rmse_m']:>6.3f} {a['p95_m']:>6.3f} {a['over_v_max']:>7.1%}"
                      f" {a['wall_crossings']:>6.1f} {a['coverage_95']:>8.1%} {a['missing']:>8.1%}"
                      + (f" {ratio:>10.2f}" if t == "pf" else "")
                      + (f" {a['rmse_m'] / agg['pf']['rmse_m']:>10.2f} (pf-mpc / pf)" if t == "pf-mpc" else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=["office", "lcorridor", "shoebox"])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--particles", type=int, default=4000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--cases", nargs="+", help="run only these cases (default: all)")
    ap.add_argument("--diffraction", choices=("on", "shadow", "off"), default="shadow",
                    help="edge diffraction in the world's and the map's traces (default: the radio's, shadow)")
    ap.add_argument("--mpc", action="store_true",
                    help="also pf-mpc: the worlds' CIRs' multipath components scored against the map's walls "
                         "(the measurements then draw other noise: a table of its own)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    only = tuple(args.cases) if args.cases else None
    mode = {"on": True, "off": False, "shadow": "shadow"}[args.diffraction]
    rows = [r for spec in args.maps for seed in args.seeds
            for r in run_map(spec, args.seconds, args.particles, seed, only, mode, args.mpc)]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{args.seconds:g} s walks, {args.particles} particles, seeds {args.seeds}; no post-processing for any tracker")
    print_table(rows, args.maps, TRACKERS + (("pf-mpc",) if args.mpc else ()))


if __name__ == "__main__":
    main()
