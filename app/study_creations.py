"""The studies being created from researcher pages, for every page of the server.

A study's creation plans every path it shows: seconds at the default budget, hours at the largest.
Its page's own widgets said how far it was, so a page reloaded meanwhile showed an empty form and
an enabled Create button (a second click stored a second, identical study), and nothing could stop
it but a restart (a QA pass). :class:`StudyCreations` keeps each running creation's name, who
started it and how far it is, for any Studies tab built meanwhile; refuses a second creation of
the same name while the first runs; and carries a stop request to the creation, which ends after the
path being planned (:meth:`StudyCreations.checkpoint`, called from the creation's progress).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field


class CreationStopped(Exception):
    """A creation stopped on request (its researcher's, or the server's as it stops)."""


@dataclass
class Creation:
    name: str
    by: str
    started: float = field(default_factory=time.time)
    progress: str = "starting"
    stop: threading.Event = field(default_factory=threading.Event)


class StudyCreations:
    """Thread-safe registry of the creations under way."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._running: dict[int, Creation] = {}
        self._next = 0
        self.closing = threading.Event()

    def begin(self, name: str, by: str) -> tuple[int, Creation] | None:
        """Register a creation of ``name``; None when one of that name runs already."""
        with self._lock:
            if any(c.name == name for c in self._running.values()):
                return None
            self._next += 1
            c = Creation(name, by)
            self._running[self._next] = c
            return self._next, c

    def checkpoint(self, key: int, progress: str) -> None:
        """Record how far creation ``key`` is; raise :class:`CreationStopped` if it is to stop."""
        with self._lock:
            c = self._running.get(key)
        if c is None:
            return
        c.progress = progress
        if c.stop.is_set() or self.closing.is_set():
            raise CreationStopped()

    def end(self, key: int) -> None:
        with self._lock:
            self._running.pop(key, None)

    def running_items(self) -> list[tuple[int, Creation]]:
        with self._lock:
            return list(self._running.items())

    def stop(self, key: int) -> None:
        """Ask creation ``key`` to stop after the path it plans."""
        with self._lock:
            c = self._running.get(key)
        if c is not None:
            c.stop.set()

    def close(self) -> None:
        """The server stops: every creation ends after the path it plans (nothing stored)."""
        self.closing.set()
