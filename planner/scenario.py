"""The scenario model: an occupancy map, standing pedestrians, start and goal.

Conventions used everywhere in the project:

* World frame: ROS map_server's map frame, metres, x right, y up; the map's
  ``origin`` is the pose of the lower-left pixel of the image.
* Grids (occupancy, features, costs) are indexed ``[iy, ix]`` with ``iy = 0``
  at the *bottom* row of the image, so ``grid[iy, ix]`` is the cell whose
  centre is ``(ox + (ix + 0.5) * res, oy + (iy + 0.5) * res)``. The image
  as stored on disk has row 0 at the top; :attr:`GridMap.image` keeps that
  orientation, every derived grid is flipped once.

This module knows geometry only; reading and writing files lives in
``storage.formats``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

ROBOT_RADIUS = 0.2
"""Robot disc radius (m). Free space for planning is the free mask eroded by it."""
GRID_SLACK_CELLS = math.sqrt(2.0) - 0.5
"""How much nearer an obstacle a point can be than its cell's ``GridMap.clearance`` says, in cells:
up to sqrt(2) / 2 from the point to its cell's centre, and up to (sqrt(2) - 1) / 2 that the
clearance overstates a diagonal obstacle's corner."""
REFERENCE_RESOLUTION = 0.05
"""The bundled maps' resolution (m per cell). The robot test is made on the grid, so on them a
robot centre keeps at least ROBOT_RADIUS - GRID_SLACK_CELLS * 0.05 = 0.154 m from an obstacle
(0.196 m the least measured over 500 bundled plans); coarser maps are eroded further so that no
map keeps less (``GridMap.required_clearance``)."""
PEDESTRIAN_RADIUS = 0.25
"""Body radius of a standing person (m), for drawing."""
PEDESTRIAN_CLEARANCE = 0.45
"""The robot centre may never be closer than this to a pedestrian centre (m)."""
GOAL_TOLERANCE = 0.3
"""Default goal tolerance (m)."""


@dataclass(frozen=True, eq=False)
class GridMap:
    """A ROS map_server occupancy map.

    ``image`` is the 8-bit grayscale image exactly as on disk (row 0 on top).
    """

    name: str
    image: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    negate: int = 0
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    image_format: str = "png"

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def size_m(self) -> tuple[float, float]:
        return self.width * self.resolution, self.height * self.resolution

    @property
    def diagonal_m(self) -> float:
        w, h = self.size_m
        return math.hypot(w, h)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the map in world metres."""
        ox, oy = self.origin[0], self.origin[1]
        w, h = self.size_m
        return ox, oy, ox + w, oy + h

    @cached_property
    def occupied(self) -> np.ndarray:
        """Boolean obstacle grid ``[iy, ix]`` (y up), as map_server thresholds it."""
        img = self.image.astype(np.float64)
        p = img / 255.0 if self.negate else (255.0 - img) / 255.0
        occ = p > self.occupied_thresh
        occ = np.flipud(occ).copy()
        occ.setflags(write=False)
        return occ

    @cached_property
    def clearance(self) -> np.ndarray:
        """Distance (m) from each cell centre to the nearest obstacle cell's
        centre, less half a cell.

        ``cv2.distanceTransform`` measures centre to centre; half a cell is
        taken off so that a cell next to a wall has clearance 0.5 * res. That
        is the distance to the obstacle cell's edge when it lies along a grid
        axis, and up to (sqrt(2) - 1) / 2 = 0.21 cells (1 cm at 0.05 m) more when
        it lies diagonally (the edge's corner is nearer than centre - half a
        cell). Kept so: f2, ``robot_free`` and every trained model are defined on it.
        Obstacle cells have clearance 0. Without obstacles, clearance is
        infinite.
        """
        free = (~self.occupied).astype(np.uint8)
        if free.all():
            out = np.full(free.shape, np.inf, dtype=np.float32)
        else:
            dt = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            out = np.maximum(dt - 0.5, 0.0).astype(np.float32) * np.float32(self.resolution)
            out[~free.astype(bool)] = 0.0
        out.setflags(write=False)
        return out

    def required_clearance(self, radius: float = ROBOT_RADIUS) -> float:
        """The clearance (m) a cell needs for a disc of ``radius`` centred anywhere in it to fit.

        ``radius`` itself on maps as fine as the bundled ones; on a coarser map a point can lie
        up to ``GRID_SLACK_CELLS`` of its larger cells nearer an obstacle than its cell's
        clearance, so the cells are eroded by the excess over the bundled maps' slack (at 0.5 m
        a cell: 0.61 m; without it a robot in a cell next to a wall could touch the wall).
        """
        return radius + GRID_SLACK_CELLS * max(0.0, self.resolution - REFERENCE_RESOLUTION)

    @cached_property
    def robot_free(self) -> np.ndarray:
        """Cells where the robot disc (radius ``ROBOT_RADIUS``) fits (``required_clearance``)."""
        free = self.clearance >= self.required_clearance()
        free.setflags(write=False)
        return free

    def world_to_cell(self, xy) -> np.ndarray:
        """Continuous cell coordinates ``(ix, iy)`` (y-up grid) of world points.

        Cell centres sit at integer values.
        """
        xy = np.asarray(xy, dtype=np.float64)
        ox, oy = self.origin[0], self.origin[1]
        return np.stack(
            [(xy[..., 0] - ox) / self.resolution - 0.5, (xy[..., 1] - oy) / self.resolution - 0.5],
            axis=-1,
        )

    def cell_to_world(self, ij) -> np.ndarray:
        """World coordinates of continuous cell coordinates ``(ix, iy)``."""
        ij = np.asarray(ij, dtype=np.float64)
        ox, oy = self.origin[0], self.origin[1]
        return np.stack(
            [ox + (ij[..., 0] + 0.5) * self.resolution, oy + (ij[..., 1] + 0.5) * self.resolution],
            axis=-1,
        )

    def world_to_pixel(self, xy) -> np.ndarray:
        """Image pixel coordinates ``(col, row)`` (row 0 at the top), continuous."""
        c = self.world_to_cell(xy)
        return np.stack([c[..., 0], self.height - 1 - c[..., 1]], axis=-1)

    def pixel_to_world(self, colrow) -> np.ndarray:
        colrow = np.asarray(colrow, dtype=np.float64)
        return self.cell_to_world(np.stack([colrow[..., 0], self.height - 1 - colrow[..., 1]], axis=-1))

    def nearest_cell(self, xy) -> tuple[int, int] | None:
        """The (ix, iy) index of the cell containing ``xy``, or None outside the map."""
        c = self.world_to_cell(xy)
        ix, iy = int(math.floor(c[0] + 0.5)), int(math.floor(c[1] + 0.5))
        if 0 <= ix < self.width and 0 <= iy < self.height:
            return ix, iy
        return None

    def contains(self, xy) -> bool:
        return self.nearest_cell(xy) is not None

    def is_occupied(self, xy) -> bool:
        c = self.nearest_cell(xy)
        return True if c is None else bool(self.occupied[c[1], c[0]])

    def clearance_at(self, xy) -> float:
        c = self.nearest_cell(xy)
        return 0.0 if c is None else float(self.clearance[c[1], c[0]])

    def is_unknown(self, xy) -> bool:
        """Whether ``xy`` lies in a cell map_server's trinary reading calls unknown (between
        free_thresh and occupied_thresh: the grey outside what was mapped). Planning counts such
        cells as free, as map_server's users do; this only lets a message say where a point is."""
        c = self.nearest_cell(xy)
        if c is None:
            return False
        v = float(self.image[self.height - 1 - c[1], c[0]])  # the image's rows run top down
        p = v / 255.0 if self.negate else (255.0 - v) / 255.0
        return self.free_thresh <= p <= self.occupied_thresh


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    yaw: float = 0.0

    @property
    def xy(self) -> tuple[float, float]:
        return (self.x, self.y)


