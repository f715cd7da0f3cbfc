"""Who is training a run: the researcher page's TrainingMonitor and the store's
claim, against trainings this server did not start (``ganrrt train`` in a
terminal, another server), with real processes standing in for them."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.researcher_training import TrainingMonitor, TrainingRefused
from storage.store import StoreError
from training import runner

PARAMS = {"method": "rtirl", "epochs": 3, "seed": 0, "runs": 1, "nodes": 1000, "source": "all"}


@pytest.fixture
def other_process():
    """A live process that is not this one (the terminal's `ganrrt train`)."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    yield proc
    proc.kill()
    proc.wait()


@pytest.fixture
def gone_pid():
    """The pid of a process that has exited (a training that was killed)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@pytest.mark.parametrize("status", ["queued", "running"])
def test_a_run_another_process_owns_blocks_start_and_resume(fresh_store, other_process, status):
    run_id = fresh_store.create_run("rtirl", PARAMS, 3, pid=other_process.pid)
    if status == "running":
        fresh_store.update_run(run_id, status="running")
    monitor = TrainingMonitor(fresh_store)
    assert fresh_store.runs()[0]["pid"] == other_process.pid
    assert monitor.active()["id"] == run_id
    assert monitor.poll().active["id"] == run_id
    assert not monitor.resumable(fresh_store.run_progress(run_id))
    with pytest.raises(TrainingRefused, match=f"Run {run_id} .* is still training"):
        monitor.start(method="rtirl", epochs=2, seed=0)
    with pytest.raises(TrainingRefused, match=f"Run {run_id} is training already"):
        monitor.resume(run_id)
    assert monitor.processes == {} and len(fresh_store.runs()) == 1  # nothing launched, nothing created


def test_a_run_whose_owner_is_gone_is_resumable(fresh_store, gone_pid):
    run_id = fresh_store.create_run("rtirl", PARAMS, 3, pid=gone_pid)
    fresh_store.update_run(run_id, status="running")
    monitor = TrainingMonitor(fresh_store)
    assert monitor.active() is None
    assert monitor.resumable(fresh_store.run_progress(run_id))



def test_a_run_whose_owner_exited_unreaped_is_resumable(fresh_store):
    """An owner that exited but was never reaped (a zombie: an orphaned `ganrrt
    train` under a container init that does not reap) is not training its run;
    it had looked alive to the page for good."""
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        stat = Path(f"/proc/{zombie.pid}/stat")
        deadline = time.monotonic() + 10
        while stat.read_text().rsplit(")", 1)[1].split()[0] != "Z":  # exited; not waited for yet
            assert time.monotonic() < deadline, "the child did not exit"
            time.sleep(0.05)
        run_id = fresh_store.create_run("rtirl", PARAMS, 3, pid=zombie.pid)
        fresh_store.update_run(run_id, status="running")
        monitor = TrainingMonitor(fresh_store)
        assert monitor.active() is None and monitor.resumable(fresh_store.run_progress(run_id))
        assert fresh_store.claim_run(run_id, 12345) == "running"  # the claim sees it gone too
    finally:
        zombie.wait()

def test_a_resumed_run_counts_as_training_before_its_process_claims_it(fresh_store, tmp_path, gone_pid,
                                                                       small_dataset):
    """Resume, then Start at once: the resumed run stayed 'interrupted' until its
    process claimed it, so Start began a second training beside it."""
    fresh_store.import_folder(small_dataset)  # something to train on: a resume checks it first
    slow = tmp_path / "slow-python"
    slow.write_text("#!/bin/sh\nsleep 60\n")  # a training process that has not claimed its run yet
    slow.chmod(0o755)
    run_id = fresh_store.create_run("rtirl", PARAMS, 3, pid=gone_pid)
    fresh_store.update_run(run_id, status="interrupted", epoch=1, pid=None)
    monitor = TrainingMonitor(fresh_store, python=str(slow), cwd=tmp_path)
    monitor.resume(run_id)
    try:
        run = fresh_store.run(run_id)
        assert run["status"] == "queued" and run["pid"] == monitor.processes[run_id].pid
        assert monitor.active()["id"] == run_id and not monitor.resumable(fresh_store.run_progress(run_id))
        with pytest.raises(TrainingRefused, match=f"Run {run_id} .* is still training"):
            monitor.start(method="rtirl", epochs=2, seed=0)
        with pytest.raises(TrainingRefused, match=f"Run {run_id} is training already"):
            monitor.resume(run_id)
        assert len(fresh_store.runs()) == 1 and len(monitor.processes) == 1
    finally:
        monitor.processes[run_id].kill()
        monitor.processes[run_id].wait()
    # its process died before claiming the run: failed, and resumable from epoch 1 again
    monitor.poll()
    run = fresh_store.run(run_id)
    assert run["status"] == "failed" and "before it began training" in run["error"] and run["epoch"] == 1
    assert monitor.resumable(fresh_store.run_progress(run_id))


def test_who_started_a_run_on_a_page_is_known_after_the_server_restarts(fresh_store, tmp_path, gone_pid,
                                                                        small_dataset):
    """The training process outlives its server; the restarted server's page said the run was started
    outside it (a QA pass). A second monitor on the same store stands for the restarted server."""
    fresh_store.import_folder(small_dataset)
    slow = tmp_path / "slow-python"
    slow.write_text("#!/bin/sh\nsleep 60\n")
    slow.chmod(0o755)
    run_id = fresh_store.create_run("rtirl", PARAMS, 3, pid=gone_pid)
    fresh_store.update_run(run_id, status="interrupted", epoch=1, pid=None)
    terminal_run = fresh_store.create_run("rtirl", PARAMS, 3, pid=gone_pid)
    monitor = TrainingMonitor(fresh_store, python=str(slow), cwd=tmp_path)
    monitor.resume(run_id, by="Ada")
    try:
        restarted = TrainingMonitor(fresh_store, python=str(slow), cwd=tmp_path)
        owner = fresh_store.run(run_id)["pid"]
        assert owner == monitor.processes[run_id].pid
        assert restarted.started_by(run_id, owner) == "Ada" and monitor.started_by(run_id, owner) == "Ada"
        assert restarted.started_by(terminal_run, gone_pid) is None
        # a terminal's `ganrrt train --resume` of the page's run, later: its process owns the run now
        terminal = owner + 1
        assert restarted.started_by(run_id, terminal) is None and monitor.started_by(run_id, terminal) is None
    finally:
        monitor.processes[run_id].kill()
        monitor.processes[run_id].wait()


def test_a_resume_on_changed_data_is_refused_before_a_process_starts_and_leaves_the_run(fresh_store, tmp_path,
                                                                                          small_dataset):
    """The page started the process, said "Run 8 resumes after epoch 5.", and only the process
    refused, ten seconds later, leaving the cancelled run 'interrupted'."""
    from support import demo_obj, write_demo

    write_demo(small_dataset / "demos" / "hall_a__v2.json", demo_obj(volunteer="v2"))
    fresh_store.import_folder(small_dataset)
    rid = runner.create_run(fresh_store, "rtirl", epochs=3, runs=1, nodes=800, patience=None, workers=1)
    with pytest.raises(KeyboardInterrupt):
        runner.execute_run(fresh_store, rid, progress=lambda rec, tr: (_ for _ in ()).throw(KeyboardInterrupt))
    fresh_store.update_run(rid, status="cancelled")
    fresh_store.exclude_demo(fresh_store.demos(volunteer="v2")[0].db_id, by="qa")
    never = tmp_path / "never-python"  # a process started would fail the test below
    monitor = TrainingMonitor(fresh_store, python=str(never), cwd=tmp_path)
    with pytest.raises(TrainingRefused, match=f"Run {rid} cannot resume: the data it trains on, the stored "
                                              r"demonstrations, changed since .*Put the data back, or start a new run"):
        monitor.resume(rid)
    run = fresh_store.run(rid)
    assert (run["status"], run["error"], run["pid"], run["epoch"]) == ("cancelled", None, None, 1)
    assert monitor.processes == {}
    fresh_store.include_demo(fresh_store.demos(include_excluded=True, volunteer="v2")[0].db_id)
    never.write_text("#!/bin/sh\nsleep 60\n")  # the data back: it resumes
    never.chmod(0o755)
    monitor.resume(rid)
    try:
        assert fresh_store.run(rid)["status"] == "queued" and rid in monitor.processes
    finally:
        monitor.processes[rid].kill()
        monitor.processes[rid].wait()


def test_a_run_in_its_last_epoch_is_not_cancelled(fresh_store, other_process):
    """Cancelled in its last epoch, a run had every epoch trained and no model."""
    run_id = fresh_store.create_run("rtirl", PARAMS, 3, pid=other_process.pid)
    fresh_store.update_run(run_id, status="running", epoch=2)
    monitor = TrainingMonitor(fresh_store)
    with pytest.raises(TrainingRefused, match=f"Run {run_id} is in its last epoch .*registers its model"):
        monitor.cancel(run_id)
    assert fresh_store.run(run_id)["status"] == "running"
    fresh_store.update_run(run_id, epoch=1)
    assert "stops after the epoch in progress (epoch 2)" in monitor.cancel(run_id)
    assert fresh_store.run(run_id)["status"] == "cancelling"


def test_claiming_a_run_is_refused_while_another_live_process_owns_it(fresh_store, other_process, gone_pid):
    owned = fresh_store.create_run("rtirl", PARAMS, 3, pid=other_process.pid)
    with pytest.raises(StoreError, match=f"run {owned} is being trained by process {other_process.pid} already"):
        fresh_store.claim_run(owned, 12345678)
    assert fresh_store.run(owned)["status"] == "queued"  # untouched
    assert fresh_store.claim_run(owned, other_process.pid) == "queued"  # its owner claims it
    assert (fresh_store.run(owned)["status"], fresh_store.run(owned)["pid"]) == ("running", other_process.pid)

    abandoned = fresh_store.create_run("rtirl", PARAMS, 3, pid=gone_pid)
    fresh_store.update_run(abandoned, status="running")
    assert fresh_store.claim_run(abandoned, 12345678) == "running"  # its owner is gone: anyone may resume
    assert fresh_store.run(abandoned)["pid"] == 12345678
    fresh_store.update_run(abandoned, status="finished")
    with pytest.raises(StoreError, match="has finished already"):
        fresh_store.claim_run(abandoned, 12345678)


def test_execute_run_on_a_run_another_process_trains_is_refused_and_leaves_it(fresh_store, other_process):
    run_id = fresh_store.create_run("rtirl", PARAMS, 3, pid=other_process.pid)
    fresh_store.update_run(run_id, status="running", epoch=1)
    with pytest.raises(runner.RunError, match=f"being trained by process {other_process.pid}"):
        runner.execute_run(fresh_store, run_id)
    run = fresh_store.run(run_id)
    assert (run["status"], run["pid"], run["epoch"], run["error"]) == ("running", other_process.pid, 1, None)


def test_the_training_process_the_page_starts_reports_errors_without_a_traceback(tmp_path):
    # the page starts trainings as `python -m app.cli ... train --resume N`
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, "-m", "app.cli", "--db", str(tmp_path / "g.db"), "--bare", "train",
                           "--resume", "7"], cwd=root, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == "ganrrt train: --resume: no training run 7 (see `ganrrt runs`)"


def test_the_curves_are_readable_in_the_panel_in_percent_and_mark_the_registered_epoch():
    """The curves were four panels in 390 x 350 px with 6-point ticks, homotopy on 0-1 where
    everything else says %, F_fd's axis spanned 0.55-0.59, no axis said "epoch" and nothing
    marked the epoch whose model was registered (a QA pass)."""
    from training.curves import CURVE_FONT, curves_figure

    log = [{"epoch": e, "gen/loss": 0.7 - 0.1 * e, "disc/loss": 0.6, "disc/acc": 0.5 + 0.1 * e,
            "train_homotopy": 0.25 * e, "test_homotopy": 0.2 * e, "train_fd": 0.55 + 0.01 * e} for e in (1, 2, 3)]
    run = {"id": 7, "method": "gan-rtirl", "epoch": 3, "epochs": 5, "log": log}
    fig = curves_figure(run, best_epoch=2)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["loss", "D accuracy (%)", "homotopy rate (%)", "F_fd (from 0)"]
    h = fig.axes[2]
    assert [list(line.get_ydata()) for line in h.lines[:2]] == [pytest.approx([25, 50, 75]), pytest.approx([20, 40, 60])]
    assert fig.axes[3].get_ylim()[0] == 0.0 and fig.axes[3].get_xlabel() == "epoch"
    marks = [ln for ax in fig.axes for ln in ax.lines if ln.get_linestyle() == "--" and ln.get_xdata()[0] == 2]
    assert len(marks) == 4 and "epoch 2's" in fig._suptitle.get_text()
    assert min(t.get_fontsize() for ax in fig.axes for t in ax.get_yticklabels()) >= CURVE_FONT - 0.5 >= 8
    assert fig.get_size_inches()[0] * fig.dpi <= 400  # about as wide as the panel shows it: no shrinking

    nn = curves_figure({"id": 8, "method": "nn-rtirl", "epoch": 3, "epochs": 3, "log": log})
    assert [ax.get_title() for ax in nn.axes] == ["loss", "homotopy rate (%)", "F_fd (from 0)"]  # no D, no panel
    assert not [ln for ax in nn.axes for ln in ax.lines if ln.get_linestyle() == "--"]  # nothing registered yet


def test_the_curves_words_are_whole_and_apart_before_and_after_the_first_epoch():
    """Before its first epoch a GAN-RTIRL run's "waiting for the first epoch" lay on the
    homotopy panel's title, across the figure's middle; it is in the first panel now."""
    from support import chart_word_problems

    from training.curves import curves_figure

    log = [{"epoch": e, "gen/loss": 0.7 - 0.01 * e, "disc/loss": 1.3 - 0.02 * e, "disc/acc": 0.5 + 0.01 * e,
            "disc/acc_after": 0.6, "train_homotopy": 0.7, "test_homotopy": 0.68, "train_fd": 0.4, "test_fd": 0.42}
           for e in range(1, 31)]
    for method in ("gan-rtirl", "nn-rtirl", "rtirl"):
        for entries, best in (([], None), (log, None), (log, 17)):
            fig = curves_figure({"id": 12, "method": method, "epoch": len(entries), "epochs": 30, "log": entries}, best)
            assert chart_word_problems(fig) == [], (method, len(entries), best)
