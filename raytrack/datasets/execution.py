"""Where a dataset's tasks run: in this process, on a local Dask cluster, or on an existing one.

A run is a stream of :class:`Job` s (episode tasks, then the shard commits they unlock).
Every backend takes the jobs lazily and calls ``on_done(job, result, error)`` as each
ends; what ``on_done`` returns is run next (the shard a finished episode completes). The
Dask backends keep a bounded window of tasks in flight, so neither side ever holds the
whole dataset.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from raytrack.errors import InputError, RaytrackError


@dataclass(frozen=True, slots=True)
class Job:
    """One task: ``fn(*args)``, named ``key`` (unique within a run); ``fn`` returns a dict.

    ``tag`` stays with the caller (what the job is for: an episode number, a shard).
    """

    key: str
    fn: Callable
    args: tuple
    tag: object = None


OnDone = Callable[[Job, "dict | None", "BaseException | None"], Iterable[Job]]
"""Told each job's result (or error); returns the jobs it unlocks."""


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def has_distributed() -> bool:
    import importlib.util

    return importlib.util.find_spec("distributed") is not None


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError("--workers K > 1 and --scheduler need dask.distributed: "
                         "pip install 'raytrack[distributed]' (or run with --workers 1)") from None
    return distributed


def run_serial(jobs: Iterator[Job], on_done: OnDone) -> None:
    """Run the jobs here, one after the other; the jobs each unlocks before the next of ``jobs``."""
    try:  # one BLAS thread, as on a Dask worker: the tracer's small matrix products only lose by threading
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional
        threadpool_limits = None
    with threadpool_limits(1) if threadpool_limits else contextlib.nullcontext():
        for job in jobs:
            queue = deque([job])
            while queue:
                j = queue.popleft()
                queue.extend(on_done(j, j.fn(*j.args), None))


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


def run_local_cluster(n_workers: int, jobs: Iterator[Job], on_done: OnDone, retries: int, say) -> None:
    say(f"starting a local Dask cluster of {n_workers} worker processes")
    with local_cluster(n_workers) as cluster, _distributed().Client(cluster) as client:
        say(f"Dask dashboard: {cluster.dashboard_link}")
        run_dask(client, jobs, on_done, retries)


def run_scheduler(address: str, jobs: Iterator[Job], on_done: OnDone, retries: int) -> None:
    Client = _distributed().Client
    try:
        client = Client(address, timeout="20s")
    except OSError as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    with client:
        run_dask(client, jobs, on_done, retries)


def run_dask(client, jobs: Iterator[Job], on_done: OnDone, retries: int) -> None:
    """Submit the jobs on ``client``, a bounded window of them in flight, those unlocked at once."""
    as_completed = _distributed().as_completed

    run_id = uuid.uuid4().hex[:12]
    threads = sum(client.nthreads().values()) or 1
    window = max(2 * threads, 8)
    jobs = iter(jobs)
    futures = {}

    def submit(job: Job):
        fut = client.submit(job.fn, *job.args, key=f"raytrack-{job.key}-{run_id}", retries=retries, pure=False)
        futures[fut] = job
        return fut

    queue = as_completed([submit(j) for j in itertools.islice(jobs, window)])
    for fut in queue:
        job = futures.pop(fut)
        if fut.status == "finished":
            unlocked = on_done(job, fut.result(), None)
        elif fut.status == "error":
            unlocked = on_done(job, None, fut.exception())
        else:
            unlocked = on_done(job, None, RaytrackError(f"task {fut.status}"))
        fut.release()
        for j in itertools.chain(unlocked, itertools.islice(jobs, 1)):
            queue.add(submit(j))
