"""Episode files: written atomically, found again on resume.

Layout of a dataset folder ``DIR``::

    DIR/dataset.json                      manifest (raytrack.datasets.manifest)
    DIR/README.md                         dataset card
    DIR/TABLE/episode-NNNNN.parquet       one file per table and episode
    DIR/.tmp/                             work in progress (absent after a finished run)

An episode's files are first written into a private folder under ``DIR/.tmp`` and then
moved into place with ``os.replace`` (atomic within one file system), the ``episodes``
file last. A killed run therefore leaves every ``TABLE/episode-*.parquet`` whole, and an
episode counts as done only when all its tables are there. Writing the same episode
twice (a retried task whose first try finished) replaces a file by identical bytes.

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

from raytrack.atomic import fsync_folder
from raytrack.errors import InputError

TEMP_DIR = ".tmp"
_NAME = re.compile(r"^episode-(\d+)\.parquet$")

WRITE_OPTIONS = {"compression": "zstd", "compression_level": 3, "use_dictionary": True, "write_statistics": True,
                 "store_schema": True, "version": "2.6", "data_page_version": "1.0"}
"""Fixed Parquet options (the same options write the same bytes)."""


def partition_path(root: Path, table: str, episode: int, width: int) -> Path:
    """``root/table/episode-NNNNN.parquet``."""
    return Path(root) / table / f"episode-{episode:0{width}d}.parquet"


def write_episode(root: Path, episode: int, tables: dict[str, pa.Table], order: tuple[str, ...], width: int) -> None:
    """Write one episode's ``tables`` atomically (see module doc), in ``order``.

    Raises
    ------
    InputError
        The dataset folder cannot be written.
    """
    root = Path(root)
    work = root / TEMP_DIR / f"episode-{episode:0{width}d}-{uuid.uuid4().hex}"
    try:
        work.mkdir(parents=True)
        staged = []
        for table in order:
            tmp = work / f"{table}.parquet"
            pq.write_table(tables[table], tmp, **WRITE_OPTIONS)
            with open(tmp, "rb+") as fh:  # the dataset is the product: durable before it is visible
                os.fsync(fh.fileno())
            staged.append((tmp, partition_path(root, table, episode, width)))
        for tmp, final in staged:
            final.parent.mkdir(exist_ok=True)
            os.replace(tmp, final)
        for folder in {final.parent for _, final in staged}:
            fsync_folder(folder)
    except OSError as exc:
        raise InputError(f"cannot write episode {episode} into {root}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)


def complete_episodes(root: Path, tables: tuple[str, ...], episodes: int) -> set[int]:
    """Episodes below ``episodes`` whose every table file exists."""
    done: set[int] | None = None
    for table in tables:
        here = set()
        folder = Path(root) / table
        if folder.is_dir():
            with os.scandir(folder) as it:
                for entry in it:
                    m = _NAME.match(entry.name)
                    if m and int(m.group(1)) < episodes:
                        here.add(int(m.group(1)))
        done = here if done is None else done & here
    return done or set()


def episode_files(root: Path, table: str) -> dict[int, Path]:
    """``{episode: file}`` of one table, whatever its number width."""
    folder = Path(root) / table
    out = {}
    if folder.is_dir():
        for path in folder.iterdir():
            m = _NAME.match(path.name)
            if m:
                out[int(m.group(1))] = path
    return out


def is_complete(root: Path, tables: tuple[str, ...], episode: int, width: int) -> bool:
    return all(partition_path(root, t, episode, width).is_file() for t in tables)


def clear_temp(root: Path) -> None:
    """Remove what killed runs left in ``root/.tmp`` (call only while no run writes)."""
    shutil.rmtree(Path(root) / TEMP_DIR, ignore_errors=True)


def remove_dataset(root: Path, tables: tuple[str, ...]) -> None:
    """Delete a dataset's own files (tables, manifest, card, work folder); nothing else."""
    from raytrack.datasets.schema import TABLES

    root = Path(root)
    for table in set(tables) | set(TABLES):
        folder = root / table
        if folder.is_dir():
            for path in folder.iterdir():
                if _NAME.match(path.name):
                    path.unlink()
            try:
                folder.rmdir()
            except OSError:
                pass  # something else lives there: leave it
    for name in ("dataset.json", "README.md"):
        (root / name).unlink(missing_ok=True)
    clear_temp(root)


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


def broken_episodes(root: Path, tables: tuple[str, ...], episodes: set[int]) -> set[int]:
    """Episodes among ``episodes`` with a table file that is missing or not a whole Parquet file (footer, row groups)."""
    files = {t: episode_files(root, t) for t in tables}
    broken = set()
    for e in sorted(episodes):
        for t in tables:
            path = files[t].get(e)
            try:
                if path is None:
                    raise OSError("missing")
                meta = pq.read_metadata(path)
                if meta.num_rows < 0 or meta.num_row_groups < 1:
                    raise ValueError("no row groups")
            except (OSError, ValueError, pa.ArrowException):
                broken.add(e)
                break
    return broken
