"""``raytrack track``: estimate a target's track from TOA/RSS measurements."""

from __future__ import annotations

import argparse
import logging
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from raytrack.cli.arguments import add_diffraction, add_scattering, check_output, map_inputs, particle_count
from raytrack.cli.plural import plural
from raytrack.errors import InputError, MapError

# The choices as plain names: importing raytrack.tracking here would cost every raytrack
# command its start-up (scipy.stats); a test keeps them equal to the library's.
PRESET_NAMES = ("pedestrian", "vehicle")
LIKELIHOOD_NAMES = ("traced", "floorplan", "mixture")

DESCRIPTION = """\
Estimate the track of one target from per-epoch TOA (and optionally RSS) measurements
of fixed anchors, with a filter that respects the physics: nothing outruns light,
the target's speed and acceleration are bounded, and with a map it never walks
through a wall.

Inputs
  ANCHORS.csv   anchor_id,x_m,y_m[,z_m]        (no z_m: the anchor is at the tracking height)
  MEAS.csv      time_s,anchor_id,toa_s[,rss_dbm][,doppler_hz]
                one row per anchor per epoch, in time order; toa_s is the one-way flight
                time in seconds; an empty cell or nan is a missing value. doppler_hz is
                the Doppler shift of the anchor's first path (Hz, positive when the target
                approaches it), used by the pf with --doppler-sigma-hz.

  MPC.csv       time_s,anchor_id,delay_s,amplitude_db[,delay_sigma_s]   (--mpc, needs --map)
                multipath components of each CIR, one row per component, in time order;
                an epoch lists every anchor's CIR: an anchor without a row that epoch
                detected nothing. Each time must be an epoch of MEAS.csv; the pf then
                scores those anchors' components against the map's virtual anchors
                (direct path, wall, floor and ceiling reflections) instead of their TOA.

Output
  EST.csv       time_s,x_m,y_m,vx_m_s,vy_m_s,cov_xx_m2,cov_xy_m2,cov_yy_m2
                one row per epoch, written atomically.

Filters (--filter)
  pf    particle filter (default): robust TOA likelihood (an outlier component whose
        weight adapts to the log), hard speed-of-light and motion bounds; with --map it
        rejects moves through walls and weighs each hypothesis with the map (--likelihood).
  ekf   extended Kalman filter on the ranges c*toa (and RSS), with a 5-sigma gate.
  ukf   unscented Kalman filter on the same measurements.
  kf    linear Kalman filter on per-epoch least-squares position fixes (>= 3 anchors).

Likelihoods of the pf with --map (--likelihood)
  traced     (default) the map's traced first-arrival density: per hypothesis, the bias the
             receiver (the radio options below) would report there, and how likely it
             reports anything at all, so a missing TOA is evidence. Traced once per mesh,
             anchors and radio, then cached (--cache-dir).
  floorplan  LOS/NLOS mixture with the floor plan's line of sight per hypothesis.
  mixture    the map-free LOS/NLOS mixture (walls still constrain the motion).

RSS is used only when --rss-ref-dbm (received power at 1 m) is given.

Doppler (--doppler-sigma-hz S, pf only): each doppler_hz is weighed against the shift of
the anchor's direct path, v . u / lambda (u the unit vector to the anchor, lambda at
--frequency-hz, else the map's carrier, else 6.5 GHz): Gaussian with S Hz of receiver
noise and 3 Hz of model error in quadrature (a near reflection detected first), mixed
with a uniform outlier share (a far one); it informs the velocity.

Bad input (unknown anchor ids, times going back, unparseable numbers) stops with the
file and row; negative TOA values and epochs without any value are warned about, with
the row, and treated as missing.

Examples
  raytrack track --anchors anchors.csv --measurements meas.csv --out est.csv
  raytrack track --map office --measurements meas.csv --out est.csv --filter ekf
  raytrack track --map office --anchors ANCHORS.csv --measurements MEAS.csv --out est.csv \
      --radio-from my-dataset/
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "track",
        help="estimate a track from TOA/RSS measurements (pf, ekf, ukf, kf)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    io = p.add_argument_group("files")
    io.add_argument("--map", metavar="MAP", help="bundled map name or mesh file; enables walls (default: open space)")
    io.add_argument("--anchors", metavar="ANCHORS.csv", type=Path, help="anchor positions (default: the map's anchors)")
    io.add_argument("--measurements", metavar="MEAS.csv", type=Path, required=True, help="TOA/RSS measurements")
    io.add_argument("--mpc", metavar="MPC.csv", type=Path,
                    help="multipath components per epoch and anchor (pf with --map): the multipath-assisted filter")
    io.add_argument("--out", metavar="EST.csv", type=Path, required=True, help="where to write the estimates")
    io.add_argument(
        "--rrd", metavar="FILE", type=Path,
        help="also write a Rerun recording: the map, the anchors and the track with its 95 %% ellipses",
    )
    f = p.add_argument_group("filter")
    f.add_argument("--filter", choices=("pf", "ekf", "ukf", "kf"), default="pf", help="tracker (default: pf)")
    f.add_argument("--particles", type=particle_count, default=5000, metavar="N", help="particles of the pf (default: 5000)")
    f.add_argument("--seed", type=int, default=0, metavar="N", help="random seed of the pf (default: 0)")
    f.add_argument(
        "--wall-policy", choices=("reject", "reflect"), default="reject",
        help="pf: a move through a wall is rejected, or the particle bounces back (default: reject)",
    )
    f.add_argument(
        "--los-raster-m", type=float, default=0.05, metavar="M",
        help="pf with --map: anchor line of sight is precomputed on a grid of this cell size "
             "(default: 0.05 m; 0 = exact for every particle, slower)",
    )
    m = p.add_argument_group("motion")
    m.add_argument("--preset", choices=PRESET_NAMES, default="pedestrian",
                   help="defaults for the three options below: pedestrian 2 m/s, 3 m/s², q 1.5; "
                        "vehicle 40 m/s, 10 m/s², q 4 (raytrack.tracking.PRESETS; default: pedestrian)")
    m.add_argument("--v-max-m-s", type=float, metavar="V", help="largest speed, m/s")
    m.add_argument("--a-max-m-s2", type=float, metavar="A", help="largest acceleration, m/s²")
    m.add_argument("--accel-psd", type=float, metavar="Q", help="CV process-noise density, m²/s³")
    m.add_argument("--height-m", type=float, metavar="H",
                   help="height of the target's antenna (default: the map's tracking height, else 1.0)")
    s = p.add_argument_group("measurement noise")
    s.add_argument("--toa-sigma-s", type=float, default=0.5e-9, metavar="S",
                   help="LOS TOA standard deviation in seconds (default: 5e-10, about 0.15 m)")
    s.add_argument("--p-los", type=float, default=0.9, metavar="P",
                   help="prior probability that a link is LOS without a map (default: 0.9; 1 = pure Gaussian)")
    s.add_argument("--nlos-bias-s", type=float, default=3e-9, metavar="S",
                   help="mean excess delay of an NLOS link in seconds (default: 3e-9)")
    s.add_argument("--rss-ref-dbm", type=float, metavar="P0", help="received power at 1 m; enables RSS")
    s.add_argument("--path-loss-exponent", type=float, default=2.0, metavar="N", help="log-distance exponent (default: 2)")
    s.add_argument("--rss-sigma-db", type=float, default=4.0, metavar="S", help="RSS standard deviation (default: 4 dB)")
    s.add_argument("--doppler-sigma-hz", type=float, metavar="S",
                   help="pf: weigh MEAS.csv's doppler_hz column; the receiver's shift noise in Hz (the filter adds "
                        "3 Hz of direct-path model error and a robust outlier share; default: the column is unused)")
    s.add_argument("--no-robust", action="store_true",
                   help="pf: none of the robust terms (adaptive outlier component, missed-detection evidence, "
                        "noise scale, wall-delay and bandwidth hypotheses, the likelihood's power)")
    lk = p.add_argument_group("map likelihood (pf with --map)")
    lk.add_argument("--likelihood", choices=LIKELIHOOD_NAMES, default="traced",
                    help="traced first-arrival density, floor-plan line of sight, or map-free mixture (default: traced)")
    lk.add_argument("--map-cell-m", type=float, default=0.5, metavar="M",
                    help="raster of the traced map (default: 0.5 m)")
    lk.add_argument("--map-samples", type=int, default=8, metavar="N",
                    help="traced points per raster cell and anchor (default: 8)")
    lk.add_argument("--cache-dir", type=Path, metavar="DIR",
                    help="where traced maps are cached (default: $RAYTRACK_CACHE_DIR, else ~/.cache/raytrack)")
    lk.add_argument("--no-cache", action="store_true", help="trace the map afresh and do not cache it")
    r = p.add_argument_group("receiver (the traced map's radio; defaults: UWB channel 5, "
                             "a DW1000-class receiver)")
    r.add_argument("--radio-from", metavar="DATASET_DIR", type=Path,
                   help="take the radio below from a raytrack dataset's dataset.json (the receiver that made it)")
    r.add_argument("--frequency-hz", type=float, metavar="F", help="carrier (default: the map's)")
    r.add_argument("--bandwidth-hz", type=float, metavar="B", help="signal bandwidth (default: 5e8)")
    r.add_argument("--max-order", type=int, metavar="K", help="reflections traced (default: 2)")
    add_diffraction(r, default=None, help_tail="the map is traced with the radio's own setting (a --radio-from "
                                               "dataset's, else off) unless this says otherwise")
    add_scattering(r, unset=True)  # a --radio-from radio keeps its own unless a flag says otherwise
    r.add_argument("--detector", choices=("threshold", "leading_edge"), help="first-path detector (default: threshold)")
    r.add_argument("--threshold-db", type=float, metavar="DB",
                   help="first-path threshold below the strongest CIR sample (default: 12)")
    r.add_argument("--tx-power-dbm", type=float, metavar="P", help="transmit EIRP over the band (default: -14.3)")
    r.add_argument("--noise-figure-db", type=float, metavar="NF", help="receiver noise figure (default: 6)")
    r.add_argument("--processing-gain-db", type=float, metavar="G", help="preamble integration gain (default: 30)")
    r.add_argument("--snr-db", type=float, metavar="SNR",
                   help="an AGC receiver: noise this far below each link's strongest path, instead of the link budget")
    p.set_defaults(func=run)


def _positive(name: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a finite number > 0, got {value}")


def _load_map(name: str, height_m: float | None):  # noqa: ANN202 - Building/FloorPlan come from optional modules
    try:
        from raytrack.geometry.floorplan import floor_plan
        from raytrack.io import load_building
    except ImportError as exc:
        raise MapError(f"--map needs raytrack.io.load_building and raytrack.geometry.floorplan ({exc})") from None
    building = load_building(name)
    h = float(building.tracking_height_m) if height_m is None else height_m
    return building, floor_plan(building, h), h


def _radio(args: argparse.Namespace):  # noqa: ANN202 - RadioConfig comes from simulation
    """The receiver of the traced map: ``--radio-from``'s, then each radio flag given."""
    import json
    from dataclasses import fields, replace

    from raytrack.simulation.measurements import RadioConfig

    radio = RadioConfig()
    if args.radio_from is not None:
        path = args.radio_from / "dataset.json" if args.radio_from.is_dir() else args.radio_from
        try:
            manifest = json.loads(path.read_text(encoding="utf-8"))
            stored = manifest["config"]["radio"]
        except FileNotFoundError:
            raise InputError(f"--radio-from: {path} not found (give a dataset folder or its dataset.json)") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise InputError(f"--radio-from: {path} is not a raytrack dataset manifest ({type(exc).__name__}: {exc})") from None
        known = {f.name for f in fields(RadioConfig)}
        if not isinstance(stored, dict) or set(stored) - known:
            raise InputError(f"--radio-from: {path}: unknown radio keys {sorted(set(stored) - known)}")
        radio = RadioConfig(**stored)
    flags = {"frequency_hz": args.frequency_hz, "bandwidth_hz": args.bandwidth_hz, "max_order": args.max_order,
             "detection": args.detector, "threshold_db": args.threshold_db, "tx_power_dbm": args.tx_power_dbm,
             "noise_figure_db": args.noise_figure_db, "processing_gain_db": args.processing_gain_db,
             "diffraction": args.diffraction, "scattering": args.scattering,
             "scattering_tile_m": args.scattering_tile_m, "scattering_coefficient": args.scattering_coefficient}
    given = {k: v for k, v in flags.items() if v is not None}
    for name in ("frequency_hz", "bandwidth_hz"):
        if name in given and not (math.isfinite(given[name]) and given[name] > 0):
            raise InputError(f"--{name.replace('_', '-')} must be a finite number > 0, got {given[name]}")
    if "max_order" in given and not 0 <= given["max_order"] <= 6:
        raise InputError(f"--max-order must be in 0..6, got {given['max_order']}")
    for name in ("threshold_db", "tx_power_dbm", "noise_figure_db", "processing_gain_db"):
        if name in given and not math.isfinite(given[name]):
            raise InputError(f"--{name.replace('_', '-')} must be finite, got {given[name]}")
    return replace(radio, **given)


