"""What viser's phone layout lacks, as a style sheet the server sends each page.

On a screen narrower than Mantine's ``xs`` breakpoint (36 em) viser shows
its controls in a bottom sheet fixed at 20 em wide against the right edge
(on a 390 px phone, 124 px of the width stay unused and the researcher's
tables overflow), and a row of answer buttons (``add_button_group``) is
Mantine's ``compact-xs`` size: 18 px high, under half the usual 44 px touch
target. viser exposes neither, so this sheet overrides them, matched on
what viser 1.1.1 renders (its inline styles and Mantine's data attributes);
the browser tests measure both, so a viser update that changes them fails
there, not silently on phones. Nothing changes on a wider screen.
"""

from __future__ import annotations

import viser

PHONE_MAX_WIDTH = "36em"
"""Mantine's ``xs`` breakpoint, below which viser shows the bottom sheet."""

TOUCH_HEIGHT = "44px"
"""44 px: the usual smallest touch target."""

SHEET = "div[style*='position: fixed'][style*='width: 20em']"

PHONE_CSS = f"""<style>
@media (max-width: {PHONE_MAX_WIDTH}) {{
  {SHEET} {{ width: 100% !important; }}
  {SHEET} div[style*='width: 20em'] {{ width: 100% !important; }}
  .mantine-Button-root[data-size='compact-xs'][data-variant='outline'] {{
    --button-height: {TOUCH_HEIGHT} !important;
    --button-fz: var(--mantine-font-size-md) !important;
  }}
}}
</style>"""


def add_phone_layout(gui: viser.GuiApi) -> viser.GuiHtmlHandle:
    """The style sheet, as an (empty-looking) element at the end of the panel; it lasts
    while the page is open, whichever role the page takes."""
    return gui.add_html(PHONE_CSS, order=1e9)
