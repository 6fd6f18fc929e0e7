"""Mesh file readers: GLB/glTF, OBJ, PLY and STL to raw named parts.

Each reader returns a :class:`RawMesh` (triangles, the part of each face, and per part
the file's own material name as a *hint*); :func:`raytrack.io.assemble.assemble` turns
it into a :class:`~raytrack.geometry.building.Building`.

* glTF/GLB (trimesh, ``process=False`` so no face is merged away): one part per scene
  node holding a mesh primitive, named after the node (the geometry's name for unnamed
  nodes), in world coordinates (the node's transform chain); hint = glTF material name.
* OBJ (parsed here): a part per ``o``/``g`` name; hint = its ``usemtl`` name. trimesh's
  OBJ reader merges ``g`` groups into objects, keeps only the last material of an
  object and forgets ``usemtl`` names without their ``.mtl`` file, so it is not used.
* PLY/STL (trimesh): one part named after the file stem, no hint.

Every file is read whole through :func:`raytrack.io.safepath.read_capped` (a regular
file of at most ``access.max_file_bytes``), and the files it names (glTF buffers and
images, PLY textures) only from its own folder (:mod:`raytrack.io.safepath`). With
``quote=False`` (a file named by a scene, perhaps not the user's) no message quotes
the file's text.
"""

from __future__ import annotations

import io
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from raytrack.errors import MapError, RaytrackError
from raytrack.io.safepath import FileAccess, read_capped, read_referenced
from raytrack.materials import Material

Hint = Material | str | None
"""A part's material as its file gives it: a full Material (Mitsuba bsdf), a name, or nothing."""


