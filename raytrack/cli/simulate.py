"""``raytrack simulate``: the whole pipeline on a map, printed, plotted and recorded."""

from __future__ import annotations

import argparse
import time

from raytrack.cli.arguments import (add_allow_outside, add_diffraction, add_scattering, add_wall_model, particle_count,
                                    positive_finite, scattering_fields)
from raytrack.cli.plural import plural
from raytrack.errors import InputError

HELP = "simulate a walk through a map, track it, print metrics, record to Rerun"
DESCRIPTION = """\
Simulate a target walking through a building and track it:

  1. ground truth from a trajectory (the map's default walk, a circle, a random walk
     that never crosses a wall, or one of the map's named trajectories);
  2. for every anchor and epoch, every specular path traced through the building
     (exact image-source method, walls penetrated by the direct path), and the
     edge-diffracted paths (alone or with a reflection before or after the edge) to
     the receivers in a wall's shadow, where one can arrive first (--diffraction
     shadow, the default; on: to every receiver; off: none); with --scattering also
     the paths scattered diffusely off rough walls (TX -> a wall tile -> RX); the
     first path detected on the noisy band-limited CIR (UWB: 6.5 GHz, 500 MHz) — so
     NLOS bias comes from the physics — and the RSS; the pf's traced map is built
     with the same paths;
  3. the chosen trackers run on those measurements;
  4. a metrics table per tracker: RMSE, p95, max error, largest step-to-step jump,
     share of steps implying a speed above v_max, estimate-path wall crossings,
     95 % ellipse coverage, NEES and milliseconds per step.

Trackers (--filters, comma separated):
  pf       map-aware constrained particle filter: per hypothesis the traced map says
           which anchors are LOS and how late their first arrival is; moves through
           walls and beyond v_max/a_max are rejected
  pf-free  the same particle filter without the map (LOS/NLOS mixture, no walls)
  ekf      robust extended Kalman filter (TOA Jacobian, innovation gating)
  ukf      unscented Kalman filter
  kf       linear Kalman filter on least-squares position fixes
  pf-mpc   the pf's filter whose anchors report the multipath components of their
           CIRs (delays of the direct path and its reflections, extracted from the
           noisy band-limited CIR), scored against the map's virtual anchors (walls,
           floor, ceiling) instead of the first path; needs --measurements mpc
  pf-doppler the pf that also weighs each anchor's measured Doppler shift against the
           shift its direct path would have (a robust mixture: a reflection detected
           first is an outlier); needs --doppler

Measurements (--measurements): toa (the first path of each CIR, and RSS), or mpc (also
the multipath components of every CIR; adds pf-mpc to the default trackers).
--anchors ID[,ID...] simulates and tracks with those of the map's anchors only.
--doppler: the receiver also measures the Doppler shift of each link's first detected
path (the traced path nearest its TOA, for the true velocity) with Gaussian noise of
--doppler-sigma-hz (default 3 Hz: the first-path tap's phase compared over 10 ms at
15 dB SNR; 1 m/s of radial speed is 21.7 Hz at 6.5 GHz), and pf-doppler joins the
trackers, assuming that noise and 3 Hz of direct-path model error in quadrature. The
other rows are the same as without --doppler.

A Rerun recording (scene, rays, particles, estimates, ellipses, CIRs, error/ESS/NEES
plots; see README "Rerun recordings") is written to MAPNAME.rrd unless --rrd names
another file or --no-rrd; open it with `raytrack view`.
--report writes PNG plots (trajectories over the floor plan, error over time, error
CDF) and the table as Markdown and JSON.
"""

EPILOG = """\
examples:
  raytrack simulate office --rrd office.rrd
  raytrack simulate mall --trajectory circle --seconds 40 --filters pf,pf-free,ekf --report out/
  raytrack simulate lcorridor --trajectory random-walk --seed 3 --quiet --no-rrd
  raytrack simulate office --measurements mpc --anchors A1 --bandwidth-hz 1e9 --no-rrd
  raytrack simulate office --seconds 30 --doppler --no-rrd
"""

