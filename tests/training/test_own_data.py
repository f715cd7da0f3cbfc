"""A researcher training on their own dataset folder: what it learns from (its excluded.csv, the
--source and --volunteer choice), and what a resume may and may not change (found by a QA pass:
each of these trained on other data than it said, or failed with a traceback)."""

from __future__ import annotations

import json
import os

import pytest
from support import demo_obj, write_demo

from app.cli import main
from storage.store import Store
from training import runner
from training.budget import MAX_SEED
from training.data import TrainingData

QUICK = ("--epochs", "3", "--runs", "1", "--nodes", "800", "--workers", "1", "--no-early-stop")


def run(db, *args):
    return main(["--db", str(db), "--bare", *args])


@pytest.fixture
def two_volunteers(small_dataset):
    """The small dataset with a second volunteer's demonstration of its one scenario."""
    write_demo(small_dataset / "demos" / "hall_a__v2.json", demo_obj(volunteer="v2"))
    return small_dataset


def exclude(root, demo):
    (root / "excluded.csv").write_text("demo,excluded_by,excluded_at,reason\n"
                                       f"{demo},qa,2026-12-20T10:00:00+00:00,drove into the wall\n")


def only_model(db) -> dict:
    with Store(db) as s:
        (m,) = s.models()
        return m


def interrupted_run(db, root, method="rtirl", **kw) -> int:
    """A run of ``method`` on ``root`` stopped after its first epoch, as a Ctrl-C would."""
    with Store(db) as store:
        rid = runner.create_run(store, method, epochs=3, runs=1, nodes=800, data_dir=str(root), patience=None,
                                workers=1, **kw)

        def stop(rec, tr):
            raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            runner.execute_run(store, rid, progress=stop)
        assert store.run(rid)["status"] == "interrupted" and store.run(rid)["epoch"] == 1
    return rid


def test_a_folders_excluded_demonstrations_are_not_trained_on(tmp_path, two_volunteers, capsys):
    exclude(two_volunteers, "hall_a__v2")
    db = tmp_path / "g.db"
    assert run(db, "train", "--method", "rtirl", *QUICK, "--data", str(two_volunteers)) == 0
    assert only_model(db)["training_demos"] == ["hall_a__v1"]  # both, before
    err = capsys.readouterr().err
    assert "learning from" in err
    # the progress bar's first epoch has no plans before it to change from: '-', not 'nan'
    assert "changed=-" in err and "nan" not in err, err[-500:]


def test_a_folders_demonstrations_are_chosen_by_volunteer_and_source(tmp_path, two_volunteers):
    data = TrainingData.from_folder(two_volunteers, volunteer="v2")
    assert data.demo_refs == ["hall_a__v2"]  # every demo of the folder, before
    assert TrainingData.from_folder(two_volunteers, source="import").demo_refs == ["hall_a__v1", "hall_a__v2"]
    with pytest.raises(ValueError, match="no training scenario has a teleop demonstration"):
        TrainingData.from_folder(two_volunteers, source="teleop")


def test_nothing_left_to_learn_from_says_the_demonstrations_are_excluded(tmp_path, small_dataset, capsys):
    exclude(small_dataset, "hall_a__v1")
    assert run(tmp_path / "g.db", "train", "--method", "rtirl", *QUICK, "--data", str(small_dataset)) == 2
    err = capsys.readouterr().err
    assert "no training scenario has a demonstration to learn from; 1 such demonstration(s) of training scenarios " \
           "are excluded" in err


def test_what_is_learnt_from_is_said_at_the_start_with_the_scenarios_left_out(tmp_path, small_dataset, capsys):
    """A scenario without a split beside a training one was left out without a word."""
    other = json.loads((small_dataset / "scenarios" / "hall_a.json").read_text())
    other.update(id="hall_b")
    other.pop("split")
    (small_dataset / "scenarios" / "hall_b.json").write_text(json.dumps(other))
    write_demo(small_dataset / "demos" / "hall_b__v1.json", {**demo_obj(), "scenario": "hall_b"})
    assert run(tmp_path / "g.db", "train", "--method", "rtirl", *QUICK, "--data", str(small_dataset)) == 0
    err = capsys.readouterr().err
    assert f"learning from the folder {small_dataset}: 1 training scenarios (1 demos), 0 test scenarios" in err
    assert "1 scenario(s) with demonstrations have no split (hall_b)" in err


