"""Independent runs of an experiment spread over the cores, with the serial run's results.

:func:`map_runs` calls ``fn(item)`` for every item, in worker processes when more than one
worker is asked for, and returns the results in the items' order, so an experiment built on it
writes the same results whatever the number of workers (each run builds its own backend and
controller from its arguments; nothing is shared between runs). Workers are forked from this
process, so they start with its imports; each loads the compiled kernels from numba's cache
(or compiles them) in parallel with the others. Where ``fork`` is unavailable they are
spawned.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

__all__ = ["default_workers", "map_runs"]


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def map_runs(fn: Callable, items: Iterable, workers: int | None = None, *,
             costs=None) -> list:
    """``[fn(item) for item in items]``, over ``workers`` processes (default: one per core, at
    most one per item; 1 runs here, serially). ``fn`` and the items must pickle (a module-level
    function and plain arguments); an exception in a run is raised here. ``costs``: a relative
    cost per item; the costliest start first (the last one to start is then a short one), the
    results still come back in the items' order."""
    items = list(items)
    workers = default_workers() if workers is None else workers
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    workers = min(workers, len(items))
    if workers <= 1:
        return [fn(item) for item in items]
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    order = list(range(len(items)))
    if costs is not None:
        order.sort(key=lambda i: -float(costs[i]))  # stable: equal costs keep their order
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        futures = {i: pool.submit(fn, items[i]) for i in order}
        return [futures[i].result() for i in range(len(items))]
