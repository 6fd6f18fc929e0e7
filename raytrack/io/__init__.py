"""Building files in and out: mesh readers and writers, the TOML sidecar.

>>> from raytrack.io import load_building
>>> office = load_building("office")                     # a bundled map
>>> hall = load_building("hall.glb", frequency_hz=3.5e9)  # hall.toml beside it is read

A file reads only what lies in its own folder (a Mitsuba shape's ``filename``, a glTF
buffer's ``uri``) unless ``allow_outside_files=True``, and nothing over ``max_file_bytes``
(:data:`MAX_FILE_BYTES`, 2 GiB) or other than a regular file (:mod:`raytrack.io.safepath`).
"""

from raytrack.io.assemble import DEFAULT_FREQUENCY_HZ, SUPPORTED_SUFFIXES, assemble, load_building, read_raw
from raytrack.io.export import save_glb, save_mitsuba_xml, save_obj, save_ply, save_sidecar, save_stl, write_sidecar
from raytrack.io.meshes import RawMesh
from raytrack.io.safepath import MAX_FILE_BYTES
from raytrack.io.sidecar import MaterialRule, Sidecar, parse_sidecar, read_sidecar

__all__ = [
    "DEFAULT_FREQUENCY_HZ", "MAX_FILE_BYTES", "SUPPORTED_SUFFIXES", "MaterialRule", "RawMesh", "Sidecar", "assemble",
    "load_building", "parse_sidecar", "read_raw", "read_sidecar", "save_glb", "save_mitsuba_xml", "save_obj",
    "save_ply", "save_sidecar", "save_stl", "write_sidecar",
]
