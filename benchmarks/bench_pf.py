"""Particle-filter step time: 1k, 10k and 100k particles × 6 anchors, with walls and map-aware LOS.

    python benchmarks/bench_pf.py [--particles 1000 10000 100000] [--steps 30] [--map office]
                                  [--los exact raster traced] [--json]

Each step includes everything a mapped filter does: CV propagation with speed and
acceleration bounds, the wall test of every move (``WallMap.crosses_wall`` and
``contains``), the LOS/NLOS mixture likelihood with per-particle line of sight from
the wall map (``FloorPlanLos``: "exact" = wall-shadow polygons per anchor, "raster" =
a 0.05 m precomputed grid; "traced" = the traced bias map's per-cell TOA density,
``raytrack.simulation.biasmap``, built once before timing, needs ``--map``), the
speed-of-light constraint, the estimate (with the mode test), and resampling with
roughening when the ESS drops. ``--robust`` adds what ``raytrack track`` uses: the
adaptive outlier component and, with "traced", missed detections as evidence.

Without ``--map`` the wall map is synthetic: 100 random wall segments inside a
50 m × 40 m building outline, segment queries through Embree (embreex, as the tracer
uses it) when it imports and a vectorised numpy orientation test otherwise; ``contains``
is a prepared shapely polygon. With ``--map NAME`` the bundled map's ``FloorPlan`` is
used. Reports medians over ``--steps`` warm steps, and the share spent in the wall map.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import shapely

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.tracking import MeasurementModel, ParticleFilter, ParticleFilterConfig, ToaModel
from raytrack.tracking.constraints import wall_map_bounds
from raytrack.tracking.likelihood import OutlierModel
from raytrack.tracking.los import FloorPlanLos
from raytrack.tracking.models import make_measurement_model

HEIGHT_M = 1.2


class RandomWalls:
    """A synthetic WallMap: random thin walls inside a rectangular outline."""

    def __init__(self, rng: np.random.Generator, num_walls: int = 100, size_m: tuple[float, float] = (50.0, 40.0)):
        w, h = size_m
        centre = rng.uniform([2.0, 2.0], [w - 2.0, h - 2.0], size=(num_walls, 2))
        angle = rng.choice([0.0, np.pi / 2], size=num_walls) + rng.normal(0.0, 0.05, num_walls)
        half = rng.uniform(0.5, 3.0, num_walls)[:, None] * np.c_[np.cos(angle), np.sin(angle)]
        outline = np.array([[[0, 0], [w, 0]], [[w, 0], [w, h]], [[w, h], [0, h]], [[0, h], [0, 0]]], float)
        self.walls_m = np.concatenate([np.stack([centre - half, centre + half], axis=1), outline])
        self.bounds_xy = np.array([[0.0, 0.0], [w, h]])
        self._free = shapely.box(0.0, 0.0, w, h)
        shapely.prepare(self._free)
        self._scene = None
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            a, b = self.walls_m[:, 0], self.walls_m[:, 1]
            n = len(a)
            lo, hi = np.zeros(n), np.full(n, 3.0)
            v = np.concatenate([np.c_[a, lo], np.c_[b, lo], np.c_[b, hi], np.c_[a, hi]])
            i = np.arange(n)
            faces = np.concatenate([np.c_[i, i + n, i + 2 * n], np.c_[i, i + 2 * n, i + 3 * n]])
            self._scene = rtcore_scene.EmbreeScene()
            TriangleMesh(self._scene, v[faces].astype(np.float32))
        except ImportError:
            pass

    @property
    def backend(self) -> str:
        return "embree" if self._scene is not None else "numpy"

    def contains(self, points_xy: np.ndarray) -> np.ndarray:
        p = np.asarray(points_xy, dtype=np.float64)
        return shapely.contains_xy(self._free, p[:, 0], p[:, 1])

    def crosses_wall(self, a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
        a = np.asarray(a_xy, dtype=np.float64)
        b = np.asarray(b_xy, dtype=np.float64)
        if self._scene is not None:
            n = len(a)
            origins = np.c_[a, np.full(n, HEIGHT_M)].astype(np.float32)
            dirs = np.c_[b - a, np.zeros(n)].astype(np.float32)
            hit = self._scene.run(origins, dirs, query="OCCLUDED", dists=np.ones(n, np.float32))
            return np.asarray(hit) != -1
        out = np.zeros(len(a), dtype=bool)
        wa, wb = self.walls_m[:, 0], self.walls_m[:, 1]
        for s in range(0, len(a), 2000):  # chunks keep the (chunk × W) temporaries small
            p, r = a[s : s + 2000, None], (b - a)[s : s + 2000, None]
            q, u = wa[None], (wb - wa)[None]
            den = r[..., 0] * u[..., 1] - r[..., 1] * u[..., 0]
            qp = q - p
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (qp[..., 0] * u[..., 1] - qp[..., 1] * u[..., 0]) / den
                v = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / den
            out[s : s + 2000] = np.any((t >= 0) & (t <= 1) & (v >= 0) & (v <= 1), axis=1)
        return out


def free_walk(wall_map, rng: np.random.Generator, steps: int, dt: float) -> np.ndarray:
    """A walking truth that never crosses a wall (rejected moves turn around)."""
    lo, hi = wall_map_bounds(wall_map)
    while True:
        p = rng.uniform(lo + 1.0, hi - 1.0)
        if wall_map.contains(p[None])[0]:
            break
    out, heading = [p], rng.uniform(0.0, 2.0 * np.pi)
    for _ in range(steps - 1):
        for _ in range(20):
            q = out[-1] + 1.2 * dt * np.array([np.cos(heading), np.sin(heading)])
            if wall_map.contains(q[None])[0] and not wall_map.crosses_wall(out[-1][None], q[None])[0]:
                break
            heading = rng.uniform(0.0, 2.0 * np.pi)
        else:
            q = out[-1]
        out.append(q)
        heading += rng.normal(0.0, 0.2)
    return np.array(out)


def anchors_for(wall_map, rng: np.random.Generator) -> np.ndarray:
    """Six anchors near the corners and edge midpoints (the synthetic map)."""
    lo, hi = wall_map_bounds(wall_map)
    xs = [lo[0] + 0.5, (lo[0] + hi[0]) / 2, hi[0] - 0.5]
    pts = np.array([[x, y] for y in (lo[1] + 0.5, hi[1] - 0.5) for x in xs])
    return np.c_[pts, np.full(6, 2.5)]


def bench(wall_map, anchors: np.ndarray, n: int, steps: int, los: str, rng: np.random.Generator,
          traced=None, robust: bool = False) -> dict:
    dt = 0.1
    truth = free_walk(wall_map, rng, steps + 5, dt)
    geometric = FloorPlanLos(wall_map, anchors, raster_m=0.05 if los == "raster" else None)
    hook = traced if los == "traced" else geometric
    if los == "traced":
        model = make_measurement_model(anchors, HEIGHT_M, ToaModel(sigma_s=1e-9), likelihood="traced",
                                       traced_map=traced, robust=robust, missed=robust)
    else:
        model = MeasurementModel(anchors, HEIGHT_M, ToaModel(sigma_s=1e-9), los_prior=hook,
                                 outlier=OutlierModel() if robust else None)
    d = model.ranges_m(truth)
    if los == "traced":  # measurements from the same physics: a traced sample of the truth's cell per link
        walls = traced.walls  # the stated receiver's wall-delay hypotheses
        nominal = walls.hypothesis(walls.num_hypotheses - 1)  # the nominal slab's samples
        cell, _ = nominal.cell_index(truth)
        samples = nominal.bias_samples_s[:, cell]  # (M, T, J)
        pick = rng.integers(0, samples.shape[2], samples.shape[:2])
        bias = np.take_along_axis(samples, pick[..., None], axis=2)[..., 0].T
        bias = np.where(np.isfinite(bias), bias, np.nanmedian(samples, axis=2).T)
        toa = d / SPEED_OF_LIGHT_M_S + np.nan_to_num(bias) + 1e-9 * rng.standard_normal(d.shape)
    else:
        blocked = ~geometric.line_of_sight_all(truth)
        toa = (d + blocked * rng.exponential(0.9, d.shape)) / SPEED_OF_LIGHT_M_S + 1e-9 * rng.standard_normal(d.shape)
    config = ParticleFilterConfig(num_particles=n)
    pf = ParticleFilter(model, config, np.random.default_rng(1), wall_map=wall_map)
    times, errors = [], []
    for k in range(len(truth)):
        t0 = time.perf_counter()
        res = pf.step(k * dt, toa[k])
        if k >= 5:
            times.append(time.perf_counter() - t0)
            errors.append(float(np.hypot(*(res.state[:2] - truth[k]))))
    # the map alone: one move test and the LOS of every anchor for n particles
    xy = pf.particles[:, :2]
    moved = xy + rng.normal(0.0, 0.1, xy.shape)
    wm = []
    for _ in range(5):
        t0 = time.perf_counter()
        wall_map.crosses_wall(xy, moved)
        wall_map.contains(moved)
        if los == "traced":
            hook.log_pdf(xy, np.zeros((len(xy), len(anchors))), np.arange(len(anchors)))
        else:
            hook.los_and_bias(xy)
        wm.append(time.perf_counter() - t0)
    return {
        "particles": n,
        "los": los,
        "step_ms_median": 1e3 * float(np.median(times)),
        "wall_map_ms_median": 1e3 * float(np.median(wm)),
        "error_m_median": float(np.median(errors)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--map", help="a bundled map (its FloorPlan) instead of the synthetic walls")
    ap.add_argument("--los", nargs="+", choices=("exact", "raster", "traced"), default=["exact", "raster"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--robust", action="store_true",
                    help="the robust likelihood of raytrack track: adaptive outlier weight (and, traced, missed "
                         "detections as evidence)")
    ap.add_argument("--json", action="store_true", help="print JSON lines instead of a table")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    if args.map:
        from raytrack.geometry.floorplan import floor_plan
        from raytrack.io import load_building

        building = load_building(args.map)
        wall_map = floor_plan(building, HEIGHT_M)
        anchors = building.anchor_positions_m()[:6]
        traced = None
        if "traced" in args.los:
            from dataclasses import replace

            from raytrack.simulation.biasmap import traced_band_maps

            six = replace(building, anchors=building.anchors[:6])
            # the wall-delay and bandwidth hypotheses the trackers use: the robust step also scores them
            traced = traced_band_maps(six, wall_map, np.random.default_rng(args.seed), samples_per_cell=4,
                                      height_m=HEIGHT_M)
        label = f"map {args.map} ({len(wall_map.walls_m)} wall segments, {len(anchors)} anchors)"
    else:
        if "traced" in args.los:
            ap.error("--los traced needs --map")
        wall_map = RandomWalls(rng)
        anchors = anchors_for(wall_map, rng)
        traced = None
        label = f"synthetic ({len(wall_map.walls_m)} wall segments, {wall_map.backend} queries, 6 anchors)"
    if not args.json:
        print(f"PF step, {label}; medians over {args.steps} steps")
        print(f"{'particles':>10} {'los':>7} {'step ms':>9} {'wall map ms':>12} {'error m':>8}")
    for n in args.particles:
        for los in args.los:
            r = bench(wall_map, anchors, n, args.steps, los, np.random.default_rng(args.seed + n), traced, args.robust)
            if args.json:
                print(json.dumps(r))
            else:
                print(f"{n:>10} {los:>7} {r['step_ms_median']:>9.2f} {r['wall_map_ms_median']:>12.2f} "
                      f"{r['error_m_median']:>8.3f}")


if __name__ == "__main__":
    main()
