"""The researcher page's Evaluation tab: the paper's comparison started from the
browser as a process of its own (``ganrrt eval``), its progress, its stored
table and charts; evaluations run in a terminal listed too; cancel; failure.
On the tiny corridor dataset of researcher_fixtures (3 scenarios), 1 run.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import zipfile

import cv2
import numpy as np
import pytest
from researcher_fixtures import open_researcher, poll, register_models, sign_in

from app.cli import main

pytestmark = pytest.mark.slow

TAB = "Evaluation"


def set_small(c, split: str = "all scenarios", runs: int = 1, nodes: int = 1000) -> None:
    c.tab_set(TAB, "Scenarios", split)
    c.tab_set(TAB, "Planning runs", runs)
    c.tab_set(TAB, "RRT node budget", nodes)


def chart_images(c) -> list[np.ndarray]:
    """The tab's charts now shown (the first images after its result table)."""
    out = []
    with c.cond:
        box = c._tab_container(TAB)
        uuids = [el.uuid for el in c.gui.values()
                 if el.type == "GuiImageMessage" and c._inside(el, box) and c.shown(el)]
    for u in uuids:
        img = c.image(uuid=u)
        if img is not None and img.shape[0] > 100:
            out.append(img)
    return out


def wait_no_process(app) -> None:
    job = app.evaluation.poll()
    if job is not None:
        poll(lambda: job.proc.poll() is not None, 60, "the evaluation process to exit")


@contextlib.contextmanager
def small_evaluation_tab(rserver):
    """A signed-in page on the Evaluation tab of a store with models and no evaluation yet, the
    small settings chosen; afterwards, the evaluation process it started has exited."""
    register_models(rserver.store)
    with open_researcher(rserver) as c:
        sign_in(c)
        c.wait_tab_markdown(TAB, "No evaluation is stored yet.")
        set_small(c)
        yield c
    wait_no_process(rserver.apps["researcher"])


