"""The evaluation: homotopy rate against the demonstrations, tables, charts
and the stored run."""

from __future__ import annotations

import json
import math
import os
import shutil
import time

import cv2
import numpy as np
import pytest
from support import demo_obj, write_demo, write_small_dataset

from app.cli import main
from storage.formats import read_dataset
from storage.store import Store
from training.eval_report import format_table
from training.evaluate import EvalPlanJob, _over_runs, evaluate, run_plan_job
from training.executor import make_executor


def _below_demo():
    o = demo_obj("v-below")
    poses = np.array(o["poses"])
    poses[:, 2] = 2.0 - (poses[:, 2] - 2.0)  # mirror: pass below the pillar, above the lower person
    return o | {"poses": poses.tolist()}


def test_homotopy_rate_counts_matches_per_demonstration(tmp_path):
    root = write_small_dataset(tmp_path / "ds")
    write_demo(root / "demos" / "below.json", _below_demo())
    ds = read_dataset(root)
    scn = ds.scenarios["hall_a"]
    demos = {"hall_a": ds.demos}
    res = evaluate([scn], demos, ["astar", "rrt*"], runs=2, nodes=3000, workers=1)
    # two demos, one on each side of the pillar: any path matches exactly one of them
    for p in ("astar", "rrt*"):
        assert res.table[p]["homotopy_rate"][0] == 0.5
        assert res.table[p]["failures"][0] == 0
    only_above = {"hall_a": [d for d in ds.demos if d.volunteer == "v1"]}
    res2 = evaluate([scn], only_above, ["astar"], runs=1, workers=1)
    astar_path = res2.paths[("astar", "hall_a", 0)]
    above = bool(np.interp(3.0, astar_path[:, 0], astar_path[:, 1]) > 2.0)
    assert res2.table["astar"]["homotopy_rate"][0] == (1.0 if above else 0.0)
    table = format_table(res2).splitlines()
    assert table[0].endswith("| failed plans per run |") and table[2].startswith("| astar |")
    assert table[2].endswith("| 0 of 1 |")  # a count of the scenarios, not "0.0"
    assert len(res.per_scenario) == 1 + 2  # astar once, rrt* twice


def test_parallel_and_serial_evaluations_agree(tmp_path):
    ds = read_dataset(write_small_dataset(tmp_path / "ds"))
    scn = list(ds.scenarios.values())
    demos = {"hall_a": ds.demos}
    a = evaluate(scn, demos, ["rrt*"], runs=2, nodes=2000, workers=1)
    b = evaluate(scn, demos, ["rrt*"], runs=2, nodes=2000, workers=2)
    assert a.table["rrt*"]["dissimilarity"] == b.table["rrt*"]["dissimilarity"]
    assert np.array_equal(a.paths[("rrt*", "hall_a", 1)], b.paths[("rrt*", "hall_a", 1)])
    # on an executor the caller already has open (a trainer's): the same plans, and it stays open
    with make_executor(scn, 2) as ex:
        c = evaluate(scn, demos, ["rrt*"], runs=2, nodes=2000, executor=ex)
        assert np.array_equal(a.paths[("rrt*", "hall_a", 1)], c.paths[("rrt*", "hall_a", 1)])
        assert len(ex.map(run_plan_job, [EvalPlanJob("hall_a", "rrt*", 0, 1, 500, None)])) == 1


