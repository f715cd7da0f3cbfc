"""The executor seam: where batches of independent planning jobs run.

Trainers and the evaluation hand a function and a list of jobs to an
:class:`Executor` and get the results back in order. :class:`LocalPool`
runs them on all cores in worker processes that receive the scenarios once
(at start-up) and keep their feature grids warm between batches;
:class:`SerialExecutor` runs them in this process (tests, one core). A
cluster engine only has to implement ``map`` and ``close``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Protocol

from planner.scenario import Scenario

_WORKER_SCENARIOS: dict[str, Scenario] = {}
_THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


def worker_scenario(sid: str) -> Scenario:
    """The scenario ``sid`` as installed in this worker (or this process)."""
    try:
        return _WORKER_SCENARIOS[sid]
    except KeyError:
        raise KeyError(f"scenario {sid!r} was not given to this executor") from None


def _install(scenarios: Sequence[Scenario]) -> None:
    _WORKER_SCENARIOS.clear()
    _WORKER_SCENARIOS.update({s.id: s for s in scenarios})


def _init_worker(scenarios: Sequence[Scenario]) -> None:
    # one thread per worker: the pool already uses every core, and idle
    # OpenMP/BLAS threads spinning in each worker would steal from the others
    import sys

    # Ctrl-C in a terminal reaches every process of the foreground group: the
    # parent alone reacts (it stops the run, keeps the last finished epoch and
    # shuts the pool down); a worker interrupted mid-job only printed a
    # traceback of its own. (Ignoring it in the parent while the pool spawns,
    # so that the workers inherit the ignore from the start, would drop a
    # Ctrl-C typed during the seconds a spawn takes.)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    _install(scenarios)
    _exit_with_parent(os.getppid())


def _exit_with_parent(parent: int, every: float = 0.5) -> None:
    """A worker whose parent died (kill -9, a crash) exits within ``every`` seconds.

    The pool's own shutdown needs a living parent; without this the workers of
    a killed training went on planning its queued jobs on every core, then sat
    idle for good, re-parented to init. A polling thread rather than Linux's
    PR_SET_PDEATHSIG: that fires when the *thread* that spawned the worker
    ends, and the pool spawns from whichever thread submits.
    """
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class Executor(Protocol):
    def map(self, fn: Callable, jobs: Iterable, progress: Callable[[int], None] | None = None) -> list: ...

    def close(self) -> None: ...


class SerialExecutor:
    """Runs jobs one after the other in this process."""

    workers = 1

    def __init__(self, scenarios: Sequence[Scenario]):
        _install(scenarios)

    def map(self, fn, jobs, progress=None) -> list:
        out = []
        for job in jobs:
            out.append(fn(job))
            if progress:
                progress(1)
        return out

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LocalPool:
    """A process pool over all cores; each worker holds the scenarios."""

    def __init__(self, scenarios: Sequence[Scenario], workers: int | None = None):
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        # spawn, not fork: the parent may hold torch and numba threads.
        ctx = mp.get_context("spawn")
        # inherited by the spawned workers (which spawn lazily, so this stays set)
        for k in _THREAD_ENV:
            os.environ.setdefault(k, "1")
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_init_worker,
                                         initargs=(list(scenarios),))
        _install(scenarios)

    def map(self, fn, jobs, progress=None) -> list:
        jobs = list(jobs)
        futures = [self._pool.submit(fn, job) for job in jobs]
        out = []
        for f in futures:
            out.append(f.result())
            if progress:
                progress(1)
        return out

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def make_executor(scenarios: Sequence[Scenario], workers: int | None = None) -> Executor:
    """A LocalPool over ``workers`` processes, or a SerialExecutor for one."""
    n = int(workers or os.cpu_count() or 1)
    return SerialExecutor(scenarios) if n <= 1 else LocalPool(scenarios, n)
