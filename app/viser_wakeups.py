"""viser's message buffer woken from the event loop's own thread only.

viser 1.1.1's ``AsyncMessageBuffer.push`` (every message to a page: a GUI change, a robot's pose)
calls ``asyncio.Event.set()`` on its ``message_event`` from whichever thread pushes, then again
through ``loop.call_soon_threadsafe``. The app pushes from worker and tick threads, and
``asyncio.Event`` is not thread-safe: ``set()`` walks its waiters while the loop may be adding or
removing one. A soak run of 400 visits met it once ("RuntimeError: deque mutated during
iteration" in a researcher's sign-in; the page was left half-built, a QA pass); in a volunteer's
tick it would stop their robot until a reload.

:func:`install` gives every buffer an event whose ``set()`` called from another thread only asks
the loop to set it (``call_soon_threadsafe``, which viser's own second call does as well). The
direct call was there so that synchronous code could read the event at once; nothing in viser
1.1.1 reads it outside the loop (its one consumer awaits it there), so the page sees no change
but the race's absence.
"""

from __future__ import annotations

import asyncio

from viser.infra import _async_message_buffer as _buffer_module

_installed = False


class LoopOwnedEvent(asyncio.Event):
    """An ``asyncio.Event`` that is set on its loop's thread, whoever calls ``set()``."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self._owner = loop

    def set(self) -> None:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is self._owner:
            super().set()
            return
        try:
            self._owner.call_soon_threadsafe(super().set)
        except RuntimeError:
            pass  # the loop has closed (the server stopped): nobody waits any more


def install() -> None:
    """Every ``AsyncMessageBuffer`` made from now on wakes its consumer so (idempotent)."""
    global _installed
    if _installed:
        return
    cls = _buffer_module.AsyncMessageBuffer
    made = cls.__init__

    def __init__(self, *args, **kwargs) -> None:
        made(self, *args, **kwargs)
        self.message_event = LoopOwnedEvent(self.event_loop)

    cls.__init__ = __init__
    _installed = True