def test_eval_command_writes_table_charts_and_stores_the_run(tmp_path, capsys):
    root = write_small_dataset(tmp_path / "ds")
    p = root / "scenarios" / "hall_a.json"
    p.write_text(p.read_text().replace('"train"', '"test"'))
    (root / "scenarios" / "hall_b.json").write_text(p.read_text().replace('"hall_a"', '"hall_b"'))  # no demo
    out = tmp_path / "out"
    db = tmp_path / "e.db"
    rc = main(["--db", str(db), "--bare", "eval", "--data", str(root), "--planners", "rrt,astar,rrt*",
               "--runs", "2", "--nodes", "2000", "--workers", "1", "--out", str(out)])
    assert rc == 0
    said = capsys.readouterr()
    printed = said.out
    assert "| rrt* |" in printed and "homotopy rate" in printed and "1 test scenario, 1 demonstrations" in printed
    assert "left out: hall_b" in said.err and "warning:" not in printed
    rows = (out / "table.csv").read_text().splitlines()
    assert rows[0].startswith("planner,model,homotopy_rate_mean") and len(rows) == 4 and rows[1].startswith("rrt,,")
    for name in ("dissimilarity_feature_difference.png", "homotopy_rate.png", "overlays.png"):
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[0] > 200
        assert (img < 250).any(axis=2).mean() > 0.02, f"{name} has content"
    with Store(db) as s:
        runs = s.eval_runs()
    assert len(runs) == 1 and runs[0]["params"]["planners"] == ["rrt", "astar", "rrt*"]
    assert runs[0]["params"]["left_out"] == ["hall_b"]  # kept with it: the Evaluation tab says so
    assert set(runs[0]["results"]["table"]) == {"rrt", "astar", "rrt*"}
    json.dumps(runs[0]["results"])
    # a learned planner without a model is a clear error
    rc = main(["--db", str(db), "eval", "--data", str(root), "--planners", "gan-rrt*", "--workers", "1"])
    assert rc == 2
    assert "no gan-rtirl model" in capsys.readouterr().err
    # a budget too small to find the path: said under the table, with what its distances are over
    assert main(["--db", str(db), "eval", "--data", str(root), "--planners", "rrt", "--runs", "1", "--nodes", "5",
                 "--workers", "1", "--out", str(tmp_path / "tiny")]) == 0
    assert "warning: Many plans failed (per run: rrt 1 of 1)" in capsys.readouterr().out



def test_the_outputs_name_the_model_each_learned_planner_used(tmp_path, capsys):
    """The table, CSV and charts said only "rtirl": which model it was stood only in the store."""
    root = write_small_dataset(tmp_path / "ds")
    db, out = tmp_path / "m.db", tmp_path / "out"
    rc = main(["--db", str(db), "eval", "--data", str(root), "--split", "all", "--planners", "rrt,rtirl",
               "--runs", "1", "--nodes", "1000", "--workers", "1", "--overlays", "0", "--out", str(out)])
    assert rc == 0
    with Store(db) as s:
        ref = next(m["ref"] for m in s.models("rtirl") if m.get("active"))  # the bundled one
    printed = capsys.readouterr().out
    assert "1 scenario (all splits)" in printed
    assert f"| rtirl ({ref}) |" in printed and "| rrt |" in printed
    assert f"| rtirl ({ref}) |" in (out / "table.md").read_text()
    assert f"rtirl,{ref}," in (out / "table.csv").read_text()
    # one run: its "± 0.0" is no spread, said under the printed table and in table.md (only the page said so)
    assert "One planning run: no spread is measured (the ± 0 says nothing)." in printed
    assert (out / "table.md").read_text().endswith("One planning run: no spread is measured (the ± 0 says nothing).\n")


