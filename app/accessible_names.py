"""Accessible names for the controls viser leaves without one.

viser 1.1.1 labels a control with a ``<label for=UUID>`` in its row, but a text
input's ``<input>`` carries another id, and a row of answer buttons
(``add_button_group``: the Likert rows) names each button only by its text, so a
screen reader announced "edit text" for the study code and "1", "2", ... for
every path's rating, without the path. This script, run once in each page
(:func:`install`, on connect), gives such an input its row's label as
``aria-label`` and each such button "ROW: TEXT" ("The first: 3"), again whenever
the page changes (viser builds and replaces controls as the server sends them).
Controls viser labels itself (number inputs, dropdowns, checkboxes) are left
as they are.

It names viser's icon buttons (its panel's configuration, its command list, a notice's close)
by their tooltips' words: a screen reader said "button" alone; and its progress bars "Progress".

A toggle's state: the study's Turing pick buttons showed the chosen path by a green colour and a
check icon, which a screen reader did not say; :func:`set_pressed` gives the page the labels of
such buttons with their state, kept as ``aria-pressed`` on each button of that label as viser
redraws them ("The second, toggle button, pressed").

:func:`focus_header` moves the focus to a folder's header once it is built: viser removes a
control with the panel part it stands in, so a participant's Next left the focus on the page and
the keyboard started from the top of the panel at each new question.

It also makes a folder's header a button the keyboard reaches: viser 1.1.1 opens
and closes a folder on a click of its header (a ``Paper`` holding the label and a
chevron icon), which Tab never reached, so a volunteer without a mouse could not
open "Your id" to type an id a researcher gave them. Each header gets
``tabindex=0``, ``role=button``, ``aria-expanded`` (from its chevron) and Enter or
Space to toggle it.
"""

from __future__ import annotations

import json

from app.page_style import run_page_script

NAMES_JS = """
(function () {
  if (window.__ganrrtNames) return;
  window.__ganrrtNames = true;
  function setName(el, name) {
    if (el.getAttribute('aria-label') !== name) el.setAttribute('aria-label', name);
  }
  function folderHeaders() {
    document.querySelectorAll('.mantine-Paper-root > .mantine-Paper-root').forEach(function (header) {
      const chevron = header.querySelector(':scope > svg.tabler-icon-chevron-down, :scope > svg.tabler-icon-chevron-up');
      if (!chevron || chevron.style.display === 'none') return;  // not a folder header, or an empty folder
      if (header.getAttribute('tabindex') !== '0') header.setAttribute('tabindex', '0');
      if (header.getAttribute('role') !== 'button') header.setAttribute('role', 'button');
      const open = String(chevron.classList.contains('tabler-icon-chevron-up'));
      if (header.getAttribute('aria-expanded') !== open) header.setAttribute('aria-expanded', open);
      if (!header.__ganrrtKeys) {
        header.__ganrrtKeys = true;
        header.addEventListener('keydown', function (e) {
          if (e.key === 'Enter' || e.key === ' ') { e.preventDefault(); header.click(); }
        });
      }
    });
  }
  // viser's icon buttons, named by their tooltips' words (read as "button" alone: a QA pass)
  const ICONS = {'tabler-icon-adjustments': 'Configuration and diagnostics', 'tabler-icon-arrow-back': 'Return to the controls',
                 'tabler-icon-list-search': 'Commands'};
  function iconButtons() {
    document.querySelectorAll('button.mantine-ActionIcon-root, button.mantine-Notification-closeButton').forEach(function (b) {
      if (b.textContent.trim()) return;
      if (b.classList.contains('mantine-Notification-closeButton')) { setName(b, 'Close this notice'); return; }
      const icon = b.querySelector('svg');
      const cls = icon ? (icon.getAttribute('class') || '') : '';
      for (const k in ICONS) { if (cls.indexOf(k) >= 0) { setName(b, ICONS[k]); return; } }
    });
  }
  // labels of toggle buttons -> pressed (set_pressed); other buttons carry no aria-pressed
  let pressed = {};
  window.__setPressed = function (states) { pressed = states; nameAll(); };
  function toggles() {
    document.querySelectorAll('button').forEach(function (b) {
      const text = b.textContent.trim();
      if (Object.prototype.hasOwnProperty.call(pressed, text)) {
        const v = String(pressed[text]);
        if (b.getAttribute('aria-pressed') !== v) b.setAttribute('aria-pressed', v);
      } else if (b.hasAttribute('aria-pressed')) {
        b.removeAttribute('aria-pressed');
      }
    });
  }
  // focus_header: a replaced panel part left the focus on the page's body (a new question: the
  // keyboard started again from the top); the new part's header takes it, once it is built
  window.__focusHeader = function (text) {
    // (the control focused now, an old Next, is removed only as viser redraws: waited for)
    const before = document.activeElement;
    let tries = 0, held = 0;
    (function look() {
      const active = document.activeElement;
      const header = Array.from(document.querySelectorAll('.mantine-Paper-root > .mantine-Paper-root[tabindex="0"]'))
        .find(function (h) { return h.isConnected && h.textContent.trim() === text; });
      if (header && active === header) { if (++held >= 3) return; }  // stayed: viser's redraw is over
      else if (header && (!active || active === document.body)) { header.focus(); held = 0; }
      else if (active && active !== document.body && active !== before && active !== header) return;  // moved on: left
      if (++tries < 100) setTimeout(look, 100);  // 10 s: a map step can take seconds to draw
    })();
  };
  function nameAll() {
    folderHeaders();
    toggles();
    iconButtons();
    // viser's progress bar had no name: read as "progress bar, 40%" with nothing saying of what;
    // the words beside it (the study's "Question 3 of 19") say the rest
    document.querySelectorAll('[role=progressbar]').forEach(function (bar) { setName(bar, 'Progress'); });
    document.querySelectorAll('p > label[for]').forEach(function (label) {
      const own = document.getElementById(label.htmlFor);
      if (own && (own.tagName === 'INPUT' || own.tagName === 'TEXTAREA')) return;  // labelled already
      const text = label.textContent.trim();
      const row = label.parentElement.parentElement && label.parentElement.parentElement.parentElement;
      if (!text || !row) return;
      row.querySelectorAll('input:not([type=checkbox]), textarea').forEach(function (input) {
        setName(input, text);
      });
      row.querySelectorAll('button').forEach(function (button) {
        setName(button, text + ': ' + button.textContent.trim());
      });
    });
  }
  let queued = false;
  new MutationObserver(function () {
    if (queued) return;
    queued = true;
    requestAnimationFrame(function () { queued = false; nameAll(); });
  }).observe(document.body, {childList: true, subtree: true, characterData: true});
  nameAll();
})();
"""


def install(client) -> None:
    """Run the naming script in ``client``'s page; where it cannot be sent the controls keep
    viser's names (nothing else depends on this)."""
    run_page_script(client, NAMES_JS)


def set_pressed(client, states: dict[str, bool]) -> None:
    """Tell ``client``'s page which toggle buttons (by their label) are pressed: ``{}`` where the
    page shows none. Kept in the page, so buttons built after it get theirs too."""
    run_page_script(client, f"window.__setPressed && window.__setPressed({json.dumps(states)});")


def focus_header(client, title: str) -> None:
    """Move ``client``'s focus to the folder headed ``title`` as soon as it is built, if the focus
    is on no control then (a removed button leaves it on the page); a focus elsewhere is left."""
    run_page_script(client, f"window.__focusHeader && window.__focusHeader({json.dumps(title)});")
