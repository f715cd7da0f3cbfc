"""app.render: what lands where in the picture."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from app import render
from app.render import render_scenario, save_png
from planner.scenario import Demonstration, GridMap, Pedestrian, Pose, Scenario

STATIC = Path(__file__).resolve().parents[1] / "static_scenarios"


def room() -> Scenario:
    """A 6 x 4 m room (120 x 80 cells) with a wall round it and a pillar."""
    img = np.full((80, 120), 254, np.uint8)
    img[:3, :] = img[-3:, :] = 0
    img[:, :3] = img[:, -3:] = 0
    img[10:20, 100:110] = 0  # pillar: x 5.0-5.5, y 3.0-3.5
    gm = GridMap(name="room", image=img, resolution=0.05)
    peds = (Pedestrian(3.025, 2.025, 0.0),  # a lone person facing +x
            Pedestrian(1.525, 3.025, 0.0, 1), Pedestrian(2.525, 3.025, math.pi, 1))
    return Scenario(id="room_a", map=gm, start=Pose(0.525, 0.525, 0.0), goal=Pose(5.525, 1.025),
                    pedestrians=peds, split="test")


def pixel(scn: Scenario, x: float, y: float, scale: int) -> tuple[int, int]:
    """(row, col) of the picture pixel at the centre of the world point's upscaled cell."""
    col, row = scn.map.world_to_pixel(np.array([x, y]))
    return int(round((row + 0.5) * scale - 0.5)), int(round((col + 0.5) * scale - 0.5))


def colour(img, rc) -> tuple[int, int, int]:
    return tuple(int(v) for v in img[rc[0], rc[1]])


def test_size_without_and_with_legend():
    scn = room()
    img = render_scenario(scn, scale=3, legend=False)
    assert img.dtype == np.uint8 and img.shape == (80 * 3, 120 * 3, 3)
    with_legend = render_scenario(scn, scale=3)
    assert with_legend.shape[1] == 120 * 3 and with_legend.shape[0] > 80 * 3
    assert np.array_equal(with_legend[: 80 * 3], img)  # the legend sits below the map
    assert render_scenario(scn, scale=1, legend=False).shape == (80, 120, 3)


def _shoulder(p) -> tuple[float, float]:
    """A point on a person's body beside their head, across where they face (not their nose)."""
    return p.x - 0.16 * math.sin(p.yaw), p.y + 0.16 * math.cos(p.yaw)


def test_people_goal_start_and_map_at_their_pixels():
    scn = room()
    s = 3
    img = render_scenario(scn, scale=s, legend=False)
    for p in scn.pedestrians:  # a light head on a dark body
        assert colour(img, pixel(scn, p.x, p.y, s)) == render.PED_HEAD_COLOUR
        assert colour(img, pixel(scn, *_shoulder(p), s)) == render.PED_COLOUR
    assert colour(img, pixel(scn, scn.goal.x, scn.goal.y, s)) == render.GOAL_COLOUR
    assert colour(img, pixel(scn, scn.start.x, scn.start.y, s)) == render.START_COLOUR
    assert colour(img, pixel(scn, 5.25, 3.25, s)) == render.OBSTACLE_COLOUR  # the pillar
    assert colour(img, pixel(scn, 0.05, 2.0, s)) == render.OBSTACLE_COLOUR  # the wall
    assert colour(img, pixel(scn, 4.5, 3.0, s)) == render.FREE_COLOUR


def test_nose_shows_where_a_person_faces():
    scn = room()
    s = 4
    img = render_scenario(scn, scale=s, legend=False)
    front = colour(img, pixel(scn, 3.025 + 0.33, 2.025, s))
    behind = colour(img, pixel(scn, 3.025 - 0.33, 2.025, s))
    assert front == render.PED_EDGE_COLOUR
    assert behind == render.FREE_COLOUR


