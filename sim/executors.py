"""Where a study's runs run: in this process, on a local process pool, or on an existing Dask
cluster (``--cluster ADDRESS``).

``sweep``, ``matrix`` and ``route sweep`` hand their jobs to :func:`map_runs`, which returns
the results in the jobs' order whatever ran them, so a table does not depend on where its
runs ran. Each job is one independent, seeded run: the same jobs give the same results on one
core, on a pool or on a cluster.

A cluster is reached with dask.distributed (the optional extra ``episervo[cluster]``); its
workers must import ``episervo_sim`` (the same episervo installed on them), and a route's
folder must be readable at the same path on every worker (a shared file system).
"""

from __future__ import annotations

import gc
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

from episervo.errors import ConfigError, EpiservoError

#: seconds to wait for a Dask scheduler to answer before giving up
CLUSTER_TIMEOUT_S = 10.0

#: what to install for --cluster
CLUSTER_EXTRA = "pip install 'episervo[cluster]'"


def default_workers() -> int:
    """Local pool size when none is given: the cores, at most 4."""
    return min(os.cpu_count() or 1, 4)


@contextmanager
def dask_executor(address: str, timeout_s: float | None = None) -> Iterator[Executor]:
    """A concurrent.futures executor on the Dask cluster whose scheduler is at ``address``
    (``tcp://HOST:PORT``); its ``map`` keeps the jobs' order. A ConfigError (one line, exit
    status 2) when no scheduler answers within ``timeout_s`` seconds (default
    :data:`CLUSTER_TIMEOUT_S`) or the address is not one; an EpiservoError (exit status 2) when
    dask.distributed is not installed. The client is closed on leaving."""
    try:
        from distributed import Client
    except ImportError as e:
        raise EpiservoError(f"--cluster needs dask.distributed ({e}): {CLUSTER_EXTRA}") from None
    timeout_s = CLUSTER_TIMEOUT_S if timeout_s is None else timeout_s
    failure = None
    try:
        client = Client(address, timeout=timeout_s, set_as_default=False)
    except ValueError as e:  # not an address: no scheme or port
        failure = f"{address} is not a Dask scheduler's address ({e}): give tcp://HOST:PORT"
    except (OSError, TimeoutError):
        failure = (
            f"no Dask scheduler answers at {address} within {timeout_s:g} s: start one "
            "(`dask scheduler`, then `dask worker ADDRESS` on each machine) or give the address "
            "it prints, tcp://HOST:8786"
        )
    if failure is not None:
        gc.collect()  # the half-made client closes now, quietly, not at exit with a traceback
        raise ConfigError(failure, key="--cluster")
    try:
        yield client.get_executor(pure=False)  # every run is one task, even two equal jobs
    finally:
        client.close()


def map_runs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    *,
    workers: int | None = None,
    cluster: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    chunksize: int = 1,
) -> list:
    """``[fn(job) for job in jobs]``, run where asked: on the Dask cluster at ``cluster``;
    else on a pool of ``workers`` local processes (default :func:`default_workers`), or in
    this process when ``workers`` is 1. ``fn`` must be a module-level function (it is pickled
    by name). ``progress(k, n)`` after each result, in order. On an error (or Ctrl-C) the runs
    not started are cancelled."""
    if cluster is not None and workers is not None:
        raise ConfigError("give --workers (a local pool) or --cluster, not both", key="--cluster")
    if cluster is not None:
        with dask_executor(cluster) as ex:
            return _collect(_worker_imports(ex.map(fn, jobs), cluster), len(jobs), progress)
    workers = workers or default_workers()
    if workers == 1:
        return _collect(map(fn, jobs), len(jobs), progress)
    pool = ProcessPoolExecutor(workers)
    try:
        return _collect(pool.map(fn, jobs, chunksize=chunksize), len(jobs), progress)
    finally:
        pool.shutdown(cancel_futures=True)


def _collect(results: Iterable, n: int, progress: Callable[[int, int], None] | None) -> list:
    out = []
    for k, r in enumerate(results, 1):
        out.append(r)
        if progress:
            progress(k, n)
    return out


def _worker_imports(results: Iterator, address: str) -> Iterator:
    """The results; a worker that cannot import episervo says so in one line."""
    try:
        yield from results
    except ModuleNotFoundError as e:
        raise EpiservoError(
            f"a worker of the Dask cluster at {address} cannot import {e.name}: install "
            "episervo on every worker (the same version as here)"
        ) from None
