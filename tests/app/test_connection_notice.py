"""A page that has lost its server says so in words, and says nothing once it is back (a volunteer
mid-drive saw a frozen status line and three small red dots, a QA pass)."""

from __future__ import annotations

import pytest
from browser_support import APPEAR_MS, page  # noqa: F401  (the fixture)

from app.connection_notice import NOTICE_ID, NOTICE_TEXT
from app.server import GanrrtServer

VIEWPORTS = {"desktop": {"width": 1280, "height": 800}, "phone": {"width": 390, "height": 844}}


@pytest.mark.parametrize("screen", sorted(VIEWPORTS))
def test_a_lost_connection_is_said_until_the_server_is_back(page, tmp_path, screen):  # noqa: F811
    page.set_viewport_size(VIEWPORTS[screen])
    db = str(tmp_path / "n.db")
    srv = GanrrtServer(db, port=0, load_bundled=False, verbose=False)
    port, running = srv.port, [srv]
    try:
        page.goto(srv.url)
        page.get_by_role("button", name="Volunteer").wait_for(timeout=APPEAR_MS)
        notice = page.locator(f"#{NOTICE_ID}")
        notice.wait_for(state="attached", timeout=APPEAR_MS)
        page.wait_for_timeout(2500)  # longer than the notice waits: connected, it says nothing
        assert not notice.is_visible()

        running.pop().close()  # the server gone (a restart, a lost link)
        notice.wait_for(state="visible", timeout=30_000)
        assert notice.inner_text() == NOTICE_TEXT
        assert notice.get_attribute("role") == "alert"

        running.append(GanrrtServer(db, port=port, load_bundled=False, verbose=False))  # back where it was
        assert running[0].port == port
        notice.wait_for(state="hidden", timeout=APPEAR_MS)  # viser reconnects by itself
        page.get_by_role("button", name="Volunteer").wait_for(timeout=APPEAR_MS)
        assert page.locator(f"#{NOTICE_ID}").count() == 1  # the script run again kept the first
    finally:
        for server in running:
            server.close()
