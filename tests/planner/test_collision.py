"""ObstacleFree: the segment test shared by RRT, RRT* and A*."""

from __future__ import annotations

import numpy as np
import pytest
from planner_maps import RES, first_collision, grid_map, scenario

from planner.collision import Workspace, segment_free


def test_segment_between_free_points_that_passes_a_person_is_blocked(open_room):
    ped = (3.0, 2.0, 0.0)
    scn = scenario(open_room.map, (1.0, 2.0), (5.0, 2.0), [ped])
    ws = Workspace.of(scn)
    a, b = (2.0, 2.3), (4.0, 2.3)  # both ends > 1 m away, the middle 0.3 m away
    assert ws.point_free(a) and ws.point_free(b)
    assert not ws.segment_free(a, b)
    assert ws.segment_free((2.0, 2.46), (4.0, 2.46))  # 0.46 m: just clear
    assert not ws.segment_free((2.0, 2.44), (4.0, 2.44))


def test_a_thin_wall_between_samples_is_not_skipped():
    occ = np.zeros((40, 80), dtype=bool)
    occ[:, 40] = True  # one cell thick
    gm = grid_map(occ)
    scn = scenario(gm, (0.5, 1.0), (3.5, 1.0))
    ws = Workspace.of(scn)
    # Whatever the crossing angle, no segment through the inflated wall is free.
    for y1 in np.linspace(0.3, 1.7, 29):
        assert not ws.segment_free((1.2, 1.0), (2.9, y1))
    assert ws.segment_free((0.5, 0.5), (1.5, 1.5))


def test_passing_exactly_through_a_cell_corner_checks_both_side_cells():
    occ = np.zeros((60, 60), dtype=bool)
    scn = scenario(grid_map(occ), (0.5, 0.5), (2.5, 2.5))
    ws = Workspace.of(scn)
    free = ws.free.copy()
    free[20, 21] = 0  # the cell right of (20, 20); the diagonal (20,20)->(21,21) touches its corner only
    a = ((20 + 0.5) * RES, (20 + 0.5) * RES)
    b = ((22 + 0.5) * RES, (22 + 0.5) * RES)
    # Zero clearance turns the open-space shortcut off, so the traversal decides.
    args = (np.zeros_like(ws.clearance), ws.origin[0], ws.origin[1], RES, ws.pedestrians, 0.45)
    assert not segment_free(free, *args, a[0], a[1], b[0], b[1])
    assert not segment_free(free, *args, b[0], b[1], a[0], a[1])  # either direction
    assert segment_free(ws.free, *args, a[0], a[1], b[0], b[1])


def test_agrees_with_a_fine_sampling_reference(office):
    """Never free where the fine reference finds a collision; almost always agreeing otherwise."""
    ws = Workspace.of(office)
    rng = np.random.default_rng(7)
    a = rng.uniform([0.0, 0.0], [16.2, 12.85], size=(4000, 2))
    b = np.clip(a + rng.normal(scale=0.7, size=a.shape), [0.0, 0.0], [16.2 - 1e-9, 12.85 - 1e-9])
    disagree = 0
    for p, q in zip(a, b):
        ours = ws.segment_free(p, q)
        ref = first_collision(office, [p, q], step=RES / 20) is None
        assert not (ours and not ref), (p, q)
        disagree += ref and not ours
    assert disagree <= 4  # only slivers thinner than RES / 20 may separate them


def test_endpoint_checks_name_the_field(office):
    ws = Workspace.of(office)
    with pytest.raises(ValueError, match="start"):
        ws.check_endpoint("start", (8.05, 4.0))  # inside the wall
    with pytest.raises(ValueError, match="goal.*pedestrian"):
        ws.check_endpoint("goal", (5.8, 6.0))  # 0.3 m from a person
    with pytest.raises(ValueError, match="outside"):
        ws.check_endpoint("goal", (-1.0, 6.0))


def _distance_to_walls(points: np.ndarray, occ: np.ndarray, res: float) -> float:
    """Least distance (m) from any of ``points`` to any occupied cell's square: the truth, not the grid's test."""
    iy, ix = np.nonzero(occ)
    cx, cy = (ix + 0.5) * res, (iy + 0.5) * res
    dx = np.maximum(np.abs(points[:, None, 0] - cx) - res / 2, 0.0)
    dy = np.maximum(np.abs(points[:, None, 1] - cy) - res / 2, 0.0)
    return float(np.hypot(dx, dy).min())


