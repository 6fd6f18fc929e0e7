"""Generate the bundled maps: ``python maps/build_maps.py`` rewrites maps/* deterministically.

Each map is a floor plan in code (shapely footprints, openings, panes) turned into a mesh
by :mod:`raytrack.geometry.extrude`, plus a ``NAME.toml`` sidecar (materials, anchors,
a default trajectory). Solid walls are closed layered bodies (doors leave lintels,
windows sills and lintels); glass is thin panes standing in the openings; the floor and
ceiling are thin sheets of the free space, so no two parts overlap.

* ``shoebox``  10 × 8 × 3 m concrete room, six thin inward-facing planes (Mitsuba XML + PLY);
* ``office``   20 × 12 m floor: corridor, five rooms, glass wall and windows, a metal cabinet (GLB);
* ``mall``     36 × 24 m: concourse, eight shops with glass fronts, pillars, a kiosk (GLB);
* ``lcorridor`` an L-shaped corridor with a side room, non-convex (OBJ).

``python maps/build_maps.py --furnished [--seed N]`` writes ``office_furnished`` (GLB +
sidecar): the office with desks, shelves, metal cabinets, chairs and people
(:mod:`raytrack.geometry.furnish`, ~24 k triangles). It is not bundled (~1 MB, and a
tracer benchmark rather than a sample): it goes to the cache folder
(:func:`furnished_dir`) unless ``--out`` says otherwise.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box

from raytrack.cachedir import cache_dir
from raytrack.geometry.building import Anchor, Trajectory
from raytrack.geometry.furnish import OFFICE_FURNITURE, furnish, material_rules
from raytrack.geometry.extrude import (
    MeshPart, Opening, concatenate_parts, horizontal_sheet, prism, vertical_panel, wall_strip, walls_with_openings,
)
from raytrack.io import assemble, load_building, save_glb, save_mitsuba_xml, save_obj, write_sidecar
from raytrack.io.meshes import RawMesh
from raytrack.io.sidecar import MaterialRule, Sidecar
from raytrack.materials import itu_material

HERE = Path(__file__).resolve().parent
FREQUENCY_HZ = 6.5e9  # UWB channel 5
TRACKING_HEIGHT_M = 1.2
DOOR_HEAD_M = 2.1


@dataclass
class Plan:
    """A one-storey floor plan: wall groups (in priority order), boxes and panes."""

    outline: Polygon
    height_m: float
    walls: list[tuple[str, object, list[Opening]]] = field(default_factory=list)
    boxes: list[tuple[str, Polygon, float, float]] = field(default_factory=list)
    panes: list[tuple[str, tuple, tuple, Polygon]] = field(default_factory=list)

    def parts(self) -> list[MeshPart]:
        out: list[MeshPart] = []
        taken = Polygon()
        floor_solid, ceiling_solid = [], []
        for prefix, footprint, openings in self.walls:
            fp = footprint.difference(taken)  # a later group stops at an earlier one: no overlap
            taken = taken.union(fp)
            for i, (v, f) in enumerate(walls_with_openings(fp, openings, height_m=self.height_m)):
                out.append(MeshPart(f"{prefix}_{i}", v, f))
            floor_solid.append(fp.difference(shapely.union_all([o.footprint for o in openings if o.bottom_m <= 0])))
            ceiling_solid.append(fp.difference(shapely.union_all(
                [o.footprint for o in openings if o.top_m >= self.height_m])))
        for name, footprint, z0, z1 in self.boxes:
            assert not footprint.intersects(taken), f"{name} overlaps a wall"
            out.append(MeshPart(name, *prism(footprint, z0, z1)))
            if z0 <= 0:
                floor_solid.append(footprint)
            if z1 >= self.height_m:
                ceiling_solid.append(footprint)
        for name, start, end, elevation in self.panes:
            out.append(MeshPart(name, *vertical_panel(start, end, elevation)))
        out.append(MeshPart("floor", *horizontal_sheet(self.outline.difference(shapely.union_all(floor_solid)),
                                                      0.0, facing="up")))
        out.append(MeshPart("ceiling", *horizontal_sheet(
            self.outline.difference(shapely.union_all(ceiling_solid)), self.height_m, facing="down")))
        return out

    def obstacles_at(self, z_m: float) -> tuple[object, list]:
        """Solid footprints and pane lines that a target at height ``z_m`` must not cross."""
        solids = []
        for _, footprint, openings in self.walls:
            solids.append(footprint.difference(shapely.union_all(
                [o.footprint for o in openings if o.bottom_m < z_m < o.top_m])))
        solids += [fp for _, fp, z0, _ in self.boxes if z0 < z_m]  # nobody walks through a counter
        lines = []
        for _, start, end, elevation in self.panes:
            s = np.asarray(start, float)
            d = np.asarray(end, float) - s
            length = float(np.hypot(*d))
            cut = elevation.intersection(shapely.LineString([(0, z_m), (length, z_m)]))
            for seg in getattr(cut, "geoms", [cut]):
                if seg.is_empty or seg.length == 0:
                    continue
                (a, _), (b, _) = seg.coords[0], seg.coords[-1]
                lines.append(shapely.LineString([s + a / length * d, s + b / length * d]))
        return shapely.union_all(solids), lines


def doorway(x0: float, y0: float, x1: float, y1: float, head: float = DOOR_HEAD_M) -> Opening:
    """A doorway whose plan cut is the rectangle [x0, x1] × [y0, y1] (deeper than the wall)."""
    return Opening(box(x0, y0, x1, y1), 0.0, head)


def pane_with_door(length: float, height: float, s0: float, s1: float, head: float = DOOR_HEAD_M) -> Polygon:
    """Elevation (s, z) of a glass front with a doorway cut out of it."""
    return box(0, 0, length, height).difference(box(s0, 0, s1, head))


# --------------------------------------------------------------------------- maps

def office() -> tuple[Plan, dict]:
    h = 3.0
    outline = box(0, 0, 20, 12)
    outer = outline.difference(box(0.25, 0.25, 19.75, 11.75))
    windows = [(2, 5, 0.0), (8.5, 11.5, 0.0), (15, 18, 0.0), (3, 6, 12.0), (14, 17, 12.0)]
    outer_openings = [Opening(box(x0, y - 0.1 if y == 0 else y - 0.35, x1, y + 0.35 if y == 0 else y + 0.1),
                              0.9, 2.1) for x0, x1, y in windows]
    south, north = ((0.25, 5.0), (19.75, 5.0)), ((0.25, 7.0), (11.0, 7.0))
    partitions = shapely.union_all([
        wall_strip(*south, 0.1), wall_strip(*north, 0.1),
        wall_strip((7.0, 0.25), (7.0, 5.0), 0.1), wall_strip((13.0, 0.25), (13.0, 5.0), 0.1),
        wall_strip((10.0, 7.0), (10.0, 11.75), 0.1),
    ])
    doors = [doorway(3.0, 4.85, 4.0, 5.15), doorway(9.5, 4.85, 10.5, 5.15), doorway(15.5, 4.85, 16.5, 5.15),
             doorway(4.0, 6.85, 5.0, 7.15)]
    plan = Plan(outline, h, walls=[("outer_wall", outer, outer_openings), ("partition", partitions, doors)])
    plan.boxes.append(("cabinet_0", box(0.6, 11.1, 1.8, 11.6), 0.0, 2.0))
    for i, (x0, x1, y) in enumerate(windows):
        yc = 0.125 if y == 0 else 11.875
        plan.panes.append((f"glass_window_{i}", (x0, yc), (x1, yc), box(0, 0.9, x1 - x0, 2.1)))
    plan.panes.append(("glass_wall_0", (11.0, 7.0), (19.75, 7.0), pane_with_door(8.75, h, 1.0, 2.0)))
    z = 2.5
    anchors = [("A1", 1.0, 6.0), ("A2", 19.0, 6.0), ("A3", 3.5, 2.5), ("A4", 16.5, 2.0), ("A5", 5.0, 9.5),
               ("A6", 15.0, 10.0)]
    tour = [(1.5, 6), (3.5, 6), (3.5, 3.5), (5.5, 3.5), (5.5, 1.5), (1.5, 1.5), (1.5, 3.5), (3.5, 3.5),
            (3.5, 6), (10, 6), (10, 2), (10, 6), (12.5, 6), (12.5, 9.5), (17.5, 9.5), (17.5, 8.5),
            (12.5, 8.5), (12.5, 6), (18.5, 6)]
    return plan, dict(
        comment="office: a 20 x 12 x 3 m floor with a corridor, five rooms, a glass meeting-room wall,\n"
                "windows and a metal cabinet. Solid walls; glass panes, floor and ceiling are thin.",
        anchors=[(a, x, y, z) for a, x, y in anchors], trajectory=("tour", tour, True),
        materials=[("outer_wall*", "concrete", 0.25), ("partition*", "plasterboard", 0.1),
                   ("glass*", "glass", 0.012), ("cabinet*", "metal", 0.002), ("floor", "concrete", 0.2),
                   ("ceiling", "ceiling_board", 0.02)],
    )


def mall() -> tuple[Plan, dict]:
    h = 4.0
    outline = box(0, 0, 36, 24)
    outer = outline.difference(box(0.3, 0.3, 35.7, 23.7))
    entrances = [Opening(box(-0.1, 11, 0.4, 13), 0.0, 2.4), Opening(box(35.6, 11, 36.1, 13), 0.0, 2.4)]
    xs = (9.0, 18.0, 27.0)
    partitions = shapely.union_all([wall_strip((x, 0.3), (x, 7.075), 0.15) for x in xs]
                                   + [wall_strip((x, 16.925), (x, 23.7), 0.15) for x in xs])
    plan = Plan(outline, h, walls=[("outer_wall", outer, entrances), ("shop_wall", partitions, [])])
    for i, (cx, cy) in enumerate((x, y) for y in (10.0, 14.0) for x in (6.0, 12.0, 24.0, 30.0)):
        plan.boxes.append((f"pillar_{i}", box(cx - 0.3, cy - 0.3, cx + 0.3, cy + 0.3), 0.0, h))
    plan.boxes.append(("kiosk_0", box(16.5, 11.0, 19.5, 13.0), 0.0, 1.1))
    edges = (0.3, 8.925, 9.075, 17.925, 18.075, 26.925, 27.075, 35.7)
    k = 0
    for y in (7.0, 17.0):
        for x0, x1 in zip(edges[0::2], edges[1::2]):
            c = 0.5 * (x1 - x0)
            plan.panes.append((f"glass_front_{k}", (x0, y), (x1, y), pane_with_door(x1 - x0, h, c - 1.0, c + 1.0,
                                                                                    2.4)))
            k += 1
    plan.panes.append(("glass_door_0", (0.15, 11.0), (0.15, 13.0), box(0, 0, 2.0, 2.4)))
    plan.panes.append(("glass_door_1", (35.85, 13.0), (35.85, 11.0), box(0, 0, 2.0, 2.4)))
    z = 2.5
    anchors = [("A1", 3.0, 9.0), ("A2", 3.0, 15.0), ("A3", 15.0, 8.5), ("A4", 21.0, 15.5), ("A5", 33.0, 9.0),
               ("A6", 33.0, 15.0), ("A7", 13.5, 3.5), ("A8", 22.5, 20.5)]
    loop = [(2.0, 12.0), (9.0, 12.0), (9.0, 8.5), (13.5, 8.5), (13.5, 4.0), (13.5, 8.5), (27.0, 8.5),
            (27.0, 15.5), (9.0, 15.5), (9.0, 12.0)]
    return plan, dict(
        comment="mall: a 36 x 24 x 4 m hall: a concourse with pillars and a kiosk, eight shops behind\n"
                "glass fronts with doorways, glass entrance doors. Solid walls; glass, floor, ceiling thin.",
        anchors=[(a, x, y, z) for a, x, y in anchors], trajectory=("loop", loop, True),
        materials=[("outer_wall*", "concrete", 0.3), ("shop_wall*", "brick", 0.15), ("pillar*", "concrete", 0.6),
                   ("kiosk*", "wood", 0.05), ("glass*", "glass", 0.012), ("floor", "marble", 0.05),
                   ("ceiling", "ceiling_board", 0.02)],
    )


def lcorridor() -> tuple[Plan, dict]:
    h = 3.0
    corridor = shapely.union_all([box(0, 0, 20, 2.5), box(17.5, 0, 20, 15)])
    room = box(5, 2.7, 10, 7)
    outline = shapely.union_all([corridor.buffer(0.2, join_style="mitre"), room.buffer(0.2, join_style="mitre")])
    walls = outline.difference(corridor).difference(room)
    plan = Plan(outline, h, walls=[("wall", walls, [doorway(7.0, 2.4, 8.0, 2.8)])])
    anchors = [("A1", 1.0, 1.25), ("A2", 10.0, 1.25), ("A3", 18.75, 1.25), ("A4", 18.75, 14.0), ("A5", 7.5, 5.0)]
    walk = [(1.0, 1.25), (7.5, 1.25), (7.5, 5.0), (7.5, 1.25), (18.75, 1.25), (18.75, 14.0)]
    return plan, dict(
        comment="lcorridor: an L-shaped corridor (20 m and 15 m arms, 2.5 m wide) with a side room;\n"
                "non-convex, so the corner blocks the line of sight between the arms.",
        anchors=[(a, x, y, 2.5) for a, x, y in anchors], trajectory=("walk", walk, False),
        materials=[("wall*", "concrete", 0.2), ("floor", "concrete", 0.2), ("ceiling", "ceiling_board", 0.02)],
    )


def furnished_free_space(plan: Plan, spec: dict, *, wall_gap_m: float = 0.05, door_clear_m: float = 0.8,
                         path_clear_m: float = 0.45, anchor_clear_m: float = 0.4) -> Polygon:
    """Where furniture may stand: the floor minus walls, boxes and panes, clear of doors,
    the trajectory (wider than :func:`check_plan`'s 0.3 m) and the anchors."""
    walls = shapely.union_all([fp for _, fp, _ in plan.walls] + [fp for _, fp, _, _ in plan.boxes])
    keep_out = [walls.buffer(wall_gap_m, join_style="mitre")]
    keep_out += [o.footprint.buffer(door_clear_m) for _, _, openings in plan.walls for o in openings if o.bottom_m <= 0]
    keep_out += [shapely.LineString([start, end]).buffer(wall_gap_m + 0.05) for _, start, end, _ in plan.panes]
    _, waypoints, loop = spec["trajectory"]
    pts = list(waypoints) + ([waypoints[0]] if loop else [])
    keep_out.append(shapely.LineString(pts).buffer(path_clear_m))
    keep_out += [Point(x, y).buffer(anchor_clear_m) for _, x, y, _ in spec["anchors"]]
    return plan.outline.difference(shapely.union_all(keep_out))


def office_furnished(seed: int = 0) -> tuple[Plan, dict]:
    """The office floor with :data:`~raytrack.geometry.furnish.OFFICE_FURNITURE` placed by ``seed``."""
    plan, spec = office()
    items = furnish(furnished_free_space(plan, spec), OFFICE_FURNITURE, np.random.default_rng(seed))
    plan.boxes.extend((it.name, it.footprint, it.z0_m, it.z1_m) for it in items)
    counts = ", ".join(f"{k.count} {k.name.replace('_', ' ')}s" for k in OFFICE_FURNITURE)
    spec = dict(spec, materials=spec["materials"] + material_rules(OFFICE_FURNITURE),
                comment=f"office_furnished (seed {seed}): the office floor with {counts}.\n"
                        "Every item is a closed prism on the floor; round ones are 48/64-sided.")
    return plan, spec


def furnished_dir() -> Path:
    """``$RAYTRACK_CACHE_DIR/maps``, else ``$XDG_CACHE_HOME/raytrack/maps``, else ``~/.cache/raytrack/maps``."""
    return cache_dir("maps")


def build_furnished(out_dir: Path | None = None, seed: int = 0) -> Path:
    """Write ``office_furnished.glb`` + ``.toml`` (seed 0) or ``office_furnished_s{seed}`` into ``out_dir``."""
    out_dir = furnished_dir() if out_dir is None else Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = "office_furnished" if seed == 0 else f"office_furnished_s{seed}"
    plan, spec = office_furnished(seed)
    side = sidecar_for(name, spec)
    check_plan(name, plan, side)
    return write_map(out_dir, name, plan.parts(), side, save_glb, ".glb", spec["comment"])


def furnished_path(seed: int = 0) -> Path:
    """The cached furnished office mesh, generated on first use."""
    name = "office_furnished" if seed == 0 else f"office_furnished_s{seed}"
    path = furnished_dir() / f"{name}.glb"
    if not (path.is_file() and path.with_suffix(".toml").is_file()):
        path = build_furnished(None, seed)
    return path


def shoebox_parts() -> list[MeshPart]:
    lx, ly, lz = 10.0, 8.0, 3.0
    # vertical_panel's normal is direction × z: walk each wall clockwise seen from above -> normals inward
    walls = [("wall_south", (lx, 0), (0, 0), lx), ("wall_west", (0, 0), (0, ly), ly),
             ("wall_north", (0, ly), (lx, ly), lx), ("wall_east", (lx, ly), (lx, 0), ly)]
    parts = [MeshPart("floor", *horizontal_sheet(box(0, 0, lx, ly), 0.0, facing="up")),
             MeshPart("ceiling", *horizontal_sheet(box(0, 0, lx, ly), lz, facing="down"))]
    parts += [MeshPart(n, *vertical_panel(a, b, box(0, 0, length, lz))) for n, a, b, length in walls]
    return parts


# --------------------------------------------------------------------------- writing

def sidecar_for(name: str, spec: dict, wall_model: str = "auto") -> Sidecar:
    tname, waypoints, loop = spec["trajectory"]
    return Sidecar(
        name=name, frequency_hz=FREQUENCY_HZ, wall_model=wall_model, floor_height_m=0.0,
        tracking_height_m=TRACKING_HEIGHT_M, default_trajectory=tname,
        materials=tuple(MaterialRule(p, itu_material(m, t)) for p, m, t in spec["materials"]),
        anchors=tuple(Anchor(a, np.array([x, y, z])) for a, x, y, z in spec["anchors"]),
        trajectories={tname: Trajectory(tname, np.array([(x, y, TRACKING_HEIGHT_M) for x, y in waypoints]),
                                        speed_m_s=1.2, loop=loop)},
    )


def check_plan(name: str, plan: Plan, side: Sidecar) -> None:
    """Anchors in free space away from walls; the trajectory crosses no wall or pane."""
    free_clear = 0.3
    for a in side.anchors:
        solids, panes = plan.obstacles_at(float(a.position_m[2]))
        p = Point(a.position_m[:2])
        assert plan.outline.contains(p) and p.distance(solids) >= free_clear, f"{name}: anchor {a.id} too close"
        assert all(p.distance(pane) >= free_clear for pane in panes), f"{name}: anchor {a.id} on a pane"
        assert a.position_m[2] < plan.height_m
    solids, panes = plan.obstacles_at(TRACKING_HEIGHT_M)
    for traj in side.trajectories.values():
        pts = traj.waypoints_m[:, :2]
        if traj.loop:
            pts = np.vstack([pts, pts[:1]])
        line = shapely.LineString(pts)
        assert line.distance(solids) >= free_clear, f"{name}: {traj.name} passes {line.distance(solids):.2f} m from a wall"
        for pane in panes:
            assert line.distance(pane) >= free_clear, f"{name}: {traj.name} crosses a glass pane"
        assert all(plan.outline.contains(Point(q)) for q in pts)


def write_map(out_dir: Path, name: str, parts: list[MeshPart], side: Sidecar, writer, suffix: str,
              comment: str) -> Path:
    vertices, faces, face_part, names = concatenate_parts(parts)
    raw = RawMesh(vertices, faces, face_part, names, (None,) * len(names), out_dir / f"{name}{suffix}")
    building = assemble(raw, side)
    mesh_path = writer(building, out_dir / f"{name}{suffix}")
    write_sidecar(side, out_dir / f"{name}.toml",
                  comment=comment + "\nGenerated by maps/build_maps.py; edit that, not this.")
    return mesh_path


def build_all(out_dir: Path = HERE) -> list[Path]:
    """Write every bundled map into ``out_dir``; returns the mesh files."""
    out = []
    side = sidecar_for("shoebox", dict(
        anchors=[("A1", 1.0, 1.0, 2.5), ("A2", 9.0, 1.0, 2.5), ("A3", 9.0, 7.0, 2.5), ("A4", 1.0, 7.0, 2.5),
                 ("A5", 5.0, 4.0, 2.8)],
        trajectory=("rectangle", [(2, 2), (8, 2), (8, 6), (2, 6)], True),
        materials=[("*", "concrete", 0.2)]), wall_model="thin")
    out.append(write_map(out_dir, "shoebox", shoebox_parts(), side, save_mitsuba_xml, ".xml",
                         "shoebox: a 10 x 8 x 3 m concrete room, x in [0, 10], y in [0, 8], z in [0, 3];\n"
                         "six thin planes with inward normals, walls 0.2 m thick (Sionna RT style XML + PLY)."))
    for name, make, writer, suffix in (("office", office, save_glb, ".glb"), ("mall", mall, save_glb, ".glb"),
                                       ("lcorridor", lcorridor, save_obj, ".obj")):
        plan, spec = make()
        side = sidecar_for(name, spec)
        check_plan(name, plan, side)
        out.append(write_map(out_dir, name, plan.parts(), side, writer, suffix, spec["comment"]))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: maps/; with --furnished the cache folder)")
    parser.add_argument("--furnished", action="store_true", help="write only the furnished office")
    parser.add_argument("--seed", type=int, default=0, help="furniture placement seed (with --furnished)")
    args = parser.parse_args()
    paths = [build_furnished(args.out, args.seed)] if args.furnished else build_all(args.out or HERE)
    for path in paths:
        b = load_building(path)
        print(f"{path.name:22s} {len(b.mesh.faces):5d} triangles {len(b.surfaces):4d} surfaces "
              f"{len(b.anchors)} anchors  wall model {b.wall_model}")


if __name__ == "__main__":
    main()
