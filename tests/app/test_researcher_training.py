"""Retraining from the researcher page: a real training process on a tiny
dataset (2 training scenarios, 1 test scenario, R = 1, 1000 nodes, one
planning process), started, watched, refused twice, cancelled, resumed,
finished into a new model version, and trained again without an excluded
demonstration.
"""

from __future__ import annotations

import os
import re
import time

import numpy as np
import pytest
from researcher_fixtures import ALICE, open_researcher, poll, sign_in

pytestmark = pytest.mark.slow


def set_training(c, epochs: int, early_stop: bool = False) -> None:
    c.set_value("Epochs", epochs)
    c.set_value("Plans per scenario", 1)
    c.set_value("RRT* nodes", 1000)
    c.set_value("Stop early", early_stop)


def status_history(c) -> list[str]:
    """Every text the training status line has shown, in order."""
    with c.cond:
        # the status line reads "**Run N: METHOD**, status: ..." (the message line above it never does)
        uuid = next(el.uuid for el in c.gui.values()
                    if el.type == "GuiMarkdownMessage" and "**Run 1: " in (el.props.get("_markdown") or ""))
    out = []
    for rec in list(c.log):
        m = rec.message
        if m["type"] == "GuiUpdateMessage" and m["uuid"] == uuid and "_markdown" in m["updates"]:
            out.append(m["updates"]["_markdown"])
    return out


def wait_status(c, app, run_id: int, status: str, timeout: float = 90.0) -> dict:
    def check():
        run = app.store.run_progress(run_id)
        return run if run and run["status"] == status else None

    try:
        return poll(check, timeout, f"run {run_id} to be {status}")
    except AssertionError:
        print(app.training.log_tail(run_id, 3000))
        raise


def test_a_training_started_from_the_page_finishes_into_a_new_model(rserver):
    app = rserver.apps["researcher"]
    with open_researcher(rserver) as c:
        sign_in(c)
        set_training(c, epochs=3)
        # G's pre-training is GAN-RTIRL's: its number is shown for that method only
        assert c.element("G's pre-training epochs", shown=None).props["visible"] is True
        c.set_value("Method", "NN-RTIRL")
        c.wait_for(lambda: c.element("G's pre-training epochs", shown=None).props["visible"] is False,
                   what="the pre-training number hidden for NN-RTIRL")
        c.set_value("Method", "GAN-RTIRL")
        c.wait_for(lambda: c.element("G's pre-training epochs", shown=None).props["visible"] is True,
                   what="the pre-training number shown again")
        c.set_value("G's pre-training epochs", 1)
        tab = app.sessions()[0].tab("training")
        poll(lambda: tab.pretrain.value == 1 and tab.method.value == "GAN-RTIRL", 5, "the choices to arrive")
        c.click("Start training")
        c.wait_markdown("Run 1 started", timeout=20)
        assert "GAN-RTIRL, 3 epochs, seed 0, all" in c.markdown() and "Note:" not in c.markdown()
        assert rserver.store.run(1)["params"]["pretrain_epochs"] == 1
        c.wait_markdown("1000 nodes, G pre-trained by NN-RTIRL in its first 1 epoch).", timeout=20)

        # A second start while the first trains is refused, with the reason.
        c.click("Start training")
        c.wait_markdown("Not started:** Run 1 (GAN-RTIRL) is still training", timeout=10)
        assert len(rserver.store.runs()) == 1

        # It trains in a process of its own, on this test's database.
        proc = app.training.processes[1]
        assert proc.pid != os.getpid()
        assert proc.args[-3:] == ["train", "--resume", "1"] and str(rserver.store.path.resolve()) in proc.args

        # Progress: the status line, the progress bar and the curves, while it runs.
        c.wait_markdown("running: epoch", timeout=60)
        # whose run it is, and why Start is greyed out (another researcher saw neither)
        c.wait_markdown("Started by **Ada** from the researcher page. One training at a time: *Start training* "
                        "waits until it ends.")
        c.wait_for(lambda: (img := c.image(uuid=chart_uuid(c))) is not None and img.shape[0] > 100,
                   timeout=20, what="the curves")
        first_chart = c.image(uuid=chart_uuid(c))
        run = wait_status(c, app, 1, "finished")
        c.wait_markdown("finished: epoch 3 of 3", timeout=10)
        c.wait_for(lambda: not np.array_equal(c.image(uuid=chart_uuid(c)), first_chart), timeout=10,
                   what="the curves to change after more epochs")
        history = status_history(c)
        running = [t for t in history if "running: epoch" in t]
        assert running and "running: epoch 3 of 3" not in running[0], history
        # (waited for: the bar is set after the status line)
        c.wait_for(lambda: any(el.type == "GuiProgressBarMessage" and el.value == 100.0 for el in c.gui.values()),
                   timeout=10, what="the progress bar at 100% once finished")

        # The new model version, with its test metrics, in the page and the store.
        c.wait_markdown("| model | **gan-rtirl:1** (id", timeout=10)
        md = c.markdown()
        assert "test homotopy rate" in md and "It is the model the app uses." in md  # the first of its kind
        # the test columns say how they were measured: the curves' test line reads alike and differs
        assert "| test homotopy rate (3 plans per scenario, when stored) |" in md
        assert "Test columns: the test split planned 3 times per scenario with the registered weights" in md
        model = rserver.store.model(run["model_id"])
        assert model["ref"] == "gan-rtirl:1" and model["run_id"] == 1
        assert model["metrics"]["epochs"] == 3 and "test_homotopy_rate" in model["metrics"]
        assert [r["epoch"] for r in model["log"]] == [1, 2, 3]
        # one epoch of G pre-trained by NN-RTIRL, as chosen, then D's judgement
        assert model["params"]["pretrain_gen_epochs"] == 1
        assert [bool(r.get("gen/pretrain")) for r in model["log"]] == [True, False, False]
        assert {"gen/loss", "disc/loss", "disc/acc", "train_homotopy", "test_homotopy", "train_fd"} <= set(model["log"][0])
        assert rserver.store.active_model("gan-rtirl")["id"] == model["id"]
        c.wait_markdown("gan-rtirl:1 (id", timeout=10)  # listed among the models (refreshed after the result)
    poll(lambda: proc.poll() is not None, 30, "the training process to exit")