DEFAULT_FILTERS = "pf,pf-free,ekf"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("map", metavar="MAP", help="bundled map name (see `raytrack maps list`) or mesh file")
    add_wall_model(p)
    add_allow_outside(p)
    p.add_argument("--trajectory", default=None, metavar="KIND",
                   help="circle | waypoints | random-walk | NAME of a map trajectory (default: the map's)")
    p.add_argument("--seconds", type=positive_finite("seconds"), default=None, metavar="T",
                   help="duration (default: one walk of the map's trajectory, at most 60 s; 30 s otherwise)")
    p.add_argument("--rate-hz", type=positive_finite("hertz"), default=10.0, metavar="R",
                   help="epochs per second (default 10)")
    p.add_argument("--filters", default=None, metavar="LIST",
                   help=f"comma-separated trackers: pf, pf-mpc, pf-doppler, pf-free, ekf, ukf, kf (default "
                        f"{DEFAULT_FILTERS}, and pf-mpc with --measurements mpc, pf-doppler with --doppler)")
    p.add_argument("--measurements", choices=("toa", "mpc"), default="toa",
                   help="toa: first paths (and RSS); mpc: also each CIR's multipath components (default toa)")
    p.add_argument("--doppler", action="store_true",
                   help="also measure each first detected path's Doppler shift and add the pf-doppler tracker")
    p.add_argument("--doppler-sigma-hz", type=positive_finite("hertz"), default=None, metavar="S",
                   help="noise of the measured Doppler shifts, with --doppler (default 3)")
    p.add_argument("--anchors", default=None, metavar="ID[,ID...]",
                   help="use only these of the map's anchors (default: all)")
    p.add_argument("--bandwidth-hz", type=positive_finite("hertz"), default=None, metavar="B",
                   help="receiver bandwidth (default 5e8)")
    p.add_argument("--max-order", type=int, default=2, metavar="K", help="reflections traced (default 2)")
    add_diffraction(p, default="shadow", help_tail="default shadow")
    add_scattering(p)
    p.add_argument("--particles", type=particle_count, default=4000, metavar="N", help="particles per filter (default 4000)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of every random draw (default 0)")
    p.add_argument("--rrd", default=None, metavar="FILE",
                   help="write the Rerun recording here (default: MAPNAME.rrd in the current folder)")
    p.add_argument("--no-rrd", action="store_true", help="do not write a recording")
    p.add_argument("--report", default=None, metavar="DIR", help="write PNG plots and the table (md, json) here")
    p.add_argument("--all-particles", action="store_true",
                   help="record every particle of each cloud (default: a strided 500 per epoch, coloured by weight; "
                        "full clouds make most of a file)")
    p.add_argument("--quiet", action="store_true", help="no progress bar; print only the table")
    p.set_defaults(func=run)




