"""Reading a ``.rrd`` back without a viewer: what entities it holds, how many rows and
instances, on which timelines.

Built on ``rerun.chunk.RrdReader(path).stream().to_chunks()`` (Rerun 0.41). Entity
paths are reported as logged, without Rerun's leading ``/``.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from raytrack.errors import InputError


RRD_FOOTER_MAGIC = b"RRF2FOOT"
"""The end of a ``.rrd`` whose writer finished: the footer's magic, then a 4-byte version."""


def recording_complete(path: str | os.PathLike[str]) -> bool:
    """Whether the file ends with an RRD footer: False for a writer killed before it closed the file.

    Such a file still reads up to its last whole chunk, but it holds only part of the
    run (``rerun rrd verify`` reports "Missing RRD footer").
    """
    p = Path(path)
    size = p.stat().st_size
    if size < len(RRD_FOOTER_MAGIC) + 4:
        return False
    with open(p, "rb") as fh:
        fh.seek(size - len(RRD_FOOTER_MAGIC) - 4)
        return fh.read(len(RRD_FOOTER_MAGIC)) == RRD_FOOTER_MAGIC


def _reader(path: str | os.PathLike[str]):
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such recording file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer" notes on streams written without one
            return RrdReader(p)
    except (ValueError, RuntimeError, OSError) as exc:
        raise InputError(f"{p}: not a readable Rerun recording ({exc})") from None


def _chunks(path: str | os.PathLike[str], blueprint: bool = False) -> list:
    reader = _reader(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if blueprint:
                stores = reader.blueprints()
                return reader.stream(store=stores[0]).to_chunks() if stores else []
            return reader.stream().to_chunks()
    except (ValueError, RuntimeError, OSError) as exc:
        raise InputError(f"{Path(path)}: not a readable Rerun recording ({exc})") from None


def _row_instances(batch: pa.RecordBatch) -> np.ndarray:
    """``(rows,)`` instances per row: the longest component list of the row."""
    n = np.zeros(batch.num_rows, dtype=np.int64)
    for f in batch.schema:
        if (f.metadata or {}).get(b"rerun:kind") != b"data":
            continue
        col = batch.column(f.name)
        if pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
            n = np.maximum(n, pc.fill_null(pc.list_value_length(col), 0).to_numpy(zero_copy_only=False))
    return n


def _index_range(batch: pa.RecordBatch, name: str) -> tuple[float, float]:
    col = batch.column(name)
    if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):
        unit = col.type.unit
        values = col.cast(pa.int64()).to_numpy(zero_copy_only=False) / {"s": 1, "ms": 1e3, "us": 1e6, "ns": 1e9}[unit]
    else:
        values = col.cast(pa.int64()).to_numpy(zero_copy_only=False)
    return values.min(), values.max()


def summarize_rrd(path: str | os.PathLike[str]) -> dict[str, dict]:
    """Per entity of the file's (first) recording: rows, instances, timelines.

    Parameters
    ----------
    path : path-like
        A ``.rrd`` file.

    Returns
    -------
    dict
        ``entity_path -> {"rows": int, "static": bool, "static_rows": int,
        "temporal_rows": int, "timelines": [str, ...], "components": [str, ...], "instances": int,
        "min_instances": int, "max_instances": int, "ranges": {timeline: [lo, hi]}}``,
        sorted by path. ``static`` is True when every row is static; ``instances``
        counts points/strips/... over all rows (per row, the longest component list);
        ``ranges`` gives each timeline's first and last value (``time`` in seconds).

    Raises
    ------
    InputError
        The file is missing, truncated or not a Rerun recording.
    """
    out: dict[str, dict] = {}
    for chunk in _chunks(path):
        batch = chunk.to_record_batch()
        key = chunk.entity_path.lstrip("/")
        e = out.setdefault(key, {"rows": 0, "static_rows": 0, "timelines": set(), "components": set(),
                                 "instances": 0, "min_instances": None, "max_instances": 0, "ranges": {}})
        rows = chunk.num_rows
        e["rows"] += rows
        e["static_rows"] += rows if chunk.is_static else 0
        e["timelines"].update(chunk.timeline_names)
        e["components"].update(f.name for f in batch.schema if (f.metadata or {}).get(b"rerun:kind") == b"data")
        inst = _row_instances(batch)
        if len(inst):
            e["instances"] += int(inst.sum())
            lo = int(inst.min())
            e["min_instances"] = lo if e["min_instances"] is None else min(e["min_instances"], lo)
            e["max_instances"] = max(e["max_instances"], int(inst.max()))
        for name in chunk.timeline_names:
            if rows == 0:
                continue
            lo, hi = _index_range(batch, name)
            old = e["ranges"].get(name)
            e["ranges"][name] = [lo, hi] if old is None else [min(old[0], lo), max(old[1], hi)]
    for e in out.values():
        e["static"] = e["rows"] > 0 and e["static_rows"] == e["rows"]
        e["temporal_rows"] = e["rows"] - e["static_rows"]
        e["timelines"] = sorted(e["timelines"])
        e["components"] = sorted(e["components"])
        e["min_instances"] = e["min_instances"] or 0
        e["ranges"] = {k: [v[0].item(), v[1].item()] for k, v in sorted(e["ranges"].items())}
    return dict(sorted(out.items()))


