"""Who may open the researcher page: the passphrase check and its rate limits.

:class:`SignInGate` checks a passphrase against the store's hash, refusing
without checking while a rate limit holds:

* per client: ``per_client`` wrong passphrases within ``window_s`` lock that
  client out until the oldest of them is ``window_s`` old (a successful
  sign-in clears the client's count);
* overall: ``overall`` wrong passphrases from anyone within ``window_s`` lock
  out the same way every client that has not signed in successfully within
  ``known_client_days``, so guessing from many addresses is slow too. A client
  that has (the researcher's own machine) is held only by its per-client limit:
  wrong guesses from a handful of other addresses cannot lock it out.

The operator's ``ganrrt researcher unlock`` ends both locks at once: it logs
an 'unlock' row, and only wrong passphrases after the latest one count (the
earlier ones stay in the log).

Every attempt, refused ones included, is logged in the store. Attempts are
serialised by one lock, so concurrent guesses cannot slip past a limit, and
each check costs one scrypt evaluation (about 50 ms).

:class:`ResumeTokens` lets a reload (or a second tab) continue a signed-in
session without the passphrase: at sign-in the browser gets a random token
in its localStorage, the server keeps only the token's SHA-256, in memory.
A token lasts while its session is used: it is dropped at sign-out, after
the idle timeout without a researcher action, when the server restarts, and
when the passphrase is set again (which ends the open pages' sessions too:
:meth:`ResumeTokens.outdated`).

A "client" is a string from :func:`app.attempt_limits.client_key`: the browser's network
address where viser lets us read it, else its connection id.
"""

from __future__ import annotations

import hashlib
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from app.attempt_limits import lockout_wait, wait_in_words
from storage.store import Store


@dataclass(frozen=True)
class SignInLimits:
    per_client: int = 5
    overall: int = 20
    window_s: float = 15 * 60.0
    known_client_days: float = 90.0
    """A client with a successful sign-in within this many days is not held by the overall limit."""

    def __post_init__(self):
        if self.per_client < 1 or self.overall < 1:
            raise ValueError("per_client and overall must be at least 1")
        if not self.window_s > 0:
            raise ValueError("window_s must be positive")
        if not self.known_client_days > 0:
            raise ValueError("known_client_days must be positive")


UNLOCK_HINT = " (the server's operator can run `ganrrt researcher unlock`)"


def _locked_for(wait: float, overall: float) -> str:
    """How long a lock lasts, in words, and who can end it where it is the overall lock."""
    return wait_in_words(wait) + (UNLOCK_HINT if overall > 0 else "")


@dataclass(frozen=True)
class SignInResult:
    ok: bool
    message: str
    retry_after: float = 0.0
    """Seconds until the next attempt is accepted (0 when it is now)."""


class SignInGate:
    def __init__(self, store: Store, limits: SignInLimits | None = None, clock: Callable[[], float] = time.time):
        self.store = store
        self.limits = limits or SignInLimits()
        self.clock = clock
        self._lock = threading.Lock()

    def _locks(self, client: str, now: float) -> tuple[float, float, int]:
        """(seconds of ``client``'s own lock, of the overall lock on it, wrong passphrases it has left
        before a lock); 0 s: none. A client known by a recent sign-in is not held by the overall one."""
        lim = self.limits
        since = now - lim.window_s
        own = self.store.researcher_failures(since, client)
        wait, left = lockout_wait(own, lim.per_client, lim.window_s, now), lim.per_client - len(own)
        if self._known(client, now):
            return wait, 0.0, left
        everyone = self.store.researcher_failures(since)
        return wait, lockout_wait(everyone, lim.overall, lim.window_s, now), min(left, lim.overall - len(everyone))

    def _known(self, client: str, now: float) -> bool:
        return self.store.researcher_signed_in_before(client, now - self.limits.known_client_days * 86400.0)

    def retry_after(self, client: str) -> float:
        """Seconds until ``client`` may try again (0: now)."""
        own, overall, _ = self._locks(client, self.clock())
        return max(own, overall)

    def attempt(self, client: str, name: str, passphrase: str) -> SignInResult:
        with self._lock:
            now = self.clock()
            if not self.store.researcher_passphrase_set():
                self.store.record_researcher_attempt(client, "unset", name, at=now)
                return SignInResult(False, "No researcher passphrase is set yet. On the server, run "
                                           "`ganrrt researcher set-passphrase` first.")
            own, overall, _ = self._locks(client, now)
            if (wait := max(own, overall)) > 0:
                self.store.record_researcher_attempt(client, "locked", name, at=now)
                return SignInResult(False, f"Too many wrong passphrases. Sign-in is locked; try again in "
                                           f"{_locked_for(wait, overall)}.", retry_after=wait)
            if self.store.verify_researcher_passphrase(passphrase):
                self.store.record_researcher_attempt(client, "ok", name, at=now)
                return SignInResult(True, "Signed in.")
            self.store.record_researcher_attempt(client, "wrong", name, at=now)
            own, overall, left = self._locks(client, now)
            if (wait := max(own, overall)) > 0:
                return SignInResult(False, f"Wrong passphrase. Too many wrong passphrases: sign-in is locked "
                                           f"for {_locked_for(wait, overall)}.", retry_after=wait)
            return SignInResult(False, f"Wrong passphrase ({left} more attempt{'s' if left != 1 else ''} before "
                                       f"sign-in is locked for a while). The attempt was logged.")


