"""The evaluation: homotopy rate against the demonstrations, tables, charts
and the stored run."""

from __future__ import annotations

import json

import cv2
import numpy as np
from support import demo_obj, write_demo, write_small_dataset

from app.cli import main
from storage.formats import read_dataset
from storage.store import Store
from training.evaluate import PlanJob, evaluate, format_table, run_plan_job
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
    assert "| astar |" in format_table(res2)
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
        assert len(ex.map(run_plan_job, [PlanJob("hall_a", "rrt*", 0, 1, 500, None)])) == 1


def test_eval_command_writes_table_charts_and_stores_the_run(tmp_path, capsys):
    root = write_small_dataset(tmp_path / "ds")
    p = root / "scenarios" / "hall_a.json"
    p.write_text(p.read_text().replace('"train"', '"test"'))
    out = tmp_path / "out"
    db = tmp_path / "e.db"
    rc = main(["--db", str(db), "--bare", "eval", "--data", str(root), "--planners", "rrt,astar,rrt*",
               "--runs", "2", "--nodes", "2000", "--workers", "1", "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| rrt* |" in printed and "homotopy rate" in printed
    rows = (out / "table.csv").read_text().splitlines()
    assert rows[0].startswith("planner,homotopy_rate_mean") and len(rows) == 4
    for name in ("dissimilarity_feature_difference.png", "homotopy_rate.png", "overlays.png"):
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[0] > 200
        assert (img < 250).any(axis=2).mean() > 0.02, f"{name} has content"
    with Store(db) as s:
        runs = s.eval_runs()
    assert len(runs) == 1 and runs[0]["params"]["planners"] == ["rrt", "astar", "rrt*"]
    assert set(runs[0]["results"]["table"]) == {"rrt", "astar", "rrt*"}
    json.dumps(runs[0]["results"])
    # a learned planner without a model is a clear error
    rc = main(["--db", str(db), "eval", "--data", str(root), "--planners", "gan-rrt*", "--workers", "1"])
    assert rc == 2
    assert "no gan-rtirl model" in capsys.readouterr().err