def blueprint_views(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The views of the file's blueprint: ``[{"kind", "origin", "name"}, ...]`` sorted by origin
    (``kind`` is Rerun's class: ``3D``, ``2D``, ``TimeSeries``, ``BarChart``, ...)."""
    views = []
    for chunk in _chunks(path, blueprint=True):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "ViewBlueprint:class_identifier" not in names:
            continue

        def first(col: str) -> str:
            if col not in names:
                return ""
            value = batch.column(col).to_pylist()[-1]
            return value[0] if isinstance(value, list) and value else (value or "")

        views.append({"kind": first("ViewBlueprint:class_identifier"), "origin": first("ViewBlueprint:space_origin"),
                      "name": first("ViewBlueprint:display_name")})
    return sorted(views, key=lambda v: (v["origin"], v["kind"], v["name"]))


def blueprint_time_ranges(path: str | os.PathLike[str]) -> dict[str, list[tuple[str, int, int]]]:
    """Per-entity visible time ranges the file's blueprint sets (trail windows, ...).

    Returns ``{entity: [(timeline, start, end), ...]}``, one entry per view that overrides
    the entity (``start``/``end`` relative to the time cursor as Rerun stores them: steps
    on a sequence timeline, nanoseconds on a duration one).
    """
    marker, out = "/ViewContents/overrides/", {}
    for chunk in _chunks(path, blueprint=True):
        where = chunk.entity_path
        if marker not in where or not where.endswith("/visualizers"):
            continue
        batch = chunk.to_record_batch()
        if "VisibleTimeRanges:ranges" not in batch.schema.names:
            continue
        entity = where.split(marker, 1)[1][: -len("/visualizers")]
        for row in batch.column("VisibleTimeRanges:ranges").to_pylist():
            for r in row or []:
                out.setdefault(entity, []).append((r["timeline"], int(r["range"]["start"]), int(r["range"]["end"])))
    return dict(sorted(out.items()))


def _to_numpy(values: pa.Array):
    """A component list's items: an array for numbers and fixed-size vectors, a list of
    arrays for nested lists (line strips), Python objects otherwise."""
    t = values.type
    if pa.types.is_fixed_size_list(t):
        return np.asarray(values.flatten().to_numpy(zero_copy_only=False)).reshape(-1, t.list_size)
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        return [_to_numpy(values[i].values) for i in range(len(values))]
    if pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_boolean(t):
        return values.to_numpy(zero_copy_only=False)
    return values.to_pylist()


def component_rows(path: str | os.PathLike[str], entity: str, component: str) -> list:
    """Every logged value of one component of one entity, one item per row.

    Rows come static first, then in order of their first timeline (``step`` when
    present). Numbers and vectors come back as numpy arrays (``Points3D:positions`` →
    ``(n, 3)``), line strips as lists of ``(k, 3)`` arrays, anything else as Python objects.

    Parameters
    ----------
    entity : str
        As logged, e.g. ``world/particles/pf``.
    component : str
        Column name, e.g. ``Points3D:positions`` (see ``summarize_rrd(...)["components"]``).
    """
    key = "/" + entity.lstrip("/")
    rows: list[tuple[float, object]] = []
    for chunk in _chunks(path):
        if chunk.entity_path != key:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        if chunk.is_static or not chunk.timeline_names:
            order = np.full(batch.num_rows, -np.inf)
        else:
            timeline = "step" if "step" in chunk.timeline_names else sorted(chunk.timeline_names)[0]
            order = batch.column(timeline).cast(pa.int64()).to_numpy(zero_copy_only=False).astype(np.float64)
        col = batch.column(component)
        for i in range(batch.num_rows):
            item = col[i]
            rows.append((order[i], None if not item.is_valid else _to_numpy(item.values)))
    rows.sort(key=lambda r: r[0])
    return [value for _, value in rows]
