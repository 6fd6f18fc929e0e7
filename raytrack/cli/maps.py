"""``raytrack maps``: list, show and check building maps."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from raytrack.cli.arguments import add_wall_model
from raytrack.cli.plural import plural

HELP = "list, show and check building maps"
DESCRIPTION = """\
Building maps are triangle meshes with a radio material per face: GLB/glTF, OBJ, PLY,
STL or Mitsuba 3 XML (as NVIDIA Sionna RT writes it), with an optional NAME.toml
sidecar beside the mesh giving what a mesh cannot: materials per part (ITU-R P.2040
names or custom ε_r/σ), wall thickness, anchors, trajectories, the default carrier.

  list    the bundled maps, one line each
  show    counts, bounds, materials, anchors and trajectories of one map
  check   defects of a mesh file (holes, flipped faces, double walls, missing
          materials); --repair writes a cleaned GLB

Wherever MAP is asked for, give a bundled name (office) or a file path.
"""
EPILOG = """\
examples:
  raytrack maps list
  raytrack maps show office
  raytrack maps show my_floor.glb --json
  raytrack maps check my_floor.obj
  raytrack maps check my_floor.obj --repair my_floor_fixed.glb
"""

SHOW_DESCRIPTION = """\
Load a map (bundled name or mesh file with its sidecar) and print what raytrack sees:
triangle and surface counts, the wall model detected (solid bodies, thin sheets or a
mix; --wall-model reads it as trace would with that flag), bounds, surfaces per material, anchors and trajectories. --json prints the same as
one JSON object (Building.summary()).
"""
CHECK_DESCRIPTION = """\
Check a mesh file for defects that break ray tracing or solid-wall detection and print
each with its location (part, face index, coordinates): missing or invalid triangles,
NaN vertices, zero-area or duplicate faces, inconsistent winding, double walls, gaps,
and parts without a radio material. Exit status 1 if any error was found, 0 otherwise
(warnings allowed). --repair OUT removes broken faces, fixes winding and writes OUT
(GLB, part and material names kept), then checks that file.
"""
LIST_DESCRIPTION = """\
List the bundled maps: name, mesh file, triangles, planar surfaces and anchors.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("maps", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    maps_sub = p.add_subparsers(dest="maps_command", metavar="ACTION")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    q = maps_sub.add_parser("list", help="list the bundled maps", description=LIST_DESCRIPTION,
                            epilog="example:\n  raytrack maps list --json\n",
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    q.set_defaults(func=run_list)

    q = maps_sub.add_parser("show", help="describe one map", description=SHOW_DESCRIPTION,
                            epilog="examples:\n  raytrack maps show mall\n  raytrack maps show scene.xml --json\n",
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("map", metavar="NAME_OR_PATH", help="bundled map name or mesh file")
    q.add_argument("--frequency-hz", type=float, default=None, metavar="F",
                   help="carrier to validate the materials at (default: the map's)")
    add_wall_model(q)
    q.add_argument("--json", action="store_true", help="print one JSON object")
    q.set_defaults(func=run_show)

    q = maps_sub.add_parser("check", help="check a mesh file for defects", description=CHECK_DESCRIPTION,
                            epilog="examples:\n  raytrack maps check hall.glb\n"
                                   "  raytrack maps check hall.stl --repair hall_fixed.glb --json\n",
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("file", metavar="FILE", help="mesh file (or bundled map name)")
    add_wall_model(q)
    q.add_argument("--repair", metavar="OUT", default=None, help="write a repaired GLB to OUT and check it")
    q.add_argument("--json", action="store_true", help="print the report as one JSON object")
    q.set_defaults(func=run_check)


def run_list(args: argparse.Namespace) -> int:
    from raytrack.catalog import list_maps, maps_dir
    from raytrack.io import load_building

    rows = []
    root = maps_dir()
    for name, path in list_maps().items():
        b = load_building(path)
        rows.append({"name": name, "file": str(path.relative_to(root)), "triangles": len(b.mesh.faces),
                     "surfaces": len(b.surfaces), "anchors": len(b.anchors), "wall_model": b.wall_model})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':12s} {'file':16s} {'triangles':>9s} {'surfaces':>8s} {'anchors':>7s}  wall model")
    for r in rows:
        print(f"{r['name']:12s} {r['file']:16s} {r['triangles']:9d} {r['surfaces']:8d} {r['anchors']:7d}  "
              f"{r['wall_model']}")
    return 0


SHOW_SURFACES = 200
"""Surface rows ``maps show`` prints (``--json`` has every one)."""


def run_show(args: argparse.Namespace) -> int:
    from raytrack.io import load_building

    b = load_building(args.map, frequency_hz=args.frequency_hz, wall_model=args.wall_model)
    s = b.summary()
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    lo, hi = s["bounds_m"]
    lines = [
        f"{s['name']}  ({s['source']})",
        f"  triangles {s['triangles']}, vertices {s['vertices']}, surfaces {s['surfaces']}, walls {s['walls']}, "
        f"wall model {s['wall_model']}" + (", open scene (allow_outside)" if s["allow_outside"] else ""),
        "  bounds    x [{:.3g}, {:.3g}]  y [{:.3g}, {:.3g}]  z [{:.3g}, {:.3g}] m".format(
            lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]),
        f"  carrier   {s['frequency_hz'] / 1e9:g} GHz; floor at z = {s['floor_height_m']:g} m, "
        f"tracking height {s['tracking_height_m']:g} m",
        "  surfaces per material:",
    ]
    for name, count in s["surfaces_per_material"].items():
        lines.append(f"    {name:16s} {count:4d}")
    rows = s["surface_table"]
    more = "" if len(rows) <= SHOW_SURFACES else f", first {SHOW_SURFACES} of {len(rows)} (--json has all)"
    lines.append(f"  surfaces (id, part, material, area, normal){more}:")
    for r in rows[:SHOW_SURFACES]:
        n = r["normal"]
        lines.append(f"    {r['id']:5d}  {r['part'][:24]:24s} {r['material'][:16]:16s} {r['area_m2']:9.3f} m²  "
                     f"({n[0]:+.3f}, {n[1]:+.3f}, {n[2]:+.3f})")
    lines.append(f"  parts ({len(s['parts'])}): " + ", ".join(s["parts"]))
    lines.append(f"  anchors ({len(s['anchors'])}):")
    for aid, pos in s["anchors"].items():
        lines.append(f"    {aid:8s} ({pos[0]:.3g}, {pos[1]:.3g}, {pos[2]:.3g}) m")
    lines.append(f"  trajectories: {', '.join(s['trajectories']) or 'none'}"
                 + (f" (default {s['default_trajectory']})" if s["default_trajectory"] else ""))
    for tname in s["trajectories"]:
        t = b.trajectories[tname]
        seg = t.waypoints_m[1:] - t.waypoints_m[:-1]
        length = float(sum((seg ** 2).sum(axis=1) ** 0.5))
        if t.loop:
            length += float(((t.waypoints_m[0] - t.waypoints_m[-1]) ** 2).sum() ** 0.5)
        lines.append(f"    {tname:10s} {plural(len(t.waypoints_m), 'waypoint')}, {length:.1f} m at {t.speed_m_s:g} m/s"
                     + (", loop" if t.loop else ""))
    print("\n".join(lines))
    return 0


def run_check(args: argparse.Namespace) -> int:
    from raytrack.io.check import check_mesh, repair

    report = repair(args.file, Path(args.repair)) if args.repair else check_mesh(args.file, wall_model=args.wall_model)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print("\n".join(report.lines()))
    return 0 if report.ok else 1
