"""``raytrack trace``: the paths between one transmitter and some receivers."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from raytrack.cli.arguments import (add_allow_outside, add_diffraction, add_scattering, add_wall_model, check_output,
                                    map_inputs, scattering_fields)
from raytrack.cli.plural import plural
from raytrack.errors import InputError

HELP = ("trace the specular (and, with --diffraction, edge-diffracted; with --scattering, diffusely scattered) "
        "paths between a transmitter and receivers")
DESCRIPTION = """\
Trace every specular path (up to --max-order reflections) from the transmitter to each
receiver with the exact image-source method, plus the direct path through walls
(attenuated by the ITU-R P.2040 slab of each wall). --diffraction adds the edge-diffracted
paths (TX -> a point on an edge -> RX, UTD with lossy faces; walls are opaque to them) and,
with --max-order 1 or more, those with one reflection before or after the edge.
--scattering adds the paths scattered diffusely off rough walls (TX -> a surface tile ->
RX, the effective-roughness model of Degli-Esposti et al. as Sionna RT uses it: each
material's scattering_coefficient S, or --scattering-coefficient for all of them; the
tiles are --scattering-tile-m squares) and keeps sqrt(1 - S^2) of every reflection on a
rough wall, so reflected plus scattered power is |Gamma|^2 of the incident.
Coordinates are metres in the map's frame (see `raytrack maps show MAP` for its bounds).

A closed body is a solid (a wall, a pillar) unless it is a room shell at least 2 m deep
from every face; --wall-model thin reads every surface as a two-sided sheet, as Sionna RT
does. A TX/RX outside the map's bounding box is refused unless --allow-outside (or the
sidecar's allow_outside = true) says the scene is open.

The tracer's building data (planes, polygon index, free cells) is cached in
$RAYTRACK_CACHE_DIR/scenes (default ~/.cache/raytrack/scenes), keyed by a digest of the
geometry and raytrack's version; a changed mesh, or a file that does not load, builds afresh.

An order whose image-source tree passes --max-images is traced for its shortest
candidate paths only; the table's last line (stderr with the other formats) names each
such order and the path length from which its paths may be missing.

Without --format/--json/--out a table per receiver is printed. Otherwise the paths are
written to stdout, or with --out FILE to that file: atomically (a reader sees the old
file or the whole new one), into a folder that must exist, never over an input of the
trace (the map, its sidecar, the meshes it names); both are checked before tracing.
--out alone takes the format from FILE's suffix (.ndjson/.jsonl, .parquet/.pq, else
json).

  json     one object (--json is short for --format json):
             {"map": NAME, "frequency_hz": F, "tx_m": [x, y, z],
              "rx_m": [[x, y, z], ...], "max_order": K, "diffraction": BOOL or "shadow",
              "paths": [{"rx_index", "order", "interactions", "surfaces", "materials",
                         "vertices_m", "length_m", "delay_s", "gain_re", "gain_im",
                         "power_db", "aod_theta_rad", "aod_phi_rad", "aoa_theta_rad",
                         "aoa_phi_rad", "los", "num_transmissions"}, ...],
              "receivers": [{"rx_index", "num_paths", "los", "first_delay_s",
                             "total_power_db", "rms_delay_spread_s", "toa_s"}, ...]}
  ndjson   line 1: {"map", "frequency_hz", "tx_m", "rx_m", "max_order", "diffraction",
            "receivers"}
           (the json object without "paths"), then one line per path: the object
           of "paths" above
  parquet  (needs --out) one row per path, one column per key of "paths" above
           (interactions/surfaces/materials are lists, vertices_m a list of [x, y, z]);
           the ndjson line-1 object is JSON under the file's metadata key "raytrack"

