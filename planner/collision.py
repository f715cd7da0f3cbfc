"""Collision checking shared by the planners: ObstacleFree of the paper.

A robot position p is free iff

* the cell containing p (its nearest cell centre) is in ``GridMap.robot_free``
  (the map's free space eroded by the robot radius with a true distance
  transform; on maps coarser than the bundled 0.05 m by more, as a point
  anywhere in a larger cell must keep the robot off the walls), and
* p is at least ``PEDESTRIAN_CLEARANCE`` from every pedestrian centre,
  measured analytically, not on the grid.

A segment is free iff every point of it is. The grid part walks every cell
the segment passes through (a grid traversal, so no thin wall can be skipped
between samples); the pedestrian part is the exact segment-to-point distance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from planner.scenario import PEDESTRIAN_CLEARANCE, ROBOT_RADIUS, Scenario
from planner.scenario_cache import ScenarioCache


@dataclass(frozen=True, eq=False)
class Workspace:
    """The arrays a compiled planner needs from a scenario, built once per scenario."""

    free: np.ndarray
    """uint8 ``[iy, ix]``: 1 where the robot disc fits (``GridMap.robot_free``)."""
    clearance: np.ndarray
    """float64 ``[iy, ix]``: ``GridMap.clearance`` (m) less what a coarse map's cells need beyond the
    robot radius (``GridMap.required_clearance``), so that the open-space shortcut's test against
    ``ROBOT_RADIUS`` agrees with ``free``."""
    pedestrians: np.ndarray
    """``(P, 2)`` pedestrian centres."""
    origin: tuple[float, float]
    resolution: float
    bounds: tuple[float, float, float, float]
    free_area: float
    """Area (m^2) of the planning-free cells connected to the start; sets RRT*'s rewire radius."""
    pedestrian_clearance: float = PEDESTRIAN_CLEARANCE
    robot_clearance: float = ROBOT_RADIUS
    """What a cell's clearance must be for the robot to stand in it (``GridMap.required_clearance``)."""

    @classmethod
    def of(cls, scenario: Scenario) -> Workspace:
        """The workspace of ``scenario``, cached while the scenario lives (among those used last:
        ``planner.scenario_cache``)."""
        ws = _WORKSPACES.get(scenario)
        if ws is None:
            m = scenario.map
            need = m.required_clearance()
            peds = scenario.pedestrian_array[:, :2] if scenario.pedestrians else np.zeros((0, 2))
            ws = cls(
                free=np.ascontiguousarray(m.robot_free, dtype=np.uint8),
                clearance=np.ascontiguousarray(m.clearance, dtype=np.float64) - (need - ROBOT_RADIUS),
                pedestrians=np.ascontiguousarray(peds, dtype=np.float64),
                origin=(float(m.origin[0]), float(m.origin[1])),
                resolution=float(m.resolution),
                bounds=tuple(float(b) for b in m.bounds),
                free_area=_reachable_area(scenario),
                robot_clearance=need,
            )
            _WORKSPACES.put(scenario, ws)
        return ws

    def point_free(self, xy) -> bool:
        return bool(point_free(self.free, self.origin[0], self.origin[1], self.resolution,
                               self.pedestrians, self.pedestrian_clearance, float(xy[0]), float(xy[1])))

    def segment_free(self, a, b) -> bool:
        return bool(segment_free(self.free, self.clearance, self.origin[0], self.origin[1], self.resolution,
                                 self.pedestrians, self.pedestrian_clearance,
                                 float(a[0]), float(a[1]), float(b[0]), float(b[1])))

    def check_endpoint(self, name: str, xy) -> None:
        """Raise ``ValueError`` naming ``name`` ("start"/"goal") if the robot cannot stand at ``xy``."""
        x, y = float(xy[0]), float(xy[1])
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmin <= x < xmax and ymin <= y < ymax):
            raise ValueError(f"{name}: ({x:g}, {y:g}) lies outside the map {self.bounds}")
        if len(self.pedestrians):
            d = np.hypot(self.pedestrians[:, 0] - x, self.pedestrians[:, 1] - y)
            k = int(np.argmin(d))
            if d[k] < self.pedestrian_clearance:
                raise ValueError(f"{name}: ({x:g}, {y:g}) is {d[k]:.2f} m from pedestrian {k}; "
                                 f"the robot must keep {self.pedestrian_clearance} m")
        if not self.point_free((x, y)):
            raise ValueError(f"{name}: ({x:g}, {y:g}) is in collision: the robot (radius {ROBOT_RADIUS} m) "
                             f"does not fit there (its cell's clearance is below {self.robot_clearance:.2f} m)")


def _reachable_area(scenario: Scenario) -> float:
    """Planning-free area in the start's connected component.

    Maps may keep free-looking unknown space outside the building's walls;
    counting it would overstate the space the tree can fill and with it
    the rewire radius.
    """
    m = scenario.map
    free = scenario.planning_free.astype(np.uint8)
    cell = m.nearest_cell(scenario.start.xy)
    if cell is None or not m.robot_free[cell[1], cell[0]]:
        return float(free.sum()) * m.resolution**2
    # The start's cell counts as free, as in Scenario.connected: its centre may lie within a
    # person's clearance while the start itself does not. 8-connected, as when every bundled
    # result was measured (4-connected, as the planners move, 2 of the 100 bundled scenes would
    # lose 1-2 of some 25,000 cells: nothing a rewire radius can tell, but a change of every number).
    free[cell[1], cell[0]] = 1
    _, labels = cv2.connectedComponents(free, connectivity=8)
    return float(np.count_nonzero(labels == labels[cell[1], cell[0]])) * m.resolution**2


