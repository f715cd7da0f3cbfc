"""The paper's comparison from the browser: the researcher page's "Evaluation" tab.

:class:`EvaluationMonitor` (one per app) runs ``python -m app.cli --db DB eval ...``
as a process of its own, as the Retraining tab runs a training: the planning
uses every core and must not compete with the web server for the interpreter.
The process is the command line's own evaluation, so what the page starts is
what ``ganrrt eval`` stores (the table, per-scenario rows, CSVs and charts, the
app's models as the learned planners). Its progress is read from the bar it
prints to its log; one evaluation runs at a time; a cancel stops the process,
which has then stored nothing (an evaluation is stored whole at its end). The
process outlives the server that started it, so each is noted in a small job
file beside its log (``eval-<time>-<n>.job.json``: its pid, settings and who
started it), through which a server started again, or another on the same
database, shows it, refuses a second one and can cancel it.

:class:`EvaluationTab` chooses the scenarios (a split), planning runs, node
budget and seed; starts and cancels; and shows any stored evaluation, this
tab's or one run in a terminal, as its table and its two charts (drawn from
the stored rows, so they need none of the files).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import viser

from app.markdown_guard import text as markdown_text
from app.palette import DANGER_COLOUR
from app.researcher_training import PROJECT_ROOT, start_logged
from app.wording import count_of, number_hint, when
from planner.limits import MAX_NODES, MAX_RUNS, MAX_SEED, MIN_NODES
from storage.store import pid_alive
from training.budget import TRAIN_NODES

SPLITS = {"test split": "test", "training split": "train", "all scenarios": "all"}
SPLIT_LABELS = {v: k for k, v in SPLITS.items()}
TABLE_METRICS = ("homotopy_rate", "dissimilarity", "feature_difference", "failures")
"""The columns the panel has room for (the paper's three, and failed plans); the download has all."""
RUNS_DEFAULT = 5
"""Planning runs per scenario, as ``ganrrt eval`` and docs/results.md."""

EVAL_LOG_NAME = "ganrrt-eval.log"
"""A page-started evaluation's output, moved into its folder once it is stored."""
_BAR = re.compile(r"planning:\s+\d+%\|[^|\r\n]*\|\s*(\d+)/(\d+)")
_STORED = re.compile(r"stored as evaluation (\d+); wrote (.*)/table\.csv")
CANCEL_MARK = "ganrrt: cancelled from the researcher page"
"""Written into the log by the server that cancels: the one that started it (another, say) and
any other showing it then tell a cancel from a failure (a QA pass: the starter said "failed",
quoting the last line the killed process wrote)."""


class EvaluationRefused(RuntimeError):
    """A start or cancel that cannot happen now; the message says why."""


class EvaluationRunning(EvaluationRefused):
    """A start refused because ``job`` still runs."""

    def __init__(self, job: EvalJob):
        super().__init__(f"An evaluation is still running ({describe_job(job)}); wait for it or cancel it.")
        self.job = job


@dataclass
class EvalJob:
    """One evaluation process this server started, or one another server started (``proc`` None:
    known by its job file, ``pid``)."""

    number: int
    params: dict
    proc: subprocess.Popen | None
    log: Path
    folder: Path
    """Where its folder goes (eval-<id> once stored) and its log."""
    out: Path | None = None
    """Its files' folder, once it is stored."""
    started_at: float = field(default_factory=time.monotonic)
    status: str = "running"
    """running, finished, failed or cancelled."""
    done: int = 0
    total: int = 0
    by: str | None = None
    """The researcher who started it (every signed-in page shows it, and its Cancel)."""
    eval_id: int | None = None
    error: str = ""
    pid: int = 0
    server_pid: int = field(default_factory=os.getpid)
    """The server that started it, which settles it when it ends (its log into its folder)."""
    job_file: Path = field(init=False)

    def __post_init__(self) -> None:
        if self.proc is not None:
            self.pid = self.proc.pid
        self.job_file = self.log.with_name(self.log.stem + ".job.json")

    def exit_code(self) -> int | None:
        """None while it runs; for a process another server started, -1 once it is gone (its exit
        status went to that server, or to init)."""
        if self.proc is not None:
            return self.proc.poll()
        return None if _evaluation_alive(self.pid) else -1

    def starter_gone(self) -> bool:
        """Whether the server that started it has stopped (then whoever sees it end settles it)."""
        return self.proc is not None or self.server_pid == os.getpid() or not pid_alive(self.server_pid)


def _evaluation_alive(pid: int) -> bool:
    """Whether ``pid`` still runs an evaluation (not a process that got its number since)."""
    if not pid_alive(pid):
        return False
    try:
        cmd = Path(f"/proc/{int(pid)}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return True  # no /proc (not Linux), or gone meanwhile: as pid_alive says
    return b"app.cli" in cmd and b"eval" in cmd


class EvaluationMonitor:
    def __init__(self, store, *, workers: int | None = None, python: str = sys.executable,
                 cwd: Path = PROJECT_ROOT):
        self.store = store
        self.workers = workers
        self.python = python
        self.cwd = Path(cwd)
        self._lock = threading.Lock()
        self._job: EvalJob | None = None
        self._count = 0

    def folder(self) -> Path:
        """Where evaluations started here write their files and logs: beside the database."""
        from training.eval_report import evaluations_folder

        return evaluations_folder(self.store.path)

    def start(self, *, split: str, runs: int, nodes: int, seed: int, by: str | None = None,
              planners: tuple[str, ...] | None = None) -> EvalJob:
        """``planners``: the ones to compare, in ``ALL_PLANNERS``' order (None: all six)."""
        from training.evaluate import ALL_PLANNERS

        if split not in SPLIT_LABELS:
            raise EvaluationRefused(f"Scenarios: one of {', '.join(SPLIT_LABELS)}, not {split!r}.")
        chosen = ALL_PLANNERS if planners is None else tuple(p for p in ALL_PLANNERS if p in planners)
        unknown = sorted(set(planners or ()) - set(ALL_PLANNERS))
        if unknown or not chosen:
            raise EvaluationRefused("Planners: choose at least one of " + ", ".join(ALL_PLANNERS)
                                    + (f" (not {', '.join(unknown)})." if unknown else "."))
        if chosen != ALL_PLANNERS:
            # named, a learned planner without a model stops ganrrt eval (all six leave it out, with a
            # note): said here, before a process starts only to fail
            from training.registry import KIND_FOR_PLANNER

            lacking = [p for p in chosen if p in KIND_FOR_PLANNER and self.store.active_model(KIND_FOR_PLANNER[p]) is None]
            if lacking:
                raise EvaluationRefused(
                    "Planners: " + ", ".join(f"{p} has no model yet (train {KIND_FOR_PLANNER[p]} on the Retraining tab)"
                                             for p in lacking)
                    + ("; untick it or train one first." if len(lacking) == 1 else "; untick them or train them first."))
        for name, value, lowest in (("Planning runs", runs, 1), ("RRT node budget", nodes, MIN_NODES),
                                    ("Planning seed", seed, 0)):
            if int(value) != value or value < lowest:
                raise EvaluationRefused(f"{name}: a whole number of at least {lowest}, not {value!r}.")
        with self._lock:
            self._update()
            if self._job is not None and self._job.status == "running":
                raise EvaluationRunning(self._job)
            self._count += 1
            folder = self.folder()
            folder.mkdir(parents=True, exist_ok=True)
            stamp = time.strftime("%Y%m%d-%H%M%S")
            log = folder / f"eval-{stamp}-{self._count}.log"
            # no --out: ganrrt eval names the folder after the stored evaluation (eval-<id>, in this
            # same folder), as it does in a terminal; the page's were named after the time and
            # this server's count, which was not the evaluation's number (a QA pass)
            cmd = [self.python, "-m", "app.cli", "--db", str(Path(self.store.path).resolve()), "eval",
                   "--split", split, "--runs", str(int(runs)), "--nodes", str(int(nodes)), "--seed", str(int(seed))]
            if chosen != ALL_PLANNERS:
                cmd += ["--planners", ",".join(chosen)]
            if self.workers:
                cmd += ["--workers", str(int(self.workers))]
            proc = start_logged(cmd, log, self.cwd)
            self._job = EvalJob(number=self._count, params=dict(split=split, runs=int(runs), nodes=int(nodes),
                                                                seed=int(seed), planners=chosen),
                                proc=proc, log=log, folder=folder, by=by)
            self._write_job_file(self._job)
            return self._job

    @staticmethod
    def _write_job_file(job: EvalJob) -> None:
        note = {"pid": job.pid, "server_pid": job.server_pid, "number": job.number, "by": job.by,
                "params": {**job.params, "planners": list(job.params["planners"])},
                "started": time.time() - (time.monotonic() - job.started_at)}
        tmp = job.job_file.with_suffix(".tmp")
        try:
            tmp.write_text(json.dumps(note))
            os.replace(tmp, job.job_file)
        except OSError:
            pass  # without it only a restarted server would not know of the process

    def _noted_jobs(self) -> list[EvalJob]:
        """The evaluations the folder's job files name, newest first (each file is removed when its
        evaluation has been settled)."""
        try:
            files = sorted(self.folder().glob("eval-*.job.json"), key=lambda f: f.stat().st_mtime, reverse=True)
        except OSError:
            return []
        jobs = []
        for f in files:
            try:
                note = json.loads(f.read_text())
                jobs.append(EvalJob(
                    number=int(note["number"]), params={**note["params"], "planners": tuple(note["params"]["planners"])},
                    proc=None, log=f.with_name(f.name[: -len(".job.json")] + ".log"), folder=f.parent,
                    by=note.get("by"), pid=int(note["pid"]), server_pid=int(note["server_pid"]),
                    started_at=time.monotonic() - (time.time() - float(note["started"]))))
            except (OSError, ValueError, KeyError, TypeError):
                continue  # gone meanwhile, or not a job file of ours
        return jobs

    def _adopt(self) -> None:
        """With none running here: the newest evaluation still running that another server started
        (or this server's process before a restart: a restart forgot it, and a second one was taken
        beside it, each on every core, the first past any Cancel; a QA pass). One that ended while
        the server that started it was gone is settled on the way (its log into its folder) and,
        the newest, shown as this server's own would be once ended."""
        for job in self._noted_jobs():
            code = job.exit_code()
            if code is None:
                if self._job is None or self._job.status != "running":
                    self._job = job
            elif job.starter_gone():
                self._settle(job, code, _read_tail(job.log))
                if self._job is None:
                    self._job = job

    def cancel(self) -> None:
        with self._lock:
            self._update()
            job = self._job
            if job is None or job.status != "running":
                raise EvaluationRefused("No evaluation is running.")
            try:
                with open(job.log, "a", encoding="utf-8") as log:
                    log.write(f"\n{CANCEL_MARK}\n")
            except OSError:
                pass
            try:
                os.killpg(job.pid, signal.SIGTERM)  # its planning workers too (one session)
            except ProcessLookupError:
                pass
            if job.proc is not None:
                job.proc.wait(timeout=30)
            else:
                deadline = time.monotonic() + 30
                while job.exit_code() is None and time.monotonic() < deadline:
                    time.sleep(0.1)
            job.status = "cancelled"
            job.job_file.unlink(missing_ok=True)

    def poll(self) -> EvalJob | None:
        """The evaluation started last (its progress read now), or None."""
        with self._lock:
            self._update()
            return self._job

    def _update(self) -> None:
        if self._job is None or self._job.status != "running":
            self._adopt()
        job = self._job
        if job is None or job.status != "running":
            return
        text = _read_tail(job.log)
        bars = _BAR.findall(text)
        if bars:
            job.done, job.total = int(bars[-1][0]), int(bars[-1][1])
        code = job.exit_code()
        if code is None:
            return
        # the server that started it, while it runs, files it away (its log, its job file); shown
        # here as ended all the same (it stayed "Evaluating" for good on another server's page)
        self._settle(job, code, text, files=job.starter_gone())

    @staticmethod
    def _settle(job: EvalJob, code: int, text: str, files: bool = True) -> None:
        """An evaluation's process has ended: finished (stored), cancelled or failed, by its log;
        ``files``: its job file removed and its log moved into its folder too."""
        if files:
            job.job_file.unlink(missing_ok=True)
        stored = _STORED.findall(text)
        if code in (0, -1) and stored:
            job.status, job.eval_id, job.out = "finished", int(stored[-1][0]), Path(stored[-1][1])
            job.done = job.total
            try:  # its log with its files: one folder per evaluation (it lay beside, under the start time)
                if files:
                    os.replace(job.log, job.out / EVAL_LOG_NAME)
                job.log = job.out / EVAL_LOG_NAME
            except OSError:
                pass  # (the folder's files are what matter; the log stays where it was)
        elif CANCEL_MARK in text:
            job.status = "cancelled"
        else:
            job.status = "failed"
            lines = [ln.strip() for ln in text.replace("\r", "\n").splitlines() if ln.strip()]
            job.error = lines[-1] if lines else (f"the evaluation process exited with code {code}" if code != -1
                                                 else "the evaluation process ended without a word")

    def close(self) -> None:
        """An evaluation under way goes on and stores its result; only forget it (its job file
        lets the next server know of it)."""
        with self._lock:
            self._job = None


def _read_tail(path: Path, size: int = 16_384) -> str:
    try:
        with open(path, "rb") as fh:
            fh.seek(max(0, path.stat().st_size - size))
            return fh.read().decode("utf-8", errors="replace")
    except OSError:
        return ""


def describe_job(job: EvalJob) -> str:
    p = job.params
    return (f"{SPLIT_LABELS[p['split']]}, {count_of(p['runs'], 'planning run')}, {p['nodes']} nodes, "
            f"seed {p['seed']}{_only(p.get('planners'))}" + (f", started by {markdown_text(job.by)}" if job.by else ""))


def _only(planners) -> str:
    """", rrt/astar only" where an evaluation compares fewer than all six planners."""
    from training.evaluate import ALL_PLANNERS

    planners = list(planners or ALL_PLANNERS)
    return "" if sorted(planners) == sorted(ALL_PLANNERS) else f", {'/'.join(planners)} only"


def planners_title(chosen) -> str:
    """The Planners folder's title: what the next evaluation compares, seen with the folder closed."""
    from training.evaluate import ALL_PLANNERS

    names = [p for p in ALL_PLANNERS if p in set(chosen)]
    if len(names) == len(ALL_PLANNERS):
        return "Planners: all six"
    return "Planners: " + (", ".join(names) if names else "none chosen")


def eval_label(row: dict) -> str:
    """A stored evaluation in the list: what it planned, and with which planners when not all."""
    p = row["params"]
    return (f"evaluation {row['id']}: {p.get('split', '?')}{_of_folder(p, short=True)}, "
            f"{count_of(int(p.get('runs', 0)), 'run')}, {p.get('nodes', '?')} nodes, seed {p.get('seed', '?')}"
            f"{_only(p.get('planners'))}, {when(row['created_at'])}")


def _of_folder(p: dict, short: bool = False) -> str:
    """" of the folder X" for an evaluation of a dataset folder (``ganrrt eval --data``), whose
    scenarios are not the stored ones; "" for the stored."""
    data = p.get("data")
    if not data or data == "store":
        return ""
    return f" of {Path(data).name}/" if short else f" of the folder `{data}`, not the stored scenarios"


def describe(row: dict) -> str:
    """The stored evaluation as the tab shows it: what was planned, then the paper's table."""
    from training.eval_report import failure_warning, format_table, spread_note
    from training.evaluate import EvalResult

    res = EvalResult.from_json(row["results"])
    p = res.params
    # a baselines-only evaluation has no models: "models: none" read as if the learned ones were missing
    models = ", ".join(f"{k} = {v}" for k, v in sorted(p.get("models", {}).items())) or "none (no learned planner)"
    runs = int(p.get("runs", 0))
    left_out = p.get("left_out", [])
    head = (f"### Evaluation {row['id']} ({when(row['created_at'])})\n\n"
            f"{count_of(len(p.get('scenarios', [])), 'scenario')} ({SPLIT_LABELS.get(p.get('split'), p.get('split'))}"
            f"{_of_folder(p)}), "
            f"{p.get('demos', '?')} demonstrations, {count_of(runs, 'planning run')} "
            f"(seed {p.get('seed', '?')}), {p.get('nodes', '?')} RRT nodes; models: {models}. "
            + spread_note(res)
            + (f" Left out, having no demonstration to measure against: {', '.join(left_out)}." if left_out else ""))
    warning = failure_warning(res)
    return head + "\n\n" + format_table(res, TABLE_METRICS) + (f"\n\n**Warning:** {warning}" if warning else "") + (
        "\n\nThe paper's metrics (a higher homotopy rate and a lower dissimilarity and F_fd are closer to the "
        "demonstrations); *Download the table* has them all (search misses, lengths, distances to people, plan "
        "times), as `ganrrt eval`'s table.csv.")


def charts(row: dict) -> list[np.ndarray]:
    """The evaluation's charts as RGB images: the homotopy rate, then dissimilarity and F_fd."""
    from training.eval_report import plot_bars
    from training.evaluate import EvalResult

    res = EvalResult.from_json(row["results"])
    with tempfile.TemporaryDirectory(prefix="ganrrt-eval-charts-") as tmp:
        files = plot_bars(res, Path(tmp), stacked=True)
        order = sorted(files, key=lambda f: "homotopy" not in f.name)
        return [cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB) for f in order]


def evaluation_zip(row: dict, folder: Path) -> tuple[str, bytes, bool]:
    """(file name, ZIP bytes, whether ``folder`` held the overlay sheet or log) of a stored
    evaluation: the tables and charts made again from its stored result (as ``ganrrt eval`` wrote
    them), with the overlay sheet and the log from its folder where they are (the planned paths
    the sheet is drawn from are not stored)."""
    import io
    import zipfile

    from training.eval_report import write_tables_and_charts
    from training.evaluate import EvalResult

    res = EvalResult.from_json(row["results"])
    base = f"evaluation-{row['id']}"
    buf = io.BytesIO()
    kept = False
    with tempfile.TemporaryDirectory(prefix="ganrrt-eval-zip-") as tmp, \
            zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in write_tables_and_charts(res, Path(tmp)):
            zf.write(Path(tmp) / name, f"{base}/{name}")
        for name in ("overlays.png", EVAL_LOG_NAME):
            if (folder / name).is_file():
                zf.write(folder / name, f"{base}/{name}")
                kept = True
    return f"{base}.zip", buf.getvalue(), kept


class EvaluationTab:
    def __init__(self, app, s):
        self.app, self.s = app, s
        self.monitor: EvaluationMonitor = app.evaluation
        gui = s.client.gui
        gui.add_markdown("Plan with every planner (or those ticked under *Planners*) on the scenarios of a split and "
                         "compare the paths with the "
                         "demonstrations: the paper's metrics (homotopy rate, dissimilarity, feature difference). "
                         "The learned planners use the app's models. Runs as a process of its own, as "
                         "`ganrrt eval` does, and goes on if you close this page.")
        # A page opened (or reloaded) while an evaluation runs shows its settings: the defaults,
        # shown before, were what the next Run took without anyone having chosen them (a QA pass).
        running = self.monitor.poll()
        p = (running.params if running is not None and running.status == "running"
             else {"split": "test", "runs": RUNS_DEFAULT, "nodes": TRAIN_NODES, "seed": 0})
        self.split = gui.add_dropdown("Scenarios", tuple(SPLITS), initial_value=SPLIT_LABELS[p["split"]])
        self.runs = gui.add_number("Planning runs", p["runs"], min=1, max=MAX_RUNS, step=1, hint=number_hint(
            1, MAX_RUNS, "Plans per scenario and planner, each with its own seed (A* plans once)", whole=True))
        self.nodes = gui.add_number("RRT node budget", p["nodes"], min=MIN_NODES, max=MAX_NODES, step=100,
                                    hint=number_hint(MIN_NODES, MAX_NODES, whole=True))
        self.seed = gui.add_number("Planning seed", p["seed"], min=0, max=MAX_SEED, step=1, hint=number_hint(0, MAX_SEED, whole=True))
        # which planners to compare (ganrrt eval's --planners): the ablation alone, or the baselines,
        # take a fraction of the time all six do
        from training.evaluate import ALL_PLANNERS

        chosen = set(p.get("planners") or ALL_PLANNERS)
        self.planners_folder = gui.add_folder(planners_title(chosen), expand_by_default=False)
        with self.planners_folder:
            self.planner_boxes = {name: gui.add_checkbox(name, initial_value=name in chosen) for name in ALL_PLANNERS}
        self.start_btn = gui.add_button("Run the evaluation", icon=viser.Icon.PLAYER_PLAY, color="green")
        self.message_md = gui.add_markdown("")
        self.status_md = gui.add_markdown("")
        self.progress = gui.add_progress_bar(0.0, visible=False)
        self.cancel_btn = gui.add_button("Cancel the evaluation", icon=viser.Icon.PLAYER_STOP, color=DANGER_COLOUR,
                                         visible=False)
        self.show = gui.add_dropdown("Show evaluation", ("-",), hint="A stored evaluation: this tab's or ganrrt eval's")
        self.result_md = gui.add_markdown("No evaluation is stored yet.")
        self.download_btn = gui.add_button("Download the table (CSV)", icon=viser.Icon.DOWNLOAD, visible=False)
        self.per_scenario_btn = gui.add_button("Download per scenario (CSV)", icon=viser.Icon.DOWNLOAD, visible=False,
                                               hint="Every plan's metrics: planner, scenario and planning run")
        # the charts for print, the overlay sheet and the log were only in the folder beside the
        # database, out of reach of a researcher whose browser is on another machine
        self.zip_btn = gui.add_button("Download tables and charts (ZIP)", icon=viser.Icon.FILE_ZIP, visible=False,
                                      hint="ganrrt eval's files: both tables, table.md, the charts at print "
                                           "resolution, and the overlay sheet and log where they were kept")
        self.zip_md = gui.add_markdown("")
        self.chart_imgs = [gui.add_image(np.full((8, 8, 3), 255, np.uint8), format="png", visible=False)
                           for _ in range(2)]
        self.labels: dict[str, int] = {}
        self.shown_id: int | None = None
        self.newest: int | None = None
        """The newest stored evaluation this tab has listed: a newer one (this tab's, another
        researcher's or ``ganrrt eval``'s) is listed when it appears, and shown if the tab showed
        the newest; an older one chosen to be read stays."""
        self.job_key = None
        self._notice = ""
        """The 'a newer evaluation was stored' line, while it is shown."""

        for box in self.planner_boxes.values():
            app.bind(box, self._planners_changed, "Planners")
        app.bind(self.start_btn, self.start)
        app.bind(self.cancel_btn, self.cancel)
        app.bind(self.show, self._show_chosen, "Show evaluation")
        app.bind(self.download_btn, self.download)
        app.bind(self.per_scenario_btn, self.download_per_scenario)
        app.bind(self.zip_btn, self.download_zip)
        self.refresh("evaluations")

    # ------------------------------------------------------------ stored evaluations

    def refresh(self, what: str) -> None:
        if what != "evaluations":
            return
        rows = self.app.store.eval_run_summaries()
        chosen = self.labels.get(self.show.value)
        newest = rows[-1]["id"] if rows else None
        self.labels = {eval_label(r): r["id"] for r in reversed(rows)}
        self.show.options = tuple(self.labels) or ("-",)
        if self.labels:
            if newest != self.newest:
                if self.shown_id in (None, self.newest):
                    chosen = newest  # a new evaluation, and this page showed the newest: shown
                else:
                    # One chosen to be read stays: it followed any newer one, stored by another
                    # researcher or a terminal, away from what was being read (a QA pass).
                    self._notice = (f"Evaluation {newest} was stored; it is under *Show evaluation*. "
                                    f"This page still shows evaluation {self.shown_id}.")
                    self.message_md.content = self._notice
            back = next((k for k, v in self.labels.items() if v == chosen), None)
            self.show.value = back or next(iter(self.labels))
        self.newest = newest
        self._show_chosen()

    def _show_chosen(self) -> None:
        eval_id = self.labels.get(self.show.value)
        if eval_id is None or eval_id == self.shown_id:
            return
        row = self.app.store.eval_run(eval_id)
        if row is None:
            return
        self.shown_id = eval_id
        if self._notice and self.message_md.content == self._notice:
            self.message_md.content = ""  # it named the one shown before (a QA pass: it stayed)
        self._notice = ""
        self.result_md.content = describe(row)
        self.download_btn.visible = self.per_scenario_btn.visible = self.zip_btn.visible = True
        self.zip_md.content = ""
        for img in self.chart_imgs:
            img.visible = False

        def done(images):
            if self.shown_id != eval_id:
                return  # another evaluation was chosen meanwhile
            for handle, img in zip(self.chart_imgs, images):
                handle.image = img
                handle.visible = True

        self.app.background(self.s, lambda: charts(row), done)

    def download(self) -> None:
        from training.eval_report import table_csv

        self._send(table_csv, "table")

    def download_per_scenario(self) -> None:
        """Every plan's metrics, as ganrrt eval's per_scenario.csv: for a researcher's own statistics
        (paired by scenario, as docs/results.md's), which the table's means do not allow."""
        from training.eval_report import per_scenario_csv

        self._send(per_scenario_csv, "per-scenario")

    def download_zip(self) -> None:
        from training.eval_report import evaluations_folder

        row = self.app.store.eval_run(self.shown_id) if self.shown_id is not None else None
        if row is None:
            return
        self.zip_md.content = f"Making evaluation {row['id']}'s files..."
        # written with --out: its folder is stored; else the one beside the database
        folder = Path(row["params"].get("folder") or evaluations_folder(self.app.store.path) / f"eval-{row['id']}")

        def done(res):
            name, data, kept = res
            self.s.client.send_file_download(name, data, save_immediately=True)
            why = "moved or removed since" if not folder.is_dir() else "a terminal's, with `--overlays 0`"
            # a terminal's evaluation written with --out has no log (the page's own evaluations do)
            what = "the overlay sheet was" if row["params"].get("folder") else "the overlay sheet and the log were"
            self.zip_md.content = (f"**{name}** sent" + ("" if kept else f": {what} not in `{folder}` ({why}), the "
                                   "rest is made again from the stored result") + ".")

        self.app.background(self.s, lambda: evaluation_zip(row, folder), done)

    def _send(self, as_csv, what: str) -> None:
        from training.evaluate import EvalResult

        row = self.app.store.eval_run(self.shown_id) if self.shown_id is not None else None
        if row is not None:
            data = as_csv(EvalResult.from_json(row["results"])).encode()
            self.s.client.send_file_download(f"evaluation-{row['id']}-{what}.csv", data, save_immediately=True)

    # ------------------------------------------------------------ running one

    def _chosen_planners(self) -> tuple[str, ...]:
        return tuple(name for name, box in self.planner_boxes.items() if box.value)

    def _planners_changed(self) -> None:
        self.planners_folder.label = planners_title(self._chosen_planners())

    def start(self) -> None:
        try:
            job = self.monitor.start(split=SPLITS[self.split.value], runs=int(self.runs.value),
                                     nodes=int(self.nodes.value), seed=int(self.seed.value), by=self.s.researcher,
                                     planners=self._chosen_planners())
        except EvaluationRunning as e:
            # (not "Not started", which read as if the run just started had failed: a double click)
            self.message_md.content = (f"**Already running** ({describe_job(e.job)}): one evaluation at a time; "
                                       "start the next once it has finished, or cancel it.")
            return
        except EvaluationRefused as e:
            self.message_md.content = f"**Not started:** {e}"
            return
        self.message_md.content = (f"**Evaluation started** ({describe_job(job)}). Its files go to "
                                   f"`{job.folder}`, in a folder named after it once stored.")
        self.tick(time.monotonic(), None)

    def cancel(self) -> None:
        try:
            self.monitor.cancel()
            self.message_md.content = ""  # (the status line says it)
        except EvaluationRefused as e:
            self.message_md.content = f"**{e}**"
        self.tick(time.monotonic(), None)

    def tick(self, now: float, _snapshot) -> None:
        if self.app.store.newest_eval_id() != self.newest:
            self.refresh("evaluations")
        job = self.monitor.poll()
        # (the evaluation shown is in it: "shown below" stayed when another was chosen, a QA pass)
        key = None if job is None else (job.number, job.status, job.done, job.total, self.shown_id)
        if key == self.job_key or job is None:  # (a message only when something changed)
            return
        self.job_key = key
        running = job.status == "running"
        self.start_btn.disabled = running
        self.cancel_btn.visible = running
        self.progress.visible = running
        what = describe_job(job)
        took = time.monotonic() - job.started_at  # (the job's own clock; ``now`` is the app's)
        if running:
            if job.total and job.done >= job.total:
                self.progress.value = 100.0
                self.status_md.content = (f"**Evaluating** ({what}): every plan made; measuring them against the "
                                          f"demonstrations and drawing the charts ({took:.0f} s so far).")
            elif job.total:
                self.progress.value = 100.0 * job.done / job.total
                self.status_md.content = (f"**Evaluating** ({what}): planning, {job.done} of {job.total} plans "
                                          f"({took:.0f} s so far).")
            else:
                self.status_md.content = f"**Evaluating** ({what}): starting (loading the scenarios and models)."
        elif job.status == "finished":
            where = "shown below" if self.shown_id == job.eval_id else "under *Show evaluation*"
            self.status_md.content = (f"**Finished** ({what}): stored as evaluation {job.eval_id} ({where}); "
                                      f"its files are in `{job.out}`.")
        elif job.status == "failed":
            self.status_md.content = f"**The evaluation failed** ({what}): {job.error}"
        else:
            self.status_md.content = f"**The evaluation was cancelled** ({what}); nothing of it was stored."
