"""What viser's layout lacks, as a style sheet the server sends each page: long words that wrap,
and answer buttons a finger can hit on a phone.

**Long words.** A word wider than the panel (an id typed far past the 64 characters allowed,
quoted in the Editor's problem; a volunteer field; a file name) ran past the panel's edge, the
rest of its line out of sight, and the panel scrolled sideways. Paragraphs and list items break
such a word where they must (``overflow-wrap: anywhere``); tables keep their own layout (the
researcher's metrics tables are split to fit instead, and a browser test checks that they do).

**Phones.** On a screen narrower than Mantine's ``xs`` breakpoint (36 em) viser shows its
controls in a bottom sheet, and a row of answer buttons (``add_button_group``,
the participant's 1-5 ratings) is Mantine's ``compact-xs`` size: 18 px high,
under half the usual 44 px touch target, and five share what the label to
their left leaves (about 22 px each). viser exposes neither, so this sheet
makes them 44 px high and puts such a row's label above its buttons (about
41 px wide each), matched on what viser 1.1.1 renders (Mantine's classes and
data attributes); the phone browser test measures the buttons, so a viser
update that changes them fails there, not silently on phones. Nothing changes
on a wider screen.

Not done, on purpose: widening viser's sheet (a fixed 20 em against the right
edge, 124 px of a 390 px phone unused). Overriding its width moved Mantine's
dropdowns, which place themselves by the sheet's own layout: on a touch phone
a question's option list opened below and beside the screen and could not be
answered (the phone browser test opens one with touch).
"""

from __future__ import annotations

import viser

PHONE_MAX_WIDTH = "36em"
"""Mantine's ``xs`` breakpoint, below which viser shows the bottom sheet."""

TOUCH_HEIGHT = "44px"
"""The usual smallest touch target."""

ROW_BUTTON = ".mantine-Button-root[data-size='compact-xs'][data-variant='outline']"
ROW = f".mantine-Flex-root:has(> div > .mantine-Flex-root > {ROW_BUTTON})"
"""A labelled row of answer buttons: viser's label box, then the buttons."""

FOLDER_HEADER = ".mantine-Paper-root > .mantine-Paper-root[role='button']"
"""A folder's header, which app/accessible_names.py makes a keyboard button: Tab reached it, and
nothing showed it had the focus (its outline none; a QA pass)."""
DIMMED = "rgb(73, 80, 87)"
"""Mantine's "dimmed" grey, in which viser writes every control's label ("Study code", "Your answer",
"Letter keys drive the robot"): its (134, 142, 150) has 3.3:1 on the white panel, under WCAG AA's 4.5:1
for text of this size (13 px; a QA pass); Mantine's gray 7, this one, has 8.3:1 (read in chromium)."""
FOCUS_RING = "rgb(37, 108, 231)"
"""Mantine's focus ring on viser's buttons, given to the folder headers too."""

PAGE_CSS = f"""<style>
:root[data-mantine-color-scheme='light'] {{ --mantine-color-dimmed: {DIMMED}; }}
p, li {{ overflow-wrap: anywhere; }}
{FOLDER_HEADER}:focus-visible {{ outline: 2px solid {FOCUS_RING}; outline-offset: 1px; }}
@media (max-width: {PHONE_MAX_WIDTH}) {{
  {ROW_BUTTON} {{
    --button-height: {TOUCH_HEIGHT} !important;
    --button-fz: var(--mantine-font-size-md) !important;
  }}
  {ROW} {{ flex-direction: column; align-items: stretch !important; }}
  {ROW} > div:first-child {{ width: auto !important; }}
}}
</style>"""


def add_page_style(gui: viser.GuiApi) -> viser.GuiHtmlHandle:
    """The style sheet, as an (empty-looking) element at the end of the panel; it lasts
    while the page is open, whichever role the page takes."""
    return gui.add_html(PAGE_CSS, order=1e9)


def run_page_script(client, source: str) -> bool:
    """Run the JavaScript ``source`` in ``client``'s page (once per page load: a reload is a new
    client), through viser's private message (pinned viser==1.1.1); False where it could not be
    sent, and the page works as viser made it (the scripts only add to it)."""
    try:
        from viser import _messages

        client._websock_connection.queue_message(_messages.RunJavascriptMessage(source=source))  # noqa: SLF001
        return True
    except Exception:
        return False
