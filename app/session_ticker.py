"""The fixed-rate loop that steps every client's session (robots, animations).

One thread per role app calls :func:`run_ticks`: it keeps the rate without
trying to catch up after a stall, never waits for a busy session (it is
stepped next tick) and keeps one broken session from stopping the others.
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable


def run_ticks(stop, clock: Callable[[], float], hz: float, sessions: Callable[[], list],
              step: Callable[[object, float], None], label: str) -> None:
    """Until ``stop`` is set, ``hz`` times a second call ``step(session, now)`` for
    every session of ``sessions()`` that is neither closed nor failed.

    A session is one with ``lock``, ``closed``, ``tick_failed`` and ``client``.
    """
    period = 1.0 / hz
    next_t = clock()
    while not stop.is_set():
        next_t += period
        delay = next_t - clock()
        if delay < -period:  # fell behind (a stall): do not try to catch up
            next_t = clock()
        elif delay > 0 and stop.wait(delay):
            break
        now = clock()
        for s in sessions():
            # Never wait: a session busy drawing a new scene (tens of ms for a
            # big map) must not hold up everyone else. It is stepped next tick.
            if not s.lock.acquire(blocking=False):
                continue
            try:
                if not (s.closed or s.tick_failed):
                    step(s, now)
            except Exception:
                # One broken session must not stop everyone else's.
                s.tick_failed = True
                print(f"{label}: tick failed for client {s.client.client_id}:", file=sys.stderr)
                traceback.print_exc()
            finally:
                s.lock.release()