def run(args: argparse.Namespace) -> int:
    from raytrack.tracking.motion import PRESETS

    preset = PRESETS[args.preset]
    v_max = preset.limits.v_max_m_s if args.v_max_m_s is None else args.v_max_m_s
    a_max = preset.limits.a_max_m_s2 if args.a_max_m_s2 is None else args.a_max_m_s2
    q = preset.accel_psd_m2_s3 if args.accel_psd is None else args.accel_psd
    for name, value in (("--v-max-m-s", v_max), ("--a-max-m-s2", a_max), ("--accel-psd", q),
                        ("--toa-sigma-s", args.toa_sigma_s), ("--nlos-bias-s", args.nlos_bias_s),
                        ("--rss-sigma-db", args.rss_sigma_db), ("--path-loss-exponent", args.path_loss_exponent),
                        ("--map-cell-m", args.map_cell_m), ("--doppler-sigma-hz", args.doppler_sigma_hz)):
        _positive(name, value)
    if not (math.isfinite(args.los_raster_m) and args.los_raster_m >= 0):
        raise InputError(f"--los-raster-m must be >= 0, got {args.los_raster_m}")
    if args.map_samples < 1:
        raise InputError(f"--map-samples must be >= 1, got {args.map_samples}")
    if not 0.0 <= args.p_los <= 1.0:
        raise InputError(f"--p-los must be in [0, 1], got {args.p_los}")
    if args.height_m is not None and not math.isfinite(args.height_m):
        raise InputError(f"--height-m must be finite, got {args.height_m}")
    if args.snr_db is not None and not math.isfinite(args.snr_db):
        raise InputError(f"--snr-db must be finite, got {args.snr_db}")
    if args.mpc is not None and not args.map:
        raise InputError("--mpc needs --map: the components are scored against the map's walls (virtual anchors)")
    if args.doppler_sigma_hz is not None and args.filter != "pf":
        raise InputError(f"--doppler-sigma-hz needs --filter pf (the Doppler term weighs particles), "
                         f"got --filter {args.filter}")
    if args.mpc is not None and args.filter != "pf":
        raise InputError(f"--mpc needs --filter pf (the multipath term weighs particles), got --filter {args.filter}")
    check_output(args.out, [("--measurements", args.measurements), ("--anchors", args.anchors), ("--mpc", args.mpc),
                            ("--rrd", args.rrd), *map_inputs(args.map)])
    radio = _radio(args)

    caught: list[warnings.WarningMessage] = []
    quiet = logging.NullHandler()  # the recovery warnings below are the user-facing copy
    log = logging.getLogger("raytrack.tracking")
    log.addHandler(quiet)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result, out, ids, anchors, building, wall_map, height, how = _track(args, v_max, a_max, q, radio)
    finally:
        log.removeHandler(quiet)
        _print_warnings(caught)
    if args.rrd is not None:
        _record(args.rrd, args.filter, result, ids, anchors, building, wall_map, height)
        print(f"recording: {args.rrd}")
    n_rec = int(result.recovered.sum())
    extra = f", {plural(n_rec, 'recovery', 'recoveries')} from weight collapse (see warnings)" if n_rec else ""
    print(f"wrote {plural(len(result), 'epoch')} to {out} (filter {args.filter}{how}, "
          f"{plural(len(ids), 'anchor')}{extra})")
    return 0


