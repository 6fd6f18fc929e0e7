"""Atomic file writes: a reader sees the old file or the whole new one, never half.

Data goes to a temporary file in the destination's folder (same file system), which
``os.replace`` then moves onto the destination; on any failure the temporary file is
removed and the destination is untouched. ``durable=True`` (for files that are the
product of a run: estimates, datasets, recordings, caches) also survives a power loss:
the data is fsynced before the rename and the folder after it.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from raytrack.errors import InputError


@contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb", *, durable: bool = False, **open_kwargs) -> Iterator[IO]:
    """Open a temporary file that becomes ``path`` when the block ends without error.

    Parameters
    ----------
    path : path-like
        Destination; missing parent folders are created.
    mode : str
        ``"wb"`` or ``"w"`` (text; pass ``encoding``/``newline`` in ``open_kwargs``).
    durable : bool
        fsync the file before the rename and its folder after it.

    Raises
    ------
    InputError
        The folder cannot be created or written (the message names the path).
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise InputError(f"cannot write {target}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file the usual mode
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable:
        fsync_folder(target.parent)


def fsync_folder(folder: str | os.PathLike) -> None:
    """Make a rename in ``folder`` durable, where the platform can open a folder."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a folder; the data itself is synced
    finally:
        os.close(fd)


def write_bytes(path: str | os.PathLike, data: bytes, *, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically (fsynced with ``durable``); returns the path."""
    with atomic_file(path, "wb", durable=durable) as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str, *, durable: bool = False) -> Path:
    """Write UTF-8 ``text`` (``\\n`` line ends) to ``path`` atomically (fsynced with ``durable``); returns the path."""
    with atomic_file(path, "w", durable=durable, encoding="utf-8", newline="\n") as fh:
        fh.write(text)
    return Path(path)
