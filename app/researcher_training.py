"""Retraining from the browser: the training process, its live curves, the models.

:class:`TrainingMonitor` (one per app) starts a training as a process of its
own, ``python -m app.cli --db DB train --resume RUN`` in a new session, so it
never competes with the web server for the interpreter and goes on when the
researcher closes the page or the server stops. The run's row in the store
is the only channel: the process writes its epoch, log and checkpoint after
every epoch; the page polls that once a second; cancelling sets the status
to 'cancelling', which the runner honours after the epoch in progress.
Only one training runs at a time (each uses every core): a second start is
refused with the reason, whoever started the first (this page, another
researcher, or ``ganrrt train`` in a terminal).

:class:`TrainingTab` is the page's "Retraining" tab: choose the method,
epochs, seed and demonstrations; start; watch the status, a progress bar and
per-epoch curves (losses, discriminator accuracy, train/test homotopy rate,
train/test F_fd, drawn with matplotlib as a PNG); cancel or resume; and when
the run has finished, see the new model's test metrics and make it the
model the app uses.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import viser

from app.markdown_guard import text as markdown_text
from app.palette import DANGER_COLOUR
from app.wording import count_of, demos_learnt_from, excluded_while_training, number_hint, run_status, stopped_early
from planner.limits import MAX_EPOCHS, MAX_NODES, MAX_RUNS, MAX_SEED, MIN_TRAIN_NODES
from storage.store import ACTIVE_RUN_STATUSES, pid_alive
from training.budget import (
    EARLY_STOP_PATIENCE,
    FINAL_EVAL_RUNS,
    PRETRAIN_GEN_EPOCHS,
    RUN_DEFAULTS,
    TRAIN_NODES,
    whole_run_pretraining,
)
from training.curves import METHOD_LABELS, render_curves, runs_folder

PROJECT_ROOT = Path(__file__).resolve().parent.parent
ACTIVE = ACTIVE_RUN_STATUSES
RESUMABLE = ("cancelled", "interrupted", "failed")
METHODS = {label: method for method, label in METHOD_LABELS.items()}
SOURCES = {"all": "all", "teleop only": "teleop", "synthetic only": "synthetic", "imported only": "import",
           "one volunteer": "all"}


def start_logged(cmd: list[str], log: Path, cwd: Path) -> subprocess.Popen:
    """``cmd`` as a process of its own, its output appended to ``log`` after the command line.
    A new session: Ctrl+C on the server's terminal, or the server stopping, does not reach it
    (and ``os.killpg`` reaches its workers too)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as out:
        out.write(f"\n$ {' '.join(cmd)}\n".encode())
        out.flush()
        return subprocess.Popen(cmd, cwd=cwd, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdin=subprocess.DEVNULL,
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True, close_fds=True)


class TrainingRefused(RuntimeError):
    """A start, resume or cancel that cannot happen now; the message says why."""


@dataclass
class Snapshot:
    """What the page shows about training, read once a second for every researcher."""

    runs: list[dict]
    """Every run, light (no log, no checkpoint), oldest first."""
    active: dict | None
    """The run training now (with its log), if any."""
    latest: dict | None
    """The newest run (with its log)."""
    at: float = field(default_factory=time.monotonic)


