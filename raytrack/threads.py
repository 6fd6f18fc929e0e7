"""Long-lived worker threads for compiled kernels that release the GIL, one pool per purpose.

A pool per purpose, not one shared: a task in one pool may wait on tasks of another (an
epoch's multipath term, run beside the first paths, scores its bandwidths in parallel), and
in a shared pool of few workers it would hold a worker its own tasks need.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor


@functools.cache
def worker_pool(name: str, workers: int) -> ThreadPoolExecutor:
    """The pool called ``name`` (its threads' name prefix), with ``workers`` threads, made on first use."""
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix=name)