def chart_uuid(c) -> str:
    with c.cond:
        # the training tab's curves: the first image element after the progress bar
        ids = [el.uuid for el in c.gui.values() if el.type == "GuiImageMessage"]
    return ids[0]


def test_cancel_then_resume(rserver):
    app = rserver.apps["researcher"]
    with open_researcher(rserver) as c:
        sign_in(c)
        # long enough to be cancelled mid-way (an epoch takes ~0.2 s here). With 20 epochs a slow moment
        # between the Cancel button showing and the click could let the run finish first; the test
        # failed once that way or another (not reproduced), so the run is three times as long.
        set_training(c, epochs=60)
        c.set_value("Method", "RTIRL")
        c.click("Start training")
        c.wait_markdown("Run 1 started", timeout=20)
        c.wait_for(lambda: c.element("Cancel training") is not None, timeout=60, what="the cancel button")
        c.click("Cancel training")
        c.wait_markdown("stops after the epoch in progress", timeout=10)
        run = wait_status(c, app, 1, "cancelled")
        assert 1 <= run["epoch"] < 60 and run["model_id"] is None
        c.wait_markdown("cancelled: epoch", timeout=10)

        c.click("Resume training")
        c.wait_markdown("Run 1 resumes", timeout=10)
        run = wait_status(c, app, 1, "finished")
        assert run["epoch"] == 60 and [r["epoch"] for r in run["log"]] == list(range(1, 61))
        assert rserver.store.model(run["model_id"])["ref"] == "rtirl:1"
        # the outcome is in the details: "Run 1 resumes after epoch N." stayed above it
        c.wait_markdown("finished: epoch 60 of 60", timeout=10)
        c.wait_for(lambda: "Run 1 resumes" not in c.markdown(), timeout=10, what="the resumes line to go")


