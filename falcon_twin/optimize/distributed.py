"""Sweeps bigger than one machine on Dask distributed.

:func:`falcon_twin.optimize.grid_search` takes a ``client``: the designs are cut into chunks,
each chunk is one task running the same numba kernel on a worker, and the pieces are put
back in grid order, so the result is identical to a local run. Workers need falcon_twin
installed (the kernel compiles on first use and caches next to the package).

    falcon-twin optimize --grid big.toml --scheduler tcp://scheduler:8786

Install the optional dependency with ``pip install 'falcon_twin[distributed]'``.
"""

from __future__ import annotations

__all__ = ["connect", "local_cluster"]


def _require():
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise RuntimeError(
            "the distributed mode needs Dask: pip install 'falcon_twin[distributed]'"
        ) from exc
    return distributed


def connect(address: str, *, timeout: float = 10.0):
    """A ``distributed.Client`` connected to the scheduler at ``address``; raises
    ``ConnectionError`` naming the address when it cannot be reached."""
    distributed = _require()
    try:
        return distributed.Client(address, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ConnectionError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from None


def local_cluster(n_workers: int = 2, threads_per_worker: int = 1, **kwargs):
    """A ``(cluster, client)`` pair on this machine (processes), for tests and small runs."""
    distributed = _require()
    cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=threads_per_worker,
                                       processes=True, dashboard_address=None, **kwargs)
    return cluster, distributed.Client(cluster)