@dataclass
class _Token:
    name: str
    last_active: float
    passphrase_version: str | None
    kept: dict = field(default_factory=dict)
    """What the session's tabs keep for a reload (the Editor's unsaved draft); goes with the token."""


class ResumeTokens:
    """Signed-in sessions a reload can resume (see the module docstring). Thread-safe."""

    def __init__(self, store: Store, idle_timeout: float, clock: Callable[[], float] = time.monotonic):
        self.store = store
        self.idle_timeout = float(idle_timeout)
        self.clock = clock
        self._lock = threading.Lock()
        self._tokens: dict[str, _Token] = {}

    @staticmethod
    def digest(token: str) -> str:
        return hashlib.sha256(token.encode()).hexdigest()

    def issue(self, name: str) -> tuple[str, str]:
        """A new token for ``name``: (the token for the browser, its digest for the session)."""
        token = secrets.token_urlsafe(32)
        key = self.digest(token)
        with self._lock:
            self._tokens[key] = _Token(name, self.clock(), self.store.researcher_passphrase_version())
        return token, key

    def touch(self, key: str | None) -> None:
        """The session holding ``key`` did something: its token lives on from now."""
        with self._lock:
            tok = self._tokens.get(key) if key else None
            if tok is not None:
                tok.last_active = self.clock()

    def resume(self, token) -> tuple[str, str] | None:
        """(name, digest) for a token that is still good, else None (and a stale one is dropped)."""
        if not isinstance(token, str) or not token:
            return None
        key = self.digest(token)
        now = self.clock()
        version = self.store.researcher_passphrase_version()
        with self._lock:
            tok = self._tokens.get(key)
            if tok is None:
                return None
            if now - tok.last_active > self.idle_timeout or tok.passphrase_version != version:
                del self._tokens[key]
                return None
            tok.last_active = now
            return tok.name, key

    def outdated(self, key: str | None) -> bool:
        """Whether the passphrase was set again since the token ``key`` was issued (its
        session must end, not only its reloads)."""
        version = self.store.researcher_passphrase_version()
        with self._lock:
            tok = self._tokens.get(key) if key else None
            return tok is None or tok.passphrase_version != version

    def keep(self, key: str | None, what: str, value) -> None:
        """Keep ``value`` under ``what`` for the session holding ``key`` (``None`` forgets it): a
        reload or a second tab of the session gets it back; signing out, the idle timeout, a new
        passphrase and a server restart forget it with the token."""
        with self._lock:
            tok = self._tokens.get(key) if key else None
            if tok is None:
                return
            if value is None:
                tok.kept.pop(what, None)
            else:
                tok.kept[what] = value

    def kept(self, key: str | None, what: str):
        with self._lock:
            tok = self._tokens.get(key) if key else None
            return tok.kept.get(what) if tok is not None else None

    def revoke(self, key: str | None) -> None:
        with self._lock:
            self._tokens.pop(key, None)

    def purge(self) -> None:
        """Forget tokens idle for longer than the timeout."""
        now = self.clock()
        with self._lock:
            for key in [k for k, t in self._tokens.items() if now - t.last_active > self.idle_timeout]:
                del self._tokens[key]

    def __len__(self) -> int:
        with self._lock:
            return len(self._tokens)
