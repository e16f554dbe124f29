"""Where a sweep's runs execute: a local process pool (``spawn``) or a Ray cluster.

:func:`backend` gives a function ``run(fn, argsets)`` that yields each result as it completes.
Ctrl-C (SIGINT) stops the workers (or cancels the Ray tasks) at once and yields the runs that
had finished before it re-raises. On Ray a task lost with its worker or node (a node killed
mid-sweep) is retried on the nodes that remain (:data:`RAY_MAX_RETRIES`); each task yields one
result, so nothing is lost or counted twice. Each worker keeps its renderers from run to run
(:func:`agvsim.plant.camera.keep_renderers`).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from agvsim.errors import InputError

# Ray runs a task again up to this many times when its worker process or its node dies.
RAY_MAX_RETRIES = 3


def default_workers() -> int:
    """The ``--workers`` default: one run per core this process may use."""
    if hasattr(os, "sched_getaffinity"):
        return max(len(os.sched_getaffinity(0)), 1)
    return os.cpu_count() or 1


def _with_kept_renderers(fn: Callable, *args: Any) -> Any:
    """Runs ``fn(*args)`` in a process that keeps its renderers from run to run (Ray workers)."""
    from agvsim.plant.camera import keep_renderers

    keep_renderers()
    return fn(*args)


def _init_worker() -> None:
    from agvsim.plant.camera import keep_renderers

    # A worker runs run after run: it keeps its renderer (one per world) between them.
    keep_renderers()
    # Ctrl-C reaches the whole process group: the parent alone handles it and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # tqdm's default lock is a named semaphore, reported as leaked when the parent terminates a
    # worker; a worker draws no bars of its own, so a thread lock is enough.
    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Ends the pool now, its running tasks included (a run takes seconds to minutes)."""
    if hasattr(pool, "terminate_workers"):  # Python >= 3.14
        pool.terminate_workers()
        return
    procs = list((pool._processes or {}).values())  # before 3.14 only the executor holds them
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=5)
    pool.shutdown(wait=True, cancel_futures=True)


def _local_backend(workers: int) -> Callable[[Callable, list], Iterator]:
    def run(fn: Callable, argsets: list) -> Iterator:
        if workers <= 1:
            from agvsim.plant.camera import keep_renderers, release_kept_renderers

            keep_renderers()
            try:
                for args in argsets:
                    yield fn(*args)
            finally:
                release_kept_renderers()
            return
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
        pending = {pool.submit(fn, *args) for args in argsets}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        except KeyboardInterrupt:
            # Runs that finished while we waited are kept; the running ones are stopped.
            finished = [f for f in pending if f.done() and not f.cancelled()]
            _stop_workers(pool)
            pending = set()
            for fut in finished:
                if fut.exception() is None:
                    yield fut.result()
            raise
        finally:
            if pending:  # interrupted, or the caller stopped early
                _stop_workers(pool)
            else:
                pool.shutdown(wait=True)

    return run


def _ray_backend(workers: int, address: str | None) -> Callable[[Callable, list], Iterator]:
    try:
        import ray
    except ImportError:
        raise InputError(
            "--backend", "ray", "needs the 'distributed' extra: pip install 'agvsim[distributed]'"
        ) from None

    def run(fn: Callable, argsets: list) -> Iterator:
        started = not ray.is_initialized()
        if started:
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        pending: list = []
        try:
            # A task whose worker or node dies (kill -9, a lost machine) runs again elsewhere:
            # max_retries counts those system failures only (retry_exceptions=False: a run that
            # raises is a result, and run_task turns it into an error row anyway).
            remote = ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES, retry_exceptions=False)(
                _with_kept_renderers
            )
            pending = [remote.remote(fn, *args) for args in argsets]
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    yield ray.get(ref)
        except KeyboardInterrupt:
            # Runs that finished while we waited are kept; the others are cancelled (finally).
            finished: list = []
            if pending:
                finished, pending = ray.wait(pending, num_returns=len(pending), timeout=0)
            for ref in pending:
                ray.cancel(ref, force=True)
            pending = []
            for ref in finished:
                yield ray.get(ref)
            raise
        finally:
            for ref in pending:  # the caller stopped early: free the cluster's CPUs
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()

    return run


def backend(name: str, workers: int, address: str | None = None):
    """A function ``run(fn, argsets)`` yielding results as they complete."""
    if name == "local":
        if address:
            raise InputError("--address", address, "only the ray backend takes an address")
        return _local_backend(workers)
    if name == "ray":
        return _ray_backend(workers, address)
    raise InputError("--backend", name, "expected local or ray")