"paths" are in trace order, each with its receiver's rx_index. "interactions" lists
"reflection"/"transmission"/"diffraction"/"scattering" from TX to RX, "surfaces" the surface ids,
"materials" their material names, "vertices_m" the interaction points (for a diffraction,
the point on the edge; its surface is the wedge's 0-face; for a scattering, the tile's
centre). "diffraction" says whether diffracted paths were traced at all ("shadow": only to
the receivers whose direct path a wall takes 10 dB or more from); with
--scattering the header also holds "scattering": true, "scattering_tile_m" and
"scattering_coefficient" (null: the materials' own). gain_re/gain_im are the complex
amplitude of the path without the propagation phase exp(-j2πfτ) (Sionna RT's
convention); angles are zenith/azimuth in radians, the arrival angle pointing from the
RX back along the ray. "toa_s" (noise-free first-path TOA) appears with --bandwidth-hz.
A value that does not exist (power of a zero-gain path, delays of a receiver without
paths) is null.
"""

EPILOG = """\
examples:
  raytrack trace shoebox --tx 2 3 1.5 --rx 7 5 1.2
  raytrack trace box.xml --wall-model thin --tx 1 -2 1.7 --rx 3 2 1.1 --max-order 3
  raytrack trace floor_wall.xml --allow-outside --tx 1.2 -0.6 1.5 --rx 1.6 0.9 1.1
  raytrack trace office --tx 2 2 2.5 --rx 10 6 1.2 --rx 15 3 1.2 --max-order 3 --json
  raytrack trace lcorridor --tx 1 1.25 2.5 --rx 18.75 9 1.2 --diffraction
  raytrack trace office --tx 2 2 2.5 --rx 10 6 1.2 --scattering --scattering-coefficient 0.3
  raytrack trace office --tx 2 2 2.5 --rx 10 6 1.2 --out paths.parquet
"""

SUFFIX_FORMATS = {".json": "json", ".ndjson": "ndjson", ".jsonl": "ndjson", ".parquet": "parquet", ".pq": "parquet"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trace", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("map", metavar="MAP", help="bundled map name or mesh file")
    p.add_argument("--tx", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"), help="transmitter position, m")
    p.add_argument("--rx", nargs=3, type=float, action="append", required=True, metavar=("X", "Y", "Z"),
                   help="receiver position, m (repeat for more receivers)")
    p.add_argument("--max-order", type=int, default=2, metavar="K", help="highest number of reflections (default 2)")
    p.add_argument("--max-images", type=int, default=None, metavar="N",
                   help="budget of the image-source tree (default 2000000); past it the images of the longest "
                        "paths are cut and the orders left incomplete are reported")
    p.add_argument("--frequency-hz", type=float, default=None, metavar="F",
                   help="carrier frequency (default: the map's, 6.5 GHz for the bundled maps)")
    p.add_argument("--bandwidth-hz", type=float, default=None, metavar="B",
                   help="also report the first-path TOA a receiver of this bandwidth measures (noise-free)")
    p.add_argument("--transmission", choices=("direct", "all", "none"), default="direct",
                   help="which segments may pass through walls (default: direct path only)")
    add_diffraction(p)
    add_scattering(p)
    add_wall_model(p)
    add_allow_outside(p)
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--format", choices=("json", "ndjson", "parquet"), default=None,
                     help="write the paths in this layout instead of printing a table (see above)")
    fmt.add_argument("--json", action="store_true", help="same as --format json")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="write the output to FILE (atomically) instead of stdout; its folder must exist")
    p.add_argument("--rrd", default=None, metavar="FILE",
                   help="also write a Rerun recording: the building, TX/RX and the paths coloured by kind "
                        "(order, through walls, via an edge)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    fmt = output_format(args)
    if args.out is not None:
        # before any work: a bad --out fails at once
        check_output(args.out, [*map_inputs(args.map), ("--rrd", args.rrd)])

    from raytrack.io import load_building
    from raytrack.io.trace_output import receiver_columns, receiver_records
    from raytrack.tracing import Tracer, TraceConfig
    from raytrack.tracing.scenecache import cached_trace_scene

    building = load_building(args.map, frequency_hz=args.frequency_hz, wall_model=args.wall_model)
    budget = {} if args.max_images is None else {"max_images": args.max_images}
    cfg = TraceConfig(max_order=args.max_order, frequency_hz=args.frequency_hz, transmission=args.transmission,
                      allow_outside=args.allow_outside, diffraction=args.diffraction, **scattering_fields(args),
                      **budget)
    scene, _ = cached_trace_scene(building)  # keyed by the geometry: a new or changed mesh builds afresh
    tracer = Tracer(building, cfg, scene=scene)
    with warnings.catch_warnings():  # the report below says it, per order
        warnings.filterwarnings("ignore", message="image-source tree past max_images")
        paths = tracer.trace(np.array(args.tx), np.array(args.rx))
    report = tracer.completeness(np.array(args.tx), np.array(args.rx))
    receivers = receiver_columns(paths, args.bandwidth_hz)
    if args.rrd:
        record_trace(args.rrd, building, paths)
    if fmt is None:
        print_table(building, paths, receiver_records(receivers), args.max_order, args.diffraction, args.scattering)
        print(f"\ncompleteness: {report.describe()}")
        return 0
    if not report.is_complete:  # stdout carries the data: the warning goes beside it
        print(f"raytrack trace: {report.describe()}", file=sys.stderr)
    write_output(fmt, args.out, building, paths, receivers, args.max_order, args.diffraction, scattering_of(cfg))
    if args.out is not None:
        print(f"wrote {plural(len(paths), 'path')} for {plural(paths.num_rx, 'receiver')} to {args.out} ({fmt})")
    return 0


def output_format(args: argparse.Namespace) -> str | None:
    """The layout asked for (``None``: the table), from --json, --format or --out's suffix."""
    fmt = "json" if args.json else args.format
    if fmt is None and args.out is not None:
        fmt = SUFFIX_FORMATS.get(Path(args.out).suffix.lower(), "json")
    if fmt == "parquet" and args.out is None:
        raise InputError("--format parquet writes a binary file: give it with --out FILE")
    return fmt


def scattering_of(cfg) -> dict:
    """The header keys of a trace with scattered paths (none without: such outputs stay as they were)."""
    if not cfg.scattering:
        return {}
    return {"scattering": True, "scattering_tile_m": float(cfg.scattering_tile_m),
            "scattering_coefficient": cfg.scattering_coefficient}


def write_output(fmt: str, out: str | None, building, paths, receivers: dict, max_order: int,
                 diffraction: bool | str = False, scattering: dict | None = None) -> None:
    """Encode in ``fmt`` to stdout, or atomically (and fsynced) to ``out``.

    ``scattering`` (from :func:`scattering_of`) is added to the header.
    """
    from raytrack.atomic import atomic_file
    from raytrack.io.trace_output import WRITERS, header

    head = {**header(building.name, paths, max_order, diffraction), **(scattering or {})}
    materials = [m.name for m in building.materials]
    writer = WRITERS[fmt]
    if out is None:
        sys.stdout.flush()
        stream = getattr(sys.stdout, "buffer", None) or _TextSink(sys.stdout)
        writer(stream, head, paths, receivers, materials)
        stream.flush()
        return
    target = Path(out).expanduser()
    with atomic_file(target, "wb", durable=True) as fh:
        writer(fh, head, paths, receivers, materials)


class _TextSink:
    """A bytes writer over a text stream without ``.buffer`` (e.g. ``io.StringIO``)."""

    def __init__(self, text):
        self._text = text

    def write(self, data: bytes) -> int:
        return self._text.write(data.decode("utf-8"))

    def flush(self) -> None:
        self._text.flush()


def print_table(building, paths, receivers: list[dict], max_order: int, diffraction: bool | str = False,
                scattering: bool = False) -> None:
    """One block per receiver; an interaction is its kind's initial and the surface (R3, T7, D2, S5)."""
    from raytrack.tracing import INTERACTION_NAMES

    print(f"{building.name}: {plural(len(paths), 'path')}, f = {paths.frequency_hz / 1e9:g} GHz, "
          f"max order {max_order}" + (", edge diffraction" + (" in shadow" if diffraction == "shadow" else "")
                                      if diffraction else "")
          + (", diffuse scattering" if scattering else ""))
    rows = paths.receiver_rows()
    for r, summary in enumerate(receivers):
        total = "no power" if summary["total_power_db"] is None else f"total {summary['total_power_db']:.1f} dB"
        print(f"\nrx {r} at {np.round(paths.rx_m[r], 3).tolist()}: {plural(summary['num_paths'], 'path')}, "
              f"{'LOS' if summary['los'] else 'NLOS'}, {total}"
              + (f", TOA {summary['toa_s'] * 1e9:.3f} ns" if summary.get("toa_s") is not None else ""))
        print(f"  {'order':>5} {'interactions':<28} {'length m':>10} {'delay ns':>10} {'power dB':>9} {'phase°':>7}")
        sub = paths.select(rows[r])
        for i in range(len(sub)):
            kinds = [INTERACTION_NAMES[int(k)][0].upper() + str(int(s)) for k, s in zip(sub.interaction[i], sub.surface[i]) if k]
            g = sub.gain[i]
            print(f"  {sub.order[i]:>5} {' '.join(kinds) or 'LOS':<28} {sub.length_m[i]:>10.4f} "
                  f"{sub.delay_s[i] * 1e9:>10.4f} {20 * np.log10(abs(g) + 1e-300):>9.2f} {np.degrees(np.angle(g)):>7.1f}")


def record_trace(path: str, building, paths) -> None:
    """The building, TX (as anchor ``tx``), the receivers and every path, in one recording."""
    from raytrack.viz import log_anchors, log_building, log_paths, open_recording, set_epoch

    with open_recording(path, recording_id=f"raytrack-trace-{building.name}") as rec:
        log_building(rec, building)
        ids = ["tx"] + [f"rx{r}" for r in range(paths.num_rx)]
        log_anchors(rec, ids, np.vstack([paths.tx_m, paths.rx_m]))
        set_epoch(rec, 0, 0.0)
        log_paths(rec, paths, "tx")