@pytest.mark.parametrize("res", [0.05, 0.15, 0.4, 0.5])
def test_planned_paths_keep_the_robot_off_the_walls_on_coarse_maps_too(res):
    from planner.planners import plan
    from planner.scenario import GRID_SLACK_CELLS, REFERENCE_RESOLUTION, ROBOT_RADIUS

    # A 10 m x 6 m room with a 0.4 m wall from the floor to y = 4 m at x = 5 m: every path rounds its top.
    w, h = int(round(10 / res)), int(round(6 / res))
    xs, ys = (np.arange(w) + 0.5) * res, (np.arange(h) + 0.5) * res
    occ = np.zeros((h, w), dtype=bool)
    occ[np.ix_(ys < 4.0, (xs > 4.8) & (xs < 5.2))] = True
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    scn = scenario(grid_map(occ, res=res), (2.25, 1.25), (8.25, 1.25))
    floor = ROBOT_RADIUS - GRID_SLACK_CELLS * REFERENCE_RESOLUTION  # what the bundled 0.05 m maps guarantee
    for planner_name, seeds in (("rrt*", range(3)), ("rrt", range(3)), ("astar", [0])):
        for seed in seeds:
            r = plan(scn, planner_name, seed=seed, nodes=2000)
            assert r.ok, (planner_name, seed, r.error)
            path = np.asarray(r.path)
            dense = np.vstack([a + (b - a) * t[:, None] for a, b in zip(path[:-1], path[1:])
                               for t in [np.linspace(0.0, 1.0, 200)]])
            # before the coarse-map erosion: 0.005 m at 0.4 m a cell, 0.0013 m at 0.5 m
            assert _distance_to_walls(dense, occ, res) >= floor - 1e-9, (planner_name, seed, res)


def test_coarse_maps_need_more_clearance_per_cell_and_the_bundled_resolution_none():
    from planner.scenario import ROBOT_RADIUS

    occ = np.zeros((20, 20), dtype=bool)
    assert grid_map(occ, res=0.05).required_clearance() == ROBOT_RADIUS
    assert grid_map(occ, res=0.02).required_clearance() == ROBOT_RADIUS
    assert grid_map(occ, res=0.5).required_clearance() == pytest.approx(0.2 + (np.sqrt(2) - 0.5) * 0.45)


def test_a_start_next_to_a_wall_on_a_coarse_map_is_refused_with_what_a_cell_needs():
    from storage.checks import check_scenario

    occ = np.zeros((12, 20), dtype=bool)
    occ[:, 10] = True  # a wall between x = 5.0 and 5.5 m
    scn = scenario(grid_map(occ, res=0.5), (5.75, 3.0), (8.0, 3.0))  # 0.25 m from the wall, in the next cell
    problems = dict(check_scenario(scn))
    assert "start" in problems
    assert "0.5 m cells a cell needs 0.61 m" in problems["start"], problems


def test_a_start_just_outside_a_persons_clearance_is_connected():
    """The start's cell centre lies within 0.45 m of the person, the start itself does not."""
    from storage.checks import check_scenario

    occ = np.zeros((100, 200), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for x_person in (1.451, 1.455, 1.46, 1.47):
        scn = scenario(grid_map(occ), (1.0, 2.5), (8.0, 2.5), pedestrians=[(x_person, 2.5, 0.0)])
        assert scn.connected(), x_person
        assert check_scenario(scn) == [], x_person


def test_rooms_that_touch_only_at_a_cell_corner_are_not_connected():
    """The planners cross to a diagonal cell only through a free side cell, so validation must agree."""
    from planner.planners import plan
    from storage.checks import check_scenario

    # Two L-shaped wall blocks meeting corner to corner across a 0.42 m diagonal gap, wider than the
    # 0.4 m robot: the cells where it fits there touch each other only at their corners.
    occ = np.zeros((80, 80), dtype=bool)
    occ[20:40, :40] = True
    occ[:40, 20:40] = True
    occ[46:, 46:66] = True
    occ[46:66, 46:] = True
    scn = scenario(grid_map(occ), (0.275, 3.775), (3.775, 0.275))
    assert not plan(scn, "astar").ok
    assert not plan(scn, "rrt*", seed=0, nodes=3000).ok
    assert not scn.connected()
    assert any(f == "goal" and "not reachable" in m for f, m in check_scenario(scn))


def test_a_goal_tolerance_reaching_through_a_wall_is_refused_with_the_largest_that_does_not(office_map):
    """Within a 1 m tolerance RRT and RRT* counted a node behind the wall as arrived ("ok" 0.95 m
    from the goal, A* no path); the scenario is refused, naming the field and a tolerance that fits."""
    import dataclasses

    from planner.planners import plan
    from storage.checks import check_scenario

    # the office's inner wall fills x = 8.0-8.2 m up to y = 9 m; the goal stands 0.25 m beyond it
    scn = scenario(office_map, (1.0, 1.0), (8.45, 2.0))
    wide = dataclasses.replace(scn, goal_tolerance=1.0)
    problems = dict(check_scenario(wide))
    assert list(problems) == ["goal_tolerance"], problems
    words = problems["goal_tolerance"]
    assert words.startswith("1 m reaches through a wall: the robot may stand at (7.") and "make it under 0.6" in words
    limit = float(words.rsplit("under ", 1)[1].rstrip(" m"))
    assert check_scenario(dataclasses.replace(scn, goal_tolerance=limit - 0.01)) == []
    assert check_scenario(scn) == []  # the 0.3 m default: the check cannot fire under 0.309 m
    r = plan(dataclasses.replace(scn, goal_tolerance=limit - 0.01), "rrt", seed=0, nodes=3000)
    assert r.ok and r.path[-1][0] > 8.2  # ends on the goal's side of the wall
    # a tolerance as wide with no wall inside it is a tolerance
    far = scenario(office_map, (1.0, 1.0), (6.0, 2.0))
    assert check_scenario(dataclasses.replace(far, goal_tolerance=1.0)) == []


def _first_hit_one_segment_at_a_time(gm, xy):
    """The obstacle check of a demonstration written out segment by segment (as the store
    checked them before 2026-12-21): samples every third of a cell, ends included."""
    for k in range(len(xy) - 1):
        a, b = xy[k], xy[k + 1]
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / (gm.resolution / 3.0))))
        cells = np.floor(gm.world_to_cell(a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)) + 0.5).astype(int)
        ix, iy = cells[:, 0], cells[:, 1]
        if not ((ix >= 0) & (ix < gm.width) & (iy >= 0) & (iy < gm.height)).all() or gm.occupied[iy, ix].any():
            return k
    return None


