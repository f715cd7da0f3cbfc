"""The sessions of one role app, by viser client id, behind one lock.

Each role (teleop, studies, researcher) keeps one :class:`SessionRegistry`:
callbacks on viser's threads, the role's tick thread and ``close()`` all
read and change it at the same time, and a session's own state stays
behind the session's own lock.
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

S = TypeVar("S")


class SessionRegistry(Generic[S]):
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_client: dict[int, S] = {}

    def add(self, client_id: int, session: S) -> None:
        with self._lock:
            self._by_client[client_id] = session

    def pop(self, client_id: int) -> S | None:
        with self._lock:
            return self._by_client.pop(client_id, None)

    def get(self, client_id: int | None) -> S | None:
        if client_id is None:
            return None
        with self._lock:
            return self._by_client.get(client_id)

    def all(self) -> list[S]:
        with self._lock:
            return list(self._by_client.values())

    def drain(self) -> list[S]:
        """Remove and return every session (at shutdown: a disconnect arriving
        afterwards finds nothing left to save or close twice)."""
        with self._lock:
            sessions = list(self._by_client.values())
            self._by_client.clear()
        return sessions