def _anchor_ids(text: str, building) -> tuple[str, ...]:  # noqa: ANN001 - a Building (imported lazily)
    """``--anchors A1,A3`` as ids of the map's anchors: a clear error naming the flag otherwise."""
    ids = tuple(a.strip() for a in text.split(","))
    if not text.strip() or not all(ids):
        raise InputError(f"--anchors: give one or more anchor ids separated by commas, got {text!r}")
    known = [a.id for a in building.anchors]
    unknown = [a for a in ids if a not in known]
    if unknown:
        raise InputError(f"--anchors: unknown anchor id(s) {', '.join(map(repr, unknown))} for map {building.name!r}; "
                         f"its anchors are {', '.join(known) or 'none'}")
    if len(set(ids)) != len(ids):
        raise InputError(f"--anchors: an anchor is named twice in {text!r}")
    return ids


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from raytrack.io import load_building
    from raytrack.simulation.measurements import DOPPLER_SIGMA_HZ, RadioConfig
    from raytrack.simulation.report import format_table
    from raytrack.simulation.scenario import ScenarioConfig, run_scenario

    t_start = time.perf_counter()
    building = load_building(args.map, wall_model=args.wall_model)
    if args.allow_outside:  # the map's own flag, as its sidecar's allow_outside = true would set it
        building = replace(building, allow_outside=True)
    if args.rrd is None and not args.no_rrd:
        args.rrd = f"{building.name}.rrd"
    if args.no_rrd:
        args.rrd = None
    if args.filters is None:
        filters = tuple(DEFAULT_FILTERS.split(",")) + (("pf-mpc",) if args.measurements == "mpc" else ())
    else:
        filters = tuple(f.strip() for f in args.filters.split(",") if f.strip())
        if "pf-mpc" in filters and args.measurements != "mpc":
            raise InputError("--filters: pf-mpc needs the multipath components: add --measurements mpc")
        if "pf-doppler" in filters and not args.doppler:
            raise InputError("--filters: pf-doppler needs the Doppler measurements: add --doppler")
    if args.doppler_sigma_hz is not None and not args.doppler:
        raise InputError("--doppler-sigma-hz sets the noise of the Doppler measurements: add --doppler")
    if args.doppler and "pf-doppler" not in filters:
        filters += ("pf-doppler",)
    doppler_sigma_hz = None
    if args.doppler:
        doppler_sigma_hz = DOPPLER_SIGMA_HZ if args.doppler_sigma_hz is None else args.doppler_sigma_hz
    anchors = None if args.anchors is None else _anchor_ids(args.anchors, building)
    radio = replace(RadioConfig(), max_order=args.max_order, diffraction=args.diffraction, **scattering_fields(args))
    if args.bandwidth_hz is not None:
        radio = replace(radio, bandwidth_hz=args.bandwidth_hz)
    cfg = ScenarioConfig(trajectory=args.trajectory, seconds=args.seconds, rate_hz=args.rate_hz, filters=filters,
                         particles=args.particles, seed=args.seed, radio=radio, measurements=args.measurements,
                         anchors=anchors, doppler_sigma_hz=doppler_sigma_hz)
    bar = None
    if not args.quiet:
        from raytrack.progress import progress as make_progress

        bar = make_progress(100, f"simulate {building.name}", "%")

    def advance(percent: int, stage: str) -> None:
        if bar is not None and percent != bar.n:
            bar.set_postfix_str(stage, refresh=False)
            bar.update(percent - bar.n)

    def progress(stage: str, fraction: float) -> None:
        advance(int(round(100 * fraction * (0.85 if args.rrd else 1.0))), stage)

    result = run_scenario(building, cfg, progress=progress, keep_particles=bool(args.rrd))
    if args.rrd:
        from raytrack.viz import open_recording
        from raytrack.viz.blueprint import default_blueprint
        from raytrack.viz.scenario import MAX_PARTICLES, record_scenario

        def rec_progress(fraction: float) -> None:
            advance(int(round(85 + 15 * fraction)), "recording")

        with open_recording(args.rrd, recording_id=f"raytrack-{building.name}-{args.seed}",
                            blueprint=default_blueprint(list(result.measurements.anchor_ids),
                                                        trails=list(result.runs))) as rec:
            record_scenario(rec, result, progress=rec_progress,
                            max_particles=None if args.all_particles else MAX_PARTICLES)
    if bar is not None:
        advance(100, "done")
        bar.close()
    written = []
    if args.report:
        from raytrack.simulation.report import write_report

        written = write_report(result, args.report)
    meas = result.measurements
    if not args.quiet:
        import numpy as np

        print(f"{building.name}: {plural(len(result.truth), 'epoch')} at {cfg.rate_hz:g} Hz ({result.truth.name}), "
              f"{plural(len(meas.anchor_ids), 'anchor')}, {100 * float(np.mean(~meas.los)):.0f} % of links NLOS, "
              f"{100 * float(np.mean(~np.isfinite(meas.toa_s))):.0f} % undetected")
    print(format_table(result.table()))
    if not args.quiet:
        if args.rrd:
            print(f"recording: {args.rrd}  (open with `raytrack view {args.rrd}`)")
        if written:
            print(f"report: {', '.join(str(p) for p in written)}")
        print(f"wall time {time.perf_counter() - t_start:.1f} s")
    return 0