_WORKSPACES: ScenarioCache[Scenario, Workspace] = ScenarioCache()


@njit(cache=True)
def cell_of(ox, oy, res, x, y):
    """Index (ix, iy) of the cell containing (x, y): the nearest cell centre.

    Written as ``floor(world_to_cell + 0.5)`` exactly like
    ``GridMap.nearest_cell`` so a point on a cell border lands in the same
    cell here and in the tests.
    """
    return int(math.floor((x - ox) / res - 0.5 + 0.5)), int(math.floor((y - oy) / res - 0.5 + 0.5))


@njit(cache=True)
def point_segment_distance2(px, py, ax, ay, bx, by):
    """Squared distance from point p to segment a-b."""
    dx = bx - ax
    dy = by - ay
    l2 = dx * dx + dy * dy
    t = 0.0
    if l2 > 0.0:
        t = min(max(((px - ax) * dx + (py - ay) * dy) / l2, 0.0), 1.0)
    ex = ax + t * dx - px
    ey = ay + t * dy - py
    return ex * ex + ey * ey


@njit(cache=True)
def _pedestrians_free(peds, clear, ax, ay, bx, by):
    c2 = clear * clear
    for k in range(peds.shape[0]):
        if point_segment_distance2(peds[k, 0], peds[k, 1], ax, ay, bx, by) < c2:
            return False
    return True


@njit(cache=True)
def _cell_free(free, i, j):
    h, w = free.shape
    return 0 <= i < w and 0 <= j < h and free[j, i] != 0


@njit(cache=True)
def point_free(free, ox, oy, res, peds, clear, x, y):
    i, j = cell_of(ox, oy, res, x, y)
    return _cell_free(free, i, j) and _pedestrians_free(peds, clear, x, y, x, y)


@njit(cache=True)
def _axis_crossing(s0, d, i):
    """Along one axis of the grid walk: the segment parameter at which it first
    leaves cell ``i`` (starting at coordinate ``s0``, moving ``d`` per unit of
    parameter) and the parameter per whole cell; infinite if it never moves."""
    if d > 0:
        return (i + 1 - s0) / d, 1.0 / d
    if d < 0:
        return (s0 - i) / -d, -1.0 / d
    return math.inf, math.inf


@njit(cache=True)
def _cells_free(free, ox, oy, res, ax, ay, bx, by):
    """Every cell that segment a-b passes through is free (Amanatides-Woo traversal).

    Where the segment passes exactly through a cell corner both side cells
    are checked too, because a point on the corner may round into either.
    """
    su = (ax - ox) / res - 0.5 + 0.5
    sv = (ay - oy) / res - 0.5 + 0.5
    eu = (bx - ox) / res - 0.5 + 0.5
    ev = (by - oy) / res - 0.5 + 0.5
    i = int(math.floor(su))
    j = int(math.floor(sv))
    i_end = int(math.floor(eu))
    j_end = int(math.floor(ev))
    if not _cell_free(free, i, j):
        return False
    du = eu - su
    dv = ev - sv
    di = 1 if du > 0 else -1
    dj = 1 if dv > 0 else -1
    t_max_u, t_delta_u = _axis_crossing(su, du, i)
    t_max_v, t_delta_v = _axis_crossing(sv, dv, j)
    steps = abs(i_end - i) + abs(j_end - j)
    while steps > 0:
        # The guards keep the walk on its |di| + |dj| steps whatever the rounding.
        if j == j_end or (i != i_end and t_max_u < t_max_v - 1e-12):
            i += di
            t_max_u += t_delta_u
            steps -= 1
        elif i == i_end or t_max_v < t_max_u - 1e-12:
            j += dj
            t_max_v += t_delta_v
            steps -= 1
        else:  # through a corner: both neighbours, then the diagonal cell
            if not (_cell_free(free, i + di, j) and _cell_free(free, i, j + dj)):
                return False
            i += di
            j += dj
            t_max_u += t_delta_u
            t_max_v += t_delta_v
            steps -= 2
        if not _cell_free(free, i, j):
            return False
    return True


@njit(cache=True)
def segment_free(free, clearance, ox, oy, res, peds, clear, ax, ay, bx, by):
    """ObstacleFree(a, b): the whole segment keeps the robot out of obstacles and people."""
    if not _pedestrians_free(peds, clear, ax, ay, bx, by):
        return False
    i, j = cell_of(ox, oy, res, ax, ay)
    if not _cell_free(free, i, j):
        return False
    # Open-space shortcut. Clearance is a distance to the obstacle set, so it
    # changes by at most the distance between cell centres; every cell the
    # segment touches has its centre within |ab| + sqrt(2) * res of a's cell
    # centre, hence clearance >= clearance(a) - |ab| - sqrt(2) * res there.
    length = math.hypot(bx - ax, by - ay)
    if clearance[j, i] - length - 1.4143 * res >= ROBOT_RADIUS + 1e-6:
        i2, j2 = cell_of(ox, oy, res, bx, by)
        return _cell_free(free, i2, j2)  # still inside the map
    return _cells_free(free, ox, oy, res, ax, ay, bx, by)
