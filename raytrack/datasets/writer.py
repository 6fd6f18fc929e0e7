"""Dataset files: episodes staged, then committed into shards, each file whole or absent.

The folder layout is :mod:`raytrack.datasets.layout`'s. A worker computes one episode
and *stages* it: its tables are written as Parquet files into a private folder under
``DIR/.tmp``, fsynced, and the folder is renamed to ``DIR/.parts/episode-NNNNN`` (one
rename: an episode is staged whole or not at all). When every episode of a shard is
staged, the shard is *committed*: per table, in :data:`~raytrack.datasets.schema.TABLES`
order (``episodes`` last), its episodes' tables go into one file, one row group per
episode, written by :func:`raytrack.atomic.atomic_file` with ``durable=True`` (a
temporary file beside it, fsync, rename, fsync of the folder); then the staged episodes
are removed. A killed run therefore leaves only whole files: staged episodes, and the
shards of some tables; a shard counts only when all its tables are there and pass
:mod:`raytrack.datasets.integrity`. Committing a shard twice (a retried task) replaces
each file by identical bytes.

Parquet bytes are reproducible: fixed row order, no timestamps, fixed compression; the
writer's ``created_by`` names the pyarrow version (recorded in the manifest).
"""

from __future__ import annotations

import os
import re
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from raytrack.atomic import atomic_file, fsync_folder
from raytrack.datasets.layout import LEGACY_NAME, SHARD_NAME, Shard
from raytrack.datasets.schema import schema
from raytrack.errors import InputError

TEMP_DIR = ".tmp"
PARTS_DIR = ".parts"
_PART = re.compile(r"^episode-(\d+)$")
_ATOMIC_LEFTOVER = re.compile(r"^\..+\.tmp$")  # what atomic_file leaves when its process is killed

WRITE_OPTIONS = {"compression": "zstd", "compression_level": 3, "use_dictionary": True, "write_statistics": True,
                 "store_schema": True, "version": "2.6", "data_page_version": "1.0", "write_page_checksum": True}
"""Fixed Parquet options (the same options write the same bytes); every page carries a CRC-32."""


def part_folder(root: Path, episode: int, width: int) -> Path:
    """``root/.parts/episode-NNNNN``: the staged tables of one episode."""
    return Path(root) / PARTS_DIR / f"episode-{episode:0{width}d}"


