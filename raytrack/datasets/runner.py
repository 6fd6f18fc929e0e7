"""Generate a dataset: plan it, then compute the missing episodes here or on a Dask cluster.

* :func:`plan_dataset` checks the inputs and the folder, writes ``dataset.json`` and
  the card, checks what a killed run left (:mod:`raytrack.datasets.integrity`: a shard
  or a staged episode that is not whole is removed, to be redone) and lists the episodes
  still missing and the shards ready to write (a rerun finishes only those).
* :func:`episode_task` computes and stages one episode; :func:`shard_task` writes a
  shard once all its episodes are staged (:mod:`raytrack.datasets.writer`). Both are
  what a worker runs, and both are idempotent: what is already on disk is skipped, and a
  retry after a worker died half-way writes the same bytes, so no episode is lost or
  duplicated.
* :func:`run_dataset` runs the tasks serially in this process, on a
  ``dask.distributed.LocalCluster`` (one single-threaded worker process per core: the
  tracer's embree queries hold the GIL), or on an existing cluster
  (:mod:`raytrack.datasets.execution`).
"""

from __future__ import annotations

import itertools
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from raytrack.datasets.card import dataset_card
from raytrack.datasets.config import DatasetConfig
from raytrack.datasets.episode import cached_context
from raytrack.datasets.execution import (
    Job,
    cores,
    has_distributed,
    local_cluster,  # noqa: F401 - re-exported: benchmarks and tests start clusters with it
    run_dask,
    run_local_cluster,
    run_scheduler,
    run_serial,
)
from raytrack.datasets.integrity import part_is_whole, shard_is_whole
from raytrack.datasets.layout import Shard, plan_shards, shard_of
from raytrack.datasets.manifest import (
    MANIFEST,
    build_manifest,
    differences,
    manifest_text,
    map_entry,
    normalise_map,
    read_manifest,
    write_text_atomic,
)
from raytrack.datasets.schema import tables_for
from raytrack.datasets.tasks import episode_task, shard_task
from raytrack.datasets.writer import (
    LOCK_FILE,
    PARTS_DIR,
    TEMP_DIR,
    clear_temp,
    dataset_lock,
    finish,
    remove_dataset,
    remove_parts,
    remove_shard,
    shard_present,
    staged_episodes,
)
from raytrack.errors import InputError, RaytrackError

__all__ = ["Plan", "RunSummary", "episode_task", "local_cluster", "plan_dataset", "run_dataset", "shard_task"]


@dataclass(frozen=True)
class Plan:
    """A checked dataset folder and what it still needs.

    Attributes
    ----------
    root : Path
    config : DatasetConfig
        With map names normalised (:func:`~raytrack.datasets.manifest.normalise_map`).
    manifest : dict
    tables : tuple of str
        In write order.
    todo : tuple of int
        Episodes to compute (neither staged nor in a written shard), ascending.
    shards : tuple of Shard
        Every shard of the dataset.
    written : frozenset of str
        Names of the shards already whole on disk.
    ready : tuple of Shard
        Shards not written whose episodes are all staged.
    """

    root: Path
    config: DatasetConfig
    manifest: dict
    tables: tuple
    todo: tuple
    shards: tuple = ()
    written: frozenset = frozenset()
    ready: tuple = ()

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
    ``failed`` lists ``(episode, error)``, ``failed_shards`` ``(shard name, error)``.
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
    shards_written: int = 0
    failed_shards: tuple = ()

    @property
    def episodes_per_s(self) -> float:
        return self.written / self.seconds if self.seconds > 0 else float("nan")

    @property
    def rows_per_s(self) -> float:
        return sum(self.rows.values()) / self.seconds if self.seconds > 0 else float("nan")