def _print_warnings(caught: list[warnings.WarningMessage], limit: int = 20) -> None:
    for w in caught[:limit]:
        print(f"raytrack track: warning: {w.message}", file=sys.stderr)
    if len(caught) > limit:
        print(f"raytrack track: warning: ... and {len(caught) - limit} more warnings", file=sys.stderr)


def _traced_map(args: argparse.Namespace, building, wall_map, anchors: np.ndarray, height: float, radio):  # noqa: ANN202
    """The traced map of ``--map`` for these anchors and this receiver, from the cache when it has it."""
    import time

    from raytrack.catalog import resolve_map
    from raytrack.simulation.mapcache import TracedMapSpec, load_or_build

    spec = TracedMapSpec(radio=radio, cell_m=args.map_cell_m, samples_per_cell=args.map_samples,
                         kernel_sigma_s=args.toa_sigma_s, snr_db=args.snr_db)
    t0 = time.perf_counter()

    def progress(done: int, total: int) -> None:
        elapsed = time.perf_counter() - t0
        eta = elapsed / done * (total - done)
        print(f"raytrack track: tracing the map: anchor {done}/{total}, {elapsed:.1f} s, ETA {eta:.1f} s",
              file=sys.stderr, flush=True)

    tm, status = load_or_build(building, wall_map, resolve_map(args.map), anchors, spec, height_m=height,
                               cache_dir=args.cache_dir, use_cache=not args.no_cache, progress=progress)
    print(f"raytrack track: traced map {status} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
    return tm


MAX_PLAUSIBLE_RANGE_M = 10_000.0
"""An indoor one-way TOA beyond this range (33 µs) is a unit or clock error, not a flight time."""


def _warn_implausible(meas, ids, anchors: np.ndarray, where: str) -> None:
    """Warn about what the filter cannot fix: too few anchors to observe a position, ranges no building has."""
    from raytrack.constants import SPEED_OF_LIGHT_M_S

    toa = np.asarray(meas.toa_s, dtype=np.float64)
    seen = np.isfinite(toa).any(axis=0)
    if seen.sum() < 3:
        warnings.warn(
            f"{where}: only {plural(int(seen.sum()), 'anchor')} ({', '.join(str(i) for i, s in zip(ids, seen) if s) or 'none'}) "
            "report a TOA: a position in the plane is not observable from fewer than 3 ranges (a circle, or two "
            "mirror-image points); the track rests on the motion model and the map",
            UserWarning, stacklevel=2)
    far = np.argwhere(SPEED_OF_LIGHT_M_S * np.nan_to_num(toa, nan=0.0) > MAX_PLAUSIBLE_RANGE_M)
    if len(far):
        k, m = (int(v) for v in far[0])
        warnings.warn(
            f"{where}: {len(far)} TOA value(s) imply a range over {MAX_PLAUSIBLE_RANGE_M / 1000:g} km, first at "
            f"t = {meas.times_s[k]:g} s, anchor {ids[m]!r}: {toa[k, m]:g} s is {SPEED_OF_LIGHT_M_S * toa[k, m] / 1000:,.0f} km "
            "(is the column in seconds?); the robust likelihood treats them as outliers",
            UserWarning, stacklevel=2)


def _track(args: argparse.Namespace, v_max: float, a_max: float, q: float, radio):  # noqa: ANN202
    from raytrack.simulation.scenario import receiver_constraints, vertical_mirrors_m
    from raytrack.tracking.csvio import read_anchors, read_measurements, write_estimates
    from raytrack.simulation.mpcfilter import epoch_mode, first_path_mode, make_mpc_filter
    from raytrack.tracking.models import make_measurement_model
    from raytrack.tracking.motion import MotionLimits
    from raytrack.tracking.noise import RssModel, ToaModel
    from raytrack.tracking.runner import make_tracker, run_filter

    building = wall_map = None
    height = 1.0 if args.height_m is None else args.height_m
    if args.map:
        building, wall_map, height = _load_map(args.map, args.height_m)
    if args.anchors is not None:
        table = read_anchors(args.anchors, default_z_m=height)
        ids, anchors, rows, where = table.ids, table.positions_m, list(table.rows), str(args.anchors)
    elif building is not None and building.anchors:
        ids = tuple(a.id for a in building.anchors)
        anchors = building.anchor_positions_m()
        rows, where = [None] * len(ids), f"map {args.map}"
    else:
        raise InputError("no anchors: give --anchors ANCHORS.csv (or a --map that defines anchors)")
    if wall_map is not None:
        free = np.asarray(wall_map.contains(anchors[:, :2]), dtype=bool)
        for k in np.flatnonzero(~free):
            at = f"row {rows[k]}: " if rows[k] is not None else ""
            warnings.warn(
                f"{where}: {at}anchor {ids[k]!r} at ({anchors[k, 0]:g}, {anchors[k, 1]:g}) m is not in free "
                "space (inside a wall or outside the floor plan); its line-of-sight tests count that wall",
                UserWarning, stacklevel=1,
            )
    meas = read_measurements(args.measurements, ids)
    _warn_implausible(meas, ids, anchors, str(args.measurements))

    toa_model = ToaModel(sigma_s=args.toa_sigma_s, p_los=args.p_los, nlos_bias_mean_s=args.nlos_bias_s)
    rss_model = None
    if args.rss_ref_dbm is not None:
        rss_model = RssModel(ref_dbm=args.rss_ref_dbm, exponent=args.path_loss_exponent, sigma_db=args.rss_sigma_db)
    kind = args.likelihood if (wall_map is not None and args.filter == "pf") else "mixture"
    robust = args.filter == "pf" and not args.no_robust
    limits, constraints = MotionLimits(v_max, a_max), receiver_constraints(radio, args.toa_sigma_s)
    doppler = _doppler_shifts(args, meas, str(args.measurements))
    doppler_model = None
    if doppler is not None:
        from raytrack.tracking.doppler import doppler_model_for

        carrier_hz = radio.frequency_hz or (building.frequency_hz if building is not None else DEFAULT_CARRIER_HZ)
        doppler_model = doppler_model_for(carrier_hz, args.doppler_sigma_hz, v_max)
    components = None
    if args.mpc is not None:  # simulate's pf-mpc: one factory
        first_path = first_path_mode(len(anchors))
        components = _mpc_epochs(args.mpc, str(args.measurements), meas.times_s, ids, epoch_mode(first_path))
        traced = _traced_map(args, building, wall_map, anchors, height, radio) if first_path == "explained" else None
        tracker = make_mpc_filter(building, wall_map, anchors, radio, toa_model, traced, limits=limits,
                                  num_particles=args.particles, accel_psd_m2_s3=q, constraints=constraints,
                                  rng=np.random.default_rng(args.seed), robust=robust,
                                  vertical_mirrors_m=vertical_mirrors_m(building), wall_policy=args.wall_policy,
                                  doppler=doppler_model)
        kind = "traced + multipath" if first_path == "explained" else "floorplan + multipath"
    else:
        traced = _traced_map(args, building, wall_map, anchors, height, radio) if kind == "traced" else None
        model = make_measurement_model(anchors, height, toa_model, likelihood=kind, traced_map=traced,
                                       wall_map=wall_map, rss=rss_model, robust=robust, missed=robust,
                                       los_raster_m=args.los_raster_m if args.los_raster_m > 0 else None)
        tracker = make_tracker(args.filter, model, wall_map=wall_map, limits=limits, accel_psd_m2_s3=q,
                               num_particles=args.particles, rng=np.random.default_rng(args.seed),
                               constraints=constraints, wall_policy=args.wall_policy, doppler=doppler_model)
    rss = meas.rss_dbm if rss_model is not None else None
    result = run_filter(tracker, meas.times_s, meas.toa_s, rss, components=components, doppler_hz=doppler)
    out = write_estimates(args.out, result)
    how = f", likelihood {kind}" + (", robust" if robust else "") if args.filter == "pf" else ""
    if doppler is not None:
        how += f", Doppler shifts in {int(np.isfinite(doppler).any(axis=1).sum())} epochs"
    if components is not None:
        how += f", multipath components in {sum(c is not None for c in components)} epochs"
    return result, out, ids, anchors, building, wall_map, height, how


DEFAULT_CARRIER_HZ = 6.5e9
"""The carrier of the Doppler shifts without --frequency-hz or a map (UWB channel 5, the maps' default)."""


def _doppler_shifts(args: argparse.Namespace, meas, where: str) -> np.ndarray | None:  # noqa: ANN001
    """MEAS.csv's ``(T, M)`` shifts when ``--doppler-sigma-hz`` asks for them; a warning where one is missing."""
    if args.doppler_sigma_hz is None:
        if meas.doppler_hz is not None:
            warnings.warn(f"{where}: the doppler_hz column is not used without --doppler-sigma-hz", UserWarning,
                          stacklevel=2)
        return None
    if meas.doppler_hz is None:
        warnings.warn(f"{where}: --doppler-sigma-hz given but there is no doppler_hz column: no Doppler term",
                      UserWarning, stacklevel=2)
        return None
    return meas.doppler_hz


MPC_TIME_TOLERANCE_S = 1e-9
"""An MPC epoch matches a measurement epoch whose time is this close (both files' own rounding)."""


def _mpc_epochs(path: Path, meas_path: str, times_s: np.ndarray, ids, first_paths: str) -> list:  # noqa: ANN001
    """The MPC file's epochs on the measurement epochs (None where it has none); an MPC time that
    is no measurement epoch is an error naming its row."""
    from raytrack.channel.mpc import read_mpc
    from raytrack.tracking.multipath import split_epochs

    table = read_mpc(path, ids)
    epochs = split_epochs(table.components, len(table.times_s), len(ids), first_paths=first_paths)  # type: ignore[arg-type]
    at = np.searchsorted(times_s, table.times_s)
    out: list = [None] * len(times_s)
    for k, (t, j) in enumerate(zip(table.times_s, at)):
        near = [i for i in (j - 1, j) if 0 <= i < len(times_s) and abs(times_s[i] - t) <= MPC_TIME_TOLERANCE_S]
        if not near:
            rows = table.rows[table.components.cir_index // len(ids) == k]
            raise InputError(f"{path}: row {int(rows.min())}: time_s {t:g} is no epoch of {meas_path} "
                             "(each multipath epoch must be a measurement epoch)")
        out[near[0]] = epochs[k]
    return out


def _record(path, name: str, result, ids, anchors, building, wall_map, height: float) -> None:
    """The map (if any), the anchors and the estimated track with its 95 % ellipses."""
    from raytrack.viz import (
        log_anchors,
        log_building,
        log_estimate,
        log_estimate_style,
        log_floor_plan,
        log_trail_segment,
        open_recording,
        set_epoch,
    )
    from raytrack.viz.blueprint import default_blueprint

    with open_recording(path, recording_id=f"raytrack-track-{name}",
                        blueprint=default_blueprint(trails=[name])) as rec:
        if building is not None:
            log_building(rec, building)
            log_floor_plan(rec, wall_map)
        log_anchors(rec, list(ids), anchors)
        log_estimate_style(rec, name)
        track = np.column_stack([result.states[:, :2], np.full(len(result), height)])
        for k in range(len(result)):
            set_epoch(rec, k, float(result.times_s[k]))
            log_estimate(rec, name, track[k], result.covariances[k, :2, :2], styled=False)
            if k > 0:
                log_trail_segment(rec, name, track[k - 1], track[k])
