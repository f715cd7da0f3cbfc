"""RRT and RRT* on a cost grid: the paper's Algorithm 2.

One iteration, in the paper's names::

    x_rand    = Sample()                       uniform in the map, the goal with p = goal_bias
    x_nearest = Nearest(T, x_rand)
    x_new     = Steer(x_nearest, x_rand)       at most `steer` metres from x_nearest
    if ObstacleFree(x_nearest, x_new):
        X_near = Near(T, x_new, r(n))          r(n) = min(gamma * sqrt(log n / n), max_radius)
        x_min  = choose_parent(X_near, x_new)  least cost-to-come over free edges
        add x_new to T under x_min
        rewire(X_near, x_new)                  re-parent neighbours that get cheaper through x_new

RRT is the same loop without ``choose_parent`` / ``rewire`` (the parent is
``x_nearest``) and stops at the first node in the goal region.

Edge cost is the trapezoid rule on the cost grid. An edge longer than a
cell (every rewire edge, and steer edges on fine maps) is integrated with
the composite trapezoid rule over sub-steps of about one cell: the same
rule refined, so that a long rewire edge cannot skip a high-cost zone that
lies between its end points. Each node stores its cost-to-come and its edge
cost, so a rewire updates the subtree without touching the cost grid.

The loop is compiled with numba (``cache=True``: the first process compiles
for a few seconds, later ones load the cache). Nearest and Near use a bucket
grid over the map, so each query looks at a few buckets instead of every node.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from planner.collision import Workspace, segment_free
from planner.costs import CostGrid, edge_cost, segment_cost, segment_cost_lower_bound
from planner.limits import DEFAULT_NODES
from planner.result import STATUS_NO_PATH, STATUS_OK, PlanResult
from planner.scenario import Scenario


@dataclass(frozen=True)
class RRTParams:
    """Tunables of RRT / RRT*, checked when built."""

    steer: float = 0.25
    """Insertion distance (m), as RTIRL's planner."""
    goal_bias: float = 0.05
    """Probability that a sample is the goal itself."""
    rewire_factor: float = 1.1
    """gamma = rewire_factor * gamma*, with gamma* = 2 (1 + 1/d)^(1/d) (A_free / pi)^(1/d), d = 2
    (Karaman & Frazzoli's lower bound for asymptotic optimality; 1.1 as OMPL)."""
    max_radius: float = 0.6
    """Cap (m) on the Near radius while the tree is small. On the static maps
    (42-149 m^2 of free space) the shrinking radius falls below 0.6 m after
    2000-8700 nodes. Tuned there at 5000 nodes (``bench/planner.py
    --radius-sweep``): with 0.4 m the median cost is 2-3% above the
    16-connected grid optimum, with 0.6 m within 0.5%, and 0.75 m gains
    another 0.3% for 25-50% more time per plan."""
    bucket_size: float = 0.25
    """Side (m) of the Nearest/Near bucket grid."""
    iteration_factor: int = 30
    """At most ``iteration_factor * nodes`` samples, so a nearly closed map cannot loop forever."""

    def __post_init__(self):
        checks = {
            "steer": self.steer > 0,
            "goal_bias": 0.0 <= self.goal_bias < 1.0,
            "rewire_factor": self.rewire_factor > 0,
            "max_radius": self.max_radius > 0,
            "bucket_size": self.bucket_size > 0,
            "iteration_factor": self.iteration_factor >= 1,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"RRTParams.{name}: out of range ({getattr(self, name)!r})")


DEFAULT_RRT_PARAMS = RRTParams()

COARSE_FACTOR = 8
"""Coarse bucket side, in fine buckets (2 m for the default 0.25 m)."""
FINE_RINGS = 3
"""Fine rings Nearest searches before it falls back to the coarse grid."""


def rrt_star(scenario: Scenario, grid: CostGrid, *, nodes: int = DEFAULT_NODES, seed=0,
             params: RRTParams = DEFAULT_RRT_PARAMS) -> PlanResult:
    """RRT* on ``grid`` with a budget of ``nodes`` tree nodes; the best path at the end."""
    return _plan(scenario, grid, nodes, seed, params, star=True, name="rrt*")


def rrt(scenario: Scenario, grid: CostGrid, *, nodes: int = DEFAULT_NODES, seed=0,
        params: RRTParams = DEFAULT_RRT_PARAMS) -> PlanResult:
    """Plain RRT: stops at the first node that reaches the goal region."""
    return _plan(scenario, grid, nodes, seed, params, star=False, name="rrt")