def plan_dataset(cfg: DatasetConfig, out_dir: str | Path, *, resume: bool = False, overwrite: bool = False) -> Plan:
    """Check ``cfg`` and ``out_dir``, write the manifest and card, list what is missing.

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
    clear_temp(root, tables)
    write_text_atomic(root / MANIFEST, manifest_text(manifest))
    write_text_atomic(root / "README.md", dataset_card(manifest))
    shards = plan_shards(cfg.episodes, cfg.episodes_per_shard)
    written, staged = _check_files(root, shards, tables)
    todo = tuple(e for s in shards if s.name not in written for e in s.episodes if e not in staged)
    ready = tuple(s for s in shards if s.name not in written and all(e in staged for e in s.episodes))
    return Plan(root=root, config=cfg, manifest=manifest, tables=tables, todo=todo, shards=shards,
                written=frozenset(written), ready=ready)


def _check_files(root: Path, shards: tuple[Shard, ...], tables: tuple[str, ...]) -> tuple[set, set]:
    """Names of the whole shards and numbers of the whole staged episodes; what is not whole is removed."""
    written = set()
    for s in shards:
        if shard_present(root, s, tables) and shard_is_whole(root, s, tables):
            written.add(s.name)
        else:  # a shard not written for every table, or cut: redone from its (staged or recomputed) episodes
            remove_shard(root, s, tables)
    in_shards = {e for s in shards if s.name in written for e in s.episodes}
    total = shards[-1].episodes.stop
    staged, broken = set(), []
    for e, folder in sorted(staged_episodes(root).items()):
        if e < total and e not in in_shards and part_is_whole(folder, tables, e):
            staged.add(e)
        else:  # written into its shard already (the run was killed before cleaning up), cut, or foreign
            broken.append(e)
    remove_parts(root, broken)
    return written, staged


def _existing_manifest(root: Path) -> dict | None:
    """The manifest of the dataset in ``root``; None for a new or empty folder."""
    if not root.exists():
        return None
    if not root.is_dir():
        raise InputError(f"--out {root} exists and is not a folder")
    if (root / MANIFEST).exists():
        return read_manifest(root)
    try:
        others = sorted(p.name for p in root.iterdir() if p.name not in (TEMP_DIR, LOCK_FILE, PARTS_DIR))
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


def run_dataset(cfg: DatasetConfig, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
                client=None, resume: bool = False, overwrite: bool = False, retries: int = 3,
                progress: bool = False, log: Callable[[str], None] | None = None) -> RunSummary:
    """Plan the dataset, compute its missing episodes and write its shards.

    Parameters
    ----------
    cfg : DatasetConfig
    out_dir : path
    workers : int, optional
        Local worker processes (default: the usable cores). 1 runs serially in this process.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``); its workers need
        raytrack, the maps and access to ``out_dir``.
    client : distributed.Client, optional
        An existing client to use (it is not closed).
    resume, overwrite : bool
        See :func:`plan_dataset`.
    retries : int
        Times Dask retries a failed task (a killed worker's tasks are also rescheduled
        by the scheduler).
    progress : bool
        Show a progress bar (episodes/s, ETA) on stderr.
    log : callable, optional
        Receives one-line status messages.

    Raises
    ------
    RaytrackError
        Planning failed (see :func:`plan_dataset`), or some episodes or shards failed
        (the others are written; a rerun finishes the rest).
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


