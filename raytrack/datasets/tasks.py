"""The two tasks a worker runs: compute and stage one episode, write one shard.

Both are idempotent (what is already on disk is skipped; a retry after a worker died
half-way writes the same bytes), and both return a :class:`RaytrackError` as an ``error``
string instead of raising it, so Dask spends its retries only on what may pass on a
second try (a lost worker, an exhausted resource).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from raytrack.datasets.config import DatasetConfig
from raytrack.datasets.episode import cached_context, simulate_episode
from raytrack.datasets.layout import Shard, plan_shards, shard_of
from raytrack.datasets.manifest import check_map_digest
from raytrack.datasets.schema import tables_for
from raytrack.datasets.tables import episode_tables
from raytrack.datasets.writer import commit_shard, part_folder, shard_present, stage_episode
from raytrack.errors import RaytrackError

_VERIFIED: set = set()
_VERIFIED_LOCK = threading.Lock()


def episode_task(root: str, cfg: DatasetConfig, episode: int, map_sha256: str, width: int) -> dict:
    """Compute and stage ``episode`` unless it is staged or in a written shard (what a worker runs).

    Returns ``{"episode", "skipped", "rows": {table: n}, "seconds", "cpu_s", "error"}``
    (``seconds`` and ``cpu_s``: wall and CPU time of this task). A
    :class:`RaytrackError` (bad map, impossible walk: it would fail again) is returned as
    ``error`` rather than raised, so Dask spends its retries only on what may pass on a
    second try (a lost worker, an exhausted resource).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    tables = tables_for(cfg.with_cir)
    shard = shard_of(plan_shards(cfg.episodes, cfg.episodes_per_shard), episode)
    if part_folder(Path(root), episode, width).is_dir() or shard.path(root, "episodes").is_file():
        return {"episode": episode, "skipped": True, "rows": {}, "seconds": 0.0, "cpu_s": 0.0, "error": None}
    try:
        spec = cfg.map_of(episode)
        with _VERIFIED_LOCK:
            if (spec, map_sha256) not in _VERIFIED:
                check_map_digest(spec, map_sha256)  # a worker elsewhere must hold the same map
                _VERIFIED.add((spec, map_sha256))
        ctx = cached_context(spec, cfg)
        ep = simulate_episode(cfg, episode, ctx)
        out = episode_tables(cfg, ep, map_sha256, ctx.building)
        stage_episode(Path(root), episode, out, tables, width)
    except RaytrackError as exc:
        return {"episode": episode, "skipped": False, "rows": {}, "seconds": time.perf_counter() - t0,
                "cpu_s": time.process_time() - c0, "error": f"{type(exc).__name__}: {exc}"}
    return {"episode": episode, "skipped": False, "rows": {k: v.num_rows for k, v in out.items()},
            "seconds": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "error": None}


def shard_task(root: str, shard: Shard, tables: tuple[str, ...], width: int) -> dict:
    """Write ``shard`` from its staged episodes, unless it is written already (what a worker runs).

    Returns ``{"shard", "skipped", "seconds", "error"}``; a :class:`RaytrackError` (a
    staged episode missing, the folder not writable) is returned as ``error``.
    """
    t0 = time.perf_counter()
    root_p = Path(root)
    staged = any(part_folder(root_p, e, width).is_dir() for e in shard.episodes)
    if not staged and shard_present(root_p, shard, tables):  # a retry of a task that finished
        return {"shard": shard.name, "skipped": True, "seconds": 0.0, "error": None}
    try:
        commit_shard(root_p, shard, tables, width)
    except RaytrackError as exc:
        return {"shard": shard.name, "skipped": False, "seconds": time.perf_counter() - t0,
                "error": f"{type(exc).__name__}: {exc}"}
    return {"shard": shard.name, "skipped": False, "seconds": time.perf_counter() - t0, "error": None}
