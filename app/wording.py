"""Wording shared by the pages and the command line (no viser here)."""

from __future__ import annotations


def count_of(n: int, noun: str, plural: str | None = None) -> str:
    """``1 demo``, ``2 demos``; ``plural`` where it is not noun + s (``people``)."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"
