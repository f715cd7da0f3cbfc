"""`ganrrt plan`: a scenario file or a stored id in, a planned-path JSON or a PNG out."""

from __future__ import annotations

import json
import math

import cv2

from app.cli import main


def test_plan_a_scenario_file_to_json_and_png(tmp_path, small_dataset, capsys):
    db = tmp_path / "p.db"
    scn_file = small_dataset / "scenarios" / "hall_a.json"
    out = tmp_path / "path.json"
    assert main(["--db", str(db), "--bare", "plan", str(scn_file), "--planner", "rrt*", "--seed", "3",
                 "--nodes", "2000", "--out", str(out)]) == 0
    obj = json.loads(out.read_text())
    assert list(obj) == ["scenario", "planner", "model", "seed", "nodes", "time_s", "cost", "path"]
    assert (obj["scenario"], obj["planner"], obj["model"], obj["seed"], obj["nodes"]) == ("hall_a", "rrt*", None, 3, 2000)
    assert obj["path"][0] == [0.6, 2.0]
    assert math.dist(obj["path"][-1], (5.4, 2.0)) <= 0.3
    assert obj["cost"] > 4.8 and obj["time_s"] > 0
    png = tmp_path / "path.png"
    assert main(["--db", str(db), "--bare", "plan", str(scn_file), "--planner", "astar", "--out", str(png),
                 "--tree"]) == 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] == 120 * 3
    printed = capsys.readouterr().out.splitlines()[-1]
    # A* counts the cells it expanded: "N nodes" read as a node budget its JSON's null denied (a QA pass)
    assert "astar found a path" in printed and " cells expanded, " in printed and " nodes" not in printed


def test_plan_errors_are_clear(tmp_path, small_dataset, capsys):
    db = tmp_path / "p.db"
    scn_file = str(small_dataset / "scenarios" / "hall_a.json")
    assert main(["--db", str(db), "--bare", "plan", scn_file, "--planner", "dijkstra", "--out", "x.json"]) == 2
    assert "unknown planner 'dijkstra'" in capsys.readouterr().err
    assert main(["--db", str(db), "--bare", "plan", scn_file, "--planner", "gan-rrt*", "--out", "x.json"]) == 2
    assert "no gan-rtirl model" in capsys.readouterr().err
    assert main(["--db", str(db), "--bare", "plan", "no_such_id", "--planner", "rrt", "--out", "x.json"]) == 2
    assert "no stored scenario 'no_such_id'" in capsys.readouterr().err


def test_the_plans_picture_says_its_length_and_cost_or_that_no_path_was_found(tmp_path, small_dataset, capsys,
                                                                                monkeypatch):
    """The picture showed the path but not the length and cost the command printed, and a failed
    plan's picture had no word of the planner (a QA pass of the pictures)."""
    import app.render as render

    labels = []
    real = render._legend
    monkeypatch.setattr(render, "_legend", lambda title, entries, width: labels.append([e[1] for e in entries])
                        or real(title, entries, width))
    db, scn_file = tmp_path / "p.db", str(small_dataset / "scenarios" / "hall_a.json")
    assert main(["--db", str(db), "--bare", "plan", scn_file, "--planner", "astar", "--out", str(tmp_path / "a.png")]) == 0
    printed = capsys.readouterr().out
    length, cost = printed.split("a path of ")[1].split(" m, cost ")
    assert f"astar: {length} m, cost {cost.split(',')[0]}" in labels[-1]
    assert main(["--db", str(db), "--bare", "plan", scn_file, "--planner", "rrt", "--nodes", "2",
                 "--out", str(tmp_path / "b.png")]) == 1
    assert "rrt: no path" in labels[-1] and (tmp_path / "b.png").is_file()