def test_a_resume_after_the_data_changed_is_refused_and_the_run_waits_for_it(tmp_path, two_volunteers, capsys):
    db = tmp_path / "g.db"
    rid = interrupted_run(db, two_volunteers)
    kept = (two_volunteers / "demos" / "hall_a__v2.json").read_text()
    (two_volunteers / "demos" / "hall_a__v2.json").unlink()
    assert run(db, "train", "--resume", str(rid)) == 2
    assert f"run {rid} cannot resume: the data it trains on, the folder {two_volunteers}, changed since its " \
           "epochs so far learnt from it" in capsys.readouterr().err
    with Store(db) as s:
        assert s.run(rid)["status"] == "interrupted" and s.models() == []
    (two_volunteers / "demos" / "hall_a__v2.json").write_text(kept)  # the data back: it resumes
    assert run(db, "train", "--resume", str(rid)) == 0
    assert only_model(db)["training_demos"] == ["hall_a__v1", "hall_a__v2"]


def test_a_resume_after_the_stored_demonstrations_changed_is_refused(tmp_path, two_volunteers, capsys):
    db = tmp_path / "g.db"
    assert run(db, "import", str(two_volunteers)) == 0
    with Store(db) as store:
        rid = runner.create_run(store, "rtirl", epochs=3, runs=1, nodes=800, patience=None, workers=1)
        with pytest.raises(KeyboardInterrupt):
            runner.execute_run(store, rid, progress=lambda rec, tr: (_ for _ in ()).throw(KeyboardInterrupt))
        store.exclude_demo(store.demos(volunteer="v2")[0].db_id, by="qa")
        store.update_run(rid, status="cancelled")  # as the page's Cancel leaves it
    capsys.readouterr()
    assert run(db, "train", "--resume", str(rid)) == 2
    err = capsys.readouterr().err
    assert (f"ganrrt train: run {rid} cannot resume: the data it trains on, the stored demonstrations, changed since "
            "its epochs so far learnt from it (demonstrations or scenarios added, removed, excluded or edited); put "
            "the data back, or start a new run (`ganrrt train --method rtirl ...`)") in err, err  # not "of store (all"
    with Store(db) as s:
        # refused before anything was trained: left as it was (it was stored with the error)
        r = s.run(rid)
        assert (r["status"], r["error"], r["pid"], r["epoch"]) == ("cancelled", None, None, 1)


def test_a_relative_data_folder_is_kept_absolute_so_a_resume_elsewhere_reads_it(tmp_path, two_volunteers,
                                                                                 monkeypatch):
    db = tmp_path / "g.db"
    monkeypatch.chdir(two_volunteers.parent)
    rid = interrupted_run(db, two_volunteers.name)
    with Store(db) as s:
        assert s.run(rid)["params"]["data_dir"] == str(two_volunteers.resolve())
    monkeypatch.chdir(tmp_path.parent)  # no such folder here: the resume read "dataset" here, before
    assert run(db, "train", "--resume", str(rid)) == 0
    assert only_model(db)["training_demos"] == ["hall_a__v1", "hall_a__v2"]


def test_data_changed_before_the_first_epoch_is_what_the_run_trains_on(tmp_path, two_volunteers, capsys):
    """The digest is of the data the epochs learnt from: changed between creating a run and its first
    epoch, the run trains on the new data and resumes on it."""
    db = tmp_path / "g.db"
    with Store(db) as store:
        rid = runner.create_run(store, "rtirl", epochs=3, runs=1, nodes=800, data_dir=str(two_volunteers),
                                patience=None, workers=1)
    (two_volunteers / "demos" / "hall_a__v2.json").unlink()
    with Store(db) as store, pytest.raises(KeyboardInterrupt):
        runner.execute_run(store, rid, progress=lambda rec, tr: (_ for _ in ()).throw(KeyboardInterrupt))
    assert run(db, "train", "--resume", str(rid)) == 0, capsys.readouterr().err
    assert only_model(db)["training_demos"] == ["hall_a__v1"]


@pytest.mark.parametrize("option", [("--epochs", "9"), ("--method", "gan-rtirl"), ("--seed", "5"), ("--seed", "0"),
                                    ("--data", "elsewhere"), ("--volunteer", "v2"), ("--no-early-stop",),
                                    ("--pretrain-epochs", "0"), ("--margin", "0.2")])
