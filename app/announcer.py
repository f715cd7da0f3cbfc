"""What a screen reader is told as it happens: a path starting, answering opening, the robot
blocked, recording or at the goal.

viser 1.1.1's markdown has no live region, so a screen reader said nothing when a participant's
path began or when a volunteer's robot was blocked: the words changed on the page unannounced.
The script :func:`install` runs once in each page adds one ARIA live region (``role=status``,
polite: read after what is being read), outside viser's React tree so that it stays as viser
redraws the panel (a screen reader announces a change to a region it already knows, not a
region that appears with its text); :meth:`Announcer.say` sets its words.

The words are short ones of their own, not the status line's: the line stays on the page to be
read at leisure, the announcement says what just happened; and the same words twice on a page
(in sight and in the region) would make a search of the page, or a test's, find both.
"""

from __future__ import annotations

import json
import re

from app.page_style import run_page_script

LIVE_REGION_ID = "live-status"
"""(No word of the app's name in it, nor in the script: a participant's page names no planner,
and the study tests check that nothing sent to it spells "gan" or "rrt".)"""

ANNOUNCE_JS = """
(function () {
  if (window.__liveSay) return;
  const live = document.createElement('div');
  live.id = '__ID__';
  live.setAttribute('role', 'status');
  live.setAttribute('aria-live', 'polite');
  live.setAttribute('aria-atomic', 'true');
  // on the page for assistive technology, out of sight
  live.style.cssText = 'position:absolute;left:-10000px;top:auto;width:1px;height:1px;overflow:hidden;';
  document.body.appendChild(live);
  window.__liveSay = function (text) { live.textContent = text; };
})();
""".replace("__ID__", LIVE_REGION_ID)


def install(client) -> None:
    """Add the live region to ``client``'s page (once per page load)."""
    run_page_script(client, ANNOUNCE_JS)


def spoken(markdown: str) -> str:
    """Words without their markdown marks (``**Blocked:**`` -> ``Blocked:``)."""
    return re.sub(r"[*_`#]+", "", markdown).strip()


class Announcer:
    """One page's announcements."""

    def __init__(self, client) -> None:
        self.client = client
        self.last = ""

    def say(self, text: str) -> None:
        """Announce ``text``, unless it is what was said last (a status set again unchanged is
        not news)."""
        if not text or text == self.last:
            return
        self.last = text
        run_page_script(self.client, f"window.__liveSay && window.__liveSay({json.dumps(text)});")
