"""viser's message buffers are woken on their event loop's thread only (app/viser_wakeups.py).

viser 1.1.1 set an asyncio.Event from the pushing thread; a soak run met "deque mutated during
iteration" once in 400 visits, leaving a researcher's page half-built."""

from __future__ import annotations

import asyncio
import threading

from viser._messages import RunJavascriptMessage
from viser.infra._async_message_buffer import AsyncMessageBuffer

from app import viser_wakeups


def test_a_message_pushed_from_another_thread_wakes_the_page_from_the_loop_thread(monkeypatch):
    viser_wakeups.install()
    loop = asyncio.new_event_loop()
    runner = threading.Thread(target=loop.run_forever, daemon=True)
    runner.start()
    sets, real = [], asyncio.Event.set

    def spy(event):
        sets.append(threading.get_ident())
        real(event)

    monkeypatch.setattr(asyncio.Event, "set", spy)
    try:
        buf = AsyncMessageBuffer(loop, persistent_messages=False)
        started = threading.Event()

        async def consumer():
            started.set()
            await buf.message_event.wait()
            return True

        woke = asyncio.run_coroutine_threadsafe(asyncio.wait_for(consumer(), 10), loop)
        assert started.wait(10)
        buf.push(RunJavascriptMessage(source="1"))  # from this, another thread: as a page's worker does
        assert woke.result(10) is True
        assert sets and set(sets) == {runner.ident}, "set() ran on a thread other than the loop's"
        # the loop gone (a stopped server), a push is still taken without an error
        loop.call_soon_threadsafe(loop.stop)
        runner.join(10)
        loop.close()
        buf.push(RunJavascriptMessage(source="2"))
    finally:
        if loop.is_running():
            loop.call_soon_threadsafe(loop.stop)
