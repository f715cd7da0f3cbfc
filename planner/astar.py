"""A* on the grid of cell centres: the paper's A* baseline and the grid optimum.

With unit cost (``grid=None``) and 8-connectivity this is the A* baseline of
the paper's Fig. 1. On a cost grid with 16-connectivity it gives the
grid-optimal path that the benchmark uses as the reference for how close
RRT* gets: each move's cost is the same composite trapezoid rule the RRT
edges and :func:`planner.costs.path_cost` use (for a one-cell move that is
exactly the trapezoid of the two cell costs times the length), so the search
is optimal over the grid graph under the very functional that paths are
compared with.

A move between two cell centres is allowed iff the straight segment is free
under :func:`planner.collision.segment_free` (every cell it crosses fits the
robot, and it keeps 0.45 m from every pedestrian centre), the same test RRT
uses. The start and goal points themselves join the grid through any of the
3 x 3 cells around them whose segment is free.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np
from numba import njit

from planner.collision import segment_free
from planner.costs import CostGrid, edge_cost, segment_cost, uniform_cost_grid
from planner.result import STATUS_NO_PATH, STATUS_OK, PlanResult
from planner.rrt import checked_problem
from planner.scenario import Scenario

MOVES_8 = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)], dtype=np.int64)
MOVES_16 = np.vstack([MOVES_8, np.array([(2, 1), (2, -1), (-2, 1), (-2, -1), (1, 2), (1, -2), (-1, 2), (-1, -2)],
                                        dtype=np.int64)])


def astar(scenario: Scenario, grid: CostGrid | None = None, *, connectivity: int = 8) -> PlanResult:
    """Least-cost path over the 8- or 16-connected grid; unit cost (path length) if ``grid`` is None."""
    if connectivity not in (8, 16):
        raise ValueError(f"connectivity: must be 8 or 16, got {connectivity!r}")
    m = scenario.map
    if grid is None:
        grid = uniform_cost_grid((m.height, m.width), m.origin[:2], m.resolution, 1.0)
    ws, start, goal = checked_problem(scenario, grid)
    moves = MOVES_8 if connectivity == 8 else MOVES_16

    def search():
        return _search(
            start[0], start[1], goal[0], goal[1], moves,
            ws.free, ws.clearance, ws.origin[0], ws.origin[1], ws.resolution, ws.pedestrians,
            ws.pedestrian_clearance,
            grid.values, grid.uniform if grid.uniform is not None else 0.0, float(grid.values.min()),
        )

    if not _search.signatures:  # compile or load the kernel before the clock starts (as rrt.py does)
        search()
    t0 = time.perf_counter()
    found, total, cells, expanded, reached = search()
    if found and np.array_equal(start, goal):
        # nowhere to go: the path is the start, as RRT's and RRT*'s are (it went out to the cell's
        # centre and back, a 3-point path of cost 0.03 m)
        path, total = start[None].copy(), 0.0
    elif found:
        centres = m.cell_to_world(np.stack([cells % m.width, cells // m.width], axis=1).astype(np.float64))
        path = np.vstack([start[None], centres, goal[None]])
    elapsed = time.perf_counter() - t0
    name = f"astar{connectivity}"
    if not found:
        return PlanResult(path=np.zeros((0, 2)), cost=math.inf, status=STATUS_NO_PATH, iterations=int(expanded),
                          nodes=int(reached), time_s=elapsed, planner=name,
                          error="the goal is not reachable on the grid of free cell centres")
    return PlanResult(path=path, cost=float(total), status=STATUS_OK, iterations=int(expanded),
                      nodes=int(reached), time_s=elapsed, planner=name)


@njit(cache=True)
def _move_cost(values, ox, oy, res, uniform_cost, ax, ay, bx, by):
    if uniform_cost > 0.0:
        return edge_cost(uniform_cost, uniform_cost, math.hypot(bx - ax, by - ay))
    return segment_cost(values, ox, oy, res, ax, ay, bx, by, res)


@njit(cache=True, nogil=True)
def _search(x_start, y_start, x_goal, y_goal, moves, free, clearance, ox, oy, res, peds, ped_clear,
            values, uniform_cost, min_cost):
    """A* with a binary heap; the goal point is a virtual node ``h * w``.

    The heuristic is the straight-line distance times the smallest cell cost:
    every move costs at least that much per metre, so it is consistent and
    the first time the goal leaves the heap its cost is optimal.
    """
    h, w = free.shape
    n_cells = h * w
    goal_node = n_cells
    g = np.full(n_cells + 1, math.inf)
    came_from = np.full(n_cells + 1, -1, dtype=np.int64)  # -2: straight from the start point
    closed = np.zeros(n_cells + 1, dtype=np.uint8)
    heap = [(0.0, np.int64(0))]
    heap.pop()

    sx = int(math.floor((x_start - ox) / res))
    sy = int(math.floor((y_start - oy) / res))
    gx = int(math.floor((x_goal - ox) / res))
    gy = int(math.floor((y_goal - oy) / res))
    for dy in range(-1, 2):
        for dx in range(-1, 2):
            i, j = sx + dx, sy + dy
            if not (0 <= i < w and 0 <= j < h):
                continue
            cx, cy = ox + (i + 0.5) * res, oy + (j + 0.5) * res
            if segment_free(free, clearance, ox, oy, res, peds, ped_clear, x_start, y_start, cx, cy):
                c = _move_cost(values, ox, oy, res, uniform_cost, x_start, y_start, cx, cy)
                node = j * w + i
                if c < g[node]:
                    g[node] = c
                    came_from[node] = -2
                    heapq.heappush(heap, (c + min_cost * math.hypot(x_goal - cx, y_goal - cy), np.int64(node)))

    expanded = 0
    while len(heap) > 0:
        _, node = heapq.heappop(heap)
        if closed[node]:
            continue
        closed[node] = 1
        expanded += 1
        if node == goal_node:
            break
        i, j = node % w, node // w
        ax, ay = ox + (i + 0.5) * res, oy + (j + 0.5) * res
        # The goal point joins from any of the 3 x 3 cells around it.
        if abs(i - gx) <= 1 and abs(j - gy) <= 1 and segment_free(free, clearance, ox, oy, res, peds, ped_clear,
                                                                   ax, ay, x_goal, y_goal):
            c = g[node] + _move_cost(values, ox, oy, res, uniform_cost, ax, ay, x_goal, y_goal)
            if c < g[goal_node]:
                g[goal_node] = c
                came_from[goal_node] = node
                heapq.heappush(heap, (c, np.int64(goal_node)))
        for k in range(moves.shape[0]):
            ni, nj = i + moves[k, 0], j + moves[k, 1]
            if not (0 <= ni < w and 0 <= nj < h) or free[nj, ni] == 0:
                continue
            nb = nj * w + ni
            if closed[nb]:
                continue
            bx, by = ox + (ni + 0.5) * res, oy + (nj + 0.5) * res
            c = g[node] + _move_cost(values, ox, oy, res, uniform_cost, ax, ay, bx, by)
            if c >= g[nb]:
                continue
            if not segment_free(free, clearance, ox, oy, res, peds, ped_clear, ax, ay, bx, by):
                continue
            g[nb] = c
            came_from[nb] = node
            heapq.heappush(heap, (c + min_cost * math.hypot(x_goal - bx, y_goal - by), np.int64(nb)))

    reached = 0
    for k in range(n_cells):
        if g[k] < math.inf:
            reached += 1
    if not closed[goal_node]:
        return False, math.inf, np.zeros(0, dtype=np.int64), expanded, reached
    chain = []
    node = came_from[goal_node]
    while node >= 0:
        chain.append(node)
        node = came_from[node]
    cells = np.empty(len(chain), dtype=np.int64)
    for k in range(len(chain)):
        cells[k] = chain[len(chain) - 1 - k]
    return True, g[goal_node], cells, expanded, reached
