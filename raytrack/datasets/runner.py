"""Generate a dataset: plan it, then compute the missing episodes here or on a Dask cluster.

* :func:`plan_dataset` checks the inputs and the folder, writes ``dataset.json`` and
  the card, and lists the episodes still missing (a rerun finishes only those).
* :func:`episode_task` computes and writes one episode; it is what a worker runs. It
  is idempotent: an episode already on disk is skipped, and a retry after a worker died
  half-way writes the same bytes, so no episode is lost or duplicated.
* :func:`run_dataset` runs the tasks serially in this process, on a
  ``dask.distributed.LocalCluster`` (one single-threaded worker process per core: the
  tracer's embree queries hold the GIL), or on an existing cluster, streaming a bounded
  window of tasks so neither side ever holds the whole dataset.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from raytrack.datasets.card import dataset_card
from raytrack.datasets.config import DatasetConfig
from raytrack.datasets.episode import cached_context, simulate_episode
from raytrack.datasets.manifest import (
    MANIFEST,
    build_manifest,
    check_map_digest,
    differences,
    manifest_text,
    map_entry,
    normalise_map,
    read_manifest,
    write_text_atomic,
)
from raytrack.datasets.schema import tables_for
from raytrack.datasets.tables import episode_tables
from raytrack.datasets.writer import (
    LOCK_FILE,
    TEMP_DIR,
    broken_episodes,
    clear_temp,
    complete_episodes,
    dataset_lock,
    episode_files,
    is_complete,
    remove_dataset,
    write_episode,
)
from raytrack.errors import InputError, RaytrackError


@dataclass(frozen=True)
class Plan:
    """A checked dataset folder and the episodes it still needs.

    Attributes
    ----------
    root : Path
    config : DatasetConfig
        With map names normalised (:func:`~raytrack.datasets.manifest.normalise_map`).
    manifest : dict
    tables : tuple of str
        In write order.
    todo : tuple of int
        Missing episodes, ascending.
    """

    root: Path
    config: DatasetConfig
    manifest: dict
    tables: tuple
    todo: tuple

    @property
    def width(self) -> int:
        return int(self.manifest["episode_width"])

    def map_sha256(self, episode: int) -> str:
        return self.manifest["episodes"][episode]["map_sha256"]


@dataclass(frozen=True)
class RunSummary:
    """What a run did.

    ``rows`` counts rows written per table; rates are over ``seconds`` (wall time of the
    computing, after planning); ``busy_s`` and ``cpu_s`` sum the episode tasks' wall and
    CPU times (``busy_s / (workers × seconds)`` is how busy the workers were).
    """

    root: Path
    episodes: int
    written: int
    already_done: int
    seconds: float
    rows: dict = field(default_factory=dict)
    failed: tuple = ()
    busy_s: float = 0.0
    cpu_s: float = 0.0

    @property
    def episodes_per_s(self) -> float:
        return self.written / self.seconds if self.seconds > 0 else float("nan")

    @property
    def rows_per_s(self) -> float:
        return sum(self.rows.values()) / self.seconds if self.seconds > 0 else float("nan")


def plan_dataset(cfg: DatasetConfig, out_dir: str | Path, *, resume: bool = False, overwrite: bool = False) -> Plan:
    """Check ``cfg`` and ``out_dir``, write the manifest and card, list missing episodes.

    ``out_dir`` must be new, empty, or hold a dataset of the same configuration (then its
    missing episodes are finished); ``resume`` insists that it holds one, ``overwrite``
    deletes the dataset there (of any configuration) and starts again.

    Raises
    ------
    MapError, MaterialError, FrequencyRangeError
        A map is unknown, broken, or has a material outside its range at the carrier.
    InputError
        Bad options; the folder is not writable, holds other files, or another dataset.
    """
    if resume and overwrite:
        raise InputError("--resume and --overwrite exclude each other")
    cfg = replace(cfg, maps=tuple(normalise_map(m) for m in cfg.maps))
    entries = []
    for spec in dict.fromkeys(cfg.maps):
        ctx = cached_context(spec, cfg)  # loads, checks the materials at the carrier, cuts the floor plan
        b = ctx.building
        if not b.anchors:
            raise InputError(f"map {b.name!r} defines no anchors (add [[anchors]] to its sidecar)")
        if cfg.min_anchors is not None and cfg.min_anchors > len(b.anchors):
            raise InputError(f"min_anchors {cfg.min_anchors} exceeds the {len(b.anchors)} anchors of map {b.name!r}")
        if cfg.trajectory == "waypoints" and not b.trajectories:
            raise InputError(f"map {b.name!r} has no named walks for trajectory 'waypoints'; use 'random-walk' or 'mixed'")
        entries.append(map_entry(spec, b))
    manifest = build_manifest(cfg, entries)
    tables = tables_for(cfg.with_cir)
    root = Path(out_dir).expanduser()
    old = _existing_manifest(root)
    if resume and old is None:
        raise InputError(f"--resume: {root} holds no dataset to resume (no {MANIFEST})")
    if old is not None:
        diffs = differences(old, manifest)
        if diffs and not overwrite:
            raise InputError(f"{root} holds a dataset of another configuration ({'; '.join(diffs[:4])}"
                             f"{'; …' if len(diffs) > 4 else ''}); choose another --out or pass --overwrite")
    root = _writable_folder(root)
    if old is not None and overwrite:
        remove_dataset(root, tuple(old.get("tables", ())))
    clear_temp(root)
    write_text_atomic(root / MANIFEST, manifest_text(manifest))
    write_text_atomic(root / "README.md", dataset_card(manifest))
    done = complete_episodes(root, tables, cfg.episodes)
    for e in broken_episodes(root, tables, done):  # truncated by a crash or a full disk: redo
        for t in tables:
            path = episode_files(root, t).get(e)
            if path is not None:
                path.unlink(missing_ok=True)
        done.discard(e)
    todo = tuple(i for i in range(cfg.episodes) if i not in done)
    return Plan(root=root, config=cfg, manifest=manifest, tables=tables, todo=todo)


def _existing_manifest(root: Path) -> dict | None:
    """The manifest of the dataset in ``root``; None for a new or empty folder."""
    if not root.exists():
        return None
    if not root.is_dir():
        raise InputError(f"--out {root} exists and is not a folder")
    if (root / MANIFEST).exists():
        return read_manifest(root)
    try:
        others = sorted(p.name for p in root.iterdir() if p.name not in (TEMP_DIR, LOCK_FILE))
    except OSError as exc:
        raise InputError(f"cannot read the dataset folder {root}: {exc.strerror or exc}") from None
    if others:
        raise InputError(f"{root} is not empty and holds no {MANIFEST} ({', '.join(others[:5])}"
                         f"{', …' if len(others) > 5 else ''}); choose a new or empty folder")
    return None


def _writable_folder(root: Path) -> Path:
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / TEMP_DIR
        probe.mkdir(exist_ok=True)
        (probe / f"probe-{uuid.uuid4().hex}").touch()
    except OSError as exc:
        raise InputError(f"cannot write the dataset folder {root}: {exc.strerror or exc}") from None
    return root.resolve()


_VERIFIED: set = set()
_VERIFIED_LOCK = threading.Lock()


def episode_task(root: str, cfg: DatasetConfig, episode: int, map_sha256: str, width: int) -> dict:
    """Compute and write ``episode`` unless it is already complete (what a worker runs).

    Returns ``{"episode", "skipped", "rows": {table: n}, "seconds", "cpu_s", "error"}``
    (``seconds`` and ``cpu_s``: wall and CPU time of this task). A
    :class:`RaytrackError` (bad map, impossible walk: it would fail again) is returned as
    ``error`` rather than raised, so Dask spends its retries only on what may pass on a
    second try (a lost worker, an exhausted resource).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    tables = tables_for(cfg.with_cir)
    if is_complete(Path(root), tables, episode, width):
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
        write_episode(Path(root), episode, out, tables, width)
    except RaytrackError as exc:
        return {"episode": episode, "skipped": False, "rows": {}, "seconds": time.perf_counter() - t0,
                "cpu_s": time.process_time() - c0, "error": f"{type(exc).__name__}: {exc}"}
    return {"episode": episode, "skipped": False, "rows": {k: v.num_rows for k, v in out.items()},
            "seconds": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "error": None}