def test_group_is_drawn_as_a_light_circle_around_its_members():
    scn = room()
    s = 3
    img = render_scenario(scn, scale=s, legend=False)
    between = colour(img, pixel(scn, 2.025, 3.025, s))  # the middle of the pair
    outside = colour(img, pixel(scn, 2.025, 2.0, s))
    assert between not in (render.FREE_COLOUR, render.PED_COLOUR)
    # tinted towards the app's sand (app/palette.py GROUP_COLOUR; the pictures' lavender before)
    assert between[2] > between[1] > between[0]  # BGR: R > G > B
    assert outside == render.FREE_COLOUR
    # the lone person gets no circle
    assert colour(img, pixel(scn, 3.025, 2.025 + 0.5, s)) == render.FREE_COLOUR


def test_paths_demos_and_tree_are_drawn_in_their_colours():
    scn = room()
    s = 3
    path = np.array([[0.525, 1.525], [5.525, 1.525]])
    demo_xy = np.array([[0.525, 0.525], [0.525, 3.525]])
    poses = np.column_stack([np.arange(2.0), demo_xy, np.zeros(2)])
    demo = Demonstration(scenario="room_a", volunteer="v1", source="synthetic", poses=poses)
    nodes = np.array([[1.025, 0.525], [4.525, 0.525], [4.525, 2.525]])
    parents = np.array([-1, 0, 1])
    img = render_scenario(scn, demos=[demo], paths=[("rrt*", path, (255, 0, 0))],
                          tree=(nodes, parents), scale=s, legend=False)
    assert colour(img, pixel(scn, 2.0, 1.525, s)) == (255, 0, 0)
    assert colour(img, pixel(scn, 0.525, 2.5, s)) == render.DEMO_COLOUR
    assert colour(img, pixel(scn, 2.5, 0.525, s)) == render.TREE_COLOUR
    assert colour(img, pixel(scn, 4.525, 1.2, s)) == render.TREE_COLOUR
    # demonstrations may also come as plain arrays of poses or points
    same = render_scenario(scn, demos=[poses], scale=s, legend=False)
    assert colour(same, pixel(scn, 0.525, 2.5, s)) == render.DEMO_COLOUR
    assert np.array_equal(same, render_scenario(scn, demos=[demo_xy], scale=s, legend=False))


def test_legend_names_paths_and_bad_input_is_refused():
    scn = room()
    plain = render_scenario(scn, scale=1)
    many = render_scenario(scn, scale=1, paths=[(f"planner {k}", np.array([[1, 1], [2, 2.0]]), (0, 0, 255))
                                                  for k in range(6)])
    assert many.shape[0] > plain.shape[0]  # the legend wraps onto more rows
    with pytest.raises(ValueError, match="scale"):
        render_scenario(scn, scale=0)
    with pytest.raises(ValueError, match="colour"):
        render_scenario(scn, paths=[("x", np.array([[1, 1], [2, 2.0]]), (0, 0, 300))])
    with pytest.raises(ValueError, match="parents"):
        render_scenario(scn, tree=(np.zeros((3, 2)), np.array([-1, 0])))


def test_save_png_round_trips(tmp_path):
    img = render_scenario(room(), scale=2)
    out = save_png(img, tmp_path / "sub" / "room.png")
    back = cv2.imread(str(out), cv2.IMREAD_COLOR)
    assert np.array_equal(back, img)


def test_a_bundled_scenario_renders_people_where_they_stand():
    if not any((STATIC / "scenarios").glob("*.json")):
        pytest.skip("no bundled scenarios")
    from storage.formats import read_scenario_file

    scn = read_scenario_file(sorted((STATIC / "scenarios").glob("*.json"))[0])
    s = 3
    img = render_scenario(scn, scale=s)
    assert img.shape[:2][1] == 324 * s and img.shape[0] > 257 * s
    for p in scn.pedestrians:
        assert colour(img, pixel(scn, p.x, p.y, s)) == render.PED_HEAD_COLOUR
        assert colour(img, pixel(scn, *_shoulder(p), s)) == render.PED_COLOUR
    assert colour(img, pixel(scn, scn.goal.x, scn.goal.y, s)) == render.GOAL_COLOUR


