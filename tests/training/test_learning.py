"""The learners: RTIRL's update, that training lowers F_fd, GAN steps,
determinism, resume after an interruption, and models through the store."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from planner.costs import LinearFeatureCost
from planner.features import LEGACY_FEATURE_PARAMS, feature_params_dict
from storage.formats import read_dataset, write_dataset
from storage.store import BUNDLED_DIR, Store
from training import runner
from training.data import TrainingData
from training.executor import SerialExecutor
from training.gan_rtirl import GanRtirlTrainer
from training.networks import CostNet, state_dict_bytes
from training.nn_rtirl import NnRtirlTrainer
from training.registry import ModelFeaturesChanged, cost_model_from_record
from training.rtirl import RtirlTrainer, rtirl_step
from training.trainer import TrainConfig

TRAIN_IDS = ["corridor_01_b", "doorway_01_a", "hall_01_a", "office_01_a", "junction_01_b", "hall_02_a"]
TEST_IDS = ["corridor_01_a", "hall_03_b"]


@pytest.fixture(scope="module")
def bundled():
    return read_dataset(BUNDLED_DIR)


@pytest.fixture(scope="module")
def small_data(bundled) -> TrainingData:
    train = [bundled.scenarios[i] for i in TRAIN_IDS if bundled.scenarios[i].split == "train"]
    test = [bundled.scenarios[i] for i in TEST_IDS]
    demos = {}
    for d in bundled.demos:
        demos.setdefault(d.scenario, []).append(d)
    return TrainingData(train, test, demos, [d.id for s in train for d in demos[s.id]])


def small_config(**kw) -> TrainConfig:
    return TrainConfig(**{"epochs": 4, "runs": 2, "nodes": 1500, "seed": 3, "patience": None, "workers": 1, **kw})


def test_rtirl_step_matches_a_hand_computed_update():
    w = np.array([0.2, 0.2, 0.2, 0.2, 0.2])
    f_demo = np.array([5.0, 1.0, 0.5, 0.0, 0.2])
    f_plan = np.array([4.0, 1.5, 1.5, 0.0, 0.2])
    # epoch 1: stab = 1; w - 0.2 * (F_demo - F_plan) = [0.0, 0.3, 0.4, 0.2, 0.2] -> sum 1.1
    np.testing.assert_allclose(rtirl_step(w, f_demo, f_plan, epoch=1), np.array([0.0, 0.3, 0.4, 0.2, 0.2]) / 1.1)
    # epoch 3: stab = 1.2; step 0.2 / 1.2; the negative weight is clipped at 0 before normalising
    f_demo2 = np.array([9.0, 1.0, 0.5, 0.0, 0.2])
    raw = np.maximum(0, w - (0.2 / 1.2) * (f_demo2 - f_plan))
    np.testing.assert_allclose(rtirl_step(w, f_demo2, f_plan, epoch=3), raw / raw.sum())
    assert rtirl_step(w, f_demo2, f_plan, epoch=3)[0] == 0.0


def test_rtirl_training_lowers_feature_difference(small_data):
    with SerialExecutor(small_data.scenarios) as ex:
        tr = RtirlTrainer(small_data, small_config(epochs=4), ex)
        log = tr.train()
    assert len(log) == 4
    assert min(r["train_fd"] for r in log[1:]) < log[0]["train_fd"] * 0.9
    assert np.isclose(tr.w.sum(), 1.0) and (tr.w >= 0).all()
    assert not np.allclose(tr.w, 0.2), "the weights moved"


def test_nn_training_lowers_feature_difference_and_is_deterministic(small_data):
    def run():
        torch.manual_seed(999)  # what the trainer does must not depend on outside state
        with SerialExecutor(small_data.scenarios) as ex:
            tr = NnRtirlTrainer(small_data, small_config(epochs=4), ex)
            return tr.train(), tr.weights_bytes()

    log_a, w_a = run()
    log_b, w_b = run()
    assert min(r["train_fd"] for r in log_a[1:]) < log_a[0]["train_fd"]
    assert [r["train_fd"] for r in log_a] == [r["train_fd"] for r in log_b]
    assert w_a == w_b


def test_discriminator_loss_falls_on_fixed_batches(small_data):
    with SerialExecutor(small_data.scenarios) as ex:
        tr = GanRtirlTrainer(small_data, small_config(), ex)
        with pytest.raises(RuntimeError, match="call plan_batch"):
            tr.train_disc()
        rng = np.random.default_rng(0)
        demo = rng.uniform(0, 1, (400, 5)).astype(np.float32)
        demo[:, 2] *= 0.2  # demonstrations stay out of people's front zone
        planned = rng.uniform(0, 1, (400, 5)).astype(np.float32)
        losses, accs = [], []
        for _ in range(3):
            st = tr.train_disc(demo_nodes=demo, plan_nodes=planned, steps=30)
            losses.append(st["disc/loss"])
            accs.append(st["disc/acc_after"])
    assert losses[0] > losses[1] > losses[2]
    assert accs[-1] > 0.6 and not st["disc/at_chance"]


def test_gan_epoch_logs_discriminator_and_generator(small_data):
    with SerialExecutor(small_data.scenarios) as ex:
        tr = GanRtirlTrainer(small_data, small_config(epochs=2), ex)
        log = tr.train()
    for key in ("disc/loss", "disc/acc", "disc/acc_demo", "disc/acc_plan", "gen/loss", "train_homotopy",
                "test_homotopy", "train_fd", "test_fd", "class_change", "t_plan_wall", "t_update"):
        assert key in log[-1], key
    assert 0.0 <= log[-1]["disc/acc"] <= 1.0


def _dataset_folder(tmp_path, bundled):
    root = tmp_path / "ds"
    scns = [bundled.scenarios[i] for i in TRAIN_IDS[:4] + TEST_IDS[:1]]
    ids = {s.id for s in scns}
    write_dataset(root, scns, [d for d in bundled.demos if d.scenario in ids])
    return root


@pytest.mark.parametrize("option,value,words", [
    ("runs", 0, "--runs: must be an integer of at least 1, got 0"),
    ("nodes", 1, "--nodes: must be an integer of at least 200, got 1"),  # planner/limits.py MIN_TRAIN_NODES
    ("runs", 51, "--runs: must be at most 50, got 51"),
    ("seed", -1, "--seed: must be an integer of at least 0, got -1"),
    ("epochs", 2.5, "--epochs: must be an integer of at least 1, got 2.5"),
    ("workers", 0, "--workers: must be at least 1"),
])
def test_a_run_with_impossible_settings_is_refused_before_it_exists(tmp_path, bundled, option, value, words):
    # the CLI's option types refuse these too; this is the check the Retraining tab relies on
    root = _dataset_folder(tmp_path, bundled)
    with Store(tmp_path / "a.db") as store:
        with pytest.raises(runner.RunError, match=words):
            runner.create_run(store, "rtirl", data_dir=str(root), **{option: value})
        assert store.runs() == []


def test_g_pretraining_is_a_gan_rtirl_run_option_kept_with_the_run(tmp_path, bundled):
    """``--pretrain-epochs`` (and the Retraining tab's number): a GAN-RTIRL run keeps what it was
    given and its trainer pre-trains G that long; left out, the method's default; refused, before
    a run exists, for a method without D or a negative count."""
    from training.budget import PRETRAIN_GEN_EPOCHS

    root = _dataset_folder(tmp_path, bundled)
    common = dict(epochs=1, runs=1, nodes=800, data_dir=str(root), workers=1)
    with Store(tmp_path / "a.db") as store:
        with pytest.raises(runner.RunError, match="--pretrain-epochs: G's pre-training is GAN-RTIRL's, not nn-rtirl's"):
            runner.create_run(store, "nn-rtirl", pretrain_epochs=3, **common)
        with pytest.raises(runner.RunError, match="--pretrain-epochs: must be an integer of at least 0, got -1"):
            runner.create_run(store, "gan-rtirl", pretrain_epochs=-1, **common)
        assert store.runs() == []
        for given, expected in ((0, 0), (4, 4), (None, PRETRAIN_GEN_EPOCHS)):
            params = store.run(runner.create_run(store, "gan-rtirl", pretrain_epochs=given, **common))["params"]
            assert params.get("pretrain_epochs") == given
            trainer, _ = runner.build_trainer(store, params)
            try:
                assert trainer.pretrain_gen_epochs == expected
            finally:
                trainer.close()


def test_resume_after_an_interrupted_epoch_gives_the_same_model(tmp_path, bundled):
    root = _dataset_folder(tmp_path, bundled)
    common = dict(epochs=3, seed=5, runs=1, nodes=1200, data_dir=str(root), patience=None, workers=1)

    with Store(tmp_path / "a.db") as store:
        rid = runner.create_run(store, "nn-rtirl", **common)
        mid = runner.execute_run(store, rid)
        uninterrupted = store.model(mid)

    with Store(tmp_path / "b.db") as store:
        rid = runner.create_run(store, "nn-rtirl", **common)

        def stop_after_two(rec, tr):
            if tr.epoch == 2:
                raise KeyboardInterrupt  # as if killed right after the checkpoint of epoch 2

        with pytest.raises(KeyboardInterrupt):
            runner.execute_run(store, rid, progress=stop_after_two)
        assert store.run(rid)["status"] == "interrupted" and store.run(rid)["epoch"] == 2
        mid = runner.execute_run(store, rid)
        resumed = store.model(mid)
        assert store.run(rid)["status"] == "finished"
    assert resumed["weights"] == uninterrupted["weights"]
    assert [r["train_fd"] for r in resumed["log"]] == [r["train_fd"] for r in uninterrupted["log"]]


def test_models_round_trip_through_the_store(tmp_path, small_data):
    net = CostNet()
    f = np.random.default_rng(1).uniform(0, 1, (50, 5)).astype(np.float32)
    with Store(tmp_path / "m.db") as store:
        params = {"hidden": 10, "floor": 0.05, "feature_params": feature_params_dict()}
        mid, ver = store.save_model("gan-rtirl", params, state_dict_bytes(net), [1, 2], [], {})
        rec = store.model(mid)
        model = cost_model_from_record(rec)
        np.testing.assert_allclose(model.state_cost(f), net.predict(f), rtol=1e-5)
        mid2, _ = store.save_model("rtirl", {"floor": 0.05, "feature_params": feature_params_dict()},
                                   b"[0.1, 0.2, 0.3, 0.2, 0.2]", [], [], {})
        lin = cost_model_from_record(store.model(mid2))
        assert isinstance(lin, LinearFeatureCost)
        np.testing.assert_allclose(lin.state_cost(f), f @ np.array([0.1, 0.2, 0.3, 0.2, 0.2]) + 0.05)
        assert ver == 1 and store.model("gan-rtirl:1")["id"] == mid


def test_a_model_trained_on_other_feature_definitions_is_refused(tmp_path, small_data):
    """Weights only mean something for the features they were trained on: a
    stored model whose recorded definitions differ from the code's fails with
    a message that names the model and the field, instead of planning with a
    wrong cost; an old one that recorded none was trained on design.md's."""
    with SerialExecutor(small_data.scenarios) as ex:
        trainer = GanRtirlTrainer(small_data, small_config(), ex)
        assert trainer.model_params()["feature_params"] == feature_params_dict()
        assert RtirlTrainer(small_data, small_config(), ex).model_params()["feature_params"] == feature_params_dict()
    net = CostNet()
    weights = state_dict_bytes(net)
    with Store(tmp_path / "m.db") as store:
        wider = {**feature_params_dict(), "front_sx": 2.0}
        mid, _ = store.save_model("nn-rtirl", {"hidden": 10, "feature_params": wider}, weights, [], [], {})
        with pytest.raises(ModelFeaturesChanged, match=r"nn-rtirl:1 .*front_sx 2\.0 \(now 1\.2\)"):
            cost_model_from_record(store.model(mid))
        grouped = {**feature_params_dict(), "group_space": True}
        gid, _ = store.save_model("gan-rtirl", {"hidden": 10, "feature_params": grouped}, weights, [], [], {})
        with pytest.raises(ModelFeaturesChanged, match=r"gan-rtirl:1 .*group_space True \(now False\)"):
            cost_model_from_record(store.model(gid))
        lin, _ = store.save_model("rtirl", {"feature_params": {**feature_params_dict(), "obstacle_scale": 0.3}},
                                  b"[0.2, 0.2, 0.2, 0.2, 0.2]", [], [], {})
        with pytest.raises(ModelFeaturesChanged, match="obstacle_scale"):
            cost_model_from_record(store.model(lin))
        # stored before the definitions were recorded: taken as design.md's, which the code still computes
        old, _ = store.save_model("gan-rtirl", {"hidden": 10}, weights, [], [], {})
        assert feature_params_dict(LEGACY_FEATURE_PARAMS) == feature_params_dict()
        f = np.random.default_rng(2).uniform(0, 1, (20, 5)).astype(np.float32)
        np.testing.assert_allclose(cost_model_from_record(store.model(old)).state_cost(f), net.predict(f), rtol=1e-5)


def test_gan_signal_options(small_data):
    with SerialExecutor(small_data.scenarios) as ex:
        plain = GanRtirlTrainer(small_data, small_config(), ex, match_step=False)
        matched = GanRtirlTrainer(small_data, small_config(), ex)  # the default since 2026-12-13
        demo_f = torch.as_tensor(plain.demo_nodes)
        plan_f = torch.as_tensor(np.random.default_rng(0).uniform(0, 1, (300, 5)).astype(np.float32))
        plan_w = torch.full((300,), 0.1)
        wd, _ = plain.node_weights(demo_f, plan_f, plan_w)
        # |2D - 1| <= 1: D's judgement can only shrink the NN signal's magnitude
        assert (wd.abs() <= plain._demo_w + 1e-6).all()
        md, mp = matched.node_weights(demo_f, plan_f, plan_w)
        nn_total = float(plain._demo_w.sum() * 2)  # demo mass + planned mass (rescaled to the same)
        assert float(md.abs().sum() + mp.abs().sum()) == pytest.approx(nn_total, rel=1e-4)
        assert torch.equal(torch.sign(md), torch.sign(wd)), "the rescaling keeps D's direction"


def test_hold_at_chance_leaves_the_generator_as_it_is_when_the_discriminator_cannot_tell(small_data, monkeypatch):
    """With the step-size match, D's noise at chance is a full step (an option, off by default)."""
    with SerialExecutor(small_data.scenarios) as ex:
        real = GanRtirlTrainer.train_disc

        def at_chance(self, *a, **kw):
            return {**real(self, *a, **kw), "disc/at_chance": True}

        monkeypatch.setattr(GanRtirlTrainer, "train_disc", at_chance)
        for hold in (True, False):
            tr = GanRtirlTrainer(small_data, small_config(epochs=1), ex, hold_at_chance=hold, pretrain_gen_epochs=0)
            before = tr.weights_bytes()
            rec = tr.train_epoch()
            assert (tr.weights_bytes() == before) == hold
            assert rec.get("gen/held", False) == hold
        assert tr.model_params().get("hold_at_chance") is None  # off: the stored params as before


def test_pretraining_the_generator_learns_as_nn_rtirl_while_the_discriminator_trains(small_data):
    """``pretrain_gen_epochs``: G's first epochs take NN-RTIRL's steps exactly (D trains beside);
    afterwards D's judgement moves G; the early stop counts only the epochs after."""
    with SerialExecutor(small_data.scenarios) as ex:
        nn_rtirl = NnRtirlTrainer(small_data, small_config(epochs=2), ex)
        gan = GanRtirlTrainer(small_data, small_config(epochs=2), ex, pretrain_gen_epochs=1)
        disc_before = state_dict_bytes(gan.disc)
        assert gan.train_epoch().get("gen/pretrain") is True
        nn_rtirl.train_epoch()
        assert gan.weights_bytes() == nn_rtirl.weights_bytes()
        assert state_dict_bytes(gan.disc) != disc_before, "D learns during G's pre-training"
        rec = gan.train_epoch()
        nn_rtirl.train_epoch()
        assert "gen/pretrain" not in rec and gan.weights_bytes() != nn_rtirl.weights_bytes()
        assert gan.model_params()["pretrain_gen_epochs"] == 1
        # planned paths that stopped changing in the pre-training do not stop the run, nor does the
        # class change of the epoch after it (planned with the last pre-trained G)
        still = GanRtirlTrainer(small_data, small_config(min_epochs=0, patience=2), ex, pretrain_gen_epochs=3)
        still.log = [{"class_change": 0.0}] * 6
        for epoch, stops in ((3, False), (4, False), (5, False), (6, True)):
            still.epoch = epoch
            assert still.converged() == stops, epoch
        with pytest.raises(ValueError, match="pretrain_gen_epochs"):
            GanRtirlTrainer(small_data, small_config(), ex, pretrain_gen_epochs=-1)
        # the method's default; a resume goes on as its run began, one from before the option without
        assert GanRtirlTrainer(small_data, small_config(), ex).pretrain_gen_epochs == 10
        state = gan.state_dict()
        again = GanRtirlTrainer(small_data, small_config(), ex)
        again.load_state_dict(state)
        assert again.pretrain_gen_epochs == 1
        del state["pretrain_gen_epochs"]
        again.load_state_dict(state)
        assert again.pretrain_gen_epochs == 0


def test_discriminator_weighs_nodes_as_the_generator_signal_does(small_data):
    """D's half of the game uses G's node weights: a scenario counts once, by
    path length, however many nodes its plans produced. Sampling one
    scenario's path twice as densely (half weights) leaves D unchanged; with
    every node weighing the same it does not."""
    rng = np.random.default_rng(1)
    demo = rng.uniform(0, 1, (300, 5)).astype(np.float32)
    demo[:, 3] *= 0.3
    a = rng.uniform(0, 1, (200, 5)).astype(np.float32)       # one scenario's planned nodes
    b = rng.uniform(0, 1, (200, 5)).astype(np.float32) ** 2  # another one's, elsewhere in feature space
    wa, wb = np.full(200, 0.1), np.full(200, 0.1)
    sparse = (np.concatenate([a, b]), np.concatenate([wa, wb]))
    dense = (np.concatenate([a, a, b]), np.concatenate([wa / 2, wa / 2, wb]))

    def trained(plan, **kw):
        with SerialExecutor(small_data.scenarios) as ex:
            tr = GanRtirlTrainer(small_data, small_config(), ex)
            tr.train_disc(demo_nodes=demo, plan_nodes=plan[0], steps=40, **kw)
            probe = torch.as_tensor(rng.uniform(0, 1, (50, 5)).astype(np.float32))
            with torch.no_grad():
                return tr.disc(probe, tr._costs(probe))

    rng_state = rng.bit_generator.state
    weighted = []
    for plan in (sparse, dense):
        rng.bit_generator.state = rng_state
        weighted.append(trained(plan, demo_weights=np.ones(len(demo)), plan_weights=plan[1]))
    torch.testing.assert_close(weighted[0], weighted[1], atol=1e-5, rtol=1e-4)
    uniform = []
    for plan in (sparse, dense):
        rng.bit_generator.state = rng_state
        uniform.append(trained(plan))
    assert float((uniform[0] - uniform[1]).abs().max()) > 1e-3
    with SerialExecutor(small_data.scenarios) as ex:
        assert GanRtirlTrainer(small_data, small_config(), ex).disc_weighting == "scenario"
        with pytest.raises(ValueError, match="disc_weighting"):
            GanRtirlTrainer(small_data, small_config(), ex, disc_weighting="nodes")



def test_a_kill_while_registering_leaves_no_model_and_the_resume_registers_one(tmp_path, bundled, monkeypatch):
    """The model, its activation and the run's end are one transaction: killed
    between saving the model and finishing the run, the run had its model while
    still 'running', and the resume registered a second, identical one."""
    root = _dataset_folder(tmp_path, bundled)
    with Store(tmp_path / "a.db") as store:
        rid = runner.create_run(store, "rtirl", epochs=1, seed=5, runs=1, nodes=1200, data_dir=str(root),
                                patience=None, workers=1)
        real_update = store.update_run

        def killed_at_the_end(run_id, **fields):
            if fields.get("status") == "finished":
                raise KeyboardInterrupt  # as if killed right after the model was saved
            real_update(run_id, **fields)

        monkeypatch.setattr(store, "update_run", killed_at_the_end)
        with pytest.raises(KeyboardInterrupt):
            runner.execute_run(store, rid)
        monkeypatch.undo()
        assert store.models() == [] and store.run(rid)["status"] == "interrupted"
        mid = runner.execute_run(store, rid)
        assert [m["id"] for m in store.models()] == [mid] and store.run(rid)["model_id"] == mid
        assert store.run(rid)["status"] == "finished" and store.active_model("rtirl")["id"] == mid

def test_a_cancel_that_reaches_the_last_epoch_finishes_the_run(tmp_path, bundled):
    """A cancel (set by the page, or another process) that arrives during the last
    epoch: every epoch is trained, so the run registers its model instead of ending
    'cancelled' without one."""
    root = _dataset_folder(tmp_path, bundled)
    with Store(tmp_path / "a.db") as store:
        rid = runner.create_run(store, "rtirl", epochs=2, seed=5, runs=1, nodes=1200, data_dir=str(root),
                                patience=None, workers=1)

        def cancel_in(epoch):
            return lambda rec, tr: store.update_run(rid, status="cancelling") if tr.epoch == epoch else None

        with pytest.raises(runner.RunCancelled):
            runner.execute_run(store, rid, progress=cancel_in(1))  # epoch 2 is left: cancelled
        assert (store.run(rid)["status"], store.run(rid)["epoch"], store.models()) == ("cancelled", 1, [])
        mid = runner.execute_run(store, rid, progress=cancel_in(2))
        run = store.run(rid)
        assert (run["status"], run["epoch"], run["model_id"]) == ("finished", 2, mid)
        assert [m["id"] for m in store.models()] == [mid]


def test_discriminator_history_is_bounded_and_survives_a_resume(small_data):
    """With ``disc_history`` D also sees the planned nodes of past epochs: at
    most that many are kept, they travel in the checkpoint, and a trainer
    restored from it continues exactly as the uninterrupted one. D's accuracy
    is measured on this epoch's nodes only (the ones it has not seen)."""
    import pickle

    with SerialExecutor(small_data.scenarios) as ex:
        straight = GanRtirlTrainer(small_data, small_config(epochs=4), ex, disc_history=2)
        straight.train()
        assert len(straight._history) == 2
        assert straight.model_params()["disc_history"] == 2

        first = GanRtirlTrainer(small_data, small_config(epochs=4), ex, disc_history=2)
        first.train(epochs=3)
        checkpoint = pickle.dumps(first.state_dict())
        resumed = GanRtirlTrainer(small_data, small_config(epochs=4), ex, disc_history=2)
        resumed.load_state_dict(pickle.loads(checkpoint))
        assert [len(n) for n, _ in resumed._history] == [len(n) for n, _ in first._history]
        resumed.train()
    assert resumed.weights_bytes() == straight.weights_bytes()
    assert [r["disc/loss"] for r in resumed.log] == [r["disc/loss"] for r in straight.log]


def test_discriminator_history_weighs_past_epochs_as_one_half(small_data):
    with SerialExecutor(small_data.scenarios) as ex:
        tr = GanRtirlTrainer(small_data, small_config(), ex, disc_history=3)
        now = np.zeros((10, 5), np.float32), np.full(10, 0.1)
        assert tr._with_history(*now)[0] is now[0]  # nothing stored yet: this epoch alone
        tr._history = [(np.ones((4, 5), np.float32), np.full(4, 0.1)), (np.ones((6, 5), np.float32), np.full(6, 0.3))]
        nodes, weights = tr._with_history(*now)
        assert nodes.shape == (20, 5)
        assert weights[:10].sum() == pytest.approx(0.5)
        assert weights[10:14].sum() == pytest.approx(0.25) and weights[14:].sum() == pytest.approx(0.25)
        with pytest.raises(ValueError, match="disc_history"):
            GanRtirlTrainer(small_data, small_config(), ex, disc_history=-1)
        assert GanRtirlTrainer(small_data, small_config(), ex).disc_history == 5  # the default since 2026-12-13


def test_discriminator_accuracy_counts_only_this_epochs_planned_nodes(small_data):
    rng = np.random.default_rng(4)
    demo = rng.uniform(0, 1, (200, 5)).astype(np.float32)
    fresh = rng.uniform(0, 1, (150, 5)).astype(np.float32)
    past = rng.uniform(0, 1, (300, 5)).astype(np.float32) ** 3
    with SerialExecutor(small_data.scenarios) as ex:
        tr = GanRtirlTrainer(small_data, small_config(), ex)
        stats = tr.train_disc(demo_nodes=demo, plan_nodes=np.concatenate([fresh, past]), steps=0,
                              fresh=len(fresh))
        f = torch.as_tensor(fresh)
        with torch.no_grad():
            expected = float((tr.disc.logits(f, tr._costs(f)) <= 0).float().mean())
    assert stats["disc/acc_plan"] == pytest.approx(expected)


def test_reselect_replans_the_best_epochs_on_fresh_seeds_and_registers_the_best(small_data):
    ex = SerialExecutor(small_data.scenarios)
    trainer = NnRtirlTrainer(small_data, small_config(epochs=4, reselect=2), ex)
    log = trainer.train()
    last = log[-1]
    logged = sorted(log, key=lambda r: (-r["train_homotopy"], r["epoch"]))[:3]
    assert last["reselect/epochs"] == [r["epoch"] for r in logged]
    assert len(last["reselect/homotopy"]) == 3 and all(0.0 <= h <= 1.0 for h in last["reselect/homotopy"])
    best_score = max(last["reselect/homotopy"])
    assert trainer.best["epoch"] == last["reselect/chosen"]
    assert trainer.best["reselect_homotopy"] == best_score
    assert last["reselect/homotopy"][last["reselect/epochs"].index(trainer.best["epoch"])] == best_score
    # the chosen candidate's weights are the ones that planned that epoch
    assert trainer.best["weights"] == next(c["weights"] for c in trainer.candidates
                                           if c["epoch"] == trainer.best["epoch"])
    # deterministic: the same run chooses the same
    again = NnRtirlTrainer(small_data, small_config(epochs=4, reselect=2), SerialExecutor(small_data.scenarios))
    again.train()
    assert again.best["epoch"] == trainer.best["epoch"] and again.best["weights"] == trainer.best["weights"]
    # without the option nothing is kept or re-planned
    plain = NnRtirlTrainer(small_data, small_config(epochs=2), SerialExecutor(small_data.scenarios))
    plain.train()
    assert plain.candidates == [] and "reselect/chosen" not in plain.log[-1]


def test_nn_rtirl_plan_history_weighs_past_epochs_as_one_half_and_survives_a_resume(small_data):
    """``plan_history`` (a diagnostic of the ablation, off by default): the
    NN signal's planned side is this epoch's paths at half weight and the last
    K epochs' at 1/(2K) each, in path-length units as without it."""
    import pickle

    with SerialExecutor(small_data.scenarios) as ex:
        tr = NnRtirlTrainer(small_data, small_config(), ex, plan_history=2)
        first = np.zeros((10, 5), np.float32), np.full(10, 0.1)
        assert tr._with_plan_history(*first)[0] is first[0]  # nothing stored yet: this epoch alone
        second = np.ones((4, 5), np.float32), np.full(4, 0.2)
        nodes, weights = tr._with_plan_history(*second)
        assert nodes.shape == (14, 5)
        assert weights[:4].sum() == pytest.approx(0.4) and weights[4:].sum() == pytest.approx(0.5)
        nodes, weights = tr._with_plan_history(np.ones((6, 5), np.float32), np.full(6, 0.3))
        assert nodes.shape == (20, 5)  # this epoch, then the first and the second
        assert weights[:6].sum() == pytest.approx(0.9) and weights[6:16].sum() == pytest.approx(0.25)
        assert weights[16:].sum() == pytest.approx(0.2)
        nodes, _ = tr._with_plan_history(np.ones((2, 5), np.float32), np.full(2, 0.5))
        assert nodes.shape == (12, 5)  # K = 2: the first epoch's paths are forgotten
        assert NnRtirlTrainer(small_data, small_config(), ex).plan_history == 0  # the paper's NN-RTIRL
        assert "plan_history" not in NnRtirlTrainer(small_data, small_config(), ex).model_params()
        with pytest.raises(ValueError, match="plan_history"):
            NnRtirlTrainer(small_data, small_config(), ex, plan_history=-1)
        with pytest.raises(ValueError, match="disc_history"):
            GanRtirlTrainer(small_data, small_config(), ex, plan_history=3)

        straight = NnRtirlTrainer(small_data, small_config(epochs=3), ex, plan_history=2)
        straight.train()
        plain = NnRtirlTrainer(small_data, small_config(epochs=3), ex)
        plain.train()
        assert straight.weights_bytes() != plain.weights_bytes()  # the memory changes the updates
        first_run = NnRtirlTrainer(small_data, small_config(epochs=3), ex, plan_history=2)
        first_run.train(epochs=2)
        resumed = NnRtirlTrainer(small_data, small_config(epochs=3), ex, plan_history=2)
        resumed.load_state_dict(pickle.loads(pickle.dumps(first_run.state_dict())))
        resumed.train()
    assert resumed.weights_bytes() == straight.weights_bytes()
    assert straight.model_params()["plan_history"] == 2


def test_the_flat_start_is_computed_once_per_process_and_is_the_one_computed(small_data, monkeypatch):
    """Every NN-RTIRL and GAN-RTIRL trainer starts from G trained to a flat cost (300 Adam steps,
    seconds): a second trainer on the same data and seed takes the first one's start, the very
    weights it would have computed; another seed or other data computes its own."""
    from training import nn_rtirl

    monkeypatch.setattr(nn_rtirl, "_FLAT_STARTS", {})
    made = []
    adam = torch.optim.Adam
    monkeypatch.setattr(torch.optim, "Adam", lambda params, lr, **kw: made.append(lr) or adam(params, lr=lr, **kw))
    with SerialExecutor(small_data.scenarios) as ex:
        first = NnRtirlTrainer(small_data, small_config(), ex)
        assert made.count(0.05) == 1  # the flat start's optimiser
        second = NnRtirlTrainer(small_data, small_config(), ex)
        gan = GanRtirlTrainer(small_data, small_config(), ex)
        assert made.count(0.05) == 1, "computed again"
        assert second.weights_bytes() == first.weights_bytes() == state_dict_bytes(gan.net)
        nn_rtirl._FLAT_STARTS.clear()
        assert NnRtirlTrainer(small_data, small_config(), ex).weights_bytes() == first.weights_bytes()
        assert made.count(0.05) == 2
        other_seed = NnRtirlTrainer(small_data, small_config(seed=4), ex)
        fewer = TrainingData(small_data.train[:3], small_data.test, small_data.demos)
        other_data = NnRtirlTrainer(fewer, small_config(), ex)
    assert made.count(0.05) == 4
    assert len({first.weights_bytes(), other_seed.weights_bytes(), other_data.weights_bytes()}) == 3


def test_a_demonstration_excluded_while_a_run_trains_is_named_with_its_model(tmp_path, bundled, capsys):
    """The data is read once, at the start: a demonstration a researcher excluded meanwhile was
    learnt from, and nothing said so (a QA pass). The model's record names it; `ganrrt models`
    and `ganrrt train` say it."""
    from app.cli import main
    from app.wording import excluded_while_training

    root = _dataset_folder(tmp_path, bundled)
    with Store(tmp_path / "x.db") as store:
        store.import_folder(root)
        victim = next(d.db_id for d in store.demos() if d.scenario in TRAIN_IDS)
        rid = runner.create_run(store, "nn-rtirl", epochs=2, runs=1, nodes=800, patience=None, workers=1)

        def exclude_after_the_first(rec, tr):
            if tr.epoch == 1:
                store.exclude_demo(victim, by="Zed", reason="meanwhile")

        m = store.model(runner.execute_run(store, rid, progress=exclude_after_the_first))
        assert victim in m["training_demos"] and m["metrics"]["excluded_while_training"] == [victim]
        again = store.model(runner.execute_run(store, runner.create_run(store, "nn-rtirl", epochs=1, runs=1,
                                                                        nodes=800, workers=1)))
        assert victim not in again["training_demos"] and "excluded_while_training" not in again["metrics"]
    note = excluded_while_training(m["metrics"])
    assert note == f"1 demonstration it learnt from was excluded while it trained (id {victim}): train again to leave it out"
    assert main(["--db", str(tmp_path / "x.db"), "models"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith(m["ref"] + " "))
    assert line.endswith(f"  ({note})")
    assert excluded_while_training({"excluded_while_training": list(range(12))}).startswith(
        "12 demonstrations it learnt from were excluded while it trained (id 0, 1, 2, 3, 4, 5, 6, 7, 8, 9 and 2 more)")