def test_an_evaluation_started_from_the_page_is_stored_and_shown_with_its_charts(rserver, tmp_path):
    store = rserver.store
    app = rserver.apps["researcher"]
    with small_evaluation_tab(rserver) as c:
        s = app.sessions()[0]
        tab = s.tab("evaluation")
        poll(lambda: (tab.split.value, tab.runs.value, tab.nodes.value) == ("all scenarios", 1, 1000), 5,
             "the choices to arrive")
        c.tab_click(TAB, "Run the evaluation")
        c.wait_tab_markdown(TAB, "**Evaluation started** (all scenarios, 1 planning run, 1000 nodes, seed 0, started by Ada)")
        # a second start while it runs is refused, with the reason (the process takes seconds to start)
        c.tab_click(TAB, "Run the evaluation")
        c.wait_tab_markdown(TAB, "**Already running** (all scenarios, 1 planning run, 1000 nodes, seed 0, started by Ada): one "
                                 "evaluation at a time")
        job = app.evaluation.poll()
        # the command line's own evaluation, in a process of its own, on this test's database
        assert job.proc.pid != os.getpid() and "eval" in job.proc.args
        assert job.proc.args[job.proc.args.index("--db") + 1] == str(store.path.resolve())
        c.wait_tab_markdown(TAB, "**Finished** (all scenarios, 1 planning run, 1000 nodes, seed 0, started by Ada): stored as "
                                 "evaluation 1 (shown below)", timeout=120)

        # its files in a folder named after it, where ganrrt eval in a terminal puts its own (the
        # page's were named after the time and a count of this server's runs, not the evaluation)
        assert job.out == store.path.resolve().with_name(f"{store.path.stem}-evaluations") / "eval-1"
        assert job.log == job.out / "ganrrt-eval.log" and "stored as evaluation 1" in job.log.read_text()
        assert not list(job.out.parent.glob("*.log"))  # nothing left beside the folders
        c.wait_tab_markdown(TAB, f"its files are in `{job.out}`.")
        # the stored evaluation, its table and both charts, in the tab
        (row,) = store.eval_runs()
        assert row["params"]["split"] == "all" and row["params"]["runs"] == 1 and row["params"]["nodes"] == 1000
        assert set(row["params"]["models"]) == {"rtirl", "nn-rrt*", "gan-rrt*"}
        md = c.wait_tab_markdown(TAB, "### Evaluation 1 (")
        assert "3 scenarios (all scenarios), 6 demonstrations, 1 planning run (seed 0), 1000 RRT nodes" in md
        assert "One planning run: no spread is measured" in md
        for planner in ("| rrt |", "| astar |", "| rrt* |", "| gan-rrt* (gan-rtirl:1) |"):
            assert planner in md, planner
        # the panel's table: the paper's metrics and failed plans (the whole table did not fit it)
        assert "| planner | homotopy rate | dissimilarity | F_fd | failed plans per run |" in md
        assert "length (m)" not in md
        charts = c.wait_for(lambda: len(chart_images(c)) == 2 and chart_images(c), 30, "the two charts")
        assert all(img.std() > 10 for img in charts)  # drawn, not blank
        # the second chart's two metrics one above the other: side by side they shrank out of reading
        assert charts[1].shape[0] > charts[1].shape[1]
        # the whole table, as ganrrt eval's table.csv
        c.tab_click(TAB, "Download the table (CSV)")
        name, data = c.wait_download()
        assert name == "evaluation-1-table.csv"
        assert data == (job.out / "table.csv").read_bytes() and "length_mean" in data.decode()
        # and every plan's metrics, as ganrrt eval's per_scenario.csv
        c.tab_click(TAB, "Download per scenario (CSV)")
        name, data = c.wait_for(lambda: len(c.downloads) == 2 and c.downloads[-1], 30, "the second download")
        assert name == "evaluation-1-per-scenario.csv"
        assert data == (job.out / "per_scenario.csv").read_bytes()
        assert data.decode().startswith("planner,scenario,run,ok,homotopy") and len(data.decode().splitlines()) > 6
        # the command line's files, where the page said
        assert (job.out / "table.csv").read_text().startswith("planner,model")
        assert (job.out / "homotopy_rate.png").exists()
        # and all of them, for a browser on another machine: only the two CSVs could be had from
        # the page, the charts for print, table.md and the log stayed beside the database
        c.tab_click(TAB, "Download tables and charts (ZIP)")
        name, data = c.wait_for(lambda: len(c.downloads) == 3 and c.downloads[-1], 60, "the ZIP")
        assert name == "evaluation-1.zip"
        zf = zipfile.ZipFile(io.BytesIO(data))
        assert sorted(zf.namelist()) == sorted(f"evaluation-1/{f}" for f in (
            "table.csv", "per_scenario.csv", "table.md", "homotopy_rate.png", "dissimilarity_feature_difference.png",
            "overlays.png", "ganrrt-eval.log"))
        for f in ("table.csv", "per_scenario.csv", "table.md"):  # made again from the stored result: the same
            assert zf.read(f"evaluation-1/{f}") == (job.out / f).read_bytes(), f
        chart = cv2.imdecode(np.frombuffer(zf.read("evaluation-1/homotopy_rate.png"), np.uint8), cv2.IMREAD_COLOR)
        assert chart.shape == cv2.imread(str(job.out / "homotopy_rate.png")).shape  # for print, as the command's
        c.wait_tab_markdown(TAB, "**evaluation-1.zip** sent.")

        # an evaluation run in a terminal on the same database is listed and shown
        assert main(["--db", str(store.path), "eval", "--split", "test", "--runs", "1", "--nodes", "800",
                     "--planners", "rrt,astar", "--workers", "1", "--out", str(tmp_path / "cli-eval")]) == 0
        c.wait_tab_markdown(TAB, "### Evaluation 2 (", timeout=20)
        c.wait_tab_markdown(TAB, "stored as evaluation 1 (under *Show evaluation*)")  # it said "shown below"
        md = c.tab_markdown(TAB)
        assert "1 scenario (test split)" in md and "| rrt |" in md and "| rrt* |" not in md
        assert c.in_tab(TAB, "Show evaluation").value.startswith("evaluation 2: test, 1 run, 800 nodes, seed 0, rrt/astar only")
        # its files went elsewhere (--out): the ZIP takes its overlay sheet from there (it looked
        # beside the database only and left it out, a QA pass) ...
        c.tab_click(TAB, "Download tables and charts (ZIP)")
        name, data = c.wait_for(lambda: len(c.downloads) == 4 and c.downloads[-1], 60, "the second ZIP")
        zf = zipfile.ZipFile(io.BytesIO(data))
        assert name == "evaluation-2.zip" and len(zf.namelist()) == 6
        assert zf.read("evaluation-2/overlays.png") == (tmp_path / "cli-eval" / "overlays.png").read_bytes()
        c.wait_tab_markdown(TAB, "**evaluation-2.zip** sent.")
        # ... and, that folder removed, has what the stored result makes, and says so
        shutil.rmtree(tmp_path / "cli-eval")
        c.tab_click(TAB, "Download tables and charts (ZIP)")
        name, data = c.wait_for(lambda: len(c.downloads) == 5 and c.downloads[-1], 60, "the third ZIP")
        assert name == "evaluation-2.zip" and len(zipfile.ZipFile(io.BytesIO(data)).namelist()) == 5
        c.wait_tab_markdown(TAB, "**evaluation-2.zip** sent: the overlay sheet was not in "
                                 f"`{tmp_path / 'cli-eval'}` (moved or removed since)")
        # and the first chosen again
        first = next(o for o in c.in_tab(TAB, "Show evaluation").props["options"] if o.startswith("evaluation 1:"))
        c.tab_set(TAB, "Show evaluation", first)
        c.wait_tab_markdown(TAB, "### Evaluation 1 (")
        c.wait_for(lambda: len(chart_images(c)) == 2, 30, "evaluation 1's charts again")

        # one chosen to be read stays when another is stored (it followed the newer one away),
        # and the page says where the new one is; a page showing the newest follows it
        def terminal_eval(k):
            assert main(["--db", str(store.path), "eval", "--split", "test", "--runs", "1", "--nodes", "800",
                         "--planners", "rrt", "--workers", "1", "--out", str(tmp_path / f"cli-eval-{k}")]) == 0

        # the page's own finished line said "(shown below)" of evaluation 1 while 2 was shown
        c.wait_tab_markdown(TAB, "stored as evaluation 1 (shown below)")
        terminal_eval(3)
        c.wait_tab_markdown(TAB, "Evaluation 3 was stored; it is under *Show evaluation*. This page still shows "
                                 "evaluation 1.", timeout=20)
        assert "### Evaluation 1 (" in c.tab_markdown(TAB)
        assert c.in_tab(TAB, "Show evaluation").value.startswith("evaluation 1:")
        third = next(o for o in c.in_tab(TAB, "Show evaluation").props["options"] if o.startswith("evaluation 3:"))
        c.tab_set(TAB, "Show evaluation", third)
        c.wait_tab_markdown(TAB, "### Evaluation 3 (")
        # the notice named the one shown before: gone once another is chosen; the finished line
        # no longer says evaluation 1 is shown below
        c.wait_for(lambda: "This page still shows" not in c.tab_markdown(TAB), 10, "the notice to go")
        c.wait_tab_markdown(TAB, "stored as evaluation 1 (under *Show evaluation*)")
        terminal_eval(4)
        c.wait_tab_markdown(TAB, "### Evaluation 4 (", timeout=20)