def test_a_resume_refuses_what_would_make_another_run(tmp_path, two_volunteers, capsys, option):
    db = tmp_path / "g.db"
    rid = interrupted_run(db, two_volunteers)
    assert run(db, "train", "--resume", str(rid), *option) == 2
    err = capsys.readouterr().err
    assert f"--resume {rid} continues the run as it was started, so {option[0]} cannot be given with it" in err
    with Store(db) as s:
        assert s.run(rid)["status"] == "interrupted" and s.run(rid)["epoch"] == 1


def test_a_resume_may_make_its_model_the_apps(tmp_path, two_volunteers):
    db = tmp_path / "g.db"
    assert run(db, "train", "--method", "rtirl", *QUICK, "--data", str(two_volunteers)) == 0  # rtirl:1, active
    rid = interrupted_run(db, two_volunteers)
    assert run(db, "train", "--resume", str(rid), "--activate", "--workers", "1") == 0  # ignored, before
    with Store(db) as s:
        assert s.model_ref(s.active_model("rtirl")["id"]) == "rtirl:2"


def test_a_ctrl_c_inside_a_compiled_planner_interrupts_the_run(tmp_path, small_dataset):
    """With one worker the planner runs in this process; numba hands a Ctrl-C on as a SystemError
    with the interrupt as its cause, and the run was stored as failed with a traceback."""
    db = tmp_path / "g.db"
    with Store(db) as store:
        rid = runner.create_run(store, "rtirl", epochs=3, runs=1, nodes=800, data_dir=str(small_dataset),
                                workers=1)

        def numba_style(rec, tr):
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as e:
                raise SystemError("CPUDispatcher(<function _grow_tree>) returned a result with an exception set") \
                    from e

        with pytest.raises(KeyboardInterrupt):
            runner.execute_run(store, rid, progress=numba_style)
        assert store.run(rid)["status"] == "interrupted" and store.run(rid)["error"] is None


def test_rtirl_whose_every_plan_fails_registers_no_model(tmp_path, small_dataset, capsys, monkeypatch):
    """It registered a model of NaN weights (and made it active); the networks' trainers refused."""
    import training.trainer

    # the smallest training budget reaches this small hall's goal: every plan is made with 2 nodes
    # instead (one planning process: in this one)
    real = training.trainer.plan
    monkeypatch.setattr(training.trainer, "plan", lambda *a, **k: real(*a, **{**k, "nodes": 2}))
    db = tmp_path / "g.db"
    assert run(db, "train", "--method", "rtirl", "--epochs", "2", "--runs", "1", "--nodes", "200", "--workers", "1",
               "--data", str(small_dataset)) == 2
    assert "run 1 failed: every plan of epoch 1 failed to reach its goal with 200 RRT* nodes" in capsys.readouterr().err
    with Store(db) as s:
        assert s.models() == [] and s.run(1)["status"] == "failed"


def test_a_seed_torch_cannot_take_is_refused_before_a_run_exists(tmp_path, small_dataset, capsys):
    db = tmp_path / "g.db"
    with pytest.raises(SystemExit) as e:
        run(db, "train", "--method", "nn-rtirl", "--seed", str(2**64), "--data", str(small_dataset))
    assert e.value.code == 2
    assert f"must be at most {MAX_SEED}" in capsys.readouterr().err
    with Store(db) as s, pytest.raises(runner.RunError, match="--seed: must be at most"):
        runner.create_run(s, "nn-rtirl", seed=MAX_SEED + 1, data_dir=str(small_dataset))
    # the largest seed trains: torch is seeded with seed * 1000 + epoch
    assert run(db, "train", "--method", "gan-rtirl", "--seed", str(MAX_SEED), "--epochs", "1", "--runs", "1",
               "--nodes", "800", "--workers", "1", "--data", str(small_dataset)) == 0


def test_a_second_resume_of_a_running_run_is_refused_before_it_says_it_resumes(tmp_path, two_volunteers, capsys):
    db = tmp_path / "g.db"
    rid = interrupted_run(db, two_volunteers)
    with Store(db) as s:
        s.claim_run(rid, os.getppid())  # a live process of another pid trains it
    assert run(db, "train", "--resume", str(rid)) == 2
    err = capsys.readouterr().err
    assert f"run {rid} is being trained by process {os.getppid()} already" in err
    assert "resuming" not in err