class TrainingMonitor:
    def __init__(self, store, *, workers: int | None = None, render=None, python: str = sys.executable,
                 cwd: Path = PROJECT_ROOT):
        self.store = store
        self.workers = workers
        self.python = python
        self.cwd = Path(cwd)
        self._render = render
        self._lock = threading.Lock()
        self._procs: dict[int, tuple[subprocess.Popen, float]] = {}
        self._by: dict[int, tuple[int, str | None]] = {}
        """The process and researcher that started (or resumed) each run launched from a page."""
        self._charts: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._pending: set[tuple] = set()

    # ------------------------------------------------------------ processes

    @property
    def processes(self) -> dict[int, subprocess.Popen]:
        """Training processes this server started and has not seen exit (run id -> process)."""
        with self._lock:
            return {rid: p for rid, (p, _) in self._procs.items()}

    def log_path(self, run_id: int) -> Path:
        db = Path(self.store.path).resolve()
        return runs_folder(db) / f"run-{int(run_id)}.log"

    def _launch(self, run_id: int, by: str | None = None) -> None:
        cmd = [self.python, "-m", "app.cli", "--db", str(Path(self.store.path).resolve()), "train",
               "--resume", str(int(run_id))]
        proc = start_logged(cmd, self.log_path(run_id), self.cwd)
        self._procs[int(run_id)] = (proc, time.monotonic())
        self._note_starter(run_id, proc.pid, by)
        # the run's owner from now on (the process claims it under the same pid
        # once it has started): other pages and servers see it as starting. A
        # resumed run is 'queued' again until then: left 'interrupted' (or
        # cancelled, failed), it looked idle, and Start began a second training.
        run = self.store.run_progress(run_id)
        if run is not None and run["status"] not in ACTIVE:
            self.store.update_run(run_id, pid=proc.pid, status="queued")
        else:
            self.store.update_run(run_id, pid=proc.pid)

    def _starter_file(self, run_id: int) -> Path:
        return self.log_path(run_id).with_suffix(".by")

    def _note_starter(self, run_id: int, pid: int, by: str | None) -> None:
        """Who started (or resumed) the run with process ``pid``, kept beside its log too: the
        process outlives a restart of the server, whose page then said it was started outside (a
        QA pass). Called under ``self._lock``, as ``_launch`` is."""
        self._by[int(run_id)] = (pid, by)
        try:
            self._starter_file(run_id).write_text(json.dumps({"pid": pid, "by": by}), encoding="utf-8")
        except OSError:
            pass  # only a restarted server would not know whose it is

    def started_by(self, run_id: int, pid: int | None) -> str | None:
        """The researcher who started or resumed ``run_id`` from a researcher page (this server's, or
        one on the same database before a restart) as the process ``pid`` that owns it now; None
        for a run a terminal started or resumed (a terminal's resume of a page's run was credited
        to the page's researcher: a QA pass)."""
        with self._lock:
            known = self._by.get(int(run_id))
        if known is None or known[0] != pid:
            try:
                note = json.loads(self._starter_file(run_id).read_text(encoding="utf-8"))
                known = (int(note["pid"]), note["by"])
            except (OSError, ValueError, KeyError, TypeError):
                return None
            with self._lock:
                self._by[int(run_id)] = known
        return known[1] if known[0] == pid else None

    def _is_active(self, run: dict) -> bool:
        """Whether a process trains (or is starting) ``run`` now: one this server
        launched, or any other on this machine that owns it (``ganrrt train`` in
        a terminal, another server), by the pid the run records."""
        if run["status"] not in ACTIVE:
            return False
        entry = self._procs.get(int(run["id"]))
        if entry is not None and entry[0].poll() is None:
            return True
        owner = run.get("pid")
        # our own exited child is not alive, whatever its pid (poll() reaped it)
        return pid_alive(owner) and (entry is None or int(owner) != entry[0].pid)

    def active(self) -> dict | None:
        """The run training now, if any (light row)."""
        for r in reversed(self.store.runs()):
            if r["status"] in ACTIVE and self._is_active(r):
                return r
        return None

    def _refuse_if_busy(self) -> None:
        act = self.active()
        if act is not None:
            raise TrainingRefused(
                f"Run {act['id']} ({METHOD_LABELS.get(act['method'], act['method'])}) is still training "
                f"(epoch {act['epoch']} of {act['epochs']}, {act['status']}). Only one training runs at a time, "
                f"since each uses every core: wait for it to finish, or cancel it first.")

    def start(self, *, method: str, epochs: int, seed: int, source: str = RUN_DEFAULTS["source"],
              volunteer: str | None = None, runs: int = RUN_DEFAULTS["runs"], nodes: int = RUN_DEFAULTS["nodes"],
              early_stop: bool = True, pretrain_epochs: int | None = None, by: str | None = None) -> int:
        """Create a run and start its process; returns the run id.

        Raises :class:`TrainingRefused` while another training is running,
        and the runner's errors (``RunError``, ``NoTrainingData``,
        ``ValueError``) for choices it cannot train on.
        """
        from training.runner import create_run

        with self._lock:
            self._refuse_if_busy()
            run_id = create_run(self.store, method, epochs=int(epochs), seed=int(seed), runs=int(runs),
                                nodes=int(nodes), source=source, volunteer=volunteer,
                                patience=EARLY_STOP_PATIENCE if early_stop else None, activate=False, workers=self.workers,
                                pretrain_epochs=pretrain_epochs)
            self._launch(run_id, by)
        return run_id

    def _refuse_resume(self, run_id: int) -> None:
        run = self.store.run_progress(run_id)
        if run is None:
            raise TrainingRefused(f"There is no training run {run_id}.")
        if run["status"] == "finished":
            raise TrainingRefused(f"Run {run_id} has finished already "
                                  f"(model {self.store.model_ref(run['model_id'])}).")
        if run["status"] in ACTIVE and self._is_active(run):
            raise TrainingRefused(f"Run {run_id} is training already.")
        self._refuse_if_busy()

    def resume(self, run_id: int, by: str | None = None) -> None:
        """Start the process that resumes ``run_id``, once the checks its process makes first
        have passed here (``runner.check_resume``): a resume on data changed since was refused
        only by the process, seconds after the page said the run resumed, and left it
        'interrupted' (it is 'queued' meanwhile). Raises :class:`TrainingRefused`, why."""
        from storage.formats import DatasetInvalid
        from training.data import NoTrainingData
        from training.runner import DataChanged, check_resume

        with self._lock:
            self._refuse_resume(run_id)
        run = self.store.run(run_id)  # (outside the lock: it reads every demonstration)
        try:
            check_resume(self.store, run)
        except DataChanged as e:
            raise TrainingRefused(f"Run {run_id} cannot resume: {e.reason}. Put the data back, or start a new "
                                  "run.") from None
        except (NoTrainingData, DatasetInvalid) as e:
            raise TrainingRefused(f"Run {run_id} cannot resume: {e}") from None
        with self._lock:
            self._refuse_resume(run_id)  # again: another page may have started or resumed one meanwhile
            self._launch(run_id, by)

    def cancel(self, run_id: int) -> str:
        with self._lock:
            run = self.store.run_progress(run_id)
            if run is None:
                raise TrainingRefused(f"There is no training run {run_id}.")
            if run["status"] == "queued" and self._is_active(run):
                raise TrainingRefused("The training is still starting; cancel it once its first epoch runs.")
            if run["status"] == "cancelling":
                return f"Run {run_id} is already stopping after epoch {run['epoch'] + 1}."
            if run["status"] != "running" or not self._is_active(run):
                raise TrainingRefused(f"Run {run_id} is not training (it is {run['status']}).")
            if run["epoch"] + 1 >= run["epochs"]:
                # a cancelled last epoch would leave every epoch trained and no model
                raise TrainingRefused(f"Run {run_id} is in its last epoch ({run['epochs']} of {run['epochs']}): "
                                      f"it finishes with it and registers its model (you need not make it "
                                      f"the app's).")
            self.store.update_run(run_id, status="cancelling")
            return (f"Run {run_id} stops after the epoch in progress (epoch {run['epoch'] + 1}); "
                    f"Resume continues it from there.")

    def resumable(self, run: dict) -> bool:
        if run["status"] in RESUMABLE:
            return True
        # killed without a word: still 'running' (or 'queued') with no process behind it
        return run["status"] in ACTIVE and not self._is_active(run)

    def _reap(self) -> None:
        """Notice our processes that exited; a run they left unfinished is marked."""
        for rid, (proc, _) in list(self._procs.items()):
            code = proc.poll()
            if code is None:
                continue
            del self._procs[rid]
            run = self.store.run_progress(rid)
            if run is None or run["status"] not in ACTIVE:
                continue
            owner = run.get("pid")
            if owner and int(owner) != proc.pid and pid_alive(owner):
                continue  # another process trains it (ours was refused, or resumed it after us)
            if run["status"] == "queued":
                self.store.update_run(rid, status="failed", pid=None,
                                      error=f"the training process exited with code {code} before it began "
                                            f"training: {self.log_tail(rid)}")
            else:
                self.store.update_run(rid, status="interrupted", pid=None)

    def log_tail(self, run_id: int, chars: int = 600) -> str:
        try:
            text = self.log_path(run_id).read_text(encoding="utf-8", errors="replace")
        except OSError:
            return "(no output)"
        lines = [ln for ln in text.replace("\r", "\n").splitlines() if ln.strip()]
        return " | ".join(lines)[-chars:] or "(no output)"

    def poll(self) -> Snapshot:
        with self._lock:
            self._reap()
            runs = self.store.runs()
            act = next((r for r in reversed(runs) if r["status"] in ACTIVE and self._is_active(r)), None)
        active = self.store.run_progress(act["id"]) if act else None
        latest = None
        if runs:
            latest = active if active is not None and active["id"] == runs[-1]["id"] else \
                self.store.run_progress(runs[-1]["id"])
        return Snapshot(runs=runs, active=active, latest=latest)

    def close(self) -> None:
        """Training processes keep running; only forget them."""
        with self._lock:
            self._procs.clear()

    # ------------------------------------------------------------ charts

    def chart(self, run: dict, best_epoch: int | None = None) -> np.ndarray | None:
        """The run's curves as an RGB image, ``best_epoch`` (its registered model's) marked;
        None while it is being drawn (ask again)."""
        key = (int(run["id"]), int(run["epoch"]), run["status"], len(run["log"]), best_epoch)
        with self._lock:
            img = self._charts.get(key)
            if img is not None:
                self._charts.move_to_end(key)
                return img
            if key in self._pending:
                return None
            self._pending.add(key)
        if self._render is None:
            self._store_chart(key, render_curves(run, best_epoch))
            return self._charts.get(key)

        def work():
            try:
                self._store_chart(key, render_curves(run, best_epoch))
            finally:
                with self._lock:
                    self._pending.discard(key)

        self._render.submit(work)
        return None

    def _store_chart(self, key, img) -> None:
        with self._lock:
            self._charts[key] = img
            while len(self._charts) > 16:
                self._charts.popitem(last=False)


