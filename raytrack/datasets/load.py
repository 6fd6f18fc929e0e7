"""Read a dataset back: Arrow tables per table and episode, and CSV for ``raytrack track``.

>>> ds = raytrack.datasets.load("data/office")
>>> meas = ds.table("measurements").to_pandas()          # needs pandas
>>> ep = ds.episode(3)                                   # {table: pyarrow.Table}
>>> test = ds.table("truth", ds.split("test"))
>>> raytrack.datasets.export_episode_csv("data/office", 3, "ep3/")   # ANCHORS.csv, MEAS.csv, TRUTH.csv
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from raytrack.atomic import atomic_file
from raytrack.datasets.layout import SPLITS, Shard, legacy_episode_files, plan_shards, shard_of, split_sizes
from raytrack.datasets.legacy import stored_columns, upgrade
from raytrack.datasets.manifest import read_manifest
from raytrack.datasets.schema import READABLE_SCHEMA_VERSIONS, schema
from raytrack.errors import InputError


@dataclass(frozen=True)
class Dataset:
    """A dataset folder opened for reading.

    Tables come back in the current schema (:func:`~raytrack.datasets.schema.schema`)
    whatever the dataset's schema version (:mod:`raytrack.datasets.legacy`).

    Attributes
    ----------
    root : Path
    manifest : dict
        ``dataset.json``.
    episodes : tuple of int
        Complete episodes (in a shard present in every table), ascending.
    tables : tuple of str
    """

    root: Path
    manifest: dict
    episodes: tuple
    tables: tuple

    @property
    def config(self) -> dict:
        return self.manifest["config"]

    @property
    def schema_version(self) -> int:
        return int(self.manifest["schema_version"])

    @property
    def shards(self) -> tuple[Shard, ...]:
        """The shards of a dataset of schema version 3 or later (empty for the one-file-per-episode layout)."""
        return _shards(self.manifest)

    def split(self, name: str) -> tuple[int, ...]:
        """Complete episodes of split ``name`` (``train``, ``validation`` or ``test``)."""
        if name not in SPLITS:
            raise InputError(f"no split {name!r} (the splits are {', '.join(SPLITS)})")
        mine = {e for s in self.shards if s.split == name for e in s.episodes}
        if not self.shards:  # one file per episode: the same rule over the episode count
            sizes = split_sizes(int(self.config["episodes"]))
            first = sum(sizes[s] for s in SPLITS[:SPLITS.index(name)])
            mine = set(range(first, first + sizes[name]))
        return tuple(e for e in self.episodes if e in mine)

    def table(self, name: str, episodes: Iterable[int] | None = None, columns: list[str] | None = None) -> pa.Table:
        """Table ``name`` of the given (default: all complete) episodes, in that order.

        Raises
        ------
        InputError
            Unknown table, or an episode that is not complete.
        """
        if name not in self.tables:
            raise InputError(f"{self.root}: no table {name!r} (the tables are {', '.join(self.tables)})")
        wanted = self.episodes if episodes is None else tuple(int(e) for e in episodes)
        missing = sorted(set(wanted) - set(self.episodes))
        if missing:
            raise InputError(f"{self.root}: episode(s) {missing[:5]} not complete or not in the dataset")
        v = self.schema_version
        stored = stored_columns(name, columns, v)
        if self.shards:
            parts = [upgrade(name, t, v, columns) for t in _read_shards(self.root, self.shards, name, wanted, stored)]
        else:
            files = legacy_episode_files(self.root, name)
            parts = [upgrade(name, pq.read_table(files[e], columns=stored), v, columns) for e in wanted]
        if not parts:
            sch = schema(name)
            return sch.empty_table() if columns is None else pa.schema([sch.field(c) for c in columns]).empty_table()
        return pa.concat_tables(parts)

    def episode(self, episode: int) -> dict[str, pa.Table]:
        """Every table of one episode."""
        return {name: self.table(name, [episode]) for name in self.tables}


def _shards(manifest: dict) -> tuple[Shard, ...]:
    if int(manifest["schema_version"]) < 3:
        return ()
    cfg = manifest["config"]
    return plan_shards(int(cfg["episodes"]), int(cfg["episodes_per_shard"]))


def _read_shards(root: Path, shards: tuple, name: str, wanted: tuple, columns) -> list[pa.Table]:
    """The row groups of the ``wanted`` episodes (row group k of a shard = its k-th episode), in that order."""
    files: dict[str, pq.ParquetFile] = {}
    parts = []
    for shard, run in itertools.groupby(wanted, key=lambda e: shard_of(shards, e)):
        if shard.name not in files:
            files[shard.name] = pq.ParquetFile(shard.path(root, name))
        parts.append(files[shard.name].read_row_groups([e - shard.first for e in run], columns=columns))
    return parts


def load(root: str | Path, *, allow_partial: bool = False) -> Dataset:
    """Open the dataset in ``root``.

    Parameters
    ----------
    root : path
    allow_partial : bool
        Accept a dataset whose run has not finished (only complete episodes are read:
        those of the shards written for every table; staged episodes are not).

    Raises
    ------
    InputError
        Not a dataset, a schema version this raytrack does not read, or (without
        ``allow_partial``) missing episodes.
    """
    root = Path(root)
    manifest = read_manifest(root)
    if manifest.get("schema_version") not in READABLE_SCHEMA_VERSIONS:
        raise InputError(f"{root}: dataset schema version {manifest.get('schema_version')} "
                         f"(this raytrack reads {', '.join(map(str, READABLE_SCHEMA_VERSIONS))})")
    tables = tuple(manifest["tables"])
    n = int(manifest["config"]["episodes"])
    shards = _shards(manifest)
    if shards:
        present = {e for s in shards if all(s.path(root, t).is_file() for t in tables) for e in s.episodes}
    else:
        present = None
        for t in tables:
            here = {e for e in legacy_episode_files(root, t) if e < n}
            present = here if present is None else present & here
    complete = tuple(sorted(present or ()))
    if len(complete) < n and not allow_partial:
        missing = sorted(set(range(n)) - set(complete))
        raise InputError(f"{root}: {len(missing)} of {n} episodes missing (first {missing[:5]}); finish the run "
                         "with `raytrack dataset ... --resume`, or load(..., allow_partial=True)")
    return Dataset(root=root, manifest=manifest, episodes=complete, tables=tables)


def _fmt(value: float) -> str:
    """Exact round trip for finite floats; an empty field for NaN (missing)."""
    return "" if value is None or math.isnan(value) else repr(float(value))


def export_episode_csv(root: str | Path, episode: int, out_dir: str | Path) -> dict[str, Path]:
    """Write one episode in the layout ``raytrack track`` reads (README "raytrack track files").

    ``ANCHORS.csv`` (``anchor_id,x_m,y_m,z_m``), ``MEAS.csv``
    (``time_s,anchor_id,toa_s,rss_dbm``, one row per anchor per epoch, empty = missing)
    and, to score a tracker, ``TRUTH.csv`` (``time_s,x_m,y_m,vx_m_s,vy_m_s``). Values are
    written with full precision (``repr``), so they read back exactly. Each file is written
    atomically.

    Returns
    -------
    dict
        ``{"anchors": Path, "measurements": Path, "truth": Path}``.
    """
    ds = load(root, allow_partial=True)
    tables = ds.episode(int(episode))
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create {out}: {exc.strerror or exc}") from None
    a = tables["anchors"].to_pydict()
    m = tables["measurements"].to_pydict()
    t = tables["truth"].to_pydict()
    files = {
        "anchors": (out / "ANCHORS.csv", ("anchor_id", "x_m", "y_m", "z_m"),
                    zip(a["anchor_id"], *(map(_fmt, a[k]) for k in ("x_m", "y_m", "z_m")))),
        "measurements": (out / "MEAS.csv", ("time_s", "anchor_id", "toa_s", "rss_dbm"),
                         zip(map(_fmt, m["time_s"]), m["anchor_id"], map(_fmt, m["toa_s"]), map(_fmt, m["rss_dbm"]))),
        "truth": (out / "TRUTH.csv", ("time_s", "x_m", "y_m", "vx_m_s", "vy_m_s"),
                  zip(*(map(_fmt, t[k]) for k in ("time_s", "x_m", "y_m", "vx_m_s", "vy_m_s")))),
    }
    written = {}
    for key, (path, header, rows) in files.items():
        _write_csv(path, header, rows)
        written[key] = path
    return written


def _write_csv(path: Path, header: tuple, rows) -> None:
    with atomic_file(path, "w", durable=True, newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