def test_the_planners_ticked_are_the_ones_evaluated(rserver):
    """The tab planned all six planners every time (``ganrrt eval --planners`` chose, the page
    could not): the ablation alone, or the baselines, take a fraction of the time."""
    store = rserver.store
    app = rserver.apps["researcher"]
    with small_evaluation_tab(rserver) as c:
        c.in_tab(TAB, "Planners: all six")  # the folder says what is chosen while it is closed
        for name in ("rrt", "astar", "rrt*", "rtirl", "nn-rrt*", "gan-rrt*"):
            c.tab_set(TAB, name, False)
        c.in_tab(TAB, "Planners: none chosen")
        tab = app.sessions()[0].tab("evaluation")
        poll(lambda: tab.nodes.value == 1000 and not any(b.value for b in tab.planner_boxes.values()), 5,
             "the choices to arrive")
        c.tab_click(TAB, "Run the evaluation")
        c.wait_tab_markdown(TAB, "**Not started:** Planners: choose at least one of rrt, astar, rrt*, rtirl, "
                                 "nn-rrt*, gan-rrt*.")
        for name in ("astar", "rrt"):
            c.tab_set(TAB, name, True)
        c.in_tab(TAB, "Planners: rrt, astar")
        c.tab_click(TAB, "Run the evaluation")
        c.wait_tab_markdown(TAB, "**Evaluation started** (all scenarios, 1 planning run, 1000 nodes, seed 0, "
                                 "rrt/astar only, started by Ada)")
        job = app.evaluation.poll()
        assert job.proc.args[job.proc.args.index("--planners") + 1] == "rrt,astar"
        c.wait_tab_markdown(TAB, "stored as evaluation 1 (shown below)", timeout=120)
        (row,) = store.eval_runs()
        assert row["params"]["planners"] == ["rrt", "astar"] and set(row["results"]["table"]) == {"rrt", "astar"}
        md = c.wait_tab_markdown(TAB, "### Evaluation 1 (")
        assert "| rrt |" in md and "| astar |" in md and "| rrt* |" not in md
        assert c.in_tab(TAB, "Show evaluation").value.startswith("evaluation 1: all, 1 run, 1000 nodes, seed 0, rrt/astar only")


