"""``dataset.json``: what a dataset folder holds and how to make it again.

The manifest records the schema version, the full configuration, the raytrack and
pyarrow versions, a SHA-256 digest of every file of every map (mesh, sidecar and the
files the mesh references), the surfaces of each map (to decode the ``surfaces``
column), and each episode's map and seed. It carries no timestamp and no host name, so
the same command writes the same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

from raytrack.atomic import write_text
from raytrack.catalog import map_digest, map_files  # noqa: F401 - map_files re-exported
from raytrack.datasets.config import DatasetConfig
from raytrack.datasets.layout import plan_shards, shard_of
from raytrack.datasets.schema import SCHEMA_VERSION, tables_for
from raytrack.errors import InputError, MapError
from raytrack.geometry.building import Building

FORMAT = "raytrack-dataset"
MANIFEST = "dataset.json"

def normalise_map(spec: str) -> str:
    """A bundled map's name (lower case) as is, any other map as an absolute path.

    Workers elsewhere resolve a bundled name to their own copy (its digest is checked);
    a file path must be valid where the workers run.

    Raises
    ------
    MapError
        Neither a file nor a bundled map.
    """
    from raytrack.catalog import list_maps, resolve_map

    path = resolve_map(spec)  # raises MapError naming the bundled maps
    key = str(spec).strip().lower()
    if not Path(spec).expanduser().is_file() and key in list_maps():
        return key
    return str(path.resolve())


def map_entry(spec: str, building: Building) -> dict:
    """The manifest's record of one map."""
    from raytrack.catalog import resolve_map

    whole, per_file = map_digest(resolve_map(spec))
    s = building.surfaces
    return {
        "map": spec,
        "name": building.name,
        "sha256": whole,
        "files": per_file,
        "frequency_hz": float(building.frequency_hz),
        "tracking_height_m": float(building.tracking_height_m),
        "anchors": {a.id: [float(v) for v in a.position_m] for a in building.anchors},
        "trajectories": sorted(building.trajectories),
        "surfaces": [
            {"id": k, "material": building.materials[int(s.material_index[k])].name,
             "part": building.part_names[int(s.part_index[k])], "wall": int(s.wall_index[k])}
            for k in range(len(s))
        ],
    }


def episode_width(episodes: int) -> int:
    """Digits of the episode number in staged episodes' folder names (at least 5)."""
    return max(5, len(str(episodes - 1)))


def build_manifest(cfg: DatasetConfig, maps: list[dict]) -> dict:
    """The whole ``dataset.json`` for ``cfg`` with the map records of :func:`map_entry`."""
    import pyarrow

    from raytrack import __version__

    by_spec = {m["map"]: m for m in maps}
    shards = plan_shards(cfg.episodes, cfg.episodes_per_shard)
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "raytrack_version": __version__,
        "pyarrow_version": pyarrow.__version__,
        "config": cfg.to_dict(),
        "tables": list(tables_for(cfg.with_cir)),
        "layout": "TABLE/SPLIT-KKKKK-of-NNNNN.parquet (shards of consecutive episodes, row group k = the shard's "
                  "k-th episode; the episode column inside)",
        "episode_width": episode_width(cfg.episodes),
        "shards": [s.to_dict() for s in shards],
        "maps": maps,
        "episodes": [
            {"episode": i, "split": shard_of(shards, i).split, "map": by_spec[cfg.map_of(i)]["name"],
             "map_sha256": by_spec[cfg.map_of(i)]["sha256"], "seed": {"entropy": cfg.seed, "spawn_key": [i]}}
            for i in range(cfg.episodes)
        ],
    }


def differences(old: dict, new: dict) -> list[str]:
    """What makes a dataset written with manifest ``old`` not a partial run of ``new``."""
    out = []
    for key in ("format", "schema_version", "raytrack_version"):
        if old.get(key) != new.get(key):
            out.append(f"{key} {old.get(key)!r} != {new.get(key)!r}")
    oc, nc = old.get("config", {}), new.get("config", {})
    for key in sorted(set(oc) | set(nc)):
        if oc.get(key) != nc.get(key):
            out.append(f"config.{key} {oc.get(key)!r} != {nc.get(key)!r}")
    od = {m.get("map"): m.get("sha256") for m in old.get("maps", [])}
    nd = {m.get("map"): m.get("sha256") for m in new.get("maps", [])}
    for spec in sorted(set(od) & set(nd)):
        if od[spec] != nd[spec]:
            out.append(f"map {spec!r} files changed (sha256 {str(od[spec])[:12]}… != {str(nd[spec])[:12]}…)")
    return out


def read_manifest(root: str | Path) -> dict:
    """Parse ``root/dataset.json``.

    Raises
    ------
    InputError
        Missing, unreadable or not a raytrack dataset manifest.
    """
    path = Path(root) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{root}: not a raytrack dataset (no {MANIFEST})") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: unreadable dataset manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"{path}: not a raytrack dataset manifest (format is not {FORMAT!r})")
    return data


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    write_text(path, text, durable=True)


def manifest_text(manifest: dict) -> str:
    """JSON text of the manifest; the per-episode and per-surface records one per line."""

    def dump(value, depth: int) -> str:
        pad = " " * depth
        text = json.dumps(value, allow_nan=False)
        if isinstance(value, dict) and len(text) > 400:
            items = [f'{pad} {json.dumps(k)}: {dump(v, depth + 1).lstrip()}' for k, v in value.items()]
            return pad + "{\n" + ",\n".join(items) + "\n" + pad + "}"
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            return pad + "[\n" + ",\n".join(dump(v, depth + 1) for v in value) + "\n" + pad + "]"
        return pad + text

    return dump(manifest, 0) + "\n"


def check_map_digest(spec: str, expected_sha256: str) -> None:
    """Raise :class:`MapError` when the map a worker would load differs from the driver's."""
    from raytrack.catalog import resolve_map

    whole, _ = map_digest(resolve_map(spec))
    if whole != expected_sha256:
        raise MapError(f"map {spec!r} on this worker differs from the one the dataset was planned with "
                       f"(sha256 {whole[:12]}… != {expected_sha256[:12]}…)")
