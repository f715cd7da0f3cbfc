"""tools/validate.py judges method changes on a split held out of the training
scenarios; it must never contain a test scenario, and it must cover every
map family."""

from __future__ import annotations

import importlib.util
from collections import Counter
from pathlib import Path

import pytest

from storage.store import BUNDLED_DIR
from training.data import TrainingData

TOOL = Path(__file__).resolve().parents[2] / "tools" / "validate.py"


def load_tool():
    spec = importlib.util.spec_from_file_location("validate_tool", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_validation_split_is_held_out_of_training_and_spans_every_family():
    data = TrainingData.from_folder(BUNDLED_DIR)
    fit, val = load_tool().split(data)
    ids_fit, ids_val = {s.id for s in fit}, {s.id for s in val}
    assert not ids_fit & ids_val
    assert ids_fit | ids_val == {s.id for s in data.train}
    assert not ids_val & {s.id for s in data.test}, "a test scenario in the validation split"
    assert len(val) == 15 and len(fit) == 60
    families = Counter(s.id.split("_")[0] for s in val)
    assert set(families) == {s.id.split("_")[0] for s in data.train}
    assert set(families.values()) == {3}


def test_the_five_folds_hold_out_every_training_scenario_once():
    data = TrainingData.from_folder(BUNDLED_DIR)
    tool = load_tool()
    held = [s.id for fold in range(tool.VALIDATION_EVERY) for s in tool.split(data, fold)[1]]
    assert sorted(held) == sorted(s.id for s in data.train)  # each exactly once, no test scenario
    for fold in range(tool.VALIDATION_EVERY):
        fit, val = tool.split(data, fold)
        assert len(val) == 15 and not {s.id for s in fit} & {s.id for s in val}
        assert set(Counter(s.id.split("_")[0] for s in val).values()) == {3}, f"fold {fold}"
    with pytest.raises(ValueError, match="0 to 4"):
        tool.split(data, 5)
