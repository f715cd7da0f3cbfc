"""Rate limits on guessed secrets: who a client is, how long a lock lasts.

Two things in the app are guessed by typing: the researcher passphrase
(:mod:`app.researcher_auth`, whose failures are logged in the store) and a
study's join code (:class:`FailureWindow`, kept in memory: a restart clears
it). Both lock the same way, by :func:`lockout_wait`: ``n``
failures within a window lock a client until the oldest of them has left
the window.

Who a client is: its network address (:func:`client_key`). Behind a reverse
proxy every browser arrives from the proxy's address, so ``ganrrt serve
--trusted-proxy ADDR`` names the proxies whose ``X-Forwarded-For`` header is
believed (:class:`ClientKeys`); from any other peer the header is ignored,
since a browser can send one of its own.
"""

from __future__ import annotations

import ipaddress
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import viser


def client_key(client: viser.ClientHandle) -> str:
    """The client's network address (``ip:...``), or ``client:<id>`` when it is unknown.

    Behind a reverse proxy that is the proxy's address for every browser: a
    per-client limit then counts all of them together (unless the proxy is
    trusted, :class:`ClientKeys`).
    """
    return _DIRECT(client)


def _peer_and_forwarded(client: viser.ClientHandle) -> tuple[str | None, str | None]:
    """(the websocket peer's host, the X-Forwarded-For header of its handshake).

    viser 1.1.1 exposes neither; both are read from the live websocket
    connection (private attributes, hence the fallback to (None, None)).
    """
    try:
        conn = client._viser_server._websock_server._live_connections[client.client_id]  # noqa: SLF001
        host = conn.remote_address[0] or None
    except (AttributeError, KeyError, IndexError, TypeError):
        return None, None
    try:
        # several X-Forwarded-For headers are one comma-separated list (RFC 9110, 5.3)
        forwarded = ", ".join(conn.request.headers.get_all("X-Forwarded-For")) or None
    except AttributeError:
        forwarded = None
    return host, forwarded


def trusted_networks(values: Iterable[str], what: str = "--trusted-proxy: ") -> tuple:
    """The networks of ``values`` (addresses like ``127.0.0.1`` or networks like ``10.0.0.0/8``)."""
    out = []
    for v in values:
        try:
            out.append(ipaddress.ip_network(str(v).strip(), strict=False))
        except ValueError:
            raise ValueError(f"{what}{v!r} is not an IP address or network "
                             "(for example 127.0.0.1, ::1 or 10.0.0.0/8)") from None
    return tuple(out)


def _ip(text: str):
    try:
        ip = ipaddress.ip_address(text.strip().strip("[]"))
    except ValueError:
        return None
    if ip.version == 6 and ip.ipv4_mapped is not None:
        return ip.ipv4_mapped  # a dual-stack socket's view of an IPv4 peer
    return ip


def _is_trusted(text: str, trusted: Sequence) -> bool:
    ip = _ip(text)
    return ip is not None and any(ip in net for net in trusted if ip.version == net.version)


def client_address(peer: str, forwarded_for: str | None, trusted: Sequence) -> str:
    """The address a request came from, given its peer and X-Forwarded-For.

    Only a trusted peer's header is read; from its right end (the entry the
    trusted proxy itself added) leftwards, the first address that is not a
    trusted proxy is the client (entries further left could be anything the
    browser sent). When every entry is a trusted proxy, the leftmost is taken.
    """
    if not forwarded_for or not _is_trusted(peer, trusted):
        return peer
    hops = [h.strip() for h in forwarded_for.split(",") if h.strip()]
    for hop in reversed(hops):
        if not _is_trusted(hop, trusted):
            return hop
    return hops[0] if hops else peer


class ClientKeys:
    """``client -> key`` like :func:`client_key`, believing the
    X-Forwarded-For header of the ``trusted_proxies`` (addresses or networks)."""

    def __init__(self, trusted_proxies: Iterable[str] = ()):
        self.trusted = trusted_networks(trusted_proxies)

    def __call__(self, client: viser.ClientHandle) -> str:
        peer, forwarded = _peer_and_forwarded(client)
        if not peer:
            return f"client:{client.client_id}"
        return f"ip:{client_address(peer, forwarded, self.trusted)}"


_DIRECT = ClientKeys()
"""No proxy trusted: the peer's own address (what :func:`client_key` returns)."""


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


class Failed(NamedTuple):
    """What one more failure left a client with."""

    wait: float
    """Seconds until it may try again (0: now)."""
    left: int
    """Failures it may still have before it is locked."""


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

    def fail(self, client: str) -> Failed:
        """Count a failure of ``client``; returns the wait it now has and the tries it has left,
        both read under the lock that counted it (two reads would race a concurrent failure)."""
        with self._lock:
            now = self.clock()
            times = self._recent(client, now)
            times.append(now)
            self._failures[client] = times
            return Failed(wait=lockout_wait(times, self.limits.per_client, self.limits.window_s, now),
                          left=max(0, self.limits.per_client - len(times)))

    def left(self, client: str) -> int:
        """Failures ``client`` may still have before it is locked."""
        with self._lock:
            return max(0, self.limits.per_client - len(self._recent(client, self.clock())))