@pytest.mark.parametrize("chunk", [1, 7, 1000, None])
def test_a_polylines_first_segment_through_a_wall_is_found_whatever_the_chunk(chunk):
    """``polyline_hits_obstacle`` (the store's check of every demonstration) looks up many
    segments' samples at once, ``chunk`` at a time; it names the same first segment as a check
    of one segment after another, off the map included."""
    from planner.scenario import SAMPLES_PER_CHUNK, polyline_hits_obstacle

    occ = np.zeros((60, 100), dtype=bool)
    occ[:, 50] = True  # a one-cell wall at x = 2.5 m
    occ[20:24, 20:24] = True  # a pillar
    gm = grid_map(occ)
    rng = np.random.default_rng(4)
    found = set()
    for _ in range(150):
        xy = np.cumsum(rng.normal(0.0, 0.4, size=(int(rng.integers(2, 30)), 2)), axis=0) + (1.2, 1.5)
        want = _first_hit_one_segment_at_a_time(gm, xy)
        assert polyline_hits_obstacle(gm, xy, chunk or SAMPLES_PER_CHUNK) == want, xy
        found.add(want is None)
    assert found == {True, False}  # both answers were asked for
    assert polyline_hits_obstacle(gm, np.array([[0.5, 2.0], [2.4, 2.0], [2.6, 2.0]]), 1) == 1
    assert polyline_hits_obstacle(gm, np.array([[0.5, 2.0], [2.4, 2.0], [2.4, 0.3]])) is None
    assert polyline_hits_obstacle(gm, np.array([[0.5, 2.0], [0.5, 2.5], [0.5, 9.0]])) == 1  # leaves the map
    assert polyline_hits_obstacle(gm, np.array([[0.5, 2.0]])) is None
    assert polyline_hits_obstacle(gm, np.array([[2.52, 2.0]])) == 0


def test_the_cells_kept_from_people_are_every_cell_centre_within_the_clearance():
    """``Scenario.planning_free`` looks only at the cells round each person; it equals the
    robot's free cells minus every cell whose centre lies nearer a person than
    ``PEDESTRIAN_CLEARANCE``, over the whole map, people at the edge and off the map included."""
    from planner.scenario import PEDESTRIAN_CLEARANCE

    occ = np.zeros((57, 83), dtype=bool)
    occ[30, 10:40] = True
    gm = grid_map(occ, origin=(-1.3, 0.7, 0.0))
    people = [(0.4, 1.9, 0.0), (-1.3, 0.7, 1.0), (2.83, 3.5, 0.0), (-1.6, 2.0, 0.0), (9.0, 9.0, 0.0),
              (1.0, 1.0 + 0.45 * 2, 0.0), (0.0, 3.52, 0.0)]
    scn = scenario(gm, (0.0, 1.2), (2.0, 1.2), people)
    ix, iy = np.meshgrid(np.arange(gm.width), np.arange(gm.height))
    centres = gm.cell_to_world(np.stack([ix, iy], axis=-1))
    want = gm.robot_free.copy()
    for x, y, _ in people:
        want &= (centres[..., 0] - x) ** 2 + (centres[..., 1] - y) ** 2 >= PEDESTRIAN_CLEARANCE**2
    assert (scn.planning_free == want).all()
    assert (gm.robot_free & ~want).sum() > 2 * np.pi * (0.45 / RES) ** 2  # the people took cells
