"""A page whose connection to the server is lost says so, in words, until it is back.

viser 1.1.1 dims the panel and swaps the small cloud by the page's name for three red dots, and a
volunteer mid-drive or a participant mid-path saw their status line frozen ("Recording: 23 s")
with nothing saying the server could not be reached (a QA pass over a stalling link; noticed
before on a server restart). viser keeps its websocket in a web worker, out of a page script's
reach, so the script :func:`install` runs once in each page watches what viser shows instead: the
connected cloud (``svg.tabler-icon-cloud-check``, pinned viser) gone for ``LOST_AFTER_MS`` after
it was once there shows a banner across the top, an ARIA alert, gone again once it is back (viser
reconnects by itself; the app then says what was kept: a volunteer's drive, a study's place).
"""

from __future__ import annotations

from app.page_style import run_page_script

NOTICE_ID = "connection-lost"
LOST_AFTER_MS = 1500
"""How long the connected mark must be gone before the banner shows: a blink of viser's fade
between its states, or a redraw, is not a lost connection."""
NOTICE_TEXT = "Connection to the server lost. The page reconnects by itself as soon as it can."
"""(No word of the app's name here: a participant's page names no planner, and the study tests
check that nothing sent to it spells "gan" or "rrt".)"""

NOTICE_JS = """
(function () {
  if (window.__linkNotice) return;
  window.__linkNotice = true;
  const note = document.createElement('div');
  note.id = '__ID__';
  note.setAttribute('role', 'alert');
  note.style.cssText = 'position:fixed;top:0;left:0;right:0;z-index:2147483000;display:none;' +
    'padding:10px 16px;background:#c92a2a;color:#ffffff;font:600 15px/1.4 system-ui,sans-serif;' +
    'text-align:center;box-shadow:0 2px 6px rgba(0,0,0,0.3);';
  document.body.appendChild(note);
  let seen = false, goneSince = null;
  setInterval(function () {
    const connected = document.querySelector('svg.tabler-icon-cloud-check') !== null;
    const now = performance.now();
    if (connected) { seen = true; goneSince = null; }
    else if (seen && goneSince === null) { goneSince = now; }
    const lost = goneSince !== null && now - goneSince >= __AFTER__;
    if (lost && note.style.display === 'none') {
      note.textContent = '__TEXT__';  // set as it shows, so that a screen reader announces it
      note.style.display = 'block';
    } else if (!lost && note.style.display !== 'none') {
      note.style.display = 'none';
      note.textContent = '';
    }
  }, 250);
})();
""".replace("__ID__", NOTICE_ID).replace("__AFTER__", str(LOST_AFTER_MS)).replace("__TEXT__", NOTICE_TEXT)


def install(client) -> None:
    """Run the script in ``client``'s page (a page reconnected by viser runs it again: it keeps
    the first)."""
    run_page_script(client, NOTICE_JS)
