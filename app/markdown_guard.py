"""Markdown that cannot carry HTML, images or links into anyone's page.

viser 1.1.1 renders a markdown element's raw HTML as HTML, script included,
and fetches the images it names. Text from outside reaches the pages' markdown:
a demonstration's volunteer field or a reason in an imported dataset, the name
a researcher signs in with, an uploaded map's file names, a map YAML's values
quoted in an error. A QA pass ran a script that way in a signed-in
researcher's page (an ``<iframe srcdoc>`` read the sign-in token from
localStorage) and made the page fetch an image from another machine (the app
is to work offline and send nothing out).

The pages' own markdown uses no HTML, no images and no links, so every
markdown string sent to a browser goes through :func:`neutralise`, installed
once under viser's markdown handling (:func:`install`): whatever text gets in,
it is shown as text. :func:`text` is for putting outside text into markdown
where its emphasis or table syntax would change the page's own (``__bold__``
from a volunteer id).
"""

from __future__ import annotations

import re

import viser._gui_handles as _viser_gui_handles

_TAG_START = re.compile(r"<(?=[A-Za-z/!?])")
"""The start of an HTML tag, closing tag, comment or declaration."""
_LINK_OPEN = re.compile(r"\]\(")
"""``[text](url)`` and ``![alt](url)``: a link or an image, fetched or followed."""
_REFERENCE = re.compile(r"(?m)^( {0,3})\[")
"""A line's opening ``[``: where a link reference definition (``[r]: //host/x.png``) begins, which
``![a][r]`` and ``[a][r]`` elsewhere then use as an image or link without any ``](`` (a security
review)."""
_AUTOLINK = re.compile(r"(?i)\b(?:www(?=\.)|(?:https?|ftp|file|mailto|javascript|data)(?=:))|(?=@)")
"""Where GFM begins a link by itself (``www.x.org``, ``http://...``, ``a@b.org``). It finds them
in the text after entities and escapes are decoded, so only a character in the text breaks them."""
WORD_JOINER = "\u2060"
"""Zero-width and unbreakable: the text reads and wraps as typed, and is no longer a link."""


def neutralise(markdown: str) -> str:
    """``markdown`` with every HTML tag, link and image shown as the text it was typed as
    (an entity where the syntax begins; a word joiner inside what would be a bare link)."""
    markdown = _TAG_START.sub("&lt;", markdown)
    markdown = _LINK_OPEN.sub("]&#40;", markdown)
    markdown = _REFERENCE.sub(r"\1&#91;", markdown)
    return _AUTOLINK.sub(lambda m: m.group(0) + WORD_JOINER, markdown)


_MARKUP = re.compile(r"([\\`*_{}\[\]()#+!|~])")
"""Markdown's punctuation, less ``<`` and ``>``: :func:`neutralise` shows those as typed."""


def text(value) -> str:
    """Outside text for inside markdown (a table cell, a bold name): one line, every
    character that means something to markdown escaped, so it shows as typed."""
    return _MARKUP.sub(r"\\\1", " ".join(str(value).split()).replace("&", "&amp;"))


_installed = False


def install() -> None:
    """Route every markdown element's content through :func:`neutralise` (idempotent).
    viser's content setter calls its module's ``_parse_markdown`` (images made into
    data URLs) by name; the guard runs before it."""
    global _installed
    if _installed:
        return
    parse = _viser_gui_handles._parse_markdown

    def guarded(markdown: str, image_root):
        return parse(neutralise(markdown), image_root)

    _viser_gui_handles._parse_markdown = guarded
    _installed = True