@dataclass(frozen=True)
class Pedestrian:
    x: float
    y: float
    yaw: float
    group: int | None = None

    @property
    def xy(self) -> tuple[float, float]:
        return (self.x, self.y)


@dataclass(frozen=True)
class GroupCircle:
    """The circle a conversation group stands on: centred on its members'
    mean position, through the farthest member."""

    group: int
    x: float
    y: float
    radius: float
    members: int


@dataclass(frozen=True, eq=False)
class Scenario:
    id: str
    map: GridMap
    start: Pose
    goal: Pose
    pedestrians: tuple[Pedestrian, ...] = ()
    split: str | None = None
    goal_tolerance: float = GOAL_TOLERANCE
    map_ref: str = ""
    """The map path as written in the scenario file (relative), for export."""

    @property
    def pedestrian_array(self) -> np.ndarray:
        """(N, 3) array of x, y, yaw."""
        if not self.pedestrians:
            return np.zeros((0, 3))
        return np.array([[p.x, p.y, p.yaw] for p in self.pedestrians], dtype=np.float64)

    def groups(self) -> dict[int, list[Pedestrian]]:
        out: dict[int, list[Pedestrian]] = {}
        for p in self.pedestrians:
            if p.group is not None:
                out.setdefault(p.group, []).append(p)
        return out

    def group_circles(self, min_members: int = 2) -> list[GroupCircle]:
        """:class:`GroupCircle` of every group of at least ``min_members``, by group number."""
        out = []
        for gid, members in sorted(self.groups().items()):
            if len(members) < min_members:
                continue
            cx = float(np.mean([q.x for q in members]))
            cy = float(np.mean([q.y for q in members]))
            r = max(math.hypot(q.x - cx, q.y - cy) for q in members)
            out.append(GroupCircle(gid, cx, cy, r, len(members)))
        return out

    @cached_property
    def planning_free(self) -> np.ndarray:
        """Cells where the robot may be: robot-inflated free space minus pedestrian discs."""
        m = self.map
        free = m.robot_free.copy()
        # cell centres as cell_to_world has them; each person only touches the cells round them
        xs = m.origin[0] + (np.arange(m.width, dtype=np.float64) + 0.5) * m.resolution
        ys = m.origin[1] + (np.arange(m.height, dtype=np.float64) + 0.5) * m.resolution
        reach = PEDESTRIAN_CLEARANCE / m.resolution + 2
        for p in self.pedestrians:
            cx, cy = (p.x - m.origin[0]) / m.resolution, (p.y - m.origin[1]) / m.resolution
            i0, i1 = max(0, math.floor(cx - reach)), min(m.width, math.ceil(cx + reach))
            j0, j1 = max(0, math.floor(cy - reach)), min(m.height, math.ceil(cy + reach))
            if i0 >= i1 or j0 >= j1:
                continue  # far off the map
            d2 = (xs[None, i0:i1] - p.x) ** 2 + (ys[j0:j1, None] - p.y) ** 2
            free[j0:j1, i0:i1] &= d2 >= PEDESTRIAN_CLEARANCE**2
        free.setflags(write=False)
        return free

    def connected(self) -> bool:
        """Whether start and goal lie in one component of :attr:`planning_free`.

        Components are 4-connected: the planners cross from a cell to a diagonal neighbour only
        through a free side cell (``planner.collision``), so two cells that touch at a corner
        alone are not a way through. The start's and goal's own cells count as free when the
        points themselves keep clear of every pedestrian: a cell is tested at its centre, which
        can lie nearer a person than a start placed just outside the clearance.
        """
        s = self.map.nearest_cell(self.start.xy)
        g = self.map.nearest_cell(self.goal.xy)
        if s is None or g is None:
            return False
        free = self.planning_free.copy()
        for (i, j), pose in ((s, self.start), (g, self.goal)):
            if not self.map.robot_free[j, i]:
                return False
            if any(math.hypot(p.x - pose.x, p.y - pose.y) < PEDESTRIAN_CLEARANCE for p in self.pedestrians):
                return False
            free[j, i] = True
        _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
        return labels[s[1], s[0]] == labels[g[1], g[0]]