def test_a_running_evaluation_is_cancelled_and_stores_nothing(rserver):
    app = rserver.apps["researcher"]
    with open_researcher(rserver) as c:
        sign_in(c)
        set_small(c, runs=50, nodes=20000)  # minutes of planning
        s = app.sessions()[0]
        tab = s.tab("evaluation")
        # this database has no models: a learned planner named without one is refused before a
        # process starts (ganrrt eval would stop at once); unticked, the rest run
        c.tab_set(TAB, "rtirl", False)
        poll(lambda: (tab.runs.value, tab.nodes.value, tab.planner_boxes["rtirl"].value) == (50, 20000, False), 5,
             "the choices to arrive")
        c.tab_click(TAB, "Run the evaluation")
        c.wait_tab_markdown(TAB, "**Not started:** Planners: nn-rrt* has no model yet (train nn-rtirl on the Retraining "
                                 "tab), gan-rrt* has no model yet (train gan-rtirl on the Retraining tab); untick them or "
                                 "train them first.")
        for name in ("nn-rrt*", "gan-rrt*"):
            c.tab_set(TAB, name, False)
        poll(lambda: not tab.planner_boxes["gan-rrt*"].value, 5, "the choices to arrive")
        c.tab_click(TAB, "Run the evaluation")
        c.wait_tab_markdown(TAB, "planning,", timeout=60)  # the progress line: "planning, 3 of 450 plans"
        assert c.in_tab(TAB, "Cancel the evaluation").props["visible"] is True
        job = app.evaluation.poll()
        # a page opened meanwhile (a reload) shows the running one's settings, not the defaults
        with open_researcher(rserver) as again:
            sign_in(again)
            again.wait_tab_markdown(TAB, "planning,", timeout=20)
            assert [again.in_tab(TAB, label).value for label in ("Scenarios", "Planning runs", "RRT node budget")] \
                == ["all scenarios", 50, 20000]
            again.in_tab(TAB, "Planners: rrt, astar, rrt*")
        c.tab_click(TAB, "Cancel the evaluation")
        c.wait_tab_markdown(TAB, "**The evaluation was cancelled** (all scenarios, 50 planning runs, 20000 nodes, "
                                 "seed 0, rrt/astar/rrt* only, started by Ada); nothing of it was stored.",
                            timeout=40)
        assert c.tab_markdown(TAB).count("cancelled") == 1  # said once
        assert job.proc.poll() is not None and rserver.store.eval_runs() == []
        c.wait_for(lambda: c.in_tab(TAB, "Run the evaluation").props.get("disabled") is False, 10,
                   what="the start button back")


