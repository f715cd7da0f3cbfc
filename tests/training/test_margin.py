"""Loss-augmented planning in training: the distance to the demonstrations,
the discounted grid, and that only training scenarios are augmented."""

from __future__ import annotations

import numpy as np
import pytest

from planner.costs import PathLength, cost_grid
from planner.planners import features_for, plan
from storage.formats import read_dataset
from storage.store import BUNDLED_DIR
from training.data import TrainingData
from training.executor import SerialExecutor
from training.margin import augment, demo_distance
from training.nn_rtirl import NnRtirlTrainer
from training.trainer import TrainConfig


@pytest.fixture(scope="module")
def bundled():
    return read_dataset(BUNDLED_DIR)


def _cell_centre(scn, ix, iy):
    return scn.map.cell_to_world(np.array([ix, iy], dtype=np.float64))


def test_demo_distance_is_zero_on_the_demonstration_and_metric_away_from_it(bundled):
    scn = bundled.scenarios["hall_01_a"]
    m = scn.map
    iy = m.height // 2
    a, b = _cell_centre(scn, 5, iy), _cell_centre(scn, m.width - 6, iy)
    d = demo_distance(scn, [np.stack([a, b])])
    assert d.shape == (m.height, m.width)
    assert d[iy, 5:m.width - 5].max() == 0.0
    # 10 cells straight above the line is 10 cells' width away, in metres
    assert d[iy + 10, m.width // 2] == pytest.approx(10 * m.resolution, rel=1e-3)
    # the nearest of several demonstrations counts
    c = _cell_centre(scn, 5, iy + 20)
    e = _cell_centre(scn, m.width - 6, iy + 20)
    d2 = demo_distance(scn, [np.stack([a, b]), np.stack([c, e])])
    assert d2[iy + 18, m.width // 2] == pytest.approx(2 * m.resolution, rel=1e-3)


def test_augment_discounts_only_away_from_the_demonstrations(bundled):
    scn = bundled.scenarios["hall_01_a"]
    grid = cost_grid(PathLength(), features_for(scn))
    distance = np.zeros(grid.values.shape)
    distance[:, : grid.values.shape[1] // 2] = 2.0   # left half far away, right half on the demonstration
    distance[0, -1] = 0.25                           # one cell half-way to the reach
    aug = augment(grid, distance, margin=0.3, reach=0.5)
    w = grid.values.shape[1]
    np.testing.assert_allclose(aug.values[:, : w // 2], 0.7)
    np.testing.assert_allclose(aug.values[1:, w // 2:], 1.0)
    assert aug.values[0, -1] == pytest.approx(0.85)
    assert aug.uniform is None and not aug.values.flags.writeable
    for bad, field in ((1.0, "margin"), (-0.1, "margin")):
        with pytest.raises(ValueError, match=field):
            augment(grid, distance, margin=bad, reach=0.5)
    with pytest.raises(ValueError, match="margin_reach"):
        augment(grid, distance, margin=0.3, reach=0.0)
    with pytest.raises(ValueError, match="does not match"):
        augment(grid, distance[:-1], margin=0.3, reach=0.5)


def test_a_loss_augmented_plan_strays_further_from_the_demonstration(bundled):
    """Summed over a few scenes and seeds, the planner on the discounted grid
    ends further from the demonstrations (that is what the discount is for)."""
    sep_plain, sep_aug = [], []
    for sid in ("hall_01_a", "corridor_01_b", "office_01_a"):
        scn = bundled.scenarios[sid]
        demos = [d.xy for d in bundled.demos if d.scenario == sid]
        dist = demo_distance(scn, demos)
        for seed in range(3):
            for out, tf in ((sep_plain, None), (sep_aug, lambda g, d=dist: augment(g, d, 0.5, 0.5))):
                res = plan(scn, "rrt*", seed=seed, nodes=2000, grid_transform=tf)
                ij = np.rint(scn.map.world_to_cell(res.path)).astype(int)
                out.append(float(dist[ij[:, 1], ij[:, 0]].mean()))
    assert np.mean(sep_aug) > np.mean(sep_plain)


class RecordingExecutor(SerialExecutor):
    def __init__(self, scenarios):
        super().__init__(scenarios)
        self.jobs = []

    def map(self, fn, jobs, progress=None):
        jobs = list(jobs)
        self.jobs.extend(jobs)
        return super().map(fn, jobs, progress)


def test_only_training_scenarios_are_planned_loss_augmented(bundled):
    train = [bundled.scenarios[i] for i in ("hall_01_a", "corridor_01_b")]
    test = [bundled.scenarios["corridor_01_a"]]
    demos = {}
    for d in bundled.demos:
        demos.setdefault(d.scenario, []).append(d)
    data = TrainingData(train, test, demos, [d.id for s in train for d in demos[s.id]])
    ex = RecordingExecutor(train + test)
    cfg = TrainConfig(epochs=1, runs=1, nodes=800, seed=0, patience=None, workers=1, margin=0.3)
    trainer = NnRtirlTrainer(data, cfg, ex)
    trainer.train_epoch()
    by_id = {j.scenario: j for j in ex.jobs}
    for s in train:
        assert by_id[s.id].margin == 0.3 and len(by_id[s.id].demos) == len(demos[s.id])
    # the test split's plans (the log's test homotopy) never see a demonstration
    assert by_id["corridor_01_a"].margin == 0.0 and by_id["corridor_01_a"].demos == ()


def test_a_run_keeps_its_margin_and_runs_stored_before_the_option_plan_plain(tmp_path, bundled):
    from storage.formats import write_dataset
    from storage.store import Store
    from training import runner

    root = tmp_path / "ds"
    scns = [bundled.scenarios[i] for i in ("hall_01_a", "corridor_01_a")]
    write_dataset(root, scns, [d for d in bundled.demos if d.scenario in {s.id for s in scns}])
    with Store(tmp_path / "m.db") as store:
        rid = runner.create_run(store, "rtirl", epochs=1, data_dir=str(root), margin=0.3)
        params = store.run(rid)["params"]
        assert params["margin"] == 0.3 and runner._config(params).margin == 0.3
        old = {k: v for k, v in params.items() if k != "margin"}
        assert runner._config(old).margin == 0.0
        for bad in (1.0, -0.2):
            with pytest.raises(runner.RunError, match="--margin"):
                runner.create_run(store, "rtirl", epochs=1, data_dir=str(root), margin=bad)
        assert [r["id"] for r in store.runs()] == [rid]  # a refused run leaves nothing behind