def test_a_model_that_is_training_s_starting_point_is_said_to_be(tmp_path, small_dataset, capsys, monkeypatch):
    from training.trainer import IrlTrainer

    real = IrlTrainer.batch_metrics

    def flat(self, batch):  # every epoch fits the training scenarios equally well: a tie throughout
        return {**real(self, batch), "train_homotopy": 0.5}

    monkeypatch.setattr(IrlTrainer, "batch_metrics", flat)
    assert run(tmp_path / "g.db", "train", "--method", "rtirl", *QUICK, "--data", str(small_dataset)) == 0
    assert "warning: the model registered is the one training started from" in capsys.readouterr().err


def test_an_evaluation_of_a_folder_leaves_its_excluded_demonstrations_out(tmp_path, two_volunteers, capsys):
    exclude(two_volunteers, "hall_a__v2")
    assert run(tmp_path / "g.db", "eval", "--data", str(two_volunteers), "--split", "train", "--planners", "rrt",
               "--runs", "1", "--nodes", "500", "--workers", "1", "--overlays", "0", "--out", str(tmp_path / "e")) == 0
    assert ", 1 demonstrations, " in capsys.readouterr().out  # 2, before


def test_the_model_list_says_which_gan_never_learnt(tmp_path, capsys):
    db = tmp_path / "g.db"
    with Store(db) as s:
        s.save_model("gan-rtirl", {}, b"w", [], [], {"discriminator_learned": False, "epochs": 3})
        s.save_model("gan-rtirl", {}, b"w", [], [], {"discriminator_learned": True, "epochs": 3})
    assert run(db, "models") == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("gan-rtirl:")]
    assert [r.endswith("(D at chance throughout: the GAN did not learn)") for r in rows] == [True, False]


def test_train_takes_g_s_pretraining_for_gan_rtirl_and_refuses_it_for_the_others(tmp_path, two_volunteers, capsys):
    db = tmp_path / "g.db"
    assert run(db, "train", "--resume", "99", "--pretrain-epochs", "0") == 2  # no such run: said first
    assert "--resume: no training run 99 (see `ganrrt runs`)" in capsys.readouterr().err
    assert run(db, "train", "--method", "rtirl", "--pretrain-epochs", "2", "--data", str(two_volunteers)) == 2
    assert "--pretrain-epochs: G's pre-training is GAN-RTIRL's, not rtirl's" in capsys.readouterr().err
    assert run(db, "train", "--method", "gan-rtirl", "--pretrain-epochs", "0", "--epochs", "1", "--runs", "1",
               "--nodes", "800", "--workers", "1", "--data", str(two_volunteers)) == 0, capsys.readouterr().err
    assert "note:" not in capsys.readouterr().err
    m = only_model(db)
    assert m["params"]["pretrain_gen_epochs"] == 0 and m["params"]["train"]["pretrain_epochs"] == 0
    # (epoch 1 of a run with G's pre-training would be NN-RTIRL's step: marked in the log)
    assert not m["log"][0].get("gen/pretrain")
    # a run that is pre-training all along is said to be, before it trains
    assert run(db, "train", "--method", "gan-rtirl", "--epochs", "1", "--runs", "1", "--nodes", "300",
               "--workers", "1", "--data", str(two_volunteers)) == 0
    assert "note: G's pre-training by NN-RTIRL (10 epochs) takes the whole run of 1" in capsys.readouterr().err


def test_train_writes_its_curves_as_a_png_beside_the_database(tmp_path, small_dataset, capsys):
    """The curves were drawn only on the Retraining tab: a terminal's training left no picture of
    itself (a QA pass of the pictures)."""
    import cv2

    db = tmp_path / "lab" / "g.db"
    db.parent.mkdir()
    assert run(db, "train", "--method", "rtirl", *QUICK, "--data", str(small_dataset)) == 0
    png = tmp_path / "lab" / "g-training" / "run-1-curves.png"
    assert f"curves: {png}" in capsys.readouterr().out
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] >= 300 and img.std() > 10  # a chart, not an empty page