def test_an_excluded_demo_is_left_out_of_the_next_training(rserver):
    from training.networks import CostNet, state_dict_bytes

    app = rserver.apps["researcher"]
    store = rserver.store
    # An older model is the app's: the new one is offered to replace it.
    old_id, _ = store.save_model("gan-rtirl", {"hidden": 10, "floor": 0.05}, state_dict_bytes(CostNet()), [], [], {})
    store.set_active_model(old_id)
    alice = store.demos(volunteer=ALICE)[0]

    with open_researcher(rserver) as c:
        sign_in(c, name="Ada")
        # Data tab: pick Alice's demo on corridor_a and exclude it, with a reason.
        c.set_value("Scenario", next(o for o in c.wait_element("Scenario").props["options"]
                                     if o.startswith("corridor_a ")))
        c.set_value("Demo", f"#{alice.db_id} {ALICE} (teleop)")
        c.wait_markdown(f"by **{ALICE}**")
        c.set_value("Reason", "drove into the wall on purpose")
        c.click("Exclude this demo")
        c.wait_markdown("**Excluded** by Ada on")
        assert "drove into the wall on purpose" in c.markdown()
        info = next(d for d in store.demo_info() if d["id"] == alice.db_id)
        assert info["excluded_by"] == "Ada" and info["excluded_at"] and info["exclude_reason"]

        set_training(c, epochs=2)
        c.click("Start training")
        c.wait_markdown("Run 1 started", timeout=20)
        run = wait_status(c, app, 1, "finished")
        new = store.model(run["model_id"])
        train_ids = {d.db_id for d in store.demos(include_excluded=True) if d.scenario in ("corridor_a", "corridor_b")}
        assert alice.db_id not in new["training_demos"]
        assert set(new["training_demos"]) == train_ids - {alice.db_id}

        # Not the app's model yet: make it so from the page.
        c.wait_markdown("The app still uses gan-rtirl:1", timeout=10)
        # the epoch's line gives its rates as the tables do, to one decimal
        assert re.search(r"Epoch 2: train homotopy \d+\.\d%, test \d+\.\d%", c.markdown()), c.markdown()
        c.click("Make it the app's model")
        c.wait_markdown(f"**{new['ref']} is now the gan-rtirl model the app uses.**")
        assert store.active_model("gan-rtirl")["id"] == new["id"]
        c.wait_markdown("It is the model the app uses.", timeout=10)
        # Made the old one again elsewhere (a terminal's `ganrrt models activate`): the run's lines
        # follow, as the models table does (they stayed "It is the model the app uses", a QA pass).
        store.set_active_model(old_id)
        c.wait_markdown("The app still uses gan-rtirl:1", timeout=10)
        c.wait_element("Make it the app's model")  # shown again (wait_element waits for a shown one)

        # Included again, it would be back in the data.
        c.click("Include it again")
        c.wait_for(lambda: next(d for d in store.demo_info() if d["id"] == alice.db_id)["excluded_at"] is None,
                   what="the demo to be included")


def test_the_time_per_epoch_is_read_from_when_epochs_ended():
    """An epoch's own time (planning and updates) left out its checkpoint and the rest: the
    page's estimate read 1.3-4.6 s where epochs took 4.7-12 s."""
    from app.researcher_training import _seconds_per_epoch

    log = [{"epoch": k + 1, "t_epoch": 1.0, "at": at} for k, at in enumerate([100.0, 110.0, 120.0, 600.0, 610.0])]
    assert _seconds_per_epoch(log) == 10.0  # the pause of a resume (480 s) does not count
    assert _seconds_per_epoch(log[:1]) == 1.0  # one epoch: its own time
    assert _seconds_per_epoch([{"epoch": 1}]) is None


@pytest.mark.parametrize("params,first_epoch,words", [
    ({"pretrain_epochs": 0}, {}, "G not pre-trained)."),
    ({"pretrain_epochs": 2}, {"gen/pretrain": True}, "G pre-trained by NN-RTIRL in its first 2 epochs)."),
    # created before the option: the first epoch says which default it had
    ({}, {"gen/pretrain": True}, "G pre-trained by NN-RTIRL in its first 10 epochs (the whole run: D never moves G))."),
    ({}, {}, "G not pre-trained)."),
    ({"pretrain_epochs": 3}, {"gen/pretrain": True}, "in its first 3 epochs (the whole run: D never moves G))."),
])
def test_a_gan_rtirl_runs_line_says_how_long_g_is_pre_trained(rserver, params, first_epoch, words):
    store = rserver.store
    base = {"method": "gan-rtirl", "epochs": 3, "seed": 0, "runs": 1, "nodes": 1000, "source": "all"}
    rid = store.create_run("gan-rtirl", {**base, **params}, epochs=3)
    store.update_run(rid, status="interrupted", epoch=1, log=[{"epoch": 1, "train_homotopy": 0.5, **first_epoch}])
    with open_researcher(rserver) as c:
        sign_in(c)
        c.wait_markdown(f"**Run {rid}: GAN-RTIRL**, interrupted: epoch 1 of 3", timeout=20)
        c.wait_markdown(words, timeout=10)


