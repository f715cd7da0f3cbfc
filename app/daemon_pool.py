"""A few worker threads that do not keep a stopping process alive.

A study's creation plans for seconds to hours (its node budget) and can stop only between two paths
(``app.study_creations``). On a ``concurrent.futures.ThreadPoolExecutor`` the interpreter joins
every worker as it exits, so a ``ganrrt serve`` stopped by Ctrl+C or SIGTERM during a creation at
1,000,000 nodes printed "Server stopped" and then waited out the plan (minutes; a QA pass). Such
work stores nothing until it has finished (one transaction at its end, refused by a closed store),
so the process may end under it: these threads are daemon threads, which the exit does not wait for.
"""

from __future__ import annotations

import queue
import threading
import traceback
from collections.abc import Callable


class DaemonPool:
    """``submit(fn)`` runs ``fn()`` on one of ``workers`` daemon threads, in submission order."""

    def __init__(self, workers: int, name: str) -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._closed = False
        self._threads = [threading.Thread(target=self._work, name=f"{name}_{k}", daemon=True) for k in range(workers)]
        for t in self._threads:
            t.start()

    def submit(self, fn: Callable[[], None]) -> None:
        with self._lock:
            if self._closed:
                raise RuntimeError("cannot submit work after shutdown")
            self._jobs.put(fn)

    def shutdown(self) -> None:
        """Drop the work not yet started and let each thread end after what it runs (not waited for)."""
        with self._lock:
            self._closed = True
            while True:
                try:
                    self._jobs.get_nowait()
                except queue.Empty:
                    break
            for _ in self._threads:
                self._jobs.put(None)

    def _work(self) -> None:
        while (fn := self._jobs.get()) is not None:
            try:
                fn()
            except Exception:  # the caller's own handler reports; this is a last resort
                traceback.print_exc()