def test_curves_that_cannot_be_written_leave_the_training_done(tmp_path, small_dataset, capsys):
    db = tmp_path / "g.db"
    (tmp_path / "g-training").write_text("a file where the folder would go")
    assert run(db, "train", "--method", "rtirl", *QUICK, "--data", str(small_dataset)) == 0
    captured = capsys.readouterr()
    assert "warning: the curves were not written:" in captured.err and "curves:" not in captured.out
    with Store(db) as s:
        assert s.run(1)["status"] == "finished"


def test_a_run_that_stopped_early_says_so_and_why(tmp_path, small_dataset, capsys, monkeypatch):
    """It ended "finished: epoch 10 of 25", its curves drawn to 25, and nothing said that the
    paths had stopped changing."""
    from training.curves import curves_figure
    from training.trainer import IrlTrainer

    # this one scenario's plan flips class now and then: here the paths "stop changing" at epoch 12
    monkeypatch.setattr(IrlTrainer, "converged", lambda self: self.epoch == 12)
    db = tmp_path / "g.db"
    assert run(db, "train", "--method", "rtirl", "--epochs", "25", "--runs", "1", "--nodes", "800", "--workers", "1",
               "--data", str(small_dataset)) == 0
    with Store(db) as s:
        ended = s.run_progress(1)
    n = ended["epoch"]
    assert ended["status"] == "finished" and n == 12
    why = f"stopped early at epoch {n} of 25: the planned paths had stopped changing homotopy class"
    assert capsys.readouterr().out.splitlines()[-1].startswith(f"run 1 {why}")
    assert run(db, "runs") == 0
    assert why in capsys.readouterr().out.splitlines()[1]
    assert curves_figure(ended).axes[0].get_xlim() == (0.5, n + 0.5)  # the epochs it trained, not 25
    assert run(db, "train", "--method", "rtirl", *QUICK, "--data", str(small_dataset)) == 0  # every epoch: no word
    assert "stopped early" not in capsys.readouterr().out


def test_an_empty_data_folder_is_named_with_what_it_lacks(tmp_path, small_dataset, capsys):
    """`ganrrt train --data` on a folder with empty maps/, scenarios/ and demos/ said only "no
    training scenario has a demonstration to learn from"."""
    empty = tmp_path / "empty"
    for sub in ("maps", "scenarios", "demos"):
        (empty / sub).mkdir(parents=True)
    assert run(tmp_path / "g.db", "train", "--method", "rtirl", *QUICK, "--data", str(empty)) == 2
    assert capsys.readouterr().err.strip() == (f"ganrrt train: the folder {empty} holds no scenarios to train on "
                                               "(no scenario file in its scenarios/)")
    assert run(tmp_path / "g.db", "eval", "--planners", "rrt", "--data", str(empty)) == 2
    assert f"--data: the folder {empty} holds no scenarios to evaluate on" in capsys.readouterr().err
    for p in (small_dataset / "demos").iterdir():
        p.unlink()
    assert run(tmp_path / "g.db", "train", "--method", "rtirl", *QUICK, "--data", str(small_dataset)) == 2
    assert capsys.readouterr().err.strip() == (f"ganrrt train: the folder {small_dataset} holds no demonstrations "
                                               "to learn from (no demonstration file in its demos/)")


def test_an_unreadable_excluded_csv_is_refused_in_the_words_of_the_command(tmp_path, small_dataset, capsys):
    """`ganrrt train --data` said such a dataset "is not imported, even with --partial"."""
    (small_dataset / "excluded.csv").write_text("who,when\nhall_a__v1,qa\n")
    assert run(tmp_path / "g.db", "train", "--method", "rtirl", *QUICK, "--data", str(small_dataset)) == 2
    err = capsys.readouterr().err
    assert "excluded.csv cannot be read is not trained on (which demonstrations it excludes cannot be told)" in err
    assert "imported" not in err and "--partial" not in err, err
    assert run(tmp_path / "g.db", "eval", "--planners", "rrt", "--data", str(small_dataset)) == 2
    err = capsys.readouterr().err
    assert "cannot be read is not evaluated on (which" in err and "--partial" not in err, err
    assert run(tmp_path / "g.db", "import", str(small_dataset)) == 2  # an import's words stay
    assert "cannot be read is not imported, even with --partial (which" in capsys.readouterr().err
