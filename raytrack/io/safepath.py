"""Opening the files a map names: inside the map's folder, regular, of bounded size.

A scene file names other files: a Mitsuba XML its shapes' ``filename``, a glTF its
buffers' and images' ``uri``, a PLY its ``TextureFile`` comment. Unchecked, a scene
from elsewhere could make raytrack open ``../../../../etc/passwd``, a mesh in a
sibling folder, or ``/dev/zero``. So a named file must

* resolve (symlinks followed) inside the folder of the file that names it, unless the
  caller passes ``allow_outside_files=True``;
* be a regular file (not a directory, FIFO, socket or device): it is read whole;
* hold at most ``max_file_bytes`` (:data:`MAX_FILE_BYTES`, 2 GiB, by default).

Errors say which file and which reference, never what an outside file contains.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

from raytrack.errors import MapError

MAX_FILE_BYTES = 2 * 1024**3
"""Largest file raytrack reads whole (2 GiB, past any building mesh); ``max_file_bytes=`` raises it."""

_OPEN_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
# O_NONBLOCK: opening a FIFO must not wait for a writer; it changes nothing for regular files.


@dataclass(frozen=True, slots=True)
class FileAccess:
    """What a reader may open besides the file it was given.

    Parameters
    ----------
    allow_outside_files : bool
        Let a scene file name files outside its own folder.
    max_file_bytes : int
        Size limit of every file read, in bytes.
    """

    allow_outside_files: bool = False
    max_file_bytes: int = MAX_FILE_BYTES

    def __post_init__(self) -> None:
        if not isinstance(self.allow_outside_files, bool):
            raise TypeError(f"allow_outside_files must be True or False, got {self.allow_outside_files!r}")
        if isinstance(self.max_file_bytes, bool) or not isinstance(self.max_file_bytes, int) \
                or self.max_file_bytes <= 0:
            raise ValueError(f"max_file_bytes must be a positive integer, got {self.max_file_bytes!r}")


def read_capped(path: str | Path, *, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for messages (``"mesh file"``, ``"sidecar"``).
    max_bytes : int

    Raises
    ------
    MapError
        Missing, a directory, not a regular file, over the limit, or unreadable.
    """
    p = Path(path)
    try:
        fd = os.open(p, _OPEN_FLAGS)
    except FileNotFoundError:
        raise MapError(f"{what} not found: {p}") from None
    except IsADirectoryError:
        raise MapError(f"{p} is a directory, not a {what}") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the name
        raise MapError(f"{p}: cannot open the {what}: {_reason(exc)}") from None
    try:
        mode = os.fstat(fd)
        if stat.S_ISDIR(mode.st_mode):
            raise MapError(f"{p} is a directory, not a {what}")
        if not stat.S_ISREG(mode.st_mode):
            raise MapError(f"{p}: not a regular file (a device, FIFO or socket); a {what} must be a regular file")
        if mode.st_size > max_bytes:
            raise MapError(f"{p}: {_size(mode.st_size)}, over the {_size(max_bytes)} limit of a {what} "
                           "(pass a larger max_file_bytes to read it)")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(mode.st_size + 1)  # one byte more tells a file that grew meanwhile
    except OSError as exc:
        raise MapError(f"{p}: cannot read the {what}: {_reason(exc)}") from None
    finally:
        os.close(fd)
    if len(data) > mode.st_size:
        raise MapError(f"{p}: the {what} changed while it was read (it was {_size(mode.st_size)})")
    return data


def referenced_path(folder: Path, name: str, *, allow_outside: bool, where: str) -> Path:
    """The file ``name`` that a scene file in ``folder`` refers to, symlinks resolved.

    Parameters
    ----------
    folder : Path
        Folder of the referring file; relative names are relative to it.
    name : str
        The name as the scene file writes it (relative or absolute).
    allow_outside : bool
        Accept a name that resolves outside ``folder``.
    where : str
        The referring file and element, the start of every message
        (``"scene.xml: shape 'mesh-wall'"``).

    Raises
    ------
    MapError
        The name resolves outside ``folder`` (and ``allow_outside`` is False), or is not a
        valid path. Whether an outside file exists is not revealed.
    """
    try:
        root = Path(folder).resolve()
        target = (root / name).resolve()
    except (OSError, RuntimeError, ValueError):  # RuntimeError: a symlink loop; ValueError: a NUL
        raise MapError(f"{where} references {_cut(name)}, which is not a usable file name") from None
    if not allow_outside and not target.is_relative_to(root):
        raise MapError(f"{where} references {_cut(name)}, which lies outside the scene's folder {root}; "
                       "scene files may only name files in their own folder (pass allow_outside_files=True "
                       "to allow it)")
    return target


def read_referenced(folder: Path, name: str, *, access: FileAccess, where: str, what: str = "file") -> bytes:
    """The bytes of the file ``name`` that a scene file in ``folder`` refers to (see :func:`referenced_path`)."""
    target = referenced_path(folder, name, allow_outside=access.allow_outside_files, where=where)
    try:
        return read_capped(target, what=what, max_bytes=access.max_file_bytes)
    except MapError as exc:
        raise MapError(f"{where} references {_cut(name)}: {exc}") from None


def _size(n: int) -> str:
    for unit, scale in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= scale:
            return f"{n / scale:.4g} {unit}"
    return f"{n} bytes"


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__


def _cut(name: str) -> str:
    return repr(name if len(name) <= 80 else name[:77] + "...")
