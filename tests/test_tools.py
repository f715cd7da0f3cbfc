"""The research tools (tools/ are scripts, not a package): their shared argument
types, and what `tools/results.py --reuse` accepts as an already measured seed."""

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


def _measured_seed(db, seed: int, train: dict, eval_nodes=(5000, 20000), runs: int = 5):
    """A seed's database as tools/results.py leaves it: three active models and
    one evaluation of all six planners per budget."""
    from results import METHODS, PLANNERS

    from storage.store import Store

    with Store(db) as store:
        for kind in METHODS:
            mid, _ = store.save_model(kind, {"train": {"seed": seed, "epochs": 30, **train}}, b"", [], [], {})
            store.set_active_model(mid)
        for nodes in eval_nodes:
            store.save_eval_run({"seed": seed, "runs": runs, "nodes": nodes, "planners": list(PLANNERS)},
                                {"table": {"nodes": nodes}})


def test_reuse_takes_a_seed_only_if_it_was_measured_with_the_same_settings(tmp_path):
    from results import finished_seed

    from training.budget import TRAIN_NODES

    args = argparse.Namespace(epochs=30, runs=5, eval_nodes=[5000, 20000])
    same = tmp_path / "same.db"
    _measured_seed(same, 2, {"nodes": TRAIN_NODES})
    got = finished_seed(same, 2, args)
    assert got is not None and sorted(got["tables"]) == [5000, 20000] and sorted(got["models"]) == sorted(
        ["rtirl", "nn-rtirl", "gan-rtirl"])
    assert finished_seed(same, 3, args) is None  # another training seed
    assert finished_seed(same, 2, argparse.Namespace(epochs=20, runs=5, eval_nodes=[5000, 20000])) is None
    assert finished_seed(same, 2, argparse.Namespace(epochs=30, runs=3, eval_nodes=[5000, 20000])) is None
    assert finished_seed(same, 2, argparse.Namespace(epochs=30, runs=5, eval_nodes=[5000, 10000])) is None
    other_budget = tmp_path / "budget.db"  # trained with another RRT* budget than training/budget.py's
    _measured_seed(other_budget, 2, {"nodes": TRAIN_NODES * 2})
    assert finished_seed(other_budget, 2, args) is None
