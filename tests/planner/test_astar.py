"""A*: known optima on small maps, and agreement with an independent Dijkstra."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planner_maps import RES, first_collision, grid_map, scenario
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from planner.astar import astar
from planner.costs import CostGrid, LinearFeatureCost, PathLength, cost_grid, path_cost
from planner.features import compute_features


def centre(ix, iy):
    return ((ix + 0.5) * RES, (iy + 0.5) * RES)


@pytest.fixture(scope="module")
def empty_room():
    occ = np.zeros((60, 80), dtype=bool)
    occ[:3, :] = occ[-3:, :] = True
    occ[:, :3] = occ[:, -3:] = True
    return grid_map(occ, name="empty_room")


@pytest.mark.parametrize("dx, dy, cells8, cells16", [
    (30, 0, 30.0, 30.0),
    (20, 20, 20 * math.sqrt(2), 20 * math.sqrt(2)),
    (10, 3, 7 + 3 * math.sqrt(2), 4 + 3 * math.sqrt(5)),      # octile vs three (2, 1) moves + 4 straight
    (12, 24, 12 * math.sqrt(2) + 12, 12 * math.sqrt(5)),     # twelve (1, 2) moves
])
def test_open_room_lengths_are_the_known_grid_optima(empty_room, dx, dy, cells8, cells16):
    scn = scenario(empty_room, centre(20, 15), centre(20 + dx, 15 + dy))
    r8 = astar(scn, connectivity=8)
    r16 = astar(scn, connectivity=16)
    assert r8.cost == pytest.approx(cells8 * RES, rel=1e-9)
    assert r16.cost == pytest.approx(cells16 * RES, rel=1e-9)
    assert r8.cost == pytest.approx(r8.length, rel=1e-9)


def test_a_wall_forces_the_detour_round_its_end(empty_room):
    occ = empty_room.occupied.copy()
    occ[:45, 40] = True  # a wall from the floor up to row 44
    scn = scenario(grid_map(occ), centre(20, 10), centre(60, 10))
    r = astar(scn, connectivity=8)
    assert r.ok and first_collision(scn, r.path) is None
    # The wall's top cell is row 44; a cell centre fits the 0.2 m robot from
    # 4.5 cells above that cell's edge, i.e. from row 49 up.
    assert r.path[:, 1].max() == pytest.approx((49 + 0.5) * RES)
    assert r.cost == pytest.approx(oracle_cost(scn, None), rel=1e-9)


def oracle_cost(scn, grid: CostGrid | None) -> float:
    """Dijkstra over the 8-connected free cells with scipy, from start cell to goal cell.

    Written from the move rules, not from the A* code: a straight move needs
    the target cell free, a diagonal move also both cells beside it; the
    cost of a move is the composite trapezoid at one-cell sub-steps, which is
    the plain trapezoid for a straight move and two pieces through the
    bilinear midpoint (the mean of the four cells) for a diagonal one.
    Start and goal must be cell centres and nobody may stand nearby.
    """
    free = scn.map.robot_free
    h, w = free.shape
    c = np.ones((h, w)) if grid is None else grid.values
    rows, cols, vals = [], [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == dy == 0:
                continue
            for iy in range(max(0, -dy), min(h, h - dy)):
                a = free[iy, max(0, -dx):min(w, w - dx)]
                b = free[iy + dy, max(0, dx):min(w, w + dx)]
                ok = a & b
                ix = np.arange(max(0, -dx), min(w, w - dx))
                ca, cb = c[iy, ix], c[iy + dy, ix + dx]
                if dx and dy:
                    ok &= free[iy, ix + dx] & free[iy + dy, ix]
                    mid = (ca + cb + c[iy, ix + dx] + c[iy + dy, ix]) / 4
                    cost = RES * math.sqrt(2) / 2 * ((ca + mid) / 2 + (mid + cb) / 2)
                else:
                    cost = RES * (ca + cb) / 2
                rows += list(iy * w + ix[ok])
                cols += list((iy + dy) * w + ix[ok] + dx)
                vals += list(np.broadcast_to(cost, ix.shape)[ok])
    graph = coo_matrix((vals, (rows, cols)), shape=(h * w, h * w)).tocsr()
    s = scn.map.nearest_cell(scn.start.xy)
    g = scn.map.nearest_cell(scn.goal.xy)
    return float(dijkstra(graph, indices=s[1] * w + s[0])[g[1] * w + g[0]])


def test_cost_grid_optimum_matches_an_independent_dijkstra(office_map):
    # The office map without people (the oracle knows no pedestrians),
    # start and goal on cell centres.
    scn = scenario(office_map, centre(20, 20), centre(290, 40))
    grid = cost_grid(LinearFeatureCost([0.2, 0.5, 0.1, 0.1, 0.1]), compute_features(scn))
    r = astar(scn, grid, connectivity=8)
    assert r.ok and first_collision(scn, r.path) is None
    assert r.cost == pytest.approx(oracle_cost(scn, grid), rel=1e-9)
    assert r.cost == pytest.approx(path_cost(grid, r.path), rel=1e-9)
    # 16-connectivity can only do better, and the result is still valid.
    r16 = astar(scn, grid, connectivity=16)
    assert r16.cost <= r.cost + 1e-12 and first_collision(scn, r16.path) is None


def test_paths_keep_clear_of_pedestrians(office):
    for conn in (8, 16):
        r = astar(office, connectivity=conn)
        assert r.ok
        problem = first_collision(office, r.path)
        assert problem is None, problem
        assert np.allclose(r.path[0], office.start.xy) and np.allclose(r.path[-1], office.goal.xy)


def test_unit_astar_is_a_lower_bound_for_rrt_star_on_the_same_grid_roughly(office):
    """RRT* at a good budget lands within a few percent of the 16-connected optimum."""
    from planner.rrt import rrt_star

    grid = cost_grid(PathLength(), compute_features(office))
    ref = astar(office, grid, connectivity=16).cost
    costs = [rrt_star(office, grid, nodes=5000, seed=s).cost for s in range(3)]
    assert 0.95 * ref < np.median(costs) < 1.05 * ref


def test_unreachable_goal_and_bad_arguments(empty_room):
    occ = empty_room.occupied.copy()
    occ[:, 40:42] = True
    scn = scenario(grid_map(occ), centre(20, 20), centre(60, 20))
    r = astar(scn)
    assert r.status == "no_path" and r.path.shape == (0, 2) and math.isinf(r.cost)
    with pytest.raises(ValueError, match="connectivity"):
        astar(scn, connectivity=4)
    with pytest.raises(ValueError, match="start"):
        astar(scenario(grid_map(occ), centre(41, 20), centre(60, 20)))


def test_a_start_on_the_goal_is_a_path_of_the_start_alone_as_rrts_are(empty_room):
    """A* went out to the start cell's centre and back: a 3-point path of cost 0.03 m where RRT and
    RRT* return the start alone (validation refuses such a scenario; a script's may not)."""
    from planner.rrt import rrt_star

    p = (20.3 * RES + 0.013, 15.6 * RES)
    scn = scenario(empty_room, p, p)
    unit = cost_grid(PathLength(), compute_features(scn))
    for r in (astar(scn), astar(scn, connectivity=16), rrt_star(scn, unit, nodes=200, seed=0)):
        assert r.ok and r.cost == 0.0 and r.path.tolist() == [list(p)]
