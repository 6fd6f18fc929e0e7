"""``raytrack maps check``: a building file's defects, read by the loader's own readers.

:func:`check_mesh` reads a file with :func:`~raytrack.io.assemble.read_raw`, the reader
:func:`~raytrack.io.assemble.load_building` uses, so a check and a load name every part
alike. It reports the geometry defects of :func:`raytrack.geometry.check.mesh_issues` (on
the triangles as read, before the loader drops anything), then what assembling the parts
as a building says of their materials and carrier. :func:`repair` writes the repaired
parts as a GLB that keeps part and material names.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from raytrack.atomic import write_bytes
from raytrack.catalog import resolve_map
from raytrack.errors import FrequencyRangeError, InputError, MapError, MaterialError, RaytrackError, RaytrackWarning
from raytrack.geometry.building import Building
from raytrack.geometry.check import CheckReport, Issue, building_issues, mesh_issues, repair_parts
from raytrack.io.assemble import assemble, read_raw, sidecar_for
from raytrack.io.meshes import Hint, RawMesh, scene_parts, stack_parts
from raytrack.materials import Material

Source = str | Path | Building | trimesh.Trimesh | trimesh.Scene
"""What :func:`check_mesh` checks: a mesh file, a bundled map name, a Building or a trimesh object."""


@dataclass(frozen=True)
class _Source:
    """Triangles as read (unvalidated) with their parts; ``raw`` for a file, ``building`` for a Building."""

    vertices: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray
    part_names: tuple[str, ...]
    part_hints: tuple[Hint, ...]
    source: str
    raw: RawMesh | None = None
    building: Building | None = None


def check_mesh(source: Source, *, wall_model: str | None = None) -> CheckReport:
    """Check a building file, a bundled map name, a :class:`Building` or a trimesh object.

    ``wall_model`` reads closed bodies as ``load_building(..., wall_model=...)`` would (a
    file's own sidecar otherwise); a :class:`Building` is checked as it was loaded.

    Raises
    ------
    MapError
        The file is missing or unreadable as a mesh at all (the loader's message).
    """
    src = _read(source)
    issues = mesh_issues(src.vertices, src.faces, src.face_part, src.part_names)
    if src.building is not None:
        issues += building_issues(src.building)
    elif src.raw is not None:
        issues = _with_load_issues(src.raw, issues, wall_model)
    return CheckReport(src.source, tuple(issues), len(src.faces), len(src.vertices), src.part_names)


def repair(source: Source, out_path: str | Path) -> CheckReport:
    """Repair a mesh (:func:`~raytrack.geometry.check.repair_parts`) and write it as GLB.

    One node per part, part and material names kept; written to a temporary file beside
    ``out_path`` and moved into place.

    Returns
    -------
    CheckReport
        The check of the written file, with :attr:`CheckReport.repairs` listing the changes.
    """
    out = Path(out_path)
    if out.suffix.lower() != ".glb":
        raise InputError(f"repair writes GLB only; give an output path ending in .glb, got {out}")
    src = _read(source)
    parts, done = repair_parts(src.vertices, src.faces, src.face_part, src.part_names)
    if not parts:
        raise MapError(f"{src.source}: nothing left to write after removing broken faces")
    hints = dict(zip(src.part_names, src.part_hints))
    scene = trimesh.Scene()
    for name, vertices, faces in parts:
        mesh = trimesh.Trimesh(vertices, faces, process=False, validate=False)
        hint = hints[name]
        material = hint.name if isinstance(hint, Material) else hint
        if material:
            mesh.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(name=material))
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    write_bytes(out, scene.export(file_type="glb"))
    report = check_mesh(out)
    return CheckReport(report.source, report.issues, report.faces, report.vertices, report.parts,
                       tuple(done) or ("nothing to repair",))


def _read(source: Source) -> _Source:
    if isinstance(source, Building):
        names = tuple(source.part_names)
        hints = []
        for k in range(len(names)):  # a part's material name, for the repaired GLB
            used = source.face_material[source.face_part == k]
            hints.append(source.materials[int(used[0])].name if len(used) else None)
        return _Source(np.asarray(source.mesh.vertices, dtype=np.float64), np.asarray(source.mesh.faces, dtype=np.int64),
                       np.asarray(source.face_part, dtype=np.int64), names, tuple(hints),
                       str(source.source or source.name), building=source)
    if isinstance(source, trimesh.Trimesh):
        return _Source(np.asarray(source.vertices, dtype=np.float64), np.asarray(source.faces, dtype=np.int64),
                       np.zeros(len(source.faces), dtype=np.int64), ("mesh",), (None,), "<trimesh>")
    if isinstance(source, trimesh.Scene):
        return _Source(*stack_parts(scene_parts(source, "<scene>")), "<scene>")
    raw = read_raw(resolve_map(source))
    return _Source(raw.vertices, raw.faces, raw.face_part, raw.part_names, raw.part_hints, str(raw.source), raw=raw)


def _with_load_issues(raw: RawMesh, issues: list[Issue], wall_model: str | None = None) -> list[Issue]:
    """``issues`` and what assembling ``raw`` with its sidecar (and ``wall_model``) says (materials, carrier)."""
    has_errors = any(i.severity == "error" for i in issues)
    side = None
    found: list[Issue] = []
    try:
        side = sidecar_for(raw.source)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RaytrackWarning)  # dropped and flipped faces are reported above
            assemble(raw, side, wall_model=wall_model)
    except FrequencyRangeError as exc:
        found = [Issue("error", "frequency-range", str(exc), part=_part_in(str(exc)))]
    except MaterialError as exc:
        found = [Issue("error", "unknown-material", str(exc), part=_part_in(str(exc)))]
    except MapError as exc:
        text = str(exc)
        if "material" in text:
            found = [Issue("error", "no-material", text, part=_part_in(text))]
        elif not has_errors:
            found = [Issue("error", "load-error", text)]
    except RaytrackError as exc:
        if not has_errors:
            found = [Issue("error", "load-error", str(exc))]
    thin = wall_model == "thin" or (wall_model is None and side is not None and side.wall_model == "thin")
    if thin:  # the loader leaves the winding of thin sheets alone
        issues = [i for i in issues if i.code != "wound-inward"]
    return issues + found


def _part_in(text: str) -> str | None:
    m = re.search(r"part '([^']+)'", text)
    return m.group(1) if m else None
