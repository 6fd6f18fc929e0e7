"""Opening a Rerun recording file, and the names of its entities.

:func:`open_recording` is the one way raytrack writes a ``.rrd``: it creates an explicit
:class:`rerun.RecordingStream` (never the global one), streams it to a temporary file
beside the target, sends the default blueprint and the scene frames, and moves the file
into place (fsynced, with its folder) when the block ends. **Only a completed run
replaces the target**: on an exception or an interrupt (Ctrl-C) inside the block the
stream is still flushed and closed — ``NAME.rrd.partial`` has its footer and reads back —
but it stays beside the target, which keeps whatever complete recording it held; a
warning names both. A process killed outright (SIGKILL, power loss) leaves the
``.partial`` without a footer.

For reproducible files the stream logs neither wall-clock ``log_time`` nor ``log_tick``
and sends no recording properties (start time); pass ``recording_id`` to fix the id too.
Byte-identical files are still impossible (Rerun stamps row ids); compare files with
``rerun rrd compare A.rrd B.rrd``.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from datetime import timedelta
from contextlib import contextmanager
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from raytrack.atomic import fsync_folder
from raytrack.errors import InputError, RaytrackWarning

PARTIAL_SUFFIX = ".partial"
"""Suffix of the file a recording is written to until it is complete."""

PLAN_LAYERS = ("walls", "free_space", "anchors", "truth", "estimates", "particles")
"""First-level children of ``floorplan/``; each carries the y-flip of the 2-D view."""


def entity_path(*parts: str) -> str:
    """Join path parts, escaping each (``"A 1/b"`` stays one part: ``A\\ 1\\/b``).

    Parameters
    ----------
    *parts : str
        Entity path parts, each a single name (an anchor id, a material, an estimator).
    """
    return "/".join(rr.escape_entity_path_part(str(p)) for p in parts)


def partial_path(path: str | os.PathLike[str]) -> Path:
    """The temporary file :func:`open_recording` writes before moving it to ``path``."""
    p = Path(path)
    return p.with_name(p.name + PARTIAL_SUFFIX)


def log_frames(recording: rr.RecordingStream) -> None:
    """Log the static frames of the entity tree: ``world`` is right-handed, z up; each
    ``floorplan/{layer}`` is mirrored in y, so the 2-D view (whose y axis points down)
    shows the plan with +y up, as the 3-D view's top-down camera does. The logged
    coordinates themselves stay world XY metres.
    """
    recording.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for layer in PLAN_LAYERS:
        recording.log(f"floorplan/{layer}", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)


@contextmanager
def open_recording(
    path: str | os.PathLike[str],
    application_id: str = "raytrack",
    recording_id: str | None = None,
    *,
    blueprint: rrb.Blueprint | None = None,
) -> Iterator[rr.RecordingStream]:
    """Write a Rerun recording to ``path``, complete even if the block raises.

    Parameters
    ----------
    path : path-like
        Target ``.rrd`` file; an existing file is replaced, missing parent folders are
        created. Data goes to ``path + ".partial"`` until the block ends.
    application_id : str
        Rerun application id (the viewer groups recordings by it).
    recording_id : str, optional
        Fixed recording id (reproducible files); a random one when None.
    blueprint : rerun.blueprint.Blueprint, optional
        Layout sent with the recording; :func:`raytrack.viz.blueprint.default_blueprint`
        when None.

    Yields
    ------
    rerun.RecordingStream
        The stream to pass to every ``raytrack.viz`` logging function.

    Raises
    ------
    InputError
        ``path`` is a folder or cannot be written.
    """
    from raytrack.viz.blueprint import default_blueprint

    target = Path(path)
    if target.is_dir():
        raise InputError(f"{target}: is a folder, not a recording file")
    temp = partial_path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(temp, "wb"):  # fail here, with the path, rather than inside Rerun's writer
            pass
    except OSError as exc:
        raise InputError(f"{target}: cannot write the recording ({exc.strerror or exc})") from None
    # A file is written once and read later: batch rows into large chunks (Rerun's default
    # tick of 200 ms makes one small chunk per entity and epoch, which the viewer must merge).
    batcher = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=30), flush_num_bytes=8 << 20)
    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False,
                             batcher_config=batcher)
    rec.set_log_time_enabled(False)  # wall-clock timelines make every run's data differ
    rec.set_log_tick_enabled(False)
    try:
        rec.save(temp, default_blueprint=blueprint if blueprint is not None else default_blueprint())
    except Exception as exc:
        temp.unlink(missing_ok=True)
        raise InputError(f"{target}: cannot start the recording ({exc})") from None
    completed = False
    try:
        rec.send_recording_name(target.stem)
        log_frames(rec)
        yield rec
        completed = True
    finally:
        # Flush before closing, so the footer is written and the file reads back even
        # after an exception in the block; only a completed run moves it into place.
        try:
            rec.flush()
        finally:
            rec.disconnect()
        if completed:
            with open(temp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(temp, target)
            fsync_folder(target.parent)
        else:
            kept = "the previous recording there is unchanged" if target.exists() else "nothing was written there"
            warnings.warn(f"the run stopped before it finished: its partial recording is {temp} "
                          f"({kept} at {target})", RaytrackWarning, stacklevel=3)