def run_dataset(cfg: DatasetConfig, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
                client=None, resume: bool = False, overwrite: bool = False, retries: int = 3,
                progress: bool = False, log: Callable[[str], None] | None = None) -> RunSummary:
    """Plan the dataset and compute its missing episodes.

    Parameters
    ----------
    cfg : DatasetConfig
    out_dir : path
    workers : int, optional
        Local worker processes (default: the usable cores). 1 runs serially in this process.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``); its workers need
        raytrack and the maps.
    client : distributed.Client, optional
        An existing client to use (it is not closed).
    resume, overwrite : bool
        See :func:`plan_dataset`.
    retries : int
        Times Dask retries a failed episode task (a killed worker's tasks are also
        rescheduled by the scheduler).
    progress : bool
        Show a progress bar (episodes/s, ETA) on stderr.
    log : callable, optional
        Receives one-line status messages.

    Raises
    ------
    RaytrackError
        Planning failed (see :func:`plan_dataset`), or some episodes failed (the others are
        written; a rerun finishes the rest).
    """
    say = log or (lambda msg: None)
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    if retries < 0:
        raise InputError(f"--retries must be >= 0, got {retries}")
    if sum(x is not None for x in (workers, scheduler, client)) > 1:
        raise InputError("give at most one of --workers, --scheduler (or a client)")
    with dataset_lock(Path(out_dir).expanduser()):
        return _run_locked(cfg, out_dir, workers, scheduler, client, resume, overwrite, retries, progress, say)


