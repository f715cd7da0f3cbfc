"""RRT and RRT*: valid paths, the right costs, reproducibility, convergence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planner_maps import first_collision, grid_map, scenario, tree_edges_collisions

from planner.costs import LinearFeatureCost, PathLength, cost_grid, path_cost
from planner.features import compute_features
from planner.planners import planned_path_obj
from planner.rrt import COARSE_FACTOR, RRTParams, _bucket_grid, _bucket_insert, _near, _nearest, rrt, rrt_star

LEARNED_LIKE = LinearFeatureCost([0.2, 0.3, 0.2, 0.15, 0.15])


@pytest.fixture(scope="module")
def office_grids(office):
    fg = compute_features(office)
    return cost_grid(PathLength(), fg), cost_grid(LEARNED_LIKE, fg)


def assert_valid_plan(scn, result):
    assert result.ok, result.error
    assert np.allclose(result.path[0], scn.start.xy)
    assert np.hypot(*(result.path[-1] - np.array(scn.goal.xy))) <= scn.goal_tolerance
    problem = first_collision(scn, result.path)
    assert problem is None, problem


@pytest.mark.parametrize("which", [0, 1], ids=["path-length", "linear-cost"])
def test_rrt_star_paths_and_trees_are_collision_free(office, office_grids, which):
    for seed in range(4):
        r = rrt_star(office, office_grids[which], nodes=3000, seed=seed)
        assert_valid_plan(office, r)
        assert np.allclose(r.path[-1], office.goal.xy)  # the exact goal is joined here
        assert r.nodes == 3000 and r.tree_xy.shape == (3000, 2)
        assert tree_edges_collisions(office, r.tree_xy, r.tree_parent) == 0


def test_constant_cost_gives_path_length(office, office_grids):
    r = rrt_star(office, office_grids[0], nodes=2000, seed=3)
    assert r.cost == pytest.approx(r.length, rel=1e-9)
    # The straight line is a lower bound (the wall forces a detour well above it).
    assert r.cost > 1.3 * math.dist(office.start.xy, office.goal.xy)


def test_reported_cost_is_the_path_cost_functional(office, office_grids):
    r = rrt_star(office, office_grids[1], nodes=2000, seed=5)
    assert r.cost == pytest.approx(path_cost(office_grids[1], r.path), rel=1e-9)


def test_same_seed_same_result_other_seed_other_result(office, office_grids):
    a = rrt_star(office, office_grids[1], nodes=1500, seed=11)
    b = rrt_star(office, office_grids[1], nodes=1500, seed=11)
    c = rrt_star(office, office_grids[1], nodes=1500, seed=12)
    np.testing.assert_array_equal(a.path, b.path)
    np.testing.assert_array_equal(a.tree_xy, b.tree_xy)
    np.testing.assert_array_equal(a.tree_parent, b.tree_parent)
    assert a.cost == b.cost and a.iterations == b.iterations
    assert not np.array_equal(a.tree_xy, c.tree_xy)
    d = rrt_star(office, office_grids[1], nodes=1500, seed=np.random.default_rng(11))
    np.testing.assert_array_equal(a.path, d.path)  # an int seeds default_rng(seed)


def test_cost_falls_as_the_node_budget_grows(office, office_grids):
    for grid in office_grids:
        medians = [np.median([rrt_star(office, grid, nodes=n, seed=s).cost for s in range(5)])
                   for n in (300, 1500, 8000)]
        assert medians[0] > medians[1] > medians[2], medians


def test_rrt_stops_at_the_first_path(office, office_grids):
    r = rrt(office, office_grids[0], nodes=5000, seed=2)
    assert_valid_plan(office, r)
    assert r.nodes < 5000
    assert tree_edges_collisions(office, r.tree_xy, r.tree_parent) == 0
    # RRT's first path is longer than what RRT* makes of the same budget.
    star = rrt_star(office, office_grids[0], nodes=5000, seed=2)
    assert star.cost < r.cost


def test_bad_start_or_goal_raises_naming_the_field(office, office_grids):
    inside_wall = scenario(office.map, (8.05, 4.0), office.goal.xy, sid="bad_start")
    with pytest.raises(ValueError, match="start"):
        rrt_star(inside_wall, office_grids[0], nodes=100)
    on_a_person = scenario(office.map, office.start.xy, (5.7, 6.1), [(5.5, 6.0, 0.0)], sid="bad_goal")
    with pytest.raises(ValueError, match="goal"):
        rrt_star(on_a_person, office_grids[0], nodes=100)
    with pytest.raises(ValueError, match="nodes"):
        rrt_star(office, office_grids[0], nodes=0)
    with pytest.raises(ValueError, match="does not match"):
        rrt_star(office, cost_grid(PathLength(), compute_features(scenario(
            grid_map(np.zeros((10, 10), dtype=bool)), (0.25, 0.25), (0.3, 0.3)))), nodes=10)


def test_no_path_is_a_status(open_room):
    occ = open_room.map.occupied.copy()
    occ[:, 60:63] = True  # a full-height wall between start and goal
    closed = scenario(grid_map(occ), open_room.start.xy, open_room.goal.xy, sid="closed")
    grid = cost_grid(PathLength(), compute_features(closed))
    r = rrt_star(closed, grid, nodes=800, seed=0)
    assert r.status == "no_path" and not r.ok
    assert r.path.shape == (0, 2) and math.isinf(r.cost) and "goal" in r.error


def test_a_tree_stopped_short_of_its_budget_says_so(open_room):
    """On a map the robot can reach little of, the sample limit stopped RRT* at a fraction of its
    nodes without a word (a 200 x 200 m SLAM map around one room: 967 of 5000 nodes, longer paths)."""
    grid = cost_grid(PathLength(), compute_features(open_room))
    assert rrt_star(open_room, grid, nodes=800, seed=0).warning is None  # the whole room reachable
    occ = open_room.map.occupied.copy()
    occ[:, 40:43] = True  # the start walled into the left third, the goal out of reach ...
    occ[30:33, :40] = True  # ... and into a strip of it
    occ[47:50, :40] = True
    small = scenario(grid_map(occ), (1.0, 2.0), (1.6, 2.0), sid="small")
    r = rrt_star(small, cost_grid(PathLength(), compute_features(small)), nodes=800, seed=0,
                 params=RRTParams(iteration_factor=2))
    assert r.nodes < 800 and r.ok
    assert planned_path_obj(r, small, "rrt*", None, 0, 800)["warning"] == r.warning  # the file says so too
    assert r.warning == (f"the sample limit ({r.iterations} samples) stopped the tree at {r.nodes} of 800 nodes: "
                         "most samples fell where the robot cannot reach; a map cropped to where it can go plans "
                         "better")


def test_a_goal_node_whose_join_is_blocked_ends_within_the_tolerance(open_room):
    # A person stands beside the goal, closer to it than the tolerance allows
    # a free straight join from most directions: every returned path must
    # still keep 0.45 m from them.
    scn = scenario(open_room.map, open_room.start.xy, (5.0, 2.0), [(5.0, 2.46, 0.0)], sid="crowded_goal")
    grid = cost_grid(PathLength(), compute_features(scn))
    for seed in range(3):
        assert_valid_plan(scn, rrt_star(scn, grid, nodes=1500, seed=seed))


def test_params_are_checked():
    with pytest.raises(ValueError, match="goal_bias"):
        RRTParams(goal_bias=1.5)
    with pytest.raises(ValueError, match="steer"):
        RRTParams(steer=0.0)


def test_bucket_grids_nearest_and_near_match_brute_force():
    rng = np.random.default_rng(0)
    n = 3000
    bounds = (0.0, 0.0, 16.2, 12.85)
    # Clustered nodes (as a tree in a building) and queries everywhere, so
    # that both the fine ring search and the coarse fallback are exercised.
    xs = np.concatenate([rng.uniform(2.0, 6.0, n // 2), rng.uniform(10.0, 15.0, n - n // 2)])
    ys = np.concatenate([rng.uniform(1.0, 4.0, n // 2), rng.uniform(8.0, 12.0, n - n // 2)])
    fine = _bucket_grid(*bounds, 0.25, n)
    coarse = _bucket_grid(*bounds, 0.25 * COARSE_FACTOR, n)
    for i in range(n):
        _bucket_insert(fine, i, xs[i], ys[i])
        _bucket_insert(coarse, i, xs[i], ys[i])
    out = np.empty(n, dtype=np.int32)
    for x, y in rng.uniform(bounds[:2], bounds[2:], size=(400, 2)):
        d = np.hypot(xs - x, ys - y)
        assert _nearest(fine, coarse, xs, ys, x, y) == int(np.argmin(d))
        for r in (0.1, 0.6, 1.3):
            k = _near(fine, xs, ys, x, y, r, out)
            assert sorted(out[:k].tolist()) == np.nonzero(d <= r)[0].tolist()
    # A one-node tree: the search must still reach a lone far node.
    lone_fine, lone_coarse = _bucket_grid(*bounds, 0.25, n), _bucket_grid(*bounds, 2.0, n)
    _bucket_insert(lone_fine, 7, xs[7], ys[7])
    _bucket_insert(lone_coarse, 7, xs[7], ys[7])
    assert _nearest(lone_fine, lone_coarse, xs, ys, 16.0, 0.1) == 7


@pytest.mark.slow
def test_every_static_scenario_gives_collision_free_paths(static_scenarios):
    """Every planner, through plan(), on every bundled scenario: a path, and
    no path or RRT tree edge crosses an inflated obstacle or a person's disc."""
    from planner.costs import NetworkCost
    from planner.planners import plan

    class SocialNet:  # stands in for a trained generator: charges for personal space
        def predict(self, f):
            return 0.02 + 0.3 * f[:, 1] + f[:, 2] + 0.5 * f[:, 3] + 0.5 * f[:, 4]

    models = {"rtirl": LEARNED_LIKE, "gan-rrt*": NetworkCost(SocialNet())}
    failures = []
    for sid, scn in sorted(static_scenarios.items()):
        for name in ("rrt", "astar", "rrt*", "rtirl", "gan-rrt*"):
            r = plan(scn, name, cost_model=models.get(name), seed=0, nodes=2000)
            if not r.ok:
                failures.append(f"{sid} {name}: {r.error}")
                continue
            problem = first_collision(scn, r.path)
            if problem is None and len(r.tree_parent) and tree_edges_collisions(scn, r.tree_xy, r.tree_parent):
                problem = "a tree edge collides"
            if problem:
                failures.append(f"{sid} {name}: {problem}")
    assert not failures, "\n".join(failures)