def test_a_run_trained_on_a_folder_says_so(rserver):
    """A `ganrrt train --data DIR` run read "all demos", as if it had learnt from the stored ones."""
    store = rserver.store
    params = {"method": "nn-rtirl", "epochs": 3, "seed": 0, "runs": 1, "nodes": 1000, "source": "all",
              "data_dir": "/home/r/lab_demos"}
    rid = store.create_run("nn-rtirl", params, epochs=3)
    store.update_run(rid, status="interrupted", epoch=1, log=[{"epoch": 1, "train_homotopy": 0.5}])
    with open_researcher(rserver) as c:
        sign_in(c)
        c.wait_markdown(f"**Run {rid}: NN-RTIRL**, interrupted: epoch 1 of 3 (seed 0, all demos of the folder "
                        "`/home/r/lab_demos`, not the stored demos, R = 1", timeout=20)


def test_the_pages_number_fields_have_the_command_lines_bounds(rserver):
    """The page took 1-500 epochs and 200-50000 nodes, `ganrrt train` 1-99999999999 and 2-1000000:
    one set of bounds (planner/limits.py) for both."""
    from planner.limits import MAX_EPOCHS, MAX_NODES, MAX_SEED, MIN_TRAIN_NODES

    with open_researcher(rserver) as c:
        sign_in(c)
        bounds = {label: (el.props["min"], el.props["max"]) for label in
                  ("Epochs", "Seed", "RRT* nodes", "G's pre-training epochs")
                  if (el := c.wait_element(label, shown=None))}
    assert bounds == {"Epochs": (1, MAX_EPOCHS), "Seed": (0, MAX_SEED), "RRT* nodes": (MIN_TRAIN_NODES, MAX_NODES),
                      "G's pre-training epochs": (0, MAX_EPOCHS)}


def test_every_number_field_of_the_researcher_page_says_its_bounds(rserver):
    """The browser sets a value outside a field's bounds to the nearer one as the field is left:
    0 epochs became 1 and 30 nodes 200, and no page said what the bounds were (a QA pass). Every
    number field of every tab names its own in its hint."""
    from app.wording import number_hint

    with open_researcher(rserver) as c:
        sign_in(c)
        c.wait_element("Goal tolerance (m)", shown=None)  # the Editor, the last tab built
        with c.cond:
            fields = [el for el in c.gui.values() if el.type == "GuiNumberMessage"]
    assert len(fields) >= 12, [el.label for el in fields]
    for el in fields:
        lo, hi = el.props["min"], el.props["max"]
        assert lo is not None and hi is not None, el.label
        whole = float(el.props["step"]).is_integer()  # its input drops a typed point ("2.5" became 25): said
        assert number_hint(lo, hi, whole=whole) in (el.props.get("hint") or ""), (el.label, el.props.get("hint"))
        assert ("A whole number from" in el.props["hint"]) == whole, (el.label, el.props.get("hint"))
    assert number_hint(200, 1_000_000) == "From 200 to 1,000,000; a value outside becomes the nearer of the two."
    assert number_hint(0, 5, whole=True) == "A whole number from 0 to 5; a value outside becomes the nearer of the two."
    assert number_hint(0.05, 2.0, "How near.") == "How near. From 0.05 to 2; a value outside becomes the nearer of the two."