def _run_locked(cfg, out_dir, workers, scheduler, client, resume, overwrite, retries, progress, say) -> RunSummary:
    """:func:`run_dataset` while holding the folder's lock."""
    plan = plan_dataset(cfg, out_dir, resume=resume, overwrite=overwrite)
    n_done = plan.config.episodes - len(plan.todo)
    if n_done:
        say(f"{plan.root}: {n_done} of {plan.config.episodes} episodes already complete")
    bar = _bar(plan, n_done) if progress else None
    t0 = time.perf_counter()
    rows: dict = {}
    failed: list = []
    busy = [0.0, 0.0]

    def record(result: dict | None, episode: int, error: BaseException | None) -> None:
        if error is None and result.get("error"):
            failed.append((episode, result["error"]))
        elif error is not None:
            failed.append((episode, f"{type(error).__name__}: {error}"))
        elif not result["skipped"]:
            for k, v in result["rows"].items():
                rows[k] = rows.get(k, 0) + v
            busy[0] += result["seconds"]
            busy[1] += result["cpu_s"]
        if bar is not None:
            bar.update(1)
            elapsed = time.perf_counter() - t0
            bar.set_postfix_str(f"{sum(rows.values()) / max(elapsed, 1e-9):,.0f} rows/s", refresh=False)

    try:
        if plan.todo:
            if client is not None:
                _run_dask(plan, client, retries, record)
            elif scheduler is not None:
                _run_scheduler(plan, scheduler, retries, record)
            else:
                k = min(workers or _cores(), len(plan.todo))
                if k > 1 and workers is None and not _has_distributed():
                    say("dask.distributed is not installed (pip install 'raytrack[distributed]'): one process")
                    k = 1
                if k <= 1:
                    _run_serial(plan, record)
                else:
                    _run_local_cluster(plan, k, retries, record, say)
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    if not failed:
        clear_temp(plan.root)
    summary = RunSummary(root=plan.root, episodes=plan.config.episodes, written=len(plan.todo) - len(failed),
                         already_done=n_done, seconds=seconds, rows=rows, failed=tuple(sorted(failed)),
                         busy_s=busy[0], cpu_s=busy[1])
    if failed:
        first = summary.failed[0]
        raise RaytrackError(f"{len(failed)} of {len(plan.todo)} episodes failed (episode {first[0]}: {first[1]}); "
                            f"the others are written in {plan.root}: fix the cause and rerun with --resume")
    return summary


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _has_distributed() -> bool:
    import importlib.util

    return importlib.util.find_spec("distributed") is not None


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError("--workers K > 1 and --scheduler need dask.distributed: "
                         "pip install 'raytrack[distributed]' (or run with --workers 1)") from None
    return distributed