def stage_episode(root: Path, episode: int, tables: dict[str, pa.Table], order: tuple[str, ...], width: int) -> None:
    """Write one episode's ``tables`` (those in ``order``) into its part folder, atomically.

    An episode staged already (a retried task) is left as it is: it holds the same bytes.

    Raises
    ------
    InputError
        The dataset folder cannot be written.
    """
    root = Path(root)
    work = root / TEMP_DIR / f"episode-{episode:0{width}d}-{uuid.uuid4().hex}"
    final = part_folder(root, episode, width)
    try:
        work.mkdir(parents=True)
        for table in order:
            tmp = work / f"{table}.parquet"
            pq.write_table(tables[table], tmp, **WRITE_OPTIONS)
            with open(tmp, "rb+") as fh:  # the dataset is the product: durable before it is visible
                os.fsync(fh.fileno())
        fsync_folder(work)
        final.parent.mkdir(exist_ok=True)
        if not final.exists():
            try:
                os.replace(work, final)
            except OSError:
                if not final.is_dir():  # not a concurrent retry that got there first
                    raise
            fsync_folder(final.parent)
    except OSError as exc:
        raise InputError(f"cannot write episode {episode} into {root}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)


def staged_episodes(root: Path) -> dict[int, Path]:
    """``{episode: part folder}`` of the episodes staged and not yet committed."""
    folder = Path(root) / PARTS_DIR
    out = {}
    if folder.is_dir():
        with os.scandir(folder) as it:
            for entry in it:
                m = _PART.match(entry.name)
                if m and entry.is_dir():
                    out[int(m.group(1))] = Path(entry.path)
    return out


def remove_parts(root: Path, episodes) -> None:
    """Delete the staged tables of ``episodes`` (committed, or found broken)."""
    staged = staged_episodes(root)
    for e in episodes:
        if e in staged:
            shutil.rmtree(staged[e], ignore_errors=True)
    if staged:
        fsync_folder(Path(root) / PARTS_DIR)


def commit_shard(root: Path, shard: Shard, order: tuple[str, ...], width: int) -> dict[str, int]:
    """Write ``shard``'s files from its staged episodes (see the module doc); rows written per table.

    Raises
    ------
    InputError
        A staged episode is missing or unreadable, or the folder cannot be written.
    """
    root = Path(root)
    rows = {}
    try:
        for table in order:
            rows[table] = 0
            with atomic_file(shard.path(root, table), "wb", durable=True) as fh:
                writer = pq.ParquetWriter(fh, schema(table), **WRITE_OPTIONS)
                for e in shard.episodes:
                    part = pq.read_table(part_folder(root, e, width) / f"{table}.parquet").combine_chunks()
                    writer.write_table(part, row_group_size=max(1, part.num_rows))  # one row group per episode
                    rows[table] += part.num_rows
                writer.close()
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise InputError(f"cannot write shard {shard.name} into {root}: {getattr(exc, 'strerror', None) or exc}"
                         ) from None
    remove_parts(root, shard.episodes)
    return rows


def shard_present(root: Path, shard: Shard, order: tuple[str, ...]) -> bool:
    """Every table of ``shard`` has its file (whole or not: see :mod:`~raytrack.datasets.integrity`)."""
    return all(shard.path(root, t).is_file() for t in order)


def remove_shard(root: Path, shard: Shard, tables) -> None:
    """Delete whatever files of ``shard`` exist (a shard that is not whole is redone)."""
    for t in tables:
        shard.path(root, t).unlink(missing_ok=True)


def clear_temp(root: Path, tables=()) -> None:
    """Remove what killed runs left: ``root/.tmp`` and atomic writes cut short in the table folders.

    Call only while no run writes (under :func:`dataset_lock`).
    """
    root = Path(root)
    shutil.rmtree(root / TEMP_DIR, ignore_errors=True)
    for table in tables:
        folder = root / table
        if folder.is_dir():
            for path in folder.iterdir():
                if _ATOMIC_LEFTOVER.match(path.name):
                    path.unlink(missing_ok=True)


def remove_dataset(root: Path, tables: tuple[str, ...]) -> None:
    """Delete a dataset's own files (tables, staged episodes, manifest, card, work folder); nothing else."""
    from raytrack.datasets.schema import TABLES

    root = Path(root)
    every = set(tables) | set(TABLES)
    clear_temp(root, every)
    for table in every:
        folder = root / table
        if folder.is_dir():
            for path in folder.iterdir():
                if SHARD_NAME.match(path.name) or LEGACY_NAME.match(path.name):
                    path.unlink()
            try:
                folder.rmdir()
            except OSError:
                pass  # something else lives there: leave it
    shutil.rmtree(root / PARTS_DIR, ignore_errors=True)
    for name in ("dataset.json", "README.md"):
        (root / name).unlink(missing_ok=True)


def finish(root: Path) -> None:
    """After a run that failed nowhere: drop the (empty) staging folders."""
    root = Path(root)
    clear_temp(root)
    try:
        (root / PARTS_DIR).rmdir()
    except OSError:
        pass  # absent, or staged episodes of a shard not yet written remain


LOCK_FILE = ".lock"
"""Held (``flock``) by the one run that writes a dataset folder; the kernel drops it when that process dies."""


@contextmanager
def dataset_lock(root: Path) -> Iterator[None]:
    """Hold ``root/.lock`` for a run: a second run on the same folder is refused, not interleaved.

    An advisory ``fcntl.flock`` on an open file: it survives no process, so a run killed
    with SIGKILL leaves no stale lock behind, only the (harmless) file.

    Raises
    ------
    InputError
        Another live run holds the folder.
    """
    import fcntl

    root = Path(root)
    if root.exists() and not root.is_dir():
        raise InputError(f"--out {root} exists and is not a folder")
    created = not root.exists()
    try:
        root.mkdir(parents=True, exist_ok=True)
        fh = open(root / LOCK_FILE, "a+")  # noqa: SIM115 - held for the whole block
    except OSError as exc:
        raise InputError(f"cannot write the dataset folder {root}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            raise InputError(f"{root} is being written by another raytrack dataset run ({holder}); wait for it "
                             "to finish or choose another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}\n")
        fh.flush()
        yield
    finally:
        fh.close()  # releases the lock
        if not (root / "dataset.json").exists():
            # planning failed: leave a folder that is no dataset as it was (and none we made)
            (root / LOCK_FILE).unlink(missing_ok=True)
            if created:
                try:
                    root.rmdir()
                except OSError:
                    pass  # the run wrote something there: keep it