def test_an_evaluation_whose_files_cannot_be_written_is_not_stored(tmp_path, capsys, monkeypatch):
    """The stored evaluation and its files come together or not at all: a chart
    that cannot be written (a full disk) leaves neither a stored run nor a
    partial folder; the default folder is named after the stored run's id, in ``<db>-evaluations/``
    beside the database (where the Evaluation tab writes; it was ``out/`` under the current folder)."""
    from training import eval_report as report

    root = write_small_dataset(tmp_path / "ds")
    db = tmp_path / "e.db"
    folder = tmp_path / "e-evaluations"
    argv = ["--db", str(db), "--bare", "eval", "--data", str(root), "--split", "train", "--planners", "rrt",
            "--runs", "1", "--nodes", "500", "--workers", "1"]
    monkeypatch.chdir(tmp_path)
    real_plot = report.plot_bars

    def disk_full(res, out_dir):
        real_plot(res, out_dir)
        raise OSError(28, "No space left on device", str(out_dir / "homotopy_rate.png"))

    monkeypatch.setattr(report, "plot_bars", disk_full)
    assert main(argv) == 1
    assert "No space left on device" in capsys.readouterr().err
    with Store(db) as s:
        assert s.eval_runs() == []
    assert list(folder.iterdir()) == []  # the staging folder is gone too

    # A staging folder an evaluation killed before moving its files left an hour ago is
    # removed by the next one; one that young may be another evaluation's, kept.
    stale, young = folder / ".eval-staging-killed", folder / ".eval-staging-writing"
    for d in (stale, young):
        d.mkdir()
        (d / "table.csv").write_text("x")
    os.utime(stale, (time.time() - 3700, time.time() - 3700))
    monkeypatch.setattr(report, "plot_bars", real_plot)
    assert main(argv) == 0
    assert f"stored as evaluation 1; wrote {folder}/eval-1/table.csv" in capsys.readouterr().out
    assert not stale.exists() and (young / "table.csv").is_file()
    shutil.rmtree(young)
    assert sorted(f.name for f in folder.iterdir()) == ["eval-1"]
    assert sorted(f.name for f in (folder / "eval-1").iterdir()) == [
        "dissimilarity_feature_difference.png", "homotopy_rate.png", "overlays.png", "per_scenario.csv",
        "table.csv", "table.md"]
    # again into that folder without overlays: the first one's sheet does not stay beside the new table
    assert main([*argv, "--out", str(folder / "eval-1"), "--overlays", "0"]) == 0
    assert not (folder / "eval-1" / "overlays.png").exists()


def test_misses_are_split_into_search_misses_and_cost_misses(tmp_path):
    """A plan in the other class than a demonstration is the search's fault
    when the demonstration, feasible for the planner, is cheaper under the
    planner's own cost, and the cost's fault otherwise."""
    from planner.costs import PathLength
    from planner.planners import cost_grid_for
    from training.evaluate import demo_feasible, search_misses

    ds = read_dataset(write_small_dataset(tmp_path / "ds"))
    scn = ds.scenarios["hall_a"]
    grid = cost_grid_for(scn, PathLength())  # the cost of rrt*: path length
    above = np.asarray(ds.demos[0].xy)       # above the pillar, about 5.0 m
    below = above * [1, -1] + [0, 4.0]       # its mirror image below the pillar
    detour_below = np.array([(0.6, 2.0), (1.0, 0.6), (2.0, 0.6), (2.5, 1.4), (3.5, 1.4), (4.0, 0.6), (5.0, 0.6),
                             (5.4, 2.0)])  # a zig-zag of 7.8 m
    through_person = np.array([(0.6, 2.0), (3.0, 3.2), (5.4, 2.0)])
    assert demo_feasible(scn, above) and demo_feasible(scn, below) and demo_feasible(scn, detour_below)
    assert not demo_feasible(scn, through_person)

    # planned below along a long detour: the demonstration above was shorter -> search miss
    assert search_misses(detour_below, [above], [False], [True], grid) == 1.0
    # planned below, short; the demonstration above is no shorter -> the cost preferred this class
    assert search_misses(below, [detour_below * [1, -1] + [0, 4.0]], [False], [True], grid) == 0.0
    # a hit is no miss, and an infeasible demonstration cannot be the search's fault
    assert search_misses(detour_below, [above, through_person], [False, True], [True, False], grid) == 0.5
    assert search_misses(detour_below, [through_person], [False], [False], grid) == 0.0

    res = evaluate([scn], {"hall_a": ds.demos}, ["rrt", "rrt*"], runs=2, nodes=2000, workers=1)
    for p in ("rrt", "rrt*"):
        hom, miss = res.table[p]["homotopy_rate"][0], res.table[p]["search_miss"][0]
        assert 0.0 <= miss <= 1.0 - hom + 1e-9
        assert all("search_miss" in r for r in res.per_scenario)


