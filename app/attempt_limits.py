"""Rate limits on guessed secrets: who a client is, how long a lock lasts.

Two things in the app are guessed by typing: the researcher passphrase
(:mod:`app.researcher_auth`, whose failures are logged in the store) and a
study's join code (:class:`FailureWindow`, kept in memory: a restart clears
it). Both lock the same way, by :func:`lockout_wait`: ``n``
failures within a window lock a client until the oldest of them has left
the window.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import viser


def client_key(client: viser.ClientHandle) -> str:
    """The client's network address (``ip:...``), or ``client:<id>`` when it is unknown.

    viser 1.1.1 does not expose the address; it is read from the live
    websocket connection (private attributes, hence the fallback). Behind a
    reverse proxy every browser has the proxy's address: a per-client limit
    then counts all of them together.
    """
    try:
        conn = client._viser_server._websock_server._live_connections[client.client_id]  # noqa: SLF001
        host = conn.remote_address[0]
        if host:
            return f"ip:{host}"
    except (AttributeError, KeyError, IndexError, TypeError):
        pass
    return f"client:{client.client_id}"


def lockout_wait(failures: Sequence[float], limit: int, window_s: float, now: float) -> float:
    """Seconds until the next attempt is accepted (0: now), from the times
    (ascending) of the failures within the window: ``limit`` of them lock
    until the oldest of those ``limit`` is ``window_s`` old."""
    if len(failures) < limit:
        return 0.0
    return max(0.0, failures[-limit] + window_s - now)


def wait_in_words(seconds: float) -> str:
    """``'12 s'`` under a minute and a half, else whole minutes rounded up."""
    if seconds < 90:
        return f"{max(1, math.ceil(seconds))} s"
    return f"{math.ceil(seconds / 60)} minutes"


@dataclass(frozen=True)
class JoinLimits:
    """Wrong study codes a client may type: ``per_client`` within ``window_s``.

    No overall limit: one guesser must not lock every participant out. 20
    per 10 minutes keeps a guesser from ever finding one of the 36^6 codes
    (under 3000 guesses a day) and leaves room for a room of participants
    behind one address (a proxy) mistyping.
    """

    per_client: int = 20
    window_s: float = 10 * 60.0

    def __post_init__(self):
        if self.per_client < 1:
            raise ValueError(f"per_client must be at least 1, got {self.per_client!r}")
        if not self.window_s > 0:
            raise ValueError(f"window_s must be positive, got {self.window_s!r}")


class FailureWindow:
    """Failed attempts per client within a sliding window, in memory (thread-safe)."""

    def __init__(self, limits: JoinLimits | None = None, clock: Callable[[], float] = time.monotonic):
        self.limits = limits or JoinLimits()
        self.clock = clock
        self._lock = threading.Lock()
        self._failures: dict[str, deque[float]] = {}

    def _recent(self, client: str, now: float) -> deque[float]:
        times = self._failures.get(client)
        if times is None:
            return deque()
        while times and times[0] <= now - self.limits.window_s:
            times.popleft()
        if not times:
            del self._failures[client]  # a client that stopped failing costs no memory
        return times

    def retry_after(self, client: str) -> float:
        """Seconds until ``client`` may try again (0: now)."""
        with self._lock:
            now = self.clock()
            return lockout_wait(self._recent(client, now), self.limits.per_client, self.limits.window_s, now)

    def fail(self, client: str) -> float:
        """Count a failure of ``client``; returns the wait it now has (0: none)."""
        with self._lock:
            now = self.clock()
            times = self._recent(client, now)
            times.append(now)
            self._failures[client] = times
            return lockout_wait(times, self.limits.per_client, self.limits.window_s, now)

    def left(self, client: str) -> int:
        """Failures ``client`` may still have before it is locked."""
        with self._lock:
            return max(0, self.limits.per_client - len(self._recent(client, self.clock())))