def _bar(plan: Plan, n_done: int):
    from raytrack.progress import progress

    return progress(plan.config.episodes, "dataset", "episode", initial=n_done)


def _run_serial(plan: Plan, record) -> None:
    try:  # one BLAS thread, as on a Dask worker: the tracer's small matrix products only lose by threading
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional
        threadpool_limits = None
    with threadpool_limits(1) if threadpool_limits else contextlib.nullcontext():
        for e in plan.todo:
            record(episode_task(str(plan.root), plan.config, e, plan.map_sha256(e), plan.width), e, None)


# Worker settings for episode tasks. Dask's default MALLOC_TRIM_THRESHOLD_ (64 KiB) pins
# glibc's mmap threshold, so every large numpy temporary is mapped and unmapped afresh:
# measured 28 % slower episodes. The sampling profiler also costs time in a busy worker.
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                 "distributed.worker.profile.enabled": False}


@contextlib.contextmanager
def local_cluster(n_workers: int):
    """A ``LocalCluster`` of ``n_workers`` single-threaded processes set up for episode tasks.

    Processes, not threads: the tracer's embree queries hold the GIL. Closed on exit.
    """
    dd = _distributed()
    import dask

    with dask.config.set(WORKER_CONFIG):
        cluster = dd.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", silence_logs=logging.ERROR)
        try:
            yield cluster
        finally:
            cluster.close()


def _run_local_cluster(plan: Plan, n_workers: int, retries: int, record, say) -> None:
    say(f"starting a local Dask cluster of {n_workers} worker processes")
    with local_cluster(n_workers) as cluster, _distributed().Client(cluster) as client:
        say(f"Dask dashboard: {cluster.dashboard_link}")
        _run_dask(plan, client, retries, record)


def _run_scheduler(plan: Plan, address: str, retries: int, record) -> None:
    Client = _distributed().Client
    try:
        client = Client(address, timeout="20s")
    except OSError as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    with client:
        _run_dask(plan, client, retries, record)


def _run_dask(plan: Plan, client, retries: int, record) -> None:
    """Submit the missing episodes, keeping a bounded window of tasks in flight."""
    as_completed = _distributed().as_completed

    run_id = uuid.uuid4().hex[:12]
    threads = sum(client.nthreads().values()) or 1
    window = max(2 * threads, 8)
    pending = iter(plan.todo)
    root = str(plan.root)

    def submit(e: int):
        return client.submit(episode_task, root, plan.config, e, plan.map_sha256(e), plan.width,
                             key=f"raytrack-episode-{run_id}-{e}", retries=retries, pure=False)

    futures = {}
    for e in itertools.islice(pending, window):
        futures[submit(e)] = e
    queue = as_completed(list(futures))
    for fut in queue:
        e = futures.pop(fut)
        if fut.status == "finished":
            record(fut.result(), e, None)
        elif fut.status == "error":
            record(None, e, fut.exception())
        else:
            record(None, e, RaytrackError(f"task {fut.status}"))
        fut.release()
        nxt = next(pending, None)
        if nxt is not None:
            new = submit(nxt)
            futures[new] = nxt
            queue.add(new)