def test_a_run_whose_plans_all_failed_leaves_the_distances_of_the_others():
    """One scenario, five runs, two of them failed: the distance columns read nan +- nan before."""
    assert _over_runs([0.2, math.nan, 0.4, math.nan, 0.3]) == (pytest.approx(0.3), pytest.approx(np.std([0.2, 0.4, 0.3])))
    assert _over_runs([0.5]) == (0.5, 0.0)
    m, sd = _over_runs([math.nan, math.nan])
    assert math.isnan(m) and math.isnan(sd)


def test_failed_plans_say_why_in_the_rows_and_keep_their_place_in_the_charts(tmp_path, monkeypatch):
    import matplotlib.figure

    from training.eval_report import plot_bars, write_per_scenario_csv

    root = write_small_dataset(tmp_path / "ds")
    ds = read_dataset(root)
    demos = {"hall_a": ds.demos}
    res = evaluate(list(ds.scenarios.values()), demos, ["rrt", "rrt*"], runs=1, nodes=2, seed=0, workers=1)
    assert not any(r["ok"] for r in res.per_scenario)  # 2 nodes reach no goal
    write_per_scenario_csv(res, tmp_path / "rows.csv")
    rows = (tmp_path / "rows.csv").read_text().splitlines()
    assert rows[0].endswith(",error") and all(r.split(",")[-1] for r in rows[1:])  # the reason, per row

    ticks = []
    real = matplotlib.figure.Figure.savefig

    def savefig(fig, *a, **kw):
        fig.canvas.draw()
        ticks.append([[t.get_text() for t in ax.get_xticklabels()  # the ones in view
                       if ax.get_xlim()[0] <= t.get_position()[0] <= ax.get_xlim()[1]] for ax in fig.axes])
        return real(fig, *a, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    plot_bars(res, tmp_path)
    assert ticks[0] == [["rrt", "rrt*"], ["rrt", "rrt*"]]  # with every value nan only "rrt" was in view

    # the overlays name the planners that found no path (their absent lines read as never run)
    import app.render
    from training.eval_report import overlay_sheet

    asked, tiles = [], []
    real_render = app.render.render_scenario

    def render(*a, **kw):
        asked.append(kw.get("missing"))
        tiles.append(real_render(*a, **kw))
        return tiles[-1]

    monkeypatch.setattr(app.render, "render_scenario", render)
    sheet = overlay_sheet(res, list(ds.scenarios.values()), demos, tmp_path / "overlays.png")
    assert [[label for label, _ in m] for m in asked] == [["rrt", "rrt*"]]
    import cv2

    assert cv2.imread(str(sheet)).shape[1] == tiles[0].shape[1]  # one scenario, one column (not two blank ones)


def _chart_result(failures: dict[str, float], n: int = 3):
    from training.evaluate import EvalResult

    def row(p, f):
        ok = f < n
        return {"homotopy_rate": (0.5 if ok else 0.0, 0.1 if ok else 0.0), "failures": (f, 0.0),
                "dissimilarity": (0.03 if ok else math.nan, 0.0), "feature_difference": (0.4 if ok else math.nan, 0.0)}
    return EvalResult({"scenarios": [f"s{k}" for k in range(n)], "runs": 2}, {p: row(p, f) for p, f in failures.items()})


def _texts(fig) -> list[str]:
    """Every text of ``fig``, no-break spaces (which keep a count whole) read as spaces."""
    return [t.get_text().replace("\u00a0", " ") for ax in fig.axes for t in ax.texts] + [
        t.get_text().replace("\u00a0", " ") for t in fig.texts]


def test_the_homotopy_chart_says_no_path_where_every_plan_failed_and_counts_the_failures():
    """A planner that failed every plan was drawn as an ordinary "0%" bar (the distance chart
    beside it said "no path"), and failures short of all were said nowhere on a chart (a QA pass)."""
    import matplotlib.pyplot as plt

    from training.eval_report import distance_figure, homotopy_figure

    res = _chart_result({"astar": 0.0, "rrt": 3.0, "rrt*": 1.0})
    fig = homotopy_figure(res)
    texts = _texts(fig)
    assert texts.count("no path") == 1 and "0%" not in texts  # rrt's place
    assert texts.count("50%") == 2  # astar and rrt*, above their error bars
    assert "failed plans per run (each a miss in the homotopy rate): rrt 3 of 3, rrt* 1 of 3" in texts
    labels = [t for t in fig.axes[0].texts if t.get_text() == "50%"]
    assert all(t.get_position()[1] >= 50 + 10 for t in labels)  # 50% + 10 sd: clear of the error bar
    plt.close(fig)
    fig = distance_figure(res)
    assert _texts(fig).count("no path") == 2 and any("rrt 3 of 3, rrt* 1 of 3" in x for x in _texts(fig))
    assert [(ax.get_title(), ax.get_ylabel()) for ax in fig.axes] == [
        ("dissimilarity", "m² per 0.1 m step"), ("F_fd", "mean |difference| per feature")]
    assert "over the plans that found a path (hatched: not every plan did)" in fig._suptitle.get_text().replace("\n", " ")
    plt.close(fig)
    fig = homotopy_figure(_chart_result({"astar": 0.0, "rrt": 0.0}))
    assert "no path" not in _texts(fig) and not fig.texts
    plt.close(fig)


def test_a_table_with_many_failed_plans_says_what_its_distances_are_over():
    """With 200 nodes most plans failed, and the few found (short, easy ones) gave a better
    dissimilarity than a budget that found them all, with nothing said (a QA pass)."""
    from training.eval_report import failure_warning
    from training.evaluate import EvalResult

    def result(failures):
        return EvalResult({"scenarios": [f"s{k}" for k in range(25)], "runs": 1},
                          {p: {"failures": (f, 0.0)} for p, f in failures.items()})

    assert failure_warning(result({"rrt": 2.0, "astar": 0.0})) is None  # 8%: within reason
    said = failure_warning(result({"rrt": 21.0, "rrt*": 21.0, "astar": 0.0}))
    assert "per run: rrt 21 of 25, rrt* 21 of 25)" in said and "astar" not in said
    assert "over the plans that found a path" in said and "raise the RRT node budget" in said


def test_the_researcher_pages_charts_have_text_large_enough_for_its_panel(tmp_path, monkeypatch):
    """Shown about 360 px wide in the Evaluation tab, the charts' text was 6-7 px high (a QA pass):
    for the panel (``stacked``) every label is drawn at PANEL_CHART_POINTS points or "small" of it."""
    import matplotlib.figure

    from app.palette import PANEL_CHART_POINTS
    from training.eval_report import plot_bars

    sizes = []
    real = matplotlib.figure.Figure.savefig

    def savefig(fig, *a, **kw):
        fig.canvas.draw()
        sizes.append(min(t.get_fontsize() for ax in fig.axes for t in [*ax.get_xticklabels(), *ax.texts]))
        return real(fig, *a, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    res = _chart_result({"astar": 0.0, "rrt": 3.0, "rrt*": 1.0})
    plot_bars(res, tmp_path)
    plot_bars(res, tmp_path, stacked=True)
    assert max(sizes[:2]) < 10 and min(sizes[2:]) >= 0.8 * PANEL_CHART_POINTS >= 12


def test_a_distance_bar_over_few_plans_is_hatched_and_says_how_many():
    """With 24 of 25 plans failed the dissimilarity and F_fd bars were one plan's and looked like
    A*'s, made of 25 (a QA pass): such a bar is hatched and says "1 of 25"."""
    import matplotlib.pyplot as plt

    from training.eval_report import distance_figure

    fig = distance_figure(_chart_result({"astar": 0.0, "rrt": 24.0, "gan-rrt*": 25.0}, n=25))
    for ax in fig.axes:
        hatched = [b.get_hatch() for b in ax.patches]
        assert hatched == [None, "//", None]  # astar found all, rrt one, gan-rrt* none ("no path")
        # every found value beside its bar (they were written nowhere), the count with the hatched one's
        v = "0.03" if ax is fig.axes[0] else "0.4"
        assert [t.get_text() for t in ax.texts] == ["no path", v, f"{v}\n(1 of 25)"]
    plt.close(fig)


def test_the_researcher_pages_charts_show_every_word_whole_and_apart(tmp_path, monkeypatch):
    """In the Evaluation tab (about 360 px wide) the homotopy chart's plot was 85 px high under
    slanted names that ran into each other, the distance chart's title ran off both sides and
    the homotopy title off the right (a QA pass): for the panel the bars go across, each
    planner's name beside its bar. Every word is inside the picture, none on another."""
    from support import chart_word_problems, on_savefig

    from training.eval_report import plot_bars

    res = _chart_result({"rrt": 2.0, "astar": 0.0, "rrt*": 0.0, "rtirl": 18.5, "nn-rrt*": 0.0, "gan-rrt*": 25.0}, n=25)
    res.params["models"] = {"rtirl": "rtirl v2", "nn-rrt*": "nn-rtirl v3", "gan-rrt*": "gan-rtirl v4"}
    for p, row in res.table.items():  # values with as many digits as measured ones have
        if p != "gan-rrt*":
            row.update(dissimilarity=(0.0312, 0.0101), feature_difference=(0.412, 0.05))
    seen = {}

    def look(fig, path, kw):  # as drawn for the panel: plot_bars sets its text size
        fig.set_dpi(kw["dpi"])  # laid out as saved: text does not scale exactly with the dpi
        seen[os.path.basename(path)] = problems = chart_word_problems(fig)
        for ax in fig.axes:  # bars across, planners top to bottom, each with room
            names = [t.get_text() for t in sorted(ax.get_yticklabels(), key=lambda t: -t.get_position()[1])]
            if names[:2] != ["rrt", "astar"] or names[-1] != "gan-rrt*\n(gan-rtirl v4)":
                problems.append(f"planners not top to bottom: {names}")
            if ax.bbox.height < 45 * len(res.table):
                problems.append(f"plot {ax.bbox.height:.0f} px high")

    on_savefig(monkeypatch, look)
    plot_bars(res, tmp_path, stacked=True)
    assert seen == {"dissimilarity_feature_difference.png": [], "homotopy_rate.png": []}


def test_a_chart_of_one_run_says_it_has_no_spread():
    """With one planning run the charts said "mean ± sd over runs" and drew error-bar caps of
    nothing (a QA pass); the table beside them said no spread is measured."""
    import matplotlib.pyplot as plt

    from training.eval_report import distance_figure, homotopy_figure

    res = _chart_result({"astar": 0.0, "rrt": 1.0})
    res.params["runs"] = 1
    fig = distance_figure(res)
    assert "(one run: no spread)" in fig._suptitle.get_text() and "sd" not in fig._suptitle.get_text()
    for f in (fig, homotopy_figure(res)):
        caps = [ln for ax in f.axes for c in ax.containers if hasattr(c, "lines") and c.lines[1] for ln in c.lines[1]]
        assert caps == []
        plt.close(f)
    res.params["runs"] = 2
    fig = homotopy_figure(res)
    assert any(c.lines[1] for ax in fig.axes for c in ax.containers if hasattr(c, "lines"))  # two runs: caps
    plt.close(fig)
