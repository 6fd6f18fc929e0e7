"""Furniture for a floor plan: desks, shelves, cabinets, chairs and people as solid prisms.

A furnished floor is what a BIM export of an office looks like to the tracer: tens of
thousands of small triangles (every facet of a round chair or a person is its own
surface) between the walls. :func:`furnish` places seeded items in a free-space polygon,
each a closed vertical prism standing on the floor, so the result extrudes like the
plan's other boxes (``maps/build_maps.py``) and no two parts overlap.

Boxes are axis-aligned (furniture lines up with the walls); round items are regular
polygons of ``sides`` facets. People have no entry in ITU-R P.2040 Table 3: they stand
in as ``wet_ground``, its lossy, high-permittivity entry valid at 1–10 GHz.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from shapely.geometry import Polygon, box
from shapely.prepared import prep

from raytrack.errors import GeometryError


@dataclass(frozen=True, slots=True)
class FurnitureKind:
    """One kind of item and how many of it to place.

    Parameters
    ----------
    name : str
        Part-name prefix (items are ``{name}_{i}``); the sidecar's material pattern is ``{name}*``.
    shape : {"box", "cylinder"}
    size_m : (float, float)
        Box footprint (width, depth) before a random quarter turn; for a cylinder
        (radius, radius).
    height_m : float
    count : int
    material : str
        ITU-R P.2040 material name.
    thickness_m : float
        Slab thickness of its faces for the reflection model.
    sides : int
        Facets of a cylinder (ignored for boxes).
    """

    name: str
    shape: Literal["box", "cylinder"]
    size_m: tuple[float, float]
    height_m: float
    count: int
    material: str
    thickness_m: float
    sides: int = 0

    def __post_init__(self) -> None:
        if self.shape not in ("box", "cylinder"):
            raise GeometryError(f"furniture {self.name!r}: shape must be 'box' or 'cylinder', got {self.shape!r}")
        if self.shape == "cylinder" and self.sides < 3:
            raise GeometryError(f"furniture {self.name!r}: a cylinder needs >= 3 sides, got {self.sides}")
        if min(self.size_m) <= 0 or self.height_m <= 0 or self.count < 0:
            raise GeometryError(f"furniture {self.name!r}: sizes must be positive and count >= 0")


@dataclass(frozen=True, slots=True)
class Item:
    """A placed item: a prism of ``footprint`` from ``z0_m`` to ``z1_m``."""

    name: str
    footprint: Polygon
    z0_m: float
    z1_m: float


# An open-plan office: about 24 k triangles on the office floor plan (seed 0).
OFFICE_FURNITURE = (
    FurnitureKind("desk", "box", (1.6, 0.8), 0.75, 26, "wood", 0.03),
    FurnitureKind("shelf", "box", (1.2, 0.4), 2.0, 8, "chipboard", 0.02),
    FurnitureKind("metal_cabinet", "box", (0.5, 0.6), 1.3, 8, "metal", 0.002),
    FurnitureKind("chair", "cylinder", (0.26, 0.26), 0.9, 40, "chipboard", 0.02, sides=48),
    FurnitureKind("person", "cylinder", (0.2, 0.2), 1.75, 36, "wet_ground", 0.3, sides=64),
)


def cylinder_footprint(center_xy: np.ndarray, radius_m: float, sides: int, phase_rad: float = 0.0) -> Polygon:
    """Regular polygon of ``sides`` vertices on the circle of ``radius_m`` (counter-clockwise)."""
    a = phase_rad + 2.0 * np.pi * np.arange(sides) / sides
    return Polygon(np.column_stack([center_xy[0] + radius_m * np.cos(a), center_xy[1] + radius_m * np.sin(a)]))


def furnish(free: Polygon, kinds: tuple[FurnitureKind, ...], rng: np.random.Generator, *, gap_m: float = 0.1,
            base_m: float = 0.0, tries_per_item: int = 400) -> list[Item]:
    """Place ``kinds`` (in order) inside ``free``, each clear of the others by ``gap_m``.

    Parameters
    ----------
    free : shapely Polygon or MultiPolygon
        Where footprints may lie (the floor minus walls and keep-out zones).
    kinds : tuple of FurnitureKind
    rng : numpy.random.Generator
        Positions (uniform in ``free``'s bounds, rejected unless inside), box quarter
        turns and cylinder phases.
    gap_m : float
        Clearance between items.
    base_m : float
        Floor height the items stand on.

    Returns
    -------
    list of Item, in placement order.

    Raises
    ------
    GeometryError
        A kind that does not fit ``count`` times within ``tries_per_item`` draws each.
    """
    x0, y0, x1, y1 = free.bounds
    room = prep(free)
    taken = Polygon()
    out: list[Item] = []
    for kind in kinds:
        placed = tries = 0
        while placed < kind.count:
            if tries >= tries_per_item * kind.count:
                raise GeometryError(f"furnish: placed {placed} of {kind.count} {kind.name!r} items in "
                                    f"{tries} tries; free space too small or too crowded")
            tries += 1
            c = rng.uniform((x0, y0), (x1, y1))
            if kind.shape == "box":
                w, d = kind.size_m if rng.random() < 0.5 else kind.size_m[::-1]
                fp = box(c[0] - w / 2, c[1] - d / 2, c[0] + w / 2, c[1] + d / 2)
            else:
                fp = cylinder_footprint(c, kind.size_m[0], kind.sides, rng.uniform(0, 2 * np.pi / kind.sides))
            if not room.contains(fp) or (not taken.is_empty and fp.distance(taken) < gap_m):
                continue
            taken = shapely.union_all([taken, fp])
            out.append(Item(f"{kind.name}_{placed}", fp, base_m, base_m + kind.height_m))
            placed += 1
    return out


def material_rules(kinds: tuple[FurnitureKind, ...]) -> list[tuple[str, str, float]]:
    """Sidecar rows ``(pattern, ITU material, thickness_m)`` for the kinds."""
    return [(f"{k.name}*", k.material, k.thickness_m) for k in kinds]