class _Progress:
    """What a run has done so far; turns each finished job into the jobs it unlocks."""

    def __init__(self, plan: Plan, bar) -> None:
        self.plan, self.bar, self.t0 = plan, bar, time.perf_counter()
        self.rows: dict = {}
        self.failed: list = []
        self.failed_shards: list = []
        self.busy = [0.0, 0.0]
        self.shards_written = 0
        todo = set(plan.todo)
        self.waiting = {s.name: {e for e in s.episodes if e in todo} for s in plan.shards}

    def jobs(self):
        """The ready shards, then every missing episode (lazily)."""
        p = self.plan
        root = str(p.root)
        return itertools.chain((self.shard_job(s) for s in p.ready),
                               (Job(f"episode-{e}", episode_task, (root, p.config, e, p.map_sha256(e), p.width), e)
                                for e in p.todo))

    def shard_job(self, shard: Shard) -> Job:
        return Job(f"shard-{shard.name}", shard_task, (str(self.plan.root), shard, self.plan.tables, self.plan.width),
                   shard)

    def on_done(self, job: Job, result: dict | None, error: BaseException | None) -> list[Job]:
        message = f"{type(error).__name__}: {error}" if error is not None else result.get("error")
        if isinstance(job.tag, Shard):
            if message:
                self.failed_shards.append((job.tag.name, message))
            elif not result["skipped"]:
                self.shards_written += 1
            return []
        episode = job.tag
        if not message and not result["skipped"]:
            for k, v in result["rows"].items():
                self.rows[k] = self.rows.get(k, 0) + v
            self.busy[0] += result["seconds"]
            self.busy[1] += result["cpu_s"]
        if self.bar is not None:
            self.bar.update(1)
            elapsed = time.perf_counter() - self.t0
            self.bar.set_postfix_str(f"{sum(self.rows.values()) / max(elapsed, 1e-9):,.0f} rows/s", refresh=False)
        if message:
            self.failed.append((episode, message))
            return []
        shard = shard_of(self.plan.shards, episode)
        waiting = self.waiting[shard.name]
        waiting.discard(episode)
        return [] if waiting else [self.shard_job(shard)]


def _run_locked(cfg, out_dir, workers, scheduler, client, resume, overwrite, retries, progress, say) -> RunSummary:
    """:func:`run_dataset` while holding the folder's lock."""
    plan = plan_dataset(cfg, out_dir, resume=resume, overwrite=overwrite)
    n_done = plan.config.episodes - len(plan.todo)
    if n_done:
        say(f"{plan.root}: {n_done} of {plan.config.episodes} episodes already complete or staged")
    bar = _bar(plan, n_done) if progress else None
    state = _Progress(plan, bar)
    try:
        if plan.todo or plan.ready:
            jobs = state.jobs()
            if client is not None:
                run_dask(client, jobs, state.on_done, retries)
            elif scheduler is not None:
                run_scheduler(scheduler, jobs, state.on_done, retries)
            else:
                k = min(workers or cores(), max(len(plan.todo), 1))
                if k > 1 and workers is None and not has_distributed():
                    say("dask.distributed is not installed (pip install 'raytrack[distributed]'): one process")
                    k = 1
                if k <= 1:
                    run_serial(jobs, state.on_done)
                else:
                    run_local_cluster(k, jobs, state.on_done, retries, say)
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - state.t0
    if state.failed or state.failed_shards:
        clear_temp(plan.root)  # staged episodes stay for the rerun
    else:
        finish(plan.root)
    summary = RunSummary(root=plan.root, episodes=plan.config.episodes, written=len(plan.todo) - len(state.failed),
                         already_done=n_done, seconds=seconds, rows=state.rows, failed=tuple(sorted(state.failed)),
                         busy_s=state.busy[0], cpu_s=state.busy[1], shards_written=state.shards_written,
                         failed_shards=tuple(sorted(state.failed_shards)))
    if summary.failed:
        first = summary.failed[0]
        raise RaytrackError(f"{len(summary.failed)} of {len(plan.todo)} episodes failed (episode {first[0]}: "
                            f"{first[1]}); the others are written or staged in {plan.root}: fix the cause and rerun "
                            "with --resume")
    if summary.failed_shards:
        first = summary.failed_shards[0]
        raise RaytrackError(f"{len(summary.failed_shards)} shards could not be written (shard {first[0]}: {first[1]}); "
                            f"their episodes are staged in {plan.root}: fix the cause and rerun with --resume")
    return summary


def _bar(plan: Plan, n_done: int):
    from raytrack.progress import progress

    return progress(plan.config.episodes, "dataset", "episode", initial=n_done)