@dataclass(frozen=True, eq=False)
class Demonstration:
    """A driven path: poses ``[t, x, y, yaw]`` at ascending t."""

    scenario: str
    volunteer: str
    source: str
    poses: np.ndarray
    id: str | None = None
    """A name: the file stem in a dataset folder, unique in the store."""
    db_id: int | None = None
    """The store's row id, when the demo came from the store."""

    @property
    def xy(self) -> np.ndarray:
        return np.asarray(self.poses[:, 1:3], dtype=np.float64)

    @property
    def duration(self) -> float:
        return float(self.poses[-1, 0] - self.poses[0, 0]) if len(self.poses) else 0.0

    @property
    def length(self) -> float:
        xy = self.xy
        return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0


SAMPLES_PER_CHUNK = 1 << 18
"""Sample points checked at once by ``polyline_hits_obstacle`` (about 100 bytes of arrays each, so
about 25 MB at most; a bundled demonstration has about 1,000)."""


def polyline_hits_obstacle(grid_map: GridMap, xy: np.ndarray, chunk: int = SAMPLES_PER_CHUNK) -> int | None:
    """Index of the first segment of ``xy`` that touches an obstacle pixel (not inflated) or
    leaves the map, else None.

    Each segment is sampled every third of a cell (its ends included), so a one-pixel wall cannot
    be skipped. The samples of many segments are looked up at once (a demonstration has a
    thousand segments, checked one by one in Python they took most of a fresh database's set-up),
    ``chunk`` samples at a time, so that a long polyline on a fine map stays small in memory.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if len(xy) == 1:
        return 0 if grid_map.is_occupied(xy[0]) else None
    a, b = xy[:-1], xy[1:]
    step = grid_map.resolution / 3.0
    n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / step)).astype(np.int64)
    ends = np.cumsum(n + 1)  # samples up to and including each segment
    first = 0
    while first < len(n):
        done = ends[first - 1] if first else 0
        last = max(first + 1, int(np.searchsorted(ends, done + chunk, side="right")))
        k = _first_segment_hit(grid_map, a[first:last], b[first:last], n[first:last])
        if k is not None:
            return first + k
        first = last
    return None


def _first_segment_hit(grid_map: GridMap, a: np.ndarray, b: np.ndarray, n: np.ndarray) -> int | None:
    """The first of the segments a[k] -> b[k], each sampled at n[k] + 1 evenly spaced points,
    with a sample on an obstacle cell or off the map."""
    counts = n + 1
    seg = np.repeat(np.arange(len(n)), counts)
    i = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    t = np.where(i == n[seg], 1.0, i * (1.0 / n[seg]))  # as np.linspace(0, 1, n + 1) has them
    pts = a[seg] + t[:, None] * (b[seg] - a[seg])
    cells = np.floor(grid_map.world_to_cell(pts) + 0.5).astype(np.int64)
    ix, iy = cells[:, 0], cells[:, 1]
    inside = (ix >= 0) & (ix < grid_map.width) & (iy >= 0) & (iy < grid_map.height)
    hit = ~inside
    hit[inside] = grid_map.occupied[iy[inside], ix[inside]]
    where = np.flatnonzero(hit)
    return int(seg[where[0]]) if len(where) else None
