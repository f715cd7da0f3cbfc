"""One training budget everywhere: ``ganrrt train``, the researcher page and a
run created without one all plan with ``TRAIN_NODES`` (they had separate
copies of 5000 before), and a stored run keeps the budget it was made with."""

from __future__ import annotations

import inspect

import pytest

from app.cli import build_parser
from app.researcher_training import TrainingMonitor
from planner.limits import MAX_EPOCHS, MAX_NODES, MIN_TRAIN_NODES
from storage.formats import read_dataset, write_dataset
from storage.store import BUNDLED_DIR, Store
from training import runner
from training.budget import RUN_DEFAULTS, TRAIN_NODES, whole_run_pretraining
from training.trainer import TrainConfig


def test_every_way_to_start_a_training_defaults_to_the_same_budget(tmp_path):
    assert TrainConfig().nodes == TRAIN_NODES
    assert build_parser().parse_args(["train", "--method", "rtirl"]).nodes is None  # left out: a new run's default
    assert RUN_DEFAULTS["nodes"] == TRAIN_NODES
    assert inspect.signature(TrainingMonitor.start).parameters["nodes"].default == TRAIN_NODES

    bundled = read_dataset(BUNDLED_DIR)
    scns = [bundled.scenarios[i] for i in ("hall_01_a", "corridor_01_a")]
    root = tmp_path / "ds"
    write_dataset(root, scns, [d for d in bundled.demos if d.scenario in {s.id for s in scns}])
    with Store(tmp_path / "m.db") as store:
        plain = runner.create_run(store, "rtirl", epochs=1, data_dir=str(root))
        small = runner.create_run(store, "rtirl", epochs=1, data_dir=str(root), nodes=1200)
        assert runner._config(store.run(plain)["params"]).nodes == TRAIN_NODES
        # a run resumed later plans with what it was created with, whatever the default is now
        assert runner._config(store.run(small)["params"]).nodes == 1200


def test_a_gan_rtirl_run_whose_pre_training_takes_every_epoch_is_named_as_such():
    """A 2-epoch GAN-RTIRL run with the default 10 epochs of G's pre-training trained NN-RTIRL's
    model under GAN-RTIRL's name, and nothing said so (a QA pass)."""
    note = whole_run_pretraining("gan-rtirl", 2)
    assert note is not None and "(10 epochs) takes the whole run of 2" in note and "more than 10 epochs" in note
    assert "(3 epochs) takes the whole run of 3" in whole_run_pretraining("gan-rtirl", 3, 3)
    assert whole_run_pretraining("gan-rtirl", 11) is None  # one epoch of its own
    assert whole_run_pretraining("gan-rtirl", 2, 1) is None and whole_run_pretraining("gan-rtirl", 1, 0) is None
    assert whole_run_pretraining("nn-rtirl", 2) is None and whole_run_pretraining("rtirl", 2) is None


@pytest.mark.parametrize("choice,words", [
    ({"epochs": MAX_EPOCHS + 1}, f"--epochs: must be at most {MAX_EPOCHS}, got {MAX_EPOCHS + 1}"),
    ({"nodes": MIN_TRAIN_NODES - 1}, f"--nodes: must be an integer of at least {MIN_TRAIN_NODES}"),
    ({"nodes": MAX_NODES + 1}, f"--nodes: must be at most {MAX_NODES}"),
    ({"method": "gan-rtirl", "pretrain_epochs": MAX_EPOCHS + 1}, f"--pretrain-epochs: must be at most {MAX_EPOCHS}"),
])
def test_a_run_outside_the_command_lines_bounds_is_refused_however_it_is_created(fresh_store, choice, words):
    """The page creates runs without the command line's parser (and a page's number field is only
    bounded in the browser): its runs took 99999999999 epochs or 2 nodes where `ganrrt train` did."""
    with pytest.raises(runner.RunError, match=words.replace("(", r"\(")):
        runner.create_run(fresh_store, **{"method": "rtirl", "epochs": 3, **choice})
    assert fresh_store.runs() == []
