"""Is a staged episode or a shard whole? What a resumed run checks before trusting a file.

Files are written atomically (:mod:`raytrack.datasets.writer`), so a kill leaves none
half-written; these checks catch what atomicity cannot: a file cut by a full disk or a
crash of the machine, one copied in part, or one edited by hand. Each episode's
``episodes`` row says how many rows its other tables hold (:func:`expected_rows`), so
every file is checked against it:

* a staged episode: every table readable with its page checksums verified (Parquet
  CRC-32, small files), the row counts its ``episodes`` row gives;
* a shard: every file's footer readable, one row group per episode, each row group's
  row count as the episode's ``episodes`` row gives, and its ``episode`` column statistics
  naming that episode (metadata only: a shard is not read in full).
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from raytrack.datasets.layout import Shard

_COUNTS = ["episode", "num_epochs", "num_anchors", "num_paths"]
_BAD = (OSError, ValueError, KeyError, pa.ArrowException)


def expected_rows(row: dict) -> dict[str, int]:
    """Rows of each table of one episode, from its ``episodes`` row (``num_epochs``, ``num_anchors``, ``num_paths``)."""
    links = row["num_epochs"] * row["num_anchors"]
    return {"episodes": 1, "anchors": row["num_anchors"], "truth": row["num_epochs"], "measurements": links,
            "paths": row["num_paths"], "cir": links}


def part_is_whole(folder: Path, tables: tuple[str, ...], episode: int) -> bool:
    """The staged episode in ``folder`` holds every table of ``tables``, readable and of the right size."""
    try:
        rows = pq.read_table(Path(folder) / "episodes.parquet", columns=_COUNTS).to_pylist()
        if len(rows) != 1 or rows[0]["episode"] != episode:
            return False
        want = expected_rows(rows[0])
        for t in tables:
            f = pq.ParquetFile(Path(folder) / f"{t}.parquet", page_checksum_verification=True)
            if f.read().num_rows != want[t]:
                return False
    except _BAD:
        return False
    return True


def shard_is_whole(root: Path, shard: Shard, tables: tuple[str, ...]) -> bool:
    """Every file of ``shard`` is whole (see the module doc)."""
    try:
        ep = pq.ParquetFile(shard.path(root, "episodes"))
        rows = ep.read(columns=_COUNTS).to_pylist()
        if [r["episode"] for r in rows] != list(shard.episodes):
            return False
        want = [expected_rows(r) for r in rows]
        for t in tables:
            meta = ep.metadata if t == "episodes" else pq.read_metadata(shard.path(root, t))
            if meta.num_row_groups != shard.num_episodes:
                return False
            for k, e in enumerate(shard.episodes):
                rg = meta.row_group(k)
                if rg.num_rows != want[k][t] or not _names_episode(rg, e):
                    return False
    except _BAD:
        return False
    return True


def _names_episode(rg: pq.RowGroupMetaData, episode: int) -> bool:
    """The row group's ``episode`` column (the first of every table) holds only ``episode``, or no row."""
    col = rg.column(0)
    if col.path_in_schema != "episode":
        return False
    if rg.num_rows == 0:
        return True
    st = col.statistics
    return st is not None and st.has_min_max and st.min == episode and st.max == episode
