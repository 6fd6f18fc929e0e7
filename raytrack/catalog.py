"""The bundled sample buildings, found by name (``office``) or by path.

The maps live in the repository's top-level ``maps/`` folder. A wheel ships them
inside the package as ``raytrack/_maps`` (see ``pyproject.toml``); an editable or
source checkout reads ``maps/`` next to the package.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

from raytrack.errors import MapError

MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply", ".stl", ".xml")


def maps_dir() -> Path:
    """The folder holding the bundled maps."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "_maps", here.parent / "maps"):
        if candidate.is_dir():
            return candidate
    raise MapError(f"bundled maps not found (looked in {here / '_maps'} and {here.parent / 'maps'})")


def list_maps() -> dict[str, Path]:
    """``{name: mesh file}`` for each bundled map (a mesh with a sidecar ``NAME.toml``)."""
    out: dict[str, Path] = {}
    root = maps_dir()
    for sidecar in sorted(root.glob("*.toml")):
        for suffix in MESH_SUFFIXES:
            mesh = sidecar.with_suffix(suffix)
            if mesh.is_file():
                out[sidecar.stem] = mesh
                break
    return out


def resolve_map(name_or_path: str | Path) -> Path:
    """The mesh file for a bundled map name or an existing path.

    Raises
    ------
    MapError
        Neither a file nor a bundled name; the message lists the bundled names.
    """
    p = Path(name_or_path).expanduser()
    if p.is_file():
        return p
    bundled = list_maps()
    key = str(name_or_path).strip().lower()
    if key in bundled:
        return bundled[key]
    if p.is_dir():
        raise MapError(f"{p} is a folder, not a map file (give the mesh inside it, e.g. {p / 'scene.xml'})")
    if p.exists():
        raise MapError(f"{p} is not a regular file (a FIFO, device or socket is no map)")
    if p.suffix or "/" in str(name_or_path):
        raise MapError(f"map file not found: {p}")
    raise MapError(f"unknown map {str(name_or_path)!r}: not a file, and the bundled maps are {', '.join(bundled) or 'none'}")


# Files a mesh pulls in: Mitsuba <string name="filename" value=...> (parsed: any attribute order),
# OBJ mtllib, glTF buffer/image uris.
_OBJ_MTL = re.compile(r"^\s*mtllib\s+(.+?)\s*$", re.MULTILINE)
_GLTF_URI = re.compile(r'"uri"\s*:\s*"([^"]+)"')


def map_files(mesh: Path) -> list[Path]:
    """The mesh, its sidecar and the files it references (those that exist), sorted."""
    mesh = Path(mesh)
    found = {mesh, mesh.with_suffix(".toml")}
    suffix = mesh.suffix.lower()
    if suffix == ".xml":
        import xml.etree.ElementTree as ET

        try:
            refs = [e.get("value", "") for e in ET.parse(mesh).iter("string") if e.get("name") == "filename"]
        except (OSError, ET.ParseError):
            refs = []  # a broken scene is reported when it is loaded
        found |= {mesh.parent / ref.replace("\\", "/") for ref in refs if ref}
    elif suffix in (".obj", ".gltf"):
        text = mesh.read_text(encoding="utf-8", errors="replace")
        pattern = _OBJ_MTL if suffix == ".obj" else _GLTF_URI
        found |= {mesh.parent / ref for ref in pattern.findall(text) if not ref.startswith("data:")}
    return sorted(p for p in found if p.is_file())


def map_digest(mesh: Path) -> tuple[str, dict[str, str]]:
    """SHA-256 of each of :func:`map_files` (names relative to the mesh's folder) and of all of them."""
    mesh = Path(mesh)
    per_file = {}
    for path in map_files(mesh):
        rel = os.path.relpath(path, mesh.parent).replace(os.sep, "/")
        per_file[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    whole = hashlib.sha256("".join(f"{k}:{v}\n" for k, v in sorted(per_file.items())).encode()).hexdigest()
    return whole, per_file