# ------------------------------------------------------------ the tab


def _seconds_per_epoch(log: list[dict]) -> float | None:
    """Wall seconds an epoch takes, from when the last few ended (the median of their gaps:
    a resume's pause is one outlier); with fewer than two ends known, the last epoch's own
    time, which leaves out what the training does between epochs (its checkpoint)."""
    gaps = np.diff([r["at"] for r in log[-6:] if isinstance(r.get("at"), (int, float))])
    if len(gaps):
        return float(np.median(gaps))
    t = log[-1].get("t_epoch")
    return float(t) if isinstance(t, (int, float)) else None


def _fmt(v, spec: str) -> str:
    return format(v, spec) if isinstance(v, (int, float)) and np.isfinite(v) else "-"


def model_metrics_table(models: list[dict]) -> str:
    if not models:
        return "No models are stored yet."
    rows = ["| model | app uses | epochs | train hom. | test hom. | test F_fd | test dissim. | demos |",
            "|---|---|---|---|---|---|---|---|"]
    for m in models:
        mt = m["metrics"]
        rows.append(f"| {m['ref']} (id {m['id']}) | {'yes' if m.get('active') else ''} | {_fmt(mt.get('epochs'), 'd')} "
                    f"| {_fmt(mt.get('train_homotopy'), '.1%')} | {_fmt(mt.get('test_homotopy_rate'), '.1%')} "
                    f"| {_fmt(mt.get('test_feature_difference'), '.3f')} | {_fmt(mt.get('test_dissimilarity'), '.4f')} "
                    f"| {markdown_text(demos_learnt_from(m))} |")
    return "\n".join(rows) + "\n\n" + TEST_COLUMNS_NOTE