@dataclass(frozen=True, slots=True)
class RawMesh:
    """Triangles of a file, grouped in named parts.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    face_part : (F,) int64
        Index into ``part_names`` per face.
    part_names : tuple of str, length P
        Unique names.
    part_hints : tuple of (Material | str | None), length P
        The file's own material of each part.
    source : Path
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray
    part_names: tuple[str, ...]
    part_hints: tuple[Hint, ...]
    source: Path

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
        fp = np.asarray(self.face_part, dtype=np.int64).reshape(-1)
        if len(f) == 0:
            raise MapError(f"{self.source}: the file has no triangles")
        if f.min() < 0 or f.max() >= len(v):
            raise MapError(f"{self.source}: faces reference vertices outside 0..{len(v) - 1}")
        if fp.shape != (len(f),) or fp.min() < 0 or fp.max() >= len(self.part_names):
            raise MapError(f"{self.source}: face_part must give one of the {len(self.part_names)} parts per face")
        if len(self.part_hints) != len(self.part_names) or len(set(self.part_names)) != len(self.part_names):
            raise MapError(f"{self.source}: part names must be unique, one hint per part")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        object.__setattr__(self, "face_part", fp)


def raw_from_parts(parts: Sequence[tuple[str, Hint, np.ndarray, np.ndarray]], source: Path) -> RawMesh:
    """Stack ``(name, hint, vertices, faces)`` parts; repeated names get ``_1``, ``_2``... suffixes.

    Parts without faces are dropped.
    """
    if not any(len(p[3]) for p in parts):
        raise MapError(f"{source}: the file has no triangles")
    return RawMesh(*stack_parts(parts), source=source)


def stack_parts(parts: Sequence[tuple[str, Hint, np.ndarray, np.ndarray]]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...], tuple[Hint, ...]]:
    """``vertices, faces, face_part, part_names, part_hints`` of parts, unvalidated (for ``maps check``).

    Parts without faces are dropped; repeated names get ``_1``, ``_2``... suffixes.
    """
    parts = [p for p in parts if len(p[3])]
    offsets = np.cumsum([0] + [len(p[2]) for p in parts])
    vertices = [np.zeros((0, 3))] + [np.asarray(p[2], dtype=np.float64).reshape(-1, 3) for p in parts]
    faces = [np.zeros((0, 3), dtype=np.int64)] + [np.asarray(p[3], dtype=np.int64).reshape(-1, 3) + offsets[i]
                                                  for i, p in enumerate(parts)]
    face_part = [np.zeros(0, dtype=np.int64)] + [np.full(len(p[3]), i, dtype=np.int64) for i, p in enumerate(parts)]
    return (np.concatenate(vertices), np.concatenate(faces), np.concatenate(face_part),
            tuple(unique_names([p[0] for p in parts])), tuple(p[1] for p in parts))


def unique_names(names: Sequence[str]) -> list[str]:
    """Make names unique by suffixing repeats with ``_1``, ``_2``, ... (first keeps its name)."""
    seen: set[str] = set()
    out = []
    for n in names:
        cand, k = n, 0
        while cand in seen:
            k += 1
            cand = f"{n}_{k}"
        seen.add(cand)
        out.append(cand)
    return out


def read_gltf(path: Path, *, access: FileAccess = FileAccess(), quote: bool = True) -> RawMesh:
    """Parts of a glTF 2.0 file (``.glb`` binary or ``.gltf`` JSON with its buffers)."""
    path = Path(path)
    scene = _trimesh_load(path, path.suffix.lower().lstrip("."), scene=True, access=access, quote=quote)
    return raw_from_parts(scene_parts(scene, path), path)


def scene_parts(scene: trimesh.Scene, source: Path | str) -> list[tuple[str, Hint, np.ndarray, np.ndarray]]:
    """``(name, hint, vertices, faces)`` per scene node holding triangles, in world coordinates.

    Named after the node (the geometry's name for an unnamed node); hint = its material name.
    """
    order = {name: i for i, name in enumerate(scene.geometry)}
    nodes = sorted(scene.graph.nodes_geometry, key=lambda n: (order.get(scene.graph[n][1], -1), str(n)))
    parts = []
    for node in nodes:
        transform, geom_name = scene.graph[node]
        geom = scene.geometry.get(geom_name)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue  # points and lines reflect nothing
        matrix = np.asarray(transform, dtype=np.float64)
        v = np.asarray(geom.vertices, dtype=np.float64)
        f = np.asarray(geom.faces, dtype=np.int64)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise MapError(f"{source}: node {str(node)[:60]!r} has a transform that is not a finite 4×4 matrix")
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise MapError(f"{source}: node {str(node)[:60]!r}: vertices {v.shape} and faces {f.shape} "
                           "are not (n, 3) points and triangles")
        v = v @ matrix[:3, :3].T + matrix[:3, 3]
        if np.linalg.det(matrix[:3, :3]) < 0:  # glTF 2.0 §3.7.4: a mirroring transform reverses the winding
            f = f[:, ::-1]
        # trimesh names an unnamed node by its index ("3", "3_1" per primitive)
        name = str(geom_name) if re.fullmatch(r"\d+(_\d+)?", str(node)) else str(node)
        parts.append((name, _material_name(geom), v, f))
    return parts


def read_obj(path: Path, *, access: FileAccess = FileAccess(), quote: bool = True) -> RawMesh:
    """Parts of a Wavefront OBJ file.

    A new part starts at each ``o`` or ``g`` statement; faces of one name under two
    ``usemtl`` materials become parts ``name:material``. Polygons are fan-triangulated.
    ``mtllib`` is not read (the ``usemtl`` names are the hints).
    """
    path = Path(path)
    text = _read_text(path, access.max_file_bytes)
    show = _shown if quote else _hidden
    vertices: list[tuple[float, float, float]] = []
    groups: dict[tuple[str, str | None], list[tuple[int, int, int]]] = {}
    current, material = path.stem, None
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split("#", 1)[0].split()
        if not tokens:
            continue
        key = tokens[0]
        if key == "v":
            try:
                xyz = tuple(float(t) for t in tokens[1:4])
            except ValueError:
                raise MapError(f"{path}: line {lineno}: bad vertex {show(line)}") from None
            if len(xyz) != 3:
                raise MapError(f"{path}: line {lineno}: a vertex needs 3 coordinates, got {len(xyz)} {show(line)}")
            vertices.append(xyz)  # type: ignore[arg-type]
        elif key in ("o", "g"):
            current = " ".join(tokens[1:]) or path.stem
        elif key == "usemtl":
            material = " ".join(tokens[1:]) or None
        elif key == "f":
            idx = [_obj_index(t, len(vertices), path, lineno, show) for t in tokens[1:]]
            if len(idx) < 3:
                raise MapError(f"{path}: line {lineno}: a face needs at least 3 vertices, got {len(idx)}")
            tris = groups.setdefault((current, material), [])
            tris.extend((idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1))
    if not groups:
        raise MapError(f"{path}: the OBJ file has no faces")
    names = [n for n, _ in groups]
    labels = unique_names([n if names.count(n) == 1 else f"{n}:{m}" for n, m in groups])
    faces = np.array([t for tris in groups.values() for t in tris], dtype=np.int64).reshape(-1, 3)
    face_part = np.repeat(np.arange(len(groups)), [len(t) for t in groups.values()])
    used, inverse = np.unique(faces, return_inverse=True)  # keep only the referenced vertices
    return RawMesh(np.array(vertices, dtype=np.float64).reshape(-1, 3)[used], inverse.reshape(-1, 3), face_part,
                   tuple(labels), tuple(m for _, m in groups), path)


def read_ply(path: Path, *, access: FileAccess = FileAccess(), quote: bool = True) -> RawMesh:
    """The triangles of a PLY file as one part named after the file stem."""
    return _single(Path(path), "ply", access, quote)


def read_stl(path: Path, *, access: FileAccess = FileAccess(), quote: bool = True) -> RawMesh:
    """The triangles of an STL file (binary or ASCII) as one part named after the file stem."""
    return _single(Path(path), "stl", access, quote)


READERS = {".glb": read_gltf, ".gltf": read_gltf, ".obj": read_obj, ".ply": read_ply, ".stl": read_stl}
"""Mesh readers by lower-case suffix (Mitsuba ``.xml`` is read by :mod:`raytrack.io.mitsuba`)."""


def _single(path: Path, file_type: str, access: FileAccess, quote: bool) -> RawMesh:
    mesh = _trimesh_load(path, file_type, scene=False, access=access, quote=quote)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MapError(f"{path}: the {file_type.upper()} file has no triangles")
    return raw_from_parts([(path.stem, None, np.asarray(mesh.vertices), np.asarray(mesh.faces))], path)


TRIMESH_ERRORS = (ValueError, KeyError, IndexError, TypeError, AttributeError, OverflowError, AssertionError,
                  UnboundLocalError, NotImplementedError, MemoryError, ModuleNotFoundError, struct.error)
"""What trimesh's readers raise on a corrupt file, as observed by fuzzing them (tests/test_fuzz_readers.py).

trimesh checks little: a truncated binary gives struct.error or ValueError, a glTF whose JSON
has a number where a list belongs TypeError, AttributeError, KeyError or IndexError deep
inside, a glTF version other than 2 NotImplementedError, an index past int64 OverflowError,
an accessor claiming 2**40 elements MemoryError, text that is not UTF-8 ModuleNotFoundError
(trimesh then guesses the encoding with the optional ``charset_normalizer``). Each is the
file's fault only when trimesh raised it: :func:`trimesh_failure` tells.
"""


def trimesh_failure(exc: BaseException, *, quote: bool = True) -> str | None:
    """Why trimesh could not read a file, for a message; None when ``exc`` is a bug, not a bad file.

    ``exc`` (one of :data:`TRIMESH_ERRORS`, being handled) is a bug when raytrack's code
    raised it: the lines of the function that caught it, or any raytrack function below
    (a resolver, say); or when it is a missing module other than ``charset_normalizer``.
    With ``quote=False`` the reason omits trimesh's message (it may quote the file).
    """
    tb = exc.__traceback__
    if tb is None or tb.tb_next is None:
        return None  # raised by the catching function's own lines
    tb = tb.tb_next
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).is_relative_to(_PACKAGE):
            return None
        tb = tb.tb_next
    if isinstance(exc, ModuleNotFoundError):
        return "its text is not UTF-8" if exc.name == "charset_normalizer" else None
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}" if quote else type(exc).__name__  # one line


_PACKAGE = Path(__file__).parent.parent  # unresolved, like the code objects' file names


def _trimesh_load(path: Path, file_type: str, *, scene: bool, access: FileAccess, quote: bool):
    data = read_capped(path, what="mesh file", max_bytes=access.max_file_bytes)
    resolver = _FolderResolver(path, access)
    try:
        # PLY/STL parts have no material hint: skip_materials, so no texture file is even opened
        loaded = trimesh.load_scene(io.BytesIO(data), file_type=file_type, resolver=resolver, process=False,
                                    skip_materials=not scene)
        return loaded if scene else loaded.to_mesh()
    except RaytrackError:
        raise  # a referenced file refused or unreadable: the message says which
    except TRIMESH_ERRORS as exc:
        why = trimesh_failure(exc, quote=quote)
        if why is None:
            raise
        raise MapError(f"{path}: not a readable {file_type.upper()} file ({why})"[:400]) from None


class _FolderResolver(trimesh.resolvers.Resolver):
    """Files a mesh names (glTF buffers and images, PLY textures), read only as :mod:`safepath` allows."""

    def __init__(self, source: Path, access: FileAccess) -> None:
        self.source, self.folder, self.access = source, source.parent, access

    def get(self, key: str) -> bytes:
        return read_referenced(self.folder, str(key).strip(), access=self.access, where=str(self.source))

    def write(self, name: str, data) -> None:
        raise MapError(f"{self.source}: raytrack does not write files while reading one")

    def namespaced(self, namespace: str) -> _FolderResolver:
        return _FolderResolver(self.folder / namespace / self.source.name, self.access)

    def keys(self):
        return iter(())


def _material_name(geom: trimesh.Trimesh) -> str | None:
    material = getattr(geom.visual, "material", None)
    name = getattr(material, "name", None)
    return str(name) if name else None


def _read_text(path: Path, max_bytes: int) -> str:
    data = read_capped(path, what="mesh file", max_bytes=max_bytes)
    if b"\x00" in data:
        raise MapError(f"{path}: not a text OBJ file (it contains NUL bytes)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _obj_index(token: str, n_vertices: int, path: Path, lineno: int, show) -> int:
    try:
        i = int(token.split("/", 1)[0])
    except ValueError:
        raise MapError(f"{path}: line {lineno}: bad face vertex {show(token)}") from None
    k = i - 1 if i > 0 else n_vertices + i  # 1-based; negative counts back from the last vertex
    if i == 0 or not 0 <= k < n_vertices:
        which = f" {i}" if show is _shown else ""
        raise MapError(f"{path}: line {lineno}: face vertex{which} is outside the {n_vertices} vertices defined so far")
    return k


def _shown(text: str) -> str:
    return repr(text.strip()[:60])


def _hidden(text: str) -> str:
    return "(text not shown: a file named by a scene)"