def test_a_narrow_map_is_widened_so_that_its_legend_is_not_cut(monkeypatch):
    """A 20-cell-wide map at scale 3 is 60 px: the legend read "coarse5C", "sta", "goa"."""
    img = np.full((40, 20), 254, np.uint8)
    scn = Scenario(id="coarse50", map=GridMap(name="narrow", image=img, resolution=0.5),
                   start=Pose(2.0, 2.0), goal=Pose(8.0, 16.0))
    seen = {}
    real = render._legend

    def legend(title, entries, width):
        seen.update(title=title, labels=[e[1] for e in entries], width=width)
        return real(title, entries, width)

    monkeypatch.setattr(render, "_legend", legend)
    out = render_scenario(scn, scale=3)
    assert seen["labels"] == ["start", "goal", "10 m"]  # no "pedestrian" on a map without people
    assert seen["width"] == out.shape[1] > 60
    assert np.array_equal(out[:120, :60], render_scenario(scn, scale=3, legend=False))  # the map as it was
    assert (out[:120, 60:] == render.LEGEND_BG_COLOUR).all()
    # every label ends inside the picture, the first entry too (it was put after the title whatever the width)
    people = (Pedestrian(5.0, 8.0, 0.0),)
    for scene in (scn, Scenario(id="coarse50", map=scn.map, start=scn.start, goal=scn.goal, pedestrians=people)):
        render_scenario(scene, scale=3)
        rows = render._legend_rows(seen["title"], [(None, label, None) for label in seen["labels"]], seen["width"])
        placed = [(x0, e[1]) for row in rows for x0, e in row]
        assert [label for _, label in placed] == seen["labels"]
        for x0, label in placed:
            assert x0 + render._LEGEND_SWATCH + 6 + render._text_width(label) <= seen["width"], (label, seen)


def test_the_legend_has_a_scale_bar_and_names_paths_not_found(monkeypatch):
    """Pictures had no scale though the commands print metres, and a planner that found no path
    had no line and no word (it read as never run; a QA pass)."""
    seen = {}
    real = render._legend

    def legend(title, entries, width):
        seen["entries"] = entries
        return real(title, entries, width)

    monkeypatch.setattr(render, "_legend", legend)
    scn = room()
    render_scenario(scn, scale=3, paths=[("astar", np.array([[1, 1], [2, 2.0]]), (0, 0, 255))],
                    missing=[("rrt*", (10, 20, 30))])
    labels = [e[1] for e in seen["entries"]]
    assert labels[-3:] == ["astar", "rrt*: no path", "1 m"]
    bar = seen["entries"][-1]
    assert bar[0] == "scale" and bar[3] == round(1.0 / scn.map.resolution * 3)  # 1 m on the map, in pixels
    assert ("none", "rrt*: no path", (10, 20, 30)) in seen["entries"]
    assert render.scale_bar(0.05, 2) == (2, 80) and render.scale_bar(0.05, 3) == (1, 60)
    assert render.scale_bar(0.5, 3) == (10, 60) and render.scale_bar(0.01, 4) == (0.2, 80)
    assert render.scale_bar(0.001, 5) == (0.1, 500)  # none fits: the shortest


def test_start_and_goal_have_the_apps_colours():
    """The pictures drew a green start and a red goal where the app draws a grey start and a green
    goal: green meant the start in one and the goal in the other (a QA pass)."""
    from app.scene_view import COLORS

    scn = room()
    s = 3
    img = render_scenario(scn, scale=s, legend=False)
    assert colour(img, pixel(scn, scn.start.x, scn.start.y, s))[::-1] == COLORS["start"]
    assert colour(img, pixel(scn, scn.goal.x, scn.goal.y, s))[::-1] == COLORS["goal"]
    rim = pixel(scn, scn.goal.x + scn.goal_tolerance, scn.goal.y, s)
    assert any(colour(img, (rim[0], rim[1] + dx))[::-1] == COLORS["goal_rim"] for dx in (-1, 0, 1))