TEST_COLUMNS_NOTE = (
    f"Test columns: the test split planned {FINAL_EVAL_RUNS} times per scenario with the registered weights, when "
    "the model was stored. A run's curves draw each epoch's own test plans, so their test line at the registered "
    "epoch differs from these by chance. A model learnt from some of the demonstrations (the demos column says "
    "whose) is tested on those of the test scenarios only. *Evaluation* gives the paper's comparison.")
"""Two measurements that read alike: a QA pass saw 38% on the curves and 30% in the table for one model."""


def _model_choice(m: dict) -> str:
    return f"{m['ref']} (id {m['id']})"


class TrainingTab:
    def __init__(self, app, s):
        self.app, self.s = app, s
        self.monitor: TrainingMonitor = app.training
        gui = s.client.gui
        gui.add_markdown("Learn a cost from the stored demonstrations. Training runs as a process of its own and "
                         "goes on if you close this page.")
        self.method = gui.add_dropdown("Method", tuple(METHODS), initial_value="GAN-RTIRL")
        self.epochs = gui.add_number("Epochs", RUN_DEFAULTS["epochs"], min=1, max=MAX_EPOCHS, step=1,
                                     hint=number_hint(1, MAX_EPOCHS, "At most this many; Stop early may end sooner", whole=True))
        self.seed = gui.add_number("Seed", RUN_DEFAULTS["seed"], min=0, max=MAX_SEED, step=1, hint=number_hint(0, MAX_SEED, whole=True))
        self.source = gui.add_dropdown("Demonstrations", tuple(SOURCES), initial_value="all",
                                       hint="Which stored demonstrations to learn from (excluded ones never)")
        self.volunteer = gui.add_dropdown("Volunteer", ("-",), visible=False)
        with gui.add_folder("Advanced", expand_by_default=False):
            self.runs = gui.add_number("Plans per scenario", 3, min=1, max=MAX_RUNS, step=1, hint=number_hint(
                1, MAX_RUNS, "R: RRT* plans per training scenario per epoch", whole=True))
            self.nodes = gui.add_number("RRT* nodes", TRAIN_NODES, min=MIN_TRAIN_NODES, max=MAX_NODES, step=100,
                                        hint=number_hint(MIN_TRAIN_NODES, MAX_NODES, whole=True))
            self.early = gui.add_checkbox("Stop early", True,
                                          hint="Stop when the planned paths stop changing class (after 10 epochs)")
            self.pretrain = gui.add_number("G's pre-training epochs", PRETRAIN_GEN_EPOCHS, min=0, max=MAX_EPOCHS, step=1,
                                           hint=number_hint(0, MAX_EPOCHS, (
                                               "GAN-RTIRL: epochs in which G learns as NN-RTIRL does before D's "
                                               "judgement moves it (0: D's from the first epoch)"), whole=True))
        self.start_btn = gui.add_button("Start training", icon=viser.Icon.PLAYER_PLAY, color="green")
        self.message_md = gui.add_markdown("")
        self.status_md = gui.add_markdown("No training has run yet.")
        self.progress = gui.add_progress_bar(0.0, visible=False)
        self.chart = gui.add_image(np.full((8, 8, 3), 255, np.uint8), format="png", visible=False)
        self.cancel_btn = gui.add_button("Cancel training", icon=viser.Icon.PLAYER_STOP, color=DANGER_COLOUR, visible=False)
        self.resume_btn = gui.add_button("Resume training", icon=viser.Icon.PLAYER_PLAY, visible=False)
        with gui.add_folder("New model", visible=False) as self.result_folder:
            self.result_md = gui.add_markdown("")
            self.activate_btn = gui.add_button("Make it the app's model", icon=viser.Icon.CHECK, color="green")
        with gui.add_folder("Models", expand_by_default=False):
            self.models_md = gui.add_markdown("")
            self.model_choice = gui.add_dropdown("Model", ("-",))
            self.model_activate_btn = gui.add_button("Make this the app's model", icon=viser.Icon.CHECK)
        self.show_run = gui.add_dropdown("Show run", ("latest",), hint="Whose progress and curves are shown")

        self.shown_key = None
        self.chart_key = None
        self.shown_run: dict | None = None
        self.models: list[dict] = []
        self.run_labels: dict[str, int] = {}
        self.told_without_demos: str | None = None
        """The chosen volunteer the page said has no demonstration in use now (said once)."""
        self.resumed: tuple[int, float] | None = None
        """The run this page resumed and when (store time): its "resumes" line goes once it ends."""

        app.bind(self.source, self._source_changed)
        app.bind(self.method, self._method_changed)
        app.bind(self.start_btn, self.start)
        app.bind(self.cancel_btn, self.cancel)
        app.bind(self.resume_btn, self.resume)
        app.bind(self.activate_btn, self.activate_result)
        app.bind(self.model_activate_btn, self.activate_chosen)
        app.bind(self.show_run, lambda: self.tick(time.monotonic(), self.monitor.poll()), "Show run")
        self.refresh("models")
        self.refresh("demos")

    # ------------------------------------------------------------ choices

    def refresh(self, what: str) -> None:
        if what == "models":
            self.models = self.app.store.models()
            self.models_md.content = model_metrics_table(self.models)
            self.model_choice.options = tuple(_model_choice(m) for m in self.models) or ("-",)
            if self.shown_run and self.shown_run["status"] == "finished":
                # its "the app uses ..." line and Make-it button follow an activation made elsewhere
                # (a terminal's `ganrrt models activate`, another page): they stayed as first drawn
                self._show_result(self.shown_run)
        elif what == "demos":
            vols = sorted({d["volunteer"] for d in self.app.store.demo_info() if d["excluded_at"] is None})
            chosen = self.volunteer.value
            if chosen not in vols and chosen in self.volunteer.options and chosen != "-":
                # kept: viser moves a value its options lose to the first one, so another researcher's
                # exclusions switched this choice to another volunteer unseen and Start trained on them
                # (a QA pass); Start now refuses a volunteer without demonstrations in use, by name
                vols.append(chosen)
                # said once: every refresh of the lists (any demo stored anywhere) overwrote the line's
                # later news ("Not started: ...") with it again (a CI run)
                if self.source.value == "one volunteer" and self.told_without_demos != chosen:
                    self.message_md.content = (f"**{markdown_text(chosen)} has no demonstration in use now** (excluded "
                                               "meanwhile): choose another volunteer, or include theirs again.")
                    self.told_without_demos = chosen
            else:
                self.told_without_demos = None
            self.volunteer.options = tuple(vols) or ("-",)

    def _source_changed(self) -> None:
        self.volunteer.visible = self.source.value == "one volunteer"

    def _method_changed(self) -> None:
        self.pretrain.visible = METHODS[self.method.value] == "gan-rtirl"  # (the other methods have no D)

    def start(self) -> None:
        method = METHODS[self.method.value]
        source = SOURCES[self.source.value]
        volunteer = self.volunteer.value if self.source.value == "one volunteer" else None
        if self.source.value == "one volunteer" and (volunteer in (None, "-")):
            self.message_md.content = "**Choose a volunteer** (no volunteer has a demonstration yet)."
            return
        self.start_btn.disabled = True
        self.message_md.content = "Starting the training process..."
        params = dict(method=method, epochs=int(self.epochs.value), seed=int(self.seed.value), source=source,
                      volunteer=volunteer, runs=int(self.runs.value), nodes=int(self.nodes.value),
                      early_stop=bool(self.early.value),
                      pretrain_epochs=int(self.pretrain.value) if method == "gan-rtirl" else None)

        def done(run_id):
            self.start_btn.disabled = False
            what = f"{self.method.value}, {count_of(params['epochs'], 'epoch')}, seed {params['seed']}, " \
                   f"{self.source.value}" + (f" ({volunteer})" if volunteer else "")
            note = whole_run_pretraining(method, params["epochs"], params["pretrain_epochs"])
            self.message_md.content = (f"**Run {run_id} started** ({what}). Its output goes to "
                                       f"`{self.monitor.log_path(run_id)}`." + (f"\n\n**Note:** {note}" if note else ""))
            self.show_run.value = "latest"
            self.tick(time.monotonic(), self.monitor.poll())

        def failed(e):
            self.start_btn.disabled = False
            self.message_md.content = f"**Not started:** {e}"

        self.app.background(self.s, lambda: self.monitor.start(**params, by=self.s.researcher), done, failed)

    def _shown_id(self) -> int | None:
        return self.shown_run["id"] if self.shown_run else None

    def cancel(self) -> None:
        rid = self._shown_id()
        if rid is None:
            return
        try:
            self.message_md.content = self.monitor.cancel(rid)
        except TrainingRefused as e:
            self.message_md.content = f"**{e}**"

    def resume(self) -> None:
        rid = self._shown_id()
        if rid is None:
            return
        epoch, asked = self.shown_run["epoch"], time.time()
        self.resume_btn.disabled = True
        self.message_md.content = f"Checking run {rid}'s data..."

        def done(_):
            self.resume_btn.disabled = False
            self.message_md.content = f"**Run {rid} resumes** after epoch {epoch}."
            self.resumed = (rid, asked)
            self.shown_key = None

        def failed(e):
            self.resume_btn.disabled = False
            self.message_md.content = f"**Not resumed:** {e}"

        self.app.background(self.s, lambda: self.monitor.resume(rid, by=self.s.researcher), done, failed)

    def activate_result(self) -> None:
        run = self.shown_run
        if not run or run["status"] != "finished" or not run.get("model_id"):
            return
        self._activate(int(run["model_id"]))

    def activate_chosen(self) -> None:
        m = next((m for m in self.models if _model_choice(m) == self.model_choice.value), None)
        if m is not None:
            self._activate(int(m["id"]))

    def _activate(self, model_id: int) -> None:
        self.app.store.set_active_model(model_id)
        m = self.app.store.model(model_id)
        self.message_md.content = f"**{m['ref']} is now the {m['kind']} model the app uses.**"
        self.app.data_changed(self.s, "models")
        self.shown_key = None

    # ------------------------------------------------------------ progress

    def tick(self, now: float, snapshot: Snapshot | None) -> None:
        if snapshot is None:
            return
        labels = {"latest": -1}
        for r in reversed(snapshot.runs):
            trained_now = snapshot.active is not None and snapshot.active["id"] == r["id"]  # as _show_run tells
            labels[f"run {r['id']}: {METHOD_LABELS.get(r['method'], r['method'])}, "
                   f"{run_status(r['status'], trained_now)}"] = r["id"]
        if list(labels) != list(self.show_run.options):
            chosen = self.run_labels.get(self.show_run.value, -1)
            self.run_labels = labels
            self.show_run.options = tuple(labels)
            back = next((k for k, v in labels.items() if v == chosen), "latest")
            if self.show_run.value != back:
                self.show_run.value = back
        want = self.run_labels.get(self.show_run.value, -1)
        if want == -1:
            run = snapshot.active or snapshot.latest
        elif snapshot.active and snapshot.active["id"] == want:
            run = snapshot.active
        else:
            run = self.app.store.run_progress(want)
        was_finished = bool(self.shown_run and self.shown_run["status"] == "finished")
        self.shown_run = run
        self.start_btn.disabled = snapshot.active is not None
        if run is None:
            return
        key = (run["id"], run["epoch"], run["status"], run.get("model_id"), run.get("updated_at"))
        if key != self.shown_key:
            self.shown_key = key
            self._show_run(run, snapshot)
            if run["status"] == "finished" and not was_finished:
                self.app.data_changed(self.s, "models")
        best = self._registered_epoch(run)
        img = self.monitor.chart(run, best)
        ckey = (run["id"], run["epoch"], run["status"], best)
        if img is not None and ckey != self.chart_key:
            self.chart_key = ckey
            self.chart.image = img
            self.chart.visible = True

    def _show_run(self, run: dict, snapshot: Snapshot) -> None:
        if (self.resumed and self.resumed[0] == run["id"] and run["status"] not in ACTIVE
                and run["updated_at"] >= self.resumed[1]):
            # the resume has an outcome, which the details say: "Run N resumes" stayed above it
            self.resumed = None
            self.message_md.content = ""
        label = METHOD_LABELS.get(run["method"], run["method"])
        p = run["params"]
        status = run["status"]
        active = snapshot.active is not None and snapshot.active["id"] == run["id"]
        status_text = run_status(status, active)
        if status_text != status:  # stored as training, and nothing trains it
            status_text += " (its process is gone)" if run.get("pid") else " (no process trains it)"
        # "volunteer v07's demos" ("all, volunteer v07 demos" read oddly: a QA pass)
        src = f"volunteer {p['volunteer']}'s" if p.get("volunteer") else p.get("source", "all")
        if p.get("data_dir"):  # `ganrrt train --data`: not the stored demonstrations
            src += f" demos of the folder `{p['data_dir']}`, not the stored"
        log = run["log"]
        pre = ""
        if run["method"] == "gan-rtirl":
            n = p.get("pretrain_epochs")
            if n is None:  # created without the option: the default of its day, which its first epoch tells
                n = PRETRAIN_GEN_EPOCHS if not log or log[0].get("gen/pretrain") else 0
            pre = f", G pre-trained by NN-RTIRL in its first {count_of(n, 'epoch')}" if n else ", G not pre-trained"
            if whole_run_pretraining(run["method"], run["epochs"], n):
                pre += " (the whole run: D never moves G)"
            if status == "running" and log and log[-1].get("gen/pretrain") and run["epoch"] < n:
                pre += ", under way"
        lines = [f"**Run {run['id']}: {label}**, {status_text}: epoch {run['epoch']} of {run['epochs']} "
                 f"(seed {p.get('seed')}, {src} demos, R = {p.get('runs')}, {p.get('nodes')} nodes{pre})."]
        if active:  # whose it is, before anyone cancels it; and why Start is greyed out
            by = self.monitor.started_by(run["id"], run.get("pid"))
            lines.append((f"Started by **{markdown_text(by)}** from the researcher page" if by else
                          "Started outside the researcher page (a terminal's `ganrrt train`)")
                         + ". One training at a time: *Start training* waits until it ends.")
        if log:
            last = log[-1]
            t = _seconds_per_epoch(log)
            parts = [f"train homotopy {_fmt(last.get('train_homotopy'), '.1%')}",
                     f"test {_fmt(last.get('test_homotopy'), '.1%')}", f"train F_fd {_fmt(last.get('train_fd'), '.3f')}"]
            if "disc/acc" in last:
                parts.append(f"D accuracy {_fmt(last.get('disc/acc'), '.0%')}")
            if isinstance(t, (int, float)):
                parts.append(f"{t:.1f} s per epoch")
                left = (run["epochs"] - run["epoch"]) * t
                if status == "running" and active and left >= 1:
                    parts.append(f"at most ~{left / 60:.0f} min left" if left > 90 else f"at most ~{left:.0f} s left")
            lines.append(f"Epoch {last.get('epoch')}: " + ", ".join(parts) + ".")
        if early := stopped_early(run):  # (the run's log never had the flag the trainer sets after its epoch)
            lines.append(early[0].upper() + early[1:] + ".")
        if status == "cancelling" and active:
            lines.append(f"Stopping after epoch {run['epoch'] + 1}.")
        if run.get("error"):
            lines.append(f"Error: `{run['error'][:400]}`")
        if status == "failed":
            lines.append(f"Output: `{self.monitor.log_path(run['id'])}`")
        self.status_md.content = "\n\n".join(lines)
        self.progress.visible = True
        self.progress.value = float(100.0 * run["epoch"] / max(1, run["epochs"])) if status != "finished" else 100.0
        self.progress.animated = active
        self.cancel_btn.visible = active and status == "running"
        self.resume_btn.visible = self.monitor.resumable(run) and snapshot.active is None
        if status == "finished":
            self._show_result(run)
        else:
            self.result_folder.visible = False

    def _registered_epoch(self, run: dict) -> int | None:
        """The epoch whose model a finished run registered (None before it finished)."""
        if run["status"] != "finished" or not run.get("model_id"):
            return None
        m = self.app.store.model(int(run["model_id"]))
        best = (m or {}).get("metrics", {}).get("best_epoch")
        return int(best) if isinstance(best, (int, float)) else None

    def _show_result(self, run: dict) -> None:
        m = self.app.store.model(int(run["model_id"])) if run.get("model_id") else None
        if m is None:
            self.result_folder.visible = False
            return
        active = self.app.store.active_model(m["kind"])
        is_active = active is not None and active["id"] == m["id"]
        mt = m["metrics"]
        rows = ["| | |", "|---|---|",
                f"| model | **{m['ref']}** (id {m['id']}) |",
                f"| epochs (best) | {_fmt(mt.get('epochs'), 'd')} ({_fmt(mt.get('best_epoch'), 'd')}) |",
                f"| train homotopy (best epoch) | {_fmt(mt.get('train_homotopy'), '.1%')} |",
                f"| test homotopy rate ({_fmt(mt.get('test_runs', FINAL_EVAL_RUNS), 'd')} plans per scenario, "
                f"when stored) | {_fmt(mt.get('test_homotopy_rate'), '.1%')} "
                f"(sd {_fmt(mt.get('test_homotopy_rate_std'), '.1%')}) |",
                f"| test F_fd | {_fmt(mt.get('test_feature_difference'), '.3f')} |",
                f"| test dissimilarity | {_fmt(mt.get('test_dissimilarity'), '.4f')} |",
                f"| test mean separation (m) | {_fmt(mt.get('test_mean_separation'), '.3f')} |",
                f"| training demonstrations | {markdown_text(demos_learnt_from(m))} |"]
        if m["kind"] == "gan-rtirl" and mt.get("discriminator_learned") is False:
            rows.append("| warning | the discriminator stayed at chance in every epoch |")
        if note := excluded_while_training(mt):
            rows.append(f"| warning | {note[0].upper()}{note[1:]} |")
        note = ("It is the model the app uses." if is_active else
                f"The app still uses {active['ref'] if active else 'no ' + m['kind'] + ' model'}.")
        self.result_md.content = "\n".join(rows) + "\n\n" + note
        self.activate_btn.visible = not is_active
        self.result_folder.visible = True
