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
from concurrent.futures import ProcessPoolExecutor, as_completed

__all__ = ["default_workers", "map_runs"]


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def map_runs(fn: Callable, items: Iterable, workers: int | None = None, *,
             costs=None, on_done: Callable[[int], None] | None = None) -> list:
    """``[fn(item) for item in items]``, over ``workers`` processes (default: one per core, at
    most one per item; 1 runs here, serially). ``fn`` and the items must pickle (a module-level
    function and plain arguments); an exception in a run is raised here. ``costs``: a relative
    cost per item; the costliest start first (the last one to start is then a short one), the
    results still come back in the items' order. ``on_done(i)`` is called here as run ``i``
    (the index of its item) finishes, in the order the runs finish (to advance a progress
    bar); it does not change the results."""
    items = list(items)
    workers = default_workers() if workers is None else workers
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    workers = min(workers, len(items))
    if workers <= 1:
        results = []
        for i, item in enumerate(items):
            results.append(fn(item))
            if on_done is not None:
                on_done(i)
        return results
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    order = list(range(len(items)))
    if costs is not None:
        order.sort(key=lambda i: -float(costs[i]))  # stable: equal costs keep their order
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        futures = {i: pool.submit(fn, items[i]) for i in order}
        if on_done is not None:
            index = {f: i for i, f in futures.items()}
            for future in as_completed(index):
                future.result()  # a run's exception is raised here, as it finishes
                on_done(index[future])
        return [futures[i].result() for i in range(len(items))]
