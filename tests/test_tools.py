"""The research tools' shared argument types (tools/ are scripts, not a package)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from arguments import node_budgets  # noqa: E402


def test_node_budgets_parse_a_comma_list():
    assert node_budgets("5000") == [5000]
    assert node_budgets("5000,20000") == [5000, 20000]


@pytest.mark.parametrize("bad", ["", "5000,", "5000,x", "1", "0,5000", "2.5"])
def test_bad_node_budgets_are_refused_with_the_value(bad):
    with pytest.raises(argparse.ArgumentTypeError, match="node budgets") as e:
        node_budgets(bad)
    assert repr(bad) in str(e.value)


def test_a_tool_reports_a_bad_budget_by_its_option():
    res = subprocess.run([sys.executable, str(ROOT / "tools" / "validate.py"), "--eval-nodes", "5000,x"],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2
    assert "--eval-nodes" in res.stderr and "'5000,x'" in res.stderr
