"""``raytrack trace`` output: JSON, NDJSON and Parquet, built from the flat ``Paths`` columns.

Every layout carries the same content (README, "``raytrack trace --json``"):

* a *header* ``{"map", "frequency_hz", "tx_m", "rx_m", "max_order", "diffraction"}``;
* one *path record* per row of :class:`~raytrack.tracing.Paths`, in its order, with the
  keys :data:`PATH_KEYS`;
* one *receiver record* per receiver, with the keys :data:`RECEIVER_KEYS` (plus ``toa_s``
  when a bandwidth is given).

``json``: one object, the header followed by ``"paths": [...]`` and ``"receivers": [...]``.
``ndjson``: line 1 is the header with ``"receivers"`` (no ``"paths"``); every further line
is one path record. ``parquet``: one row per path (columns :data:`PATH_KEYS`, lists as
Parquet lists, ``vertices_m`` a list of 3-element lists), with the ndjson header line as
JSON under the file's key-value metadata key ``raytrack``.

How it is fast: no record is ever a Python dict. orjson encodes each numpy column in one
call (``OPT_SERIALIZE_NUMPY``); the result is cut into one JSON token per path with one
``str.split``, and the tokens of all columns are interleaved with the constant key
fragments by list-slice assignment and joined once. The variable-length fields
(interactions, surfaces, materials, vertices) are encoded per interaction pattern (a few
groups: paths with the same real slots), each group with one orjson call. Paths are
encoded :data:`CHUNK_PATHS` at a time, so memory stays bounded for large traces. Values
that are not finite (the power of a zero-gain path, the delays of a receiver without
paths) are ``null``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import BinaryIO

import numpy as np
import orjson

from raytrack.tracing.paths import INTERACTION_NAMES, NONE, Paths

HEADER_KEYS = ("map", "frequency_hz", "tx_m", "rx_m", "max_order", "diffraction")
PATH_KEYS = (
    "rx_index", "order", "interactions", "surfaces", "materials", "vertices_m", "length_m", "delay_s",
    "gain_re", "gain_im", "power_db", "aod_theta_rad", "aod_phi_rad", "aoa_theta_rad", "aoa_phi_rad",
    "los", "num_transmissions",
)
RECEIVER_KEYS = ("rx_index", "num_paths", "los", "first_delay_s", "total_power_db", "rms_delay_spread_s")
PARQUET_METADATA_KEY = b"raytrack"
CHUNK_PATHS = 16384
"""Paths encoded at a time (JSON / NDJSON)."""

_OPT = orjson.OPT_SERIALIZE_NUMPY


# ----------------------------------------------------------------------------- content


def header(map_name: str, paths: Paths, max_order: int, diffraction: bool | str = False) -> dict:
    """The header object: map name, carrier, TX, receivers, highest reflection order, whether
    edge-diffracted paths were traced (``"shadow"``: to the receivers in a wall's shadow only)."""
    return {
        "map": map_name, "frequency_hz": float(paths.frequency_hz), "tx_m": paths.tx_m.tolist(),
        "rx_m": paths.rx_m.tolist(), "max_order": int(max_order),
        "diffraction": "shadow" if diffraction == "shadow" else bool(diffraction),
    }


def receiver_columns(paths: Paths, bandwidth_hz: float | None = None) -> dict[str, np.ndarray]:
    """Per receiver (``(R,)`` arrays under :data:`RECEIVER_KEYS`, plus ``toa_s`` with a bandwidth).

    Path count, LOS (any direct path without interaction), earliest delay, total power
    (dB), RMS delay spread and, given ``bandwidth_hz``, the noise-free first-path TOA of a
    receiver of that bandwidth. Undefined values are NaN.
    """
    from raytrack.channel.metrics import first_delay_s, rms_delay_spread_s, total_power

    R = paths.num_rx
    power = total_power(paths, R)
    with np.errstate(divide="ignore"):
        power_db = np.where(power > 0, 10 * np.log10(np.where(power > 0, power, 1.0)), np.nan)
    cols = {
        "rx_index": np.arange(R, dtype=np.int64),
        "num_paths": np.bincount(paths.rx_index, minlength=R).astype(np.int64),
        "los": np.bincount(paths.rx_index, weights=paths.los.astype(np.float64), minlength=R) > 0,
        "first_delay_s": np.asarray(first_delay_s(paths, R), dtype=np.float64),
        "total_power_db": power_db,
        "rms_delay_spread_s": np.asarray(rms_delay_spread_s(paths, R), dtype=np.float64),
    }
    if bandwidth_hz:
        from raytrack.channel.toa import measure_toa

        toa = measure_toa(paths, R, bandwidth_hz=bandwidth_hz, rng=None, snr_db=np.inf).toa_s
        cols["toa_s"] = np.asarray(toa, dtype=np.float64)
    return cols


def receiver_records(receivers: dict[str, np.ndarray]) -> list[dict]:
    """:func:`receiver_columns` as one dict per receiver (NaN → ``None``), e.g. for a table."""
    lists = {k: _nullable(v) if v.dtype.kind == "f" else v.tolist() for k, v in receivers.items()}
    return [dict(zip(lists, row)) for row in zip(*lists.values())]


def power_db(gain: np.ndarray) -> np.ndarray:
    """10 log10 |gain|² per path; NaN for a zero gain."""
    p = np.abs(gain) ** 2
    with np.errstate(divide="ignore"):
        return np.where(p > 0, 10 * np.log10(np.where(p > 0, p, 1.0)), np.nan)


# ----------------------------------------------------------------------------- JSON / NDJSON


def write_json(fh: BinaryIO, head: dict, paths: Paths, receivers: dict[str, np.ndarray],
               material_names: Sequence[str]) -> None:
    """One JSON object (compact, a newline at the end): header, ``paths``, ``receivers``."""
    fh.write(orjson.dumps(head, option=_OPT)[:-1] + b',"paths":[')
    sep = b""
    for a in range(0, len(paths), CHUNK_PATHS):
        fh.write(sep + encode_paths(paths, material_names, a, a + CHUNK_PATHS, b","))
        sep = b","
    fh.write(b'],"receivers":[' + encode_receivers(receivers, b",") + b"]}\n")


def write_ndjson(fh: BinaryIO, head: dict, paths: Paths, receivers: dict[str, np.ndarray],
                 material_names: Sequence[str]) -> None:
    """Line 1: the header with ``receivers``; then one line per path record."""
    fh.write(header_line(head, receivers) + b"\n")
    for a in range(0, len(paths), CHUNK_PATHS):
        fh.write(encode_paths(paths, material_names, a, a + CHUNK_PATHS, b"\n") + b"\n")


def header_line(head: dict, receivers: dict[str, np.ndarray]) -> bytes:
    """The header with ``"receivers": [...]`` as one JSON object (no newline)."""
    return orjson.dumps(head, option=_OPT)[:-1] + b',"receivers":[' + encode_receivers(receivers, b",") + b"]}"


def encode_receivers(receivers: dict[str, np.ndarray], row_sep: bytes) -> bytes:
    """The receiver objects, joined by ``row_sep``."""
    keys = list(receivers)
    n = len(receivers[keys[0]]) if keys else 0
    return _objects(keys, [_scalar_tokens(receivers[k]) for k in keys], n, row_sep)


def encode_paths(paths: Paths, material_names: Sequence[str], start: int = 0, stop: int | None = None,
                 row_sep: bytes = b",") -> bytes:
    """Path records ``start:stop`` as JSON objects (keys :data:`PATH_KEYS`) joined by ``row_sep``."""
    s = slice(start, len(paths) if stop is None else min(stop, len(paths)))
    n = len(range(*s.indices(len(paths))))
    if n == 0:
        return b""
    interactions, surfaces, materials, vertices = _ragged_tokens(
        paths.interaction[s], paths.surface[s], paths.material[s], paths.vertices_m[s], material_names)
    g = paths.gain[s]
    columns = {
        "rx_index": _scalar_tokens(paths.rx_index[s]),
        "order": _scalar_tokens(paths.order[s]),
        "interactions": interactions,
        "surfaces": surfaces,
        "materials": materials,
        "vertices_m": vertices,
        "length_m": _scalar_tokens(paths.length_m[s]),
        "delay_s": _scalar_tokens(paths.delay_s[s]),
        "gain_re": _scalar_tokens(g.real),
        "gain_im": _scalar_tokens(g.imag),
        "power_db": _scalar_tokens(power_db(g)),
        "aod_theta_rad": _scalar_tokens(paths.aod_theta_rad[s]),
        "aod_phi_rad": _scalar_tokens(paths.aod_phi_rad[s]),
        "aoa_theta_rad": _scalar_tokens(paths.aoa_theta_rad[s]),
        "aoa_phi_rad": _scalar_tokens(paths.aoa_phi_rad[s]),
        "los": _scalar_tokens(paths.los[s]),
        "num_transmissions": _scalar_tokens(paths.num_transmissions[s]),
    }
    return _objects(PATH_KEYS, [columns[k] for k in PATH_KEYS], n, row_sep)


def _objects(keys: Sequence[str], columns: Sequence[list[str]], n: int, row_sep: bytes) -> bytes:
    """``n`` JSON objects ``{keys[j]: columns[j][i]}`` (tokens already JSON), joined by ``row_sep``.

    The pieces are ``str`` (``str.join`` copies without the per-item buffer lookup of
    ``bytes.join``); the result is encoded once.
    """
    if n == 0:
        return b""
    k = len(keys)
    quoted = [orjson.dumps(key).decode() + ":" for key in keys]
    sep = row_sep.decode()
    out: list[str] = [""] * (2 * k * n)
    out[0::2 * k] = ["{" + quoted[0]] + ["}" + sep + "{" + quoted[0]] * (n - 1)
    for j in range(k):
        if j:
            out[2 * j::2 * k] = ["," + quoted[j]] * n
        out[2 * j + 1::2 * k] = columns[j]
    out.append("}")
    return "".join(out).encode()


def _scalar_tokens(x: np.ndarray) -> list[str]:
    """One JSON token per element of a 1-D numeric/bool array (NaN/inf → ``null``)."""
    x = np.ascontiguousarray(x)
    if x.dtype.kind == "f":
        x = x.astype(np.float64, copy=False)
    if len(x) == 0:
        return []
    return orjson.dumps(x, option=_OPT)[1:-1].decode().split(",")


def _row_tokens(x: np.ndarray) -> list[str]:
    """One JSON array per row of an ``(n, k, ...)`` array with k ≥ 1 (brackets included)."""
    x = np.ascontiguousarray(x)
    depth = x.ndim - 1
    body = orjson.dumps(x, option=_OPT)[1:-1].decode()
    sep = "]" * depth + "," + "[" * depth  # only between rows: inside one, fewer brackets meet
    return body.replace(sep, "]" * depth + "\n" + "[" * depth).split("\n")


def _string_list_tokens(codes: np.ndarray, names: Sequence[str]) -> list[str]:
    """Per row of ``(n, k)`` integer codes, the JSON list of ``names[code]``.

    Rows are keyed by their code combination (one int64 per row where it fits), each
    distinct combination is encoded once and the tokens are gathered per row.
    """
    n, k = codes.shape
    if n == 0:
        return []
    shifted = codes - codes.min()
    base = int(shifted.max()) + 1
    if k * np.log2(max(base, 2)) < 62:
        key = shifted @ (np.int64(base) ** np.arange(k, dtype=np.int64))
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        combos = codes[first]
    else:
        combos, inverse = np.unique(codes, axis=0, return_inverse=True)
    table = np.empty(len(combos), dtype=object)
    table[:] = [orjson.dumps([names[int(c)] for c in combo]).decode() for combo in combos]
    return table[inverse.reshape(-1)].tolist()


def _ragged_tokens(interaction: np.ndarray, surface: np.ndarray, material: np.ndarray, vertices: np.ndarray,
                   material_names: Sequence[str]) -> tuple[list, list, list, list]:
    """Per path, the JSON of its interaction names, surface ids, material names and points.

    Only the real interaction slots count. Paths are grouped by which slots are real
    (left-packed in practice: one group per interaction count); each group is encoded
    with one orjson call per field and its tokens scattered back to path order.
    """
    n, w = interaction.shape
    real = interaction != NONE
    if w == 0 or not real.any():
        return ["[]"] * n, ["[]"] * n, ["[]"] * n, ["[]"] * n
    if np.all(real[:, :-1] >= real[:, 1:]):  # left-packed: the count says which slots
        group = real.sum(axis=1)
        patterns = [np.arange(w) < c for c in range(w + 1)]
    else:
        uniq, group = np.unique(real, axis=0, return_inverse=True)
        group = group.reshape(-1)
        patterns = list(uniq)
    kinds = [INTERACTION_NAMES.get(c, str(c)) for c in range(max(INTERACTION_NAMES) + 1)]
    out = [np.empty(n, dtype=object) for _ in range(4)]
    for g, pattern in enumerate(patterns):
        rows = np.flatnonzero(group == g)
        if len(rows) == 0:
            continue
        cols = np.flatnonzero(pattern)
        if len(cols) == 0:
            for o in out:
                o[rows] = "[]"
            continue
        sub = np.ix_(rows, cols)
        out[0][rows] = _string_list_tokens(interaction[sub].astype(np.int64), kinds)
        out[1][rows] = _row_tokens(surface[sub].astype(np.int64))
        out[2][rows] = _string_list_tokens(material[sub].astype(np.int64), material_names)
        out[3][rows] = _row_tokens(vertices[rows][:, cols].astype(np.float64))
    return out[0].tolist(), out[1].tolist(), out[2].tolist(), out[3].tolist()


# ----------------------------------------------------------------------------- Parquet


def path_table(paths: Paths, material_names: Sequence[str]):
    """A ``pyarrow.Table`` with one row per path and the columns :data:`PATH_KEYS`.

    ``interactions``/``materials`` are ``list<string>``, ``surfaces`` ``list<int64>``,
    ``vertices_m`` ``list<fixed_size_list<double, 3>>``; ``power_db`` is null for a
    zero-gain path.
    """
    import pyarrow as pa

    real = paths.interaction != NONE
    offsets = pa.array(np.concatenate([[0], np.cumsum(real.sum(axis=1))]).astype(np.int32))
    kinds = pa.array([INTERACTION_NAMES.get(c, str(c)) for c in range(max(INTERACTION_NAMES) + 1)], pa.string())
    mats = pa.array(list(material_names), pa.string())

    def ragged(values) -> pa.Array:
        return pa.ListArray.from_arrays(offsets, values)

    def names(table: pa.Array, codes: np.ndarray) -> pa.Array:
        return table.take(pa.array(codes.astype(np.int64)))

    g = paths.gain
    pdb = power_db(g)
    verts = np.ascontiguousarray(paths.vertices_m[real], dtype=np.float64).reshape(-1)
    cols = {
        "rx_index": pa.array(paths.rx_index, pa.int64()),
        "order": pa.array(paths.order, pa.int64()),
        "interactions": ragged(names(kinds, paths.interaction[real])),
        "surfaces": ragged(pa.array(paths.surface[real], pa.int64())),
        "materials": ragged(names(mats, paths.material[real])),
        "vertices_m": ragged(pa.FixedSizeListArray.from_arrays(pa.array(verts, pa.float64()), 3)),
        "length_m": pa.array(paths.length_m, pa.float64()),
        "delay_s": pa.array(paths.delay_s, pa.float64()),
        "gain_re": pa.array(np.ascontiguousarray(g.real), pa.float64()),
        "gain_im": pa.array(np.ascontiguousarray(g.imag), pa.float64()),
        "power_db": pa.array(pdb, pa.float64(), mask=np.isnan(pdb)),
        "aod_theta_rad": pa.array(paths.aod_theta_rad, pa.float64()),
        "aod_phi_rad": pa.array(paths.aod_phi_rad, pa.float64()),
        "aoa_theta_rad": pa.array(paths.aoa_theta_rad, pa.float64()),
        "aoa_phi_rad": pa.array(paths.aoa_phi_rad, pa.float64()),
        "los": pa.array(paths.los, pa.bool_()),
        "num_transmissions": pa.array(paths.num_transmissions, pa.int64()),
    }
    return pa.table(cols)


def write_parquet(fh: BinaryIO, head: dict, paths: Paths, receivers: dict[str, np.ndarray],
                  material_names: Sequence[str]) -> None:
    """The path table, with the header and receivers as JSON under metadata key ``raytrack``."""
    import pyarrow.parquet as pq

    table = path_table(paths, material_names)
    table = table.replace_schema_metadata({PARQUET_METADATA_KEY: header_line(head, receivers)})
    pq.write_table(table, fh, compression="zstd")


WRITERS = {"json": write_json, "ndjson": write_ndjson, "parquet": write_parquet}


# ----------------------------------------------------------------------------- reading back


def read_ndjson(text: str | bytes) -> dict:
    """An NDJSON document of :func:`write_ndjson` back as the ``--json`` object."""
    lines = [line for line in (text.decode() if isinstance(text, bytes) else text).splitlines() if line.strip()]
    out = json.loads(lines[0])
    receivers = out.pop("receivers")
    out["paths"] = [json.loads(line) for line in lines[1:]]
    out["receivers"] = receivers
    return out


def read_parquet(path) -> dict:
    """A Parquet file of :func:`write_parquet` back as the ``--json`` object."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    out = json.loads(table.schema.metadata[PARQUET_METADATA_KEY])
    receivers = out.pop("receivers")
    out["paths"] = table.to_pylist()
    out["receivers"] = receivers
    return out


def _nullable(x: np.ndarray) -> list:
    """``x.tolist()`` with non-finite values as ``None``."""
    x = np.asarray(x, dtype=np.float64)
    bad = ~np.isfinite(x)
    if not bad.any():
        return x.tolist()
    out = x.astype(object)
    out[bad] = None
    return out.tolist()
