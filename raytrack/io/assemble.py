"""From a mesh file and its sidecar to a :class:`~raytrack.geometry.building.Building`.

Every reader returns raw parts (:class:`~raytrack.io.meshes.RawMesh`); :func:`assemble`
gives each part its radio material, checks the carrier against every material's
validity range and builds the surfaces. A part's material comes from, in order:

1. the sidecar's ``[materials]`` (exact part name, else the first matching glob);
2. the file's own material: a Mitsuba bsdf, or a glTF material / OBJ ``usemtl`` name
   that is an ITU-R P.2040 name (``concrete``, ``itu_glass``, ``mat-itu_metal``);
3. the sidecar's ``default_material``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import shapely

from raytrack.catalog import resolve_map
from raytrack.errors import FrequencyRangeError, MapError, RaytrackError, RaytrackWarning
from raytrack.geometry.building import Building, make_building
from raytrack.geometry.surfaces import degenerate_faces, duplicate_faces
from raytrack.io.meshes import READERS, Hint, RawMesh
from raytrack.io.mitsuba import read_mitsuba_xml
from raytrack.io.safepath import MAX_FILE_BYTES, FileAccess
from raytrack.io.sidecar import DEFAULT_TRACKING_HEIGHT_M, Sidecar, read_sidecar, sidecar_path
from raytrack.materials import Material, is_itu_material, itu_material

DEFAULT_FREQUENCY_HZ = 6.5e9
"""Carrier when neither the caller nor the sidecar gives one (UWB channel 5)."""

SUPPORTED_SUFFIXES = (*READERS, ".xml")

MAX_COORDINATE_M = 1e6
PLAUSIBLE_SPAN_M = (0.5, 5_000.0)
"""Horizontal spans of a building or a city block in metres; outside it a mesh is likely in other units."""
"""Coordinates beyond this are a unit mistake (or a corrupt file), not a building."""


def read_raw(path: str | Path, *, allow_outside_files: bool = False,
             max_file_bytes: int = MAX_FILE_BYTES) -> RawMesh:
    """Read the raw parts of a mesh file, dispatching on its suffix.

    ``allow_outside_files`` and ``max_file_bytes`` are those of :func:`load_building`.
    """
    p = Path(path)
    access = FileAccess(allow_outside_files, max_file_bytes)
    suffix = p.suffix.lower()
    if suffix == ".xml":
        return read_mitsuba_xml(p, access=access)
    if suffix not in READERS:
        raise MapError(f"{p}: unsupported mesh format {p.suffix or '(no suffix)'!r}; "
                       f"raytrack reads {', '.join(SUPPORTED_SUFFIXES)}")
    return READERS[suffix](p, access=access)


def load_building(path_or_name: str | Path, *, sidecar: str | Path | Sidecar | None = None,
                  frequency_hz: float | None = None, wall_model: str | None = None,
                  allow_outside_files: bool = False, max_file_bytes: int = MAX_FILE_BYTES) -> Building:
    """Load a building from a bundled map name or a mesh file.

    Parameters
    ----------
    path_or_name : str or Path
        A bundled map (``"office"``, see ``raytrack maps list``) or a ``.glb``, ``.gltf``,
        ``.obj``, ``.ply``, ``.stl`` or Mitsuba ``.xml`` file.
    sidecar : path or Sidecar, optional
        Sidecar to use instead of ``NAME.toml`` beside the mesh (read when present).
    frequency_hz : float, optional
        Carrier every material must cover; default the sidecar's, else 6.5 GHz.
    wall_model : {"auto", "thin", "solid"}, optional
        Overrides the sidecar's (default ``"auto"``).
    allow_outside_files : bool
        Let the file name files outside its own folder (a Mitsuba shape's ``filename``,
        a glTF buffer's ``uri``; symlinks are resolved first). Off by default, so a
        scene from elsewhere reads nothing but its own folder.
    max_file_bytes : int
        Size limit of every file read (default :data:`~raytrack.io.safepath.MAX_FILE_BYTES`,
        2 GiB); only regular files are read.

    Raises
    ------
    MapError
        Missing, unsupported or corrupt file, a directory, a file named outside the
        map's folder, over the size limit or not a regular file; a part without a radio
        material.
    MaterialError
        Unknown material name (file and part named).
    FrequencyRangeError
        The carrier is outside a material's range (material and part named).
    """
    try:
        path = resolve_map(path_or_name)
    except MapError:  # "not found" also for what exists but is no file: say what it is
        given = Path(path_or_name).expanduser()
        if given.is_dir():
            raise MapError(f"{given} is a directory, not a map file; give a mesh file in it "
                           f"({', '.join(SUPPORTED_SUFFIXES)}) or a bundled map name") from None
        if given.exists():
            raise MapError(f"{given}: not a regular file (a device, FIFO or socket); a map file must be "
                           "a regular file") from None
        raise
    side = sidecar_for(path, sidecar, max_file_bytes=max_file_bytes)
    raw = read_raw(path, allow_outside_files=allow_outside_files, max_file_bytes=max_file_bytes)
    return assemble(raw, side, frequency_hz=frequency_hz, wall_model=wall_model)


def sidecar_for(path: Path, sidecar: str | Path | Sidecar | None = None, *,
                max_file_bytes: int = MAX_FILE_BYTES) -> Sidecar:
    """The sidecar of a mesh file: ``sidecar`` if given, else ``NAME.toml`` beside it, else the defaults."""
    if isinstance(sidecar, Sidecar):
        return sidecar
    if sidecar is not None:
        return read_sidecar(sidecar, max_file_bytes=max_file_bytes)
    beside = sidecar_path(path)
    return read_sidecar(beside, max_file_bytes=max_file_bytes) if beside.is_file() else Sidecar()


def declared_thicknesses_m(raw: RawMesh, sidecar: Sidecar) -> np.ndarray:
    """``(P,)`` the wall thickness the scene declares per part, NaN where none.

    Declared is a sidecar rule's ``thickness_m`` (``[materials]``, else ``default_material``
    for the parts it names) or a Mitsuba bsdf's ``thickness``; an ITU name alone declares none.

    With the sidecar's ``solid_thickness = "declared"`` a solid part's slab takes it
    instead of the depth measured through the body. (Measured stays the default: for a
    wall's two faces both agree, and a door jamb or the top of a wall is backed by the
    wall's whole length, which the measured depth says and a declared slab does not.)
    """
    out = np.full(len(raw.part_names), np.nan)
    for i, (name, hint) in enumerate(zip(raw.part_names, raw.part_hints)):
        rule = sidecar.rule_for(name)
        if rule is not None and rule.thickness_given:
            out[i] = rule.material.thickness_m
        elif isinstance(hint, Material):  # a Mitsuba bsdf: the file's own slab
            out[i] = hint.thickness_m
        elif rule is None and not (isinstance(hint, str) and is_itu_material(hint)) \
                and sidecar.default_material is not None and sidecar.default_material.thickness_given:
            out[i] = sidecar.default_material.material.thickness_m
    return out


def part_materials(raw: RawMesh, sidecar: Sidecar) -> list[Material]:
    """The radio material of each part of ``raw`` (see the module docstring for the order)."""
    out = []
    for name, hint in zip(raw.part_names, raw.part_hints):
        rule = sidecar.rule_for(name)
        if rule is not None:
            material = rule.material
            if not rule.thickness_given and isinstance(hint, Material):
                material = material.with_thickness(hint.thickness_m)  # keep the bsdf's thickness
        elif isinstance(hint, Material):
            material = hint
        elif isinstance(hint, str) and is_itu_material(hint):
            material = itu_material(hint)
        elif sidecar.default_material is not None:
            material = sidecar.default_material.material
        else:
            raise MapError(_no_material(raw.source, name, hint))
        out.append(material)
    return out


def assemble(raw: RawMesh, sidecar: Sidecar | None = None, *, frequency_hz: float | None = None,
             wall_model: str | None = None) -> Building:
    """Resolve materials, check the carrier and build the surfaces of a raw mesh.

    Zero-area and duplicate triangles are dropped first. ``wall_model``, when given,
    applies to every part; otherwise a part takes its sidecar ``[wall_models]`` entry, else
    the sidecar's ``wall_model``, else ``"auto"``.
    """
    side = sidecar if sidecar is not None else Sidecar()
    src = raw.source
    materials = part_materials(raw, side)
    freq = frequency_hz if frequency_hz is not None else (side.frequency_hz or DEFAULT_FREQUENCY_HZ)
    for name, material in zip(raw.part_names, materials):
        try:
            material.check_frequency(freq)
        except FrequencyRangeError as exc:
            raise FrequencyRangeError(f"{src}: part {name!r}: {exc}") from None  # exc names the material
    vertices, faces, face_part = raw.vertices, raw.faces, raw.face_part
    if not np.all(np.isfinite(vertices[faces])):
        raise MapError(f"{src}: vertices of some triangles are NaN or infinite")
    extent = float(np.abs(vertices[faces]).max())
    if extent > MAX_COORDINATE_M:
        raise MapError(f"{src}: coordinates reach {extent:.3g} m (beyond ±{MAX_COORDINATE_M:g} m); "
                       "raytrack expects metres")
    _check_scale(src, vertices[faces].reshape(-1, 3))
    # Zero-area and repeated triangles reflect nothing (twice): drop them, as check_mesh reports.
    _, ids = np.unique(np.round(vertices, 9), axis=0, return_inverse=True)
    keep = ~degenerate_faces(vertices, faces) & ~duplicate_faces(ids.reshape(-1)[faces])
    if not keep.any():
        raise MapError(f"{src}: every triangle has zero area")
    used, inverse = np.unique(faces[keep], return_inverse=True)  # unreferenced vertices are no concern
    vertices, faces, face_part = vertices[used], inverse.reshape(-1, 3), face_part[keep]
    trajectories = dict(side.trajectories)
    default_traj = side.default_trajectory or next(iter(trajectories), None)
    try:
        return make_building(
            vertices, faces, face_part, raw.part_names, materials,
            name=side.name or src.stem, wall_model=wall_model or side.wall_model or "auto",
            part_wall_models=None if wall_model else [side.wall_model_for(n) for n in raw.part_names],
            declared_thickness_m=declared_thicknesses_m(raw, side) if side.solid_thickness == "declared" else None,
            allow_outside=bool(side.allow_outside),
            anchors=side.anchors, trajectories=trajectories, default_trajectory=default_traj,
            floor_height_m=side.floor_height_m if side.floor_height_m is not None else 0.0,
            tracking_height_m=(side.tracking_height_m if side.tracking_height_m is not None
                               else DEFAULT_TRACKING_HEIGHT_M),
            frequency_hz=freq, source=src,
        )
    except RaytrackError as exc:
        text = str(exc)
        raise type(exc)(text if str(src) in text else f"{src}: {text}") from None
    except shapely.errors.GEOSException as exc:  # GEOS failing on odd geometry: still the file's fault
        raise MapError(f"{src}: cannot build surfaces ({type(exc).__name__}: {exc})"[:400]) from None


def _check_scale(src: Path, points_m: np.ndarray) -> None:
    """Warn, with the likely unit, when a mesh's size is no building's in metres (a CAD export in mm, cm or km)."""
    span = float(np.ptp(points_m[:, :2], axis=0).max())
    lo, hi = PLAUSIBLE_SPAN_M
    if lo <= span <= hi:
        return
    guesses = [(unit, span * factor) for unit, factor in (("millimetres", 1e-3), ("centimetres", 1e-2),
                                                           ("kilometres", 1e3)) if lo <= span * factor <= hi]
    unit = f"; if it is in {guesses[0][0]}, it is {guesses[0][1]:.3g} m across" if guesses else ""
    warnings.warn(f"{src}: the mesh spans {span:.4g} m horizontally, which is no building in metres{unit} — "
                  "raytrack reads coordinates as metres: rescale the mesh (e.g. trimesh's apply_scale)",
                  RaytrackWarning, stacklevel=3)


def _no_material(source: Path, part: str, hint: Hint) -> str:
    why = f" (its material {hint!r} is not an ITU-R P.2040 name)" if isinstance(hint, str) else ""
    return (f"part {part!r} in {source} has no radio material{why}; name it after an ITU-R P.2040 material "
            f"or map it under [materials] in {sidecar_path(source).name}")