def as_generator(seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed: expected an int or a numpy Generator, got {type(seed).__name__}")
    return np.random.default_rng(int(seed))


def check_grid(scenario: Scenario, grid: CostGrid) -> None:
    m = scenario.map
    if grid.shape != (m.height, m.width) or not math.isclose(grid.resolution, m.resolution) or not (
        math.isclose(grid.origin[0], m.origin[0]) and math.isclose(grid.origin[1], m.origin[1])
    ):
        raise ValueError(
            f"cost grid {grid.shape} at {grid.origin}, {grid.resolution} m/cell does not match map "
            f"{m.name!r} ({m.height}, {m.width}) at {m.origin[:2]}, {m.resolution} m/cell"
        )
    # cost_grid() refuses such values from a cost model; a grid made or transformed by hand
    # (plan's grid_transform) comes here unchecked, and with a cost of 0 or less, or NaN, RRT*'s
    # rewiring can make a node its own ancestor (then the cost propagation never ends, in compiled
    # code that no Ctrl-C reaches) and A*'s search is no longer a shortest-path search.
    bad = ~(np.isfinite(grid.values) & (grid.values > 0))
    if bad.any():
        iy, ix = (int(k) for k in np.argwhere(bad)[0])
        raise ValueError(f"cost grid: {int(bad.sum())} cell costs are not positive and finite "
                         f"(e.g. {grid.values[iy, ix]!r} at cell [{iy}, {ix}]); every planner needs costs > 0")


def checked_problem(scenario: Scenario, grid: CostGrid) -> tuple[Workspace, np.ndarray, np.ndarray]:
    """(workspace, start, goal) after checking that the grid fits the map and the
    robot can stand at both ends (``ValueError`` naming "start" or "goal" if not)."""
    check_grid(scenario, grid)
    ws = Workspace.of(scenario)
    start = np.array(scenario.start.xy, dtype=np.float64)
    goal = np.array(scenario.goal.xy, dtype=np.float64)
    ws.check_endpoint("start", start)
    ws.check_endpoint("goal", goal)
    return ws, start, goal


def rewire_gamma(free_area: float, rewire_factor: float) -> float:
    """gamma of the shrinking Near radius for a 2-D free space of ``free_area`` m^2."""
    return rewire_factor * 2.0 * math.sqrt(1.5) * math.sqrt(max(free_area, 1e-9) / math.pi)


def _plan(scenario, grid, nodes, seed, params, star, name) -> PlanResult:
    if int(nodes) < 1:
        raise ValueError(f"nodes: the budget must be at least 1, got {nodes!r}")
    nodes = int(nodes)
    ws, start, goal = checked_problem(scenario, grid)
    rng = as_generator(seed)
    xmin, ymin, xmax, ymax = ws.bounds

    def grow(rng, nodes):
        return _grow_tree(
            rng, start[0], start[1], goal[0], goal[1], float(scenario.goal_tolerance),
            xmin, ymin, xmax, ymax,
            ws.free, ws.clearance, ws.origin[0], ws.origin[1], ws.resolution, ws.pedestrians,
            ws.pedestrian_clearance,
            grid.values, grid.block_min, grid.uniform if grid.uniform is not None else 0.0,
            star, not star, nodes, nodes * params.iteration_factor,
            params.steer, params.goal_bias, rewire_gamma(ws.free_area, params.rewire_factor), params.max_radius,
            params.bucket_size,
        )

    if not _grow_tree.signatures:
        # The first call in a process compiles the kernel or loads it from numba's
        # cache (0.5-10 s): start-up, not planning, so it happens before the clock
        # starts (``time_s``, docs/formats.md), on a throwaway generator.
        grow(as_generator(0), 2)
    t0 = time.perf_counter()
    xs, ys, parent, cost, n, iterations, best, join_cost = grow(rng, nodes)
    path, total = _extract_path(xs, ys, parent, cost, best, join_cost, goal)
    elapsed = time.perf_counter() - t0

    tree_xy = np.stack([xs[:n], ys[:n]], axis=1)
    common = dict(iterations=int(iterations), nodes=int(n), time_s=elapsed, tree_xy=tree_xy,
                  tree_parent=parent[:n].copy(), planner=name)
    if star and n < nodes:
        # Samples are drawn over the whole map: on a big map that the robot can reach little
        # of (a SLAM map mostly unknown around one building) most of them add no node.
        common["warning"] = (f"the sample limit ({iterations} samples) stopped the tree at {n} of {nodes} nodes: "
                             f"most samples fell where the robot cannot reach; a map cropped to where it can "
                             f"go plans better")
    if path is None:
        return PlanResult(path=np.zeros((0, 2)), cost=math.inf, status=STATUS_NO_PATH,
                          error=f"no tree node reached within {scenario.goal_tolerance:g} m of the goal "
                                f"after {iterations} samples ({n} nodes)", **common)
    return PlanResult(path=path, cost=total, status=STATUS_OK, **common)


def _extract_path(xs, ys, parent, cost, best, join_cost, goal):
    """Root -> ``best`` along the parents, then the exact goal if it was joined."""
    if best < 0:
        return None, math.inf
    chain = []
    k = best
    while k >= 0:
        chain.append(k)
        k = parent[k]
    chain.reverse()
    path = np.stack([xs[chain], ys[chain]], axis=1)
    total = float(cost[best])
    if join_cost >= 0.0:
        if math.hypot(path[-1, 0] - goal[0], path[-1, 1] - goal[1]) > 0.0:
            path = np.vstack([path, goal[None]])
        total += float(join_cost)
    return path, total


# ------------------------------------------------------------------ the compiled loop


@njit(cache=True, nogil=True)
def _grow_tree(rng, x_start, y_start, x_goal, y_goal, goal_tol,
               xmin, ymin, xmax, ymax,
               free, clearance, ox, oy, res, peds, ped_clear,
               cost_values, block_min, uniform_cost,
               star, stop_at_goal, max_nodes, max_iterations,
               steer, goal_bias, gamma, max_radius, bucket_size):
    """Grow the tree; return it with the best goal node and the cost of joining the goal.

    ``uniform_cost > 0`` means the cost grid is that constant everywhere,
    so an edge costs ``uniform_cost * length`` without grid lookups.
    """
    # The tree T: coordinates, parent, cost-to-come, cost of the edge from the
    # parent, and child lists (first child / next sibling) for rewiring.
    xs = np.empty(max_nodes)
    ys = np.empty(max_nodes)
    parent = np.full(max_nodes, -1, dtype=np.int32)
    cost = np.zeros(max_nodes)
    edge = np.zeros(max_nodes)
    first_child = np.full(max_nodes, -1, dtype=np.int32)
    next_sibling = np.full(max_nodes, -1, dtype=np.int32)
    # Bucket grids for Nearest / Near (a linked list of nodes per bucket): a
    # fine one, and a coarse one for samples far from the tree, where the
    # fine ring search would walk many empty buckets.
    fine = _bucket_grid(xmin, ymin, xmax, ymax, bucket_size, max_nodes)
    coarse = _bucket_grid(xmin, ymin, xmax, ymax, bucket_size * COARSE_FACTOR, max_nodes)
    # Scratch space for X_near: neighbour ids, a lower bound on and (once
    # needed) the exact cost of their edge to x_new (NaN until computed),
    # and whether the edge is known free (1), blocked (0) or unchecked (-1).
    near_ids = np.empty(max_nodes, dtype=np.int32)
    near_lb = np.empty(max_nodes)
    near_edge = np.empty(max_nodes)
    near_free = np.empty(max_nodes, dtype=np.int8)
    c_bound = np.empty(max_nodes)
    stack = np.empty(max_nodes, dtype=np.int32)

    xs[0] = x_start
    ys[0] = y_start
    _bucket_insert(fine, 0, x_start, y_start)
    _bucket_insert(coarse, 0, x_start, y_start)
    n = 1
    iterations = 0
    while n < max_nodes and iterations < max_iterations:
        iterations += 1
        x_rand, y_rand = _sample(rng, x_goal, y_goal, xmin, ymin, xmax, ymax, goal_bias)
        x_nearest = _nearest(fine, coarse, xs, ys, x_rand, y_rand)
        x_new, y_new = _steer(xs[x_nearest], ys[x_nearest], x_rand, y_rand, steer)
        if x_new == xs[x_nearest] and y_new == ys[x_nearest]:
            continue  # the sample fell on an existing node
        if not segment_free(free, clearance, ox, oy, res, peds, ped_clear,
                            xs[x_nearest], ys[x_nearest], x_new, y_new):
            continue
        i_new = n
        xs[i_new] = x_new
        ys[i_new] = y_new
        e_nearest = _edge(cost_values, ox, oy, res, uniform_cost, xs[x_nearest], ys[x_nearest], x_new, y_new)
        if star:
            r = min(gamma * math.sqrt(math.log(n + 1) / (n + 1)), max_radius)
            k_near = _near(fine, xs, ys, x_new, y_new, r, near_ids)
            for k in range(k_near):
                x_near = near_ids[k]
                near_lb[k] = _edge_lower_bound(block_min, ox, oy, res, uniform_cost, xs[x_near], ys[x_near],
                                               x_new, y_new)
                near_edge[k] = e_nearest if x_near == x_nearest else math.nan
                near_free[k] = 1 if x_near == x_nearest else -1
            x_min, e_min = _choose_parent(xs, ys, cost, near_ids, near_lb, near_edge, near_free, c_bound, k_near,
                                          x_nearest, e_nearest, x_new, y_new, cost_values, uniform_cost,
                                          free, clearance, ox, oy, res, peds, ped_clear)
        else:
            k_near = 0
            x_min, e_min = x_nearest, e_nearest
        _attach(parent, first_child, next_sibling, i_new, x_min)
        edge[i_new] = e_min
        cost[i_new] = cost[x_min] + e_min
        _bucket_insert(fine, i_new, x_new, y_new)
        _bucket_insert(coarse, i_new, x_new, y_new)
        n += 1
        if star:
            _rewire(xs, ys, parent, cost, edge, first_child, next_sibling, stack,
                    near_ids, near_lb, near_edge, near_free, k_near, i_new, cost_values, uniform_cost,
                    free, clearance, ox, oy, res, peds, ped_clear)
        if stop_at_goal and math.hypot(x_new - x_goal, y_new - y_goal) <= goal_tol:
            break

    best, join_cost = _best_goal_node(xs, ys, cost, n, x_goal, y_goal, goal_tol, cost_values, ox, oy, res,
                                      uniform_cost, free, clearance, peds, ped_clear)
    return xs, ys, parent, cost, n, iterations, best, join_cost


@njit(cache=True)
def _sample(rng, x_goal, y_goal, xmin, ymin, xmax, ymax, goal_bias):
    """x_rand: the goal with probability goal_bias, else uniform over the map's bounds."""
    if rng.random() < goal_bias:
        return x_goal, y_goal
    return xmin + rng.random() * (xmax - xmin), ymin + rng.random() * (ymax - ymin)


@njit(cache=True)
def _steer(x_from, y_from, x_to, y_to, steer):
    """x_new: from x_nearest towards x_rand, at most ``steer`` metres."""
    d = math.hypot(x_to - x_from, y_to - y_from)
    if d <= steer:
        return x_to, y_to
    s = steer / d
    return x_from + s * (x_to - x_from), y_from + s * (y_to - y_from)


@njit(cache=True)
def _edge(cost_values, ox, oy, res, uniform_cost, ax, ay, bx, by):
    """Cost of the edge a->b: trapezoid rule, composite over ~one-cell sub-steps."""
    if uniform_cost > 0.0:
        return edge_cost(uniform_cost, uniform_cost, math.hypot(bx - ax, by - ay))
    return segment_cost(cost_values, ox, oy, res, ax, ay, bx, by, res)


@njit(cache=True)
def _edge_lower_bound(block_min, ox, oy, res, uniform_cost, ax, ay, bx, by):
    """A lower bound on _edge (exact for a constant cost) that costs a few lookups."""
    if uniform_cost > 0.0:
        return edge_cost(uniform_cost, uniform_cost, math.hypot(bx - ax, by - ay))
    return segment_cost_lower_bound(block_min, ox, oy, res, ax, ay, bx, by)


@njit(cache=True)
def _near_edge(near_edge, k, cost_values, ox, oy, res, uniform_cost, ax, ay, bx, by):
    """The exact cost of the k-th near edge, computed on first use."""
    if math.isnan(near_edge[k]):
        near_edge[k] = _edge(cost_values, ox, oy, res, uniform_cost, ax, ay, bx, by)
    return near_edge[k]


@njit(cache=True)
def _choose_parent(xs, ys, cost, near_ids, near_lb, near_edge, near_free, c_bound, k_near,
                   x_nearest, e_nearest, x_new, y_new, cost_values, uniform_cost,
                   free, clearance, ox, oy, res, peds, ped_clear):
    """x_min: the neighbour through which x_new is cheapest, over collision-free edges.

    Neighbours are visited by a lower bound on their cost through them,
    cheapest first; the exact edge cost is computed, and the edge
    collision-checked, only while that bound can still beat the best so far.
    x_nearest (already checked) is the starting best. The cheapest bound is
    picked by a linear scan each time rather than by sorting: the loop
    usually stops after a handful of candidates.
    """
    x_min = x_nearest
    e_min = e_nearest
    c_min = cost[x_nearest] + e_nearest
    for k in range(k_near):
        c_bound[k] = cost[near_ids[k]] + near_lb[k]
    while True:
        k = -1
        c_lowest = c_min
        for j in range(k_near):
            if c_bound[j] < c_lowest:
                k, c_lowest = j, c_bound[j]
        if k < 0:
            break  # no bound left below the best cost
        c_bound[k] = math.inf  # visited
        x_near = near_ids[k]
        e = _near_edge(near_edge, k, cost_values, ox, oy, res, uniform_cost, xs[x_near], ys[x_near], x_new, y_new)
        if cost[x_near] + e >= c_min:
            continue
        ok = segment_free(free, clearance, ox, oy, res, peds, ped_clear, xs[x_near], ys[x_near], x_new, y_new)
        near_free[k] = 1 if ok else 0
        if ok:
            x_min, e_min, c_min = x_near, e, cost[x_near] + e
    return x_min, e_min


@njit(cache=True)
def _rewire(xs, ys, parent, cost, edge, first_child, next_sibling, stack,
            near_ids, near_lb, near_edge, near_free, k_near, i_new, cost_values, uniform_cost,
            free, clearance, ox, oy, res, peds, ped_clear):
    """Re-parent each x_near that becomes cheaper through x_new; update its subtree.

    Edge costs and collision results from choose_parent are reused (both
    are symmetric), and the lower bound rules most neighbours out before
    any exact cost. Costs are > 0, so x_new (a leaf) can never become
    cheaper for one of its own ancestors and no cycle can form.
    """
    c_new = cost[i_new]
    for k in range(k_near):
        x_near = near_ids[k]
        if x_near == parent[i_new] or c_new + near_lb[k] >= cost[x_near]:
            continue
        e = _near_edge(near_edge, k, cost_values, ox, oy, res, uniform_cost, xs[x_near], ys[x_near],
                       xs[i_new], ys[i_new])
        c = c_new + e
        if c >= cost[x_near]:
            continue
        if near_free[k] < 0:
            ok = segment_free(free, clearance, ox, oy, res, peds, ped_clear, xs[i_new], ys[i_new],
                              xs[x_near], ys[x_near])
            near_free[k] = 1 if ok else 0
        if near_free[k] == 1:
            _detach(parent, first_child, next_sibling, x_near)
            _attach(parent, first_child, next_sibling, x_near, i_new)
            edge[x_near] = e
            cost[x_near] = c
            _propagate_cost(cost, edge, first_child, next_sibling, stack, x_near)


@njit(cache=True)
def _propagate_cost(cost, edge, first_child, next_sibling, stack, root):
    """Cost-to-come of every descendant of ``root`` from the stored edge costs."""
    top = 0
    stack[top] = root
    top += 1
    while top > 0:
        top -= 1
        p = stack[top]
        c = first_child[p]
        while c >= 0:
            cost[c] = cost[p] + edge[c]
            stack[top] = c
            top += 1
            c = next_sibling[c]


@njit(cache=True)
def _attach(parent, first_child, next_sibling, child, new_parent):
    parent[child] = new_parent
    next_sibling[child] = first_child[new_parent]
    first_child[new_parent] = child


@njit(cache=True)
def _detach(parent, first_child, next_sibling, child):
    p = parent[child]
    if first_child[p] == child:
        first_child[p] = next_sibling[child]
    else:
        c = first_child[p]
        while next_sibling[c] != child:
            c = next_sibling[c]
        next_sibling[c] = next_sibling[child]
    next_sibling[child] = -1
    parent[child] = -1


@njit(cache=True)
def _bucket_grid(xmin, ymin, xmax, ymax, size, max_nodes):
    """An empty bucket grid: (head per bucket, next per node, nbx, nby, xmin, ymin, size)."""
    nbx = max(1, int(math.ceil((xmax - xmin) / size)))
    nby = max(1, int(math.ceil((ymax - ymin) / size)))
    return (np.full(nbx * nby, -1, dtype=np.int32), np.full(max_nodes, -1, dtype=np.int32),
            nbx, nby, xmin, ymin, size)


@njit(cache=True)
def _bucket_of(grid, x, y):
    _, _, nbx, nby, xmin, ymin, size = grid
    bx = min(max(int((x - xmin) / size), 0), nbx - 1)
    by = min(max(int((y - ymin) / size), 0), nby - 1)
    return bx, by


@njit(cache=True)
def _bucket_insert(grid, i, x, y):
    head, nxt, nbx = grid[0], grid[1], grid[2]
    bx, by = _bucket_of(grid, x, y)
    b = by * nbx + bx
    nxt[i] = head[b]
    head[b] = i


@njit(cache=True)
def _nearest_within(grid, xs, ys, x, y, max_ring):
    """Ring search of one bucket grid, at most ``max_ring`` rings out.

    After ring k every unseen node is at least k * size away, since the
    query point lies inside the ring's centre bucket; returns the best node
    so far, its squared distance and whether it is certainly the nearest.
    """
    head, nxt, nbx, nby, _, _, size = grid
    bx, by = _bucket_of(grid, x, y)
    best = -1
    best_d2 = math.inf
    for ring in range(max_ring + 1):
        for cy in range(max(by - ring, 0), min(by + ring, nby - 1) + 1):
            edge_row = cy == by - ring or cy == by + ring
            cx = max(bx - ring, 0)
            while cx <= min(bx + ring, nbx - 1):
                i = head[cy * nbx + cx]
                while i >= 0:
                    d2 = (xs[i] - x) ** 2 + (ys[i] - y) ** 2
                    if d2 < best_d2:
                        best, best_d2 = i, d2
                    i = nxt[i]
                # Inside the ring only its left and right columns are new.
                if edge_row or cx >= bx + ring:
                    cx += 1
                else:
                    cx = bx + ring
        if best >= 0 and best_d2 <= (ring * size) ** 2:
            return best, best_d2, True
    return best, best_d2, False


@njit(cache=True)
def _nearest(fine, coarse, xs, ys, x, y):
    """x_nearest: a few rings of the fine grid, else the coarse grid (exact either way)."""
    best, _, certain = _nearest_within(fine, xs, ys, x, y, FINE_RINGS)
    if certain:
        return best
    best, _, _ = _nearest_within(coarse, xs, ys, x, y, max(coarse[2], coarse[3]))
    return best


@njit(cache=True)
def _near(grid, xs, ys, x, y, r, out):
    """X_near: every node within ``r`` of (x, y), written to ``out``; returns the count."""
    head, nxt, nbx, nby, _, _, size = grid
    bx, by = _bucket_of(grid, x, y)
    reach = int(math.ceil(r / size))
    r2 = r * r
    k = 0
    for cy in range(max(by - reach, 0), min(by + reach, nby - 1) + 1):
        for cx in range(max(bx - reach, 0), min(bx + reach, nbx - 1) + 1):
            i = head[cy * nbx + cx]
            while i >= 0:
                if (xs[i] - x) ** 2 + (ys[i] - y) ** 2 <= r2:
                    out[k] = i
                    k += 1
                i = nxt[i]
    return k


@njit(cache=True)
def _best_goal_node(xs, ys, cost, n, x_goal, y_goal, goal_tol, cost_values, ox, oy, res, uniform_cost,
                    free, clearance, peds, ped_clear):
    """The goal node of least total cost, and the cost of its edge to the exact goal.

    Nodes whose edge to the goal is free compete on cost-to-come plus that
    edge; only if none is free does the cheapest node in the region win
    alone (join cost -1: the path then ends within the tolerance).
    """
    best_joined, c_joined, e_joined = -1, math.inf, 0.0
    best_alone, c_alone = -1, math.inf
    tol2 = goal_tol * goal_tol
    for i in range(n):
        if (xs[i] - x_goal) ** 2 + (ys[i] - y_goal) ** 2 > tol2:
            continue
        if cost[i] < c_alone:
            best_alone, c_alone = i, cost[i]
        if cost[i] < c_joined and segment_free(free, clearance, ox, oy, res, peds, ped_clear,
                                               xs[i], ys[i], x_goal, y_goal):
            e = _edge(cost_values, ox, oy, res, uniform_cost, xs[i], ys[i], x_goal, y_goal)
            if cost[i] + e < c_joined:
                best_joined, c_joined, e_joined = i, cost[i] + e, e
    if best_joined >= 0:
        return best_joined, e_joined
    return best_alone, -1.0