def test_an_evaluation_outlives_a_restart_of_the_server_that_started_it(rserver):
    """A restarted server forgot the evaluation its page had started: no progress, no Cancel, and
    a second one was taken beside it, each on every core (a QA pass). The job file beside its log
    tells the next server (here a second monitor: a restart)."""
    from app.researcher_evaluation import EVAL_LOG_NAME, EvaluationMonitor, EvaluationRunning

    three = ("rrt", "astar", "rrt*")
    first = EvaluationMonitor(rserver.store)
    job = first.start(split="all", runs=50, nodes=20000, seed=0, by="Ada", planners=three)  # minutes
    try:
        poll(lambda: first.poll().total > 0, 90, "its progress")
        first.close()  # the server stops; the process goes on
        again = EvaluationMonitor(rserver.store)
        seen = again.poll()
        assert (seen.status, seen.pid, seen.by, seen.params) == ("running", job.pid, "Ada", job.params)
        poll(lambda: again.poll().done > 0, 90, "its progress read again")
        with pytest.raises(EvaluationRunning, match="started by Ada"):
            again.start(split="all", runs=1, nodes=1000, seed=0, planners=three)
        again.cancel()
        assert job.proc.wait(timeout=10) is not None and seen.status == "cancelled"
        assert not seen.job_file.exists() and rserver.store.eval_runs() == []
        assert EvaluationMonitor(rserver.store).poll() is None

        # one that ends while no server runs is settled by the next: its log into its folder
        quick = first.start(split="all", runs=1, nodes=1000, seed=0, by="Ada", planners=three)
        first.close()
        assert quick.proc.wait(timeout=120) == 0
        done = EvaluationMonitor(rserver.store).poll()
        assert done.status == "finished" and done.eval_id == rserver.store.eval_runs()[0]["id"]
        assert (done.out / EVAL_LOG_NAME).exists() and not quick.log.exists() and not quick.job_file.exists()
    finally:
        for p in (job, locals().get("quick")):
            if p is not None and p.proc.poll() is None:
                os.killpg(p.proc.pid, 9)
                p.proc.wait()


def test_two_servers_see_one_evaluation_end_and_a_cancel_from_either_is_a_cancel(rserver):
    """Two servers on one database (a QA pass): the other server's page stayed on 'Evaluating' for
    good once the evaluation ended, and a cancel from it made the starting server say 'failed',
    quoting a warning the killed process printed."""
    import json
    import subprocess
    import sys

    from app.researcher_evaluation import EvaluationMonitor

    three = ("rrt", "astar", "rrt*")
    starter = EvaluationMonitor(rserver.store)
    live_server = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"])  # the starter's process

    def start_there():
        job = starter.start(split="all", runs=50, nodes=20000, seed=0, by="Ada", planners=three)
        note = json.loads(job.job_file.read_text())
        job.job_file.write_text(json.dumps({**note, "server_pid": live_server.pid}))
        poll(lambda: starter.poll().total > 0, 90, "its progress")
        return job

    jobs = []
    try:
        jobs.append(start_there())
        other = EvaluationMonitor(rserver.store)
        assert other.poll().status == "running" and other.poll().proc is None
        other.cancel()  # the other server's Cancel
        assert other.poll().status == "cancelled"
        poll(lambda: starter.poll().status != "running", 30, "the starter to see it end")
        assert starter.poll().status == "cancelled", starter.poll().error

        jobs.append(start_there())
        other = EvaluationMonitor(rserver.store)
        assert other.poll().status == "running"
        starter.cancel()  # the starter's own Cancel: the other page sees it end
        poll(lambda: other.poll().status != "running", 30, "the other server to see it end")
        assert other.poll().status == "cancelled" and rserver.store.eval_runs() == []
    finally:
        live_server.kill()
        live_server.wait()
        for job in jobs:
            if job.proc.poll() is None:
                os.killpg(job.proc.pid, 9)
                job.proc.wait()


