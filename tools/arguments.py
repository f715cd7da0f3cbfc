"""Argument types the tools share (each tool is a script run from the repository root)."""

from __future__ import annotations

import argparse


def node_budgets(text: str) -> list[int]:
    """``"5000,20000"`` -> ``[5000, 20000]``: RRT node budgets, at least 2 each."""
    try:
        budgets = [int(x) for x in text.split(",")]
    except ValueError:
        budgets = []
    if not budgets or any(b < 2 for b in budgets):
        raise argparse.ArgumentTypeError(
            f"node budgets are whole numbers of at least 2 separated by commas, e.g. 5000,20000; got {text!r}")
    return budgets
