"""One training budget everywhere: ``ganrrt train``, the researcher page and a
run created without one all plan with ``TRAIN_NODES`` (they had separate
copies of 5000 before), and a stored run keeps the budget it was made with."""

from __future__ import annotations

import inspect

from app.cli import build_parser
from app.researcher_training import TrainingMonitor
from storage.formats import read_dataset, write_dataset
from storage.store import BUNDLED_DIR, Store
from training import runner
from training.budget import RUN_DEFAULTS, TRAIN_NODES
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