def test_an_evaluation_that_cannot_run_says_why(rserver):
    store = rserver.store
    for d in store.demo_info():
        if d["scenario"] == "corridor_c":  # the one test scenario
            store.exclude_demo(d["id"], "qa", "test")
    app = rserver.apps["researcher"]
    with open_researcher(rserver) as c:
        sign_in(c)
        set_small(c, split="test split")
        tab = app.sessions()[0].tab("evaluation")
        poll(lambda: tab.split.value == "test split", 5, "the choice to arrive")
        c.tab_click(TAB, "Run the evaluation")
        c.wait_tab_markdown(TAB, "**The evaluation failed** (test split, 1 planning run, 1000 nodes, seed 0, started by Ada): "
                                 "ganrrt eval: no test scenario has a demonstration", timeout=60)
    assert store.eval_runs() == []


def test_the_tab_says_when_plans_failed_a_run_was_alone_or_scenarios_were_left_out():
    """Read as the tab shows a stored evaluation: 21 of 25 plans failed and the distances looked
    better than with every path found; one run read '± 0.0'; a scenario without demonstrations
    was left out with only the log saying so (a QA pass)."""
    from app.researcher_evaluation import describe
    from training.evaluate import EvalResult

    def row(runs, failures, **params):
        res = EvalResult({"scenarios": [f"s{k}" for k in range(25)], "runs": runs, "split": "test", "seed": 0,
                          "nodes": 200, "demos": 50, **params},
                         {"rrt": {"homotopy_rate": (0.1, 0.0), "dissimilarity": (0.03, 0.0),
                                  "feature_difference": (0.4, 0.0), "failures": (failures, 0.0)}})
        return {"id": 1, "created_at": 1766303222.0, "results": res.to_json()}

    md = describe(row(1, 21.0, left_out=["qa_doorway_copy"]))
    assert "One planning run: no spread is measured" in md and "Mean ± sd over the runs" not in md
    assert "Left out, having no demonstration to measure against: qa_doorway_copy." in md
    assert "**Warning:** Many plans failed (per run: rrt 21 of 25)" in md
    md = describe(row(5, 0.0))
    assert "Mean ± sd over the runs." in md and "Warning" not in md and "Left out" not in md


def test_an_evaluation_of_a_folder_says_so_and_a_planner_without_paths_has_no_nan_cells():
    """`ganrrt eval --data ds1` showed as "1 scenario (test split)" like the stored data's, and
    every plan failing read "nan ± nan" (a QA pass of the pictures)."""
    import math

    from app.researcher_evaluation import describe, eval_label
    from training.evaluate import EvalResult

    res = EvalResult({"scenarios": ["office_03_c"], "runs": 2, "split": "test", "seed": 0, "nodes": 800, "demos": 3,
                      "data": "/home/r/ds1", "planners": ["rrt"]},
                     {"rrt": {"homotopy_rate": (0.0, 0.0), "dissimilarity": (math.nan, math.nan),
                              "feature_difference": (math.nan, math.nan), "failures": (1.0, 0.0)}})
    row = {"id": 4, "created_at": 1766303222.0, "params": res.params, "results": res.to_json()}
    md = describe(row)
    assert "1 scenario (test split of the folder `/home/r/ds1`, not the stored scenarios)" in md
    assert "nan" not in md and "| rrt | 0.0% ± 0.0 | - | - | 1 of 1 |" in md
    assert "models: none (no learned planner)." in md  # rrt only: "models: none" read as missing ones
    assert eval_label(row).startswith("evaluation 4: test of ds1/, 2 runs, 800 nodes, seed 0, rrt only")
    stored = {**row, "params": {**res.params, "data": "store"}}
    assert eval_label(stored).startswith("evaluation 4: test, 2 runs")