def test_a_killed_runs_status_reads_the_same_in_the_run_list_and_its_details(rserver):
    """Killed (SIGTERM), a run stayed 'running' in the store: the page's run list said "run 6:
    NN-RTIRL, running" where its details said "interrupted (its process is gone)"."""
    import subprocess
    import sys

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    store = rserver.store
    params = {"method": "nn-rtirl", "epochs": 3, "seed": 0, "runs": 1, "nodes": 1000, "source": "all"}
    rid = store.create_run("nn-rtirl", params, epochs=3, pid=gone.pid)
    store.update_run(rid, status="running", epoch=1, log=[{"epoch": 1, "train_homotopy": 0.5}])
    with open_researcher(rserver) as c:
        sign_in(c)
        c.wait_markdown(f"**Run {rid}: NN-RTIRL**, interrupted (its process is gone): epoch 1 of 3", timeout=20)
        c.wait_for(lambda: f"run {rid}: NN-RTIRL, interrupted" in c.element("Show run").props["options"],
                   timeout=10, what="the run list to say interrupted")
        assert f"run {rid}: NN-RTIRL, running" not in c.element("Show run").props["options"]


def test_a_run_that_stopped_early_says_so_in_its_details(rserver):
    """"finished: epoch 10 of 25", and nothing said why (the run's log never held the trainer's flag)."""
    store = rserver.store
    params = {"method": "nn-rtirl", "epochs": 25, "seed": 0, "runs": 1, "nodes": 1000, "source": "all"}
    rid = store.create_run("nn-rtirl", params, epochs=25)
    log = [{"epoch": k, "train_homotopy": 0.5} for k in range(1, 11)]
    mid, _ = store.save_model("nn-rtirl", {}, b"w", [], log, {"epochs": 10, "best_epoch": 10, "converged": True},
                              run_id=rid)
    store.update_run(rid, status="finished", epoch=10, log=log, model_id=mid)
    with open_researcher(rserver) as c:
        sign_in(c)
        c.wait_markdown(f"**Run {rid}: NN-RTIRL**, finished: epoch 10 of 25", timeout=20)
        c.wait_markdown("Stopped early at epoch 10 of 25: the planned paths had stopped changing homotopy class",
                        timeout=10)


def test_a_chosen_volunteer_whose_demos_another_researcher_excludes_stays_chosen_and_start_refuses(rserver):
    """viser moves a dropdown's value its options lose to the first option: another researcher's
    exclusion of every demo of the chosen volunteer switched the choice to another volunteer
    unseen, and Start trained on that one (a QA pass). The choice stays, the page says why it
    cannot train, and Start refuses it by name."""
    app = rserver.apps["researcher"]
    alice = rserver.store.demos(volunteer=ALICE)
    assert len(alice) == 1
    with open_researcher(rserver) as ada, open_researcher(rserver) as bob:
        sign_in(ada, name="Ada")
        sign_in(bob, name="Bob")
        ada.set_value("Demonstrations", "one volunteer")
        ada.set_value("Volunteer", ALICE)
        tab = next(s for s in app.sessions() if s.researcher == "Ada").tab("training")
        ada.wait_for(lambda: tab.volunteer.value == ALICE, what="the choice to reach the server")
        # Bob excludes Alice's only demonstration on his Data tab
        bob.set_value("Scenario", next(o for o in bob.wait_element("Scenario").props["options"]
                                       if o.startswith("corridor_a ")))
        bob.set_value("Demo", f"#{alice[0].db_id} {ALICE} (teleop)")
        bob.wait_markdown(f"by **{ALICE}**")
        bob.click("Exclude this demo")
        bob.wait_markdown("**Excluded** by Bob on")
        ada.wait_markdown(f"**{ALICE} has no demonstration in use now** (excluded meanwhile)")
        assert tab.volunteer.value == ALICE and ALICE in tab.volunteer.options  # not switched to another
        set_training(ada, epochs=1)
        ada.click("Start training")
        ada.wait_markdown("**Not started:**", timeout=20)
        assert ALICE in ada.markdown().split("**Not started:**")[1]
        # a later refresh of the lists (any demo stored anywhere) leaves that line: it said its news again
        # over it, and the refusal was gone before the page read it (a CI run)
        app.data_changed(None, "demos")
        time.sleep(1.0)
        assert "**Not started:**" in ada.markdown() and "has no demonstration in use now" not in ada.markdown()
    assert rserver.store.runs() == []  # nothing trained
