"""What viser's phone layout lacks, as a style sheet the server sends each page.

On a screen narrower than Mantine's ``xs`` breakpoint (36 em) viser shows its
controls in a bottom sheet, and a row of answer buttons (``add_button_group``,
the participant's 1-5 ratings) is Mantine's ``compact-xs`` size: 18 px high,
under half the usual 44 px touch target. viser does not expose the size, so
this sheet overrides it, matched on what viser 1.1.1 renders (Mantine's data
attributes); the phone browser test measures the buttons, so a viser update
that changes them fails there, not silently on phones. Nothing changes on a
wider screen.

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

PHONE_CSS = f"""<style>
@media (max-width: {PHONE_MAX_WIDTH}) {{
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
