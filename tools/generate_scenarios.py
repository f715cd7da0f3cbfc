"""Generate the bundled static scenarios (``static_scenarios/``).

    python tools/generate_scenarios.py [--out DIR] [--seed N]

Writes a dataset folder (``maps/*.yaml + *.png``, ``scenarios/*.json``) of
100 scenarios on 35 maps of 324 x 257 pixels at 0.05 m per pixel, seven maps
from each of five layout families: corridors with side rooms, halls with
pillars and furniture, offices, doorways and bottlenecks, and junctions
(T, L, cross). Each scenario has 2-12 standing people, alone or in
conversation groups of 2-4 on a small circle facing its centre, and some of
them stand on or beside the shortest start-goal route, so that a planner has
to choose between passing in front of or behind a person and around a group
or through its middle. Every scenario passes ``storage.checks.check_scenario``
and keeps a way around every group.

Everything derives from ``--seed``: each map draws from its own generator
seeded by (seed, family, map number), nothing iterates a set, nothing reads
the clock, so the same seed writes the same bytes.

Maps are built by carving free rectangles (rooms, corridors, doors) out of
unknown space (205), then turning every unknown cell within the wall
thickness of free space into wall (0), then adding furniture (0). Unknown
cells outside the building stay 205: map_server reads them as unknown, and
the project's planners, which block only cells above occupied_thresh, see
them as free but walled off from the building.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from planner.scenario import GridMap, Pedestrian, Pose, Scenario
from storage.checks import check_scenario
from storage.formats import scenario_json, write_map

WIDTH_PX, HEIGHT_PX = 324, 257
RES = 0.05
W_M, H_M = WIDTH_PX * RES, HEIGHT_PX * RES
FREE, UNKNOWN, OCCUPIED = 254, 205, 0
DEFAULT_SEED = 7
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "static_scenarios"

PERSON_WALL_CLEARANCE = 0.5
"""A free-standing person's centre keeps this far from walls and furniture (m)."""
SPOT_CLEARANCE = 0.4
"""A person at a desk, counter or window stands at least this far from it (m)."""
ELEMENT_GAP = 1.2
"""Centre distance between people of different groups (or lone people) (m)."""
ENDPOINT_GAP = 1.2
"""People keep this far from the start and the goal (m)."""
DOOR_GAP = 0.75
"""People keep this far from a door opening or a narrow passage (m)."""
GROUP_RADIUS = {2: (0.5, 0.7), 3: (0.6, 0.75), 4: (0.75, 0.85)}
"""Radius of the circle a conversation group stands on, by size (m)."""
MIN_GROUP_CHORD = 1.0
"""Members of a free-standing group stand this far apart at least, so the
middle of the group is a (rude) way through for a robot keeping 0.45 m."""
GROUP_MARGIN = 0.4
"""Free space beyond a free-standing group's circle, to the nearest obstacle (m)."""
BYPASS_MARGIN = (0.1, 0.55)
"""Going around a group keeps this far beyond its circle, and from each member (m)."""
MIN_START_GOAL = 8.0
"""Preferred straight-line distance between start and goal (m)."""

# Scenarios per map, per family: 7 maps and 20 scenarios each.
SCENARIOS_PER_MAP = (4, 3, 3, 3, 3, 2, 2)
TEST_PER_FAMILY = 5
LETTERS = "abcd"


def snap(v: float) -> float:
    """Round a length to the map's 0.05 m grid."""
    return round(v / RES) * RES


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def rnd(v: float) -> float:
    """Round to 3 decimals for writing (and never write -0.0)."""
    return round(float(v), 3) + 0.0


def rect_gap(a, b) -> float:
    dx = max(0.0, a[0] - b[2], b[0] - a[2])
    dy = max(0.0, a[1] - b[3], b[1] - a[3])
    return math.hypot(dx, dy)


def grow(r, d):
    return (r[0] - d, r[1] - d, r[2] + d, r[3] + d)


# --------------------------------------------------------------------------- floors


@dataclass
class Spot:
    """A place where a person plausibly stands, facing something (a desk, a window)."""

    x: float
    y: float
    yaw: float
    kind: str


@dataclass
class Table:
    """A table people can stand around and talk."""

    x: float
    y: float
    r: float


@dataclass
class Floor:
    """A floor plan under construction, on the y-up grid ``[iy, ix]``."""

    name: str
    family: str
    grid: np.ndarray = field(default_factory=lambda: np.full((HEIGHT_PX, WIDTH_PX), UNKNOWN, np.uint8))
    walled: bool = False
    items: list = field(default_factory=list)
    keepout: list = field(default_factory=list)
    endpoints: list = field(default_factory=list)
    spots: list = field(default_factory=list)
    tables: list = field(default_factory=list)
    doors: list = field(default_factory=list)
    """Door openings and narrow passages: people do not stand in them."""

    # ---- cells

    @staticmethod
    def _span(a: float, b: float, n: int) -> tuple[int, int]:
        i0, i1 = int(round(min(a, b) / RES)), int(round(max(a, b) / RES))
        return max(0, i0), min(n, i1)

    def _slice(self, r):
        ix0, ix1 = self._span(r[0], r[2], WIDTH_PX)
        iy0, iy1 = self._span(r[1], r[3], HEIGHT_PX)
        return slice(iy0, iy1), slice(ix0, ix1)

    def carve(self, x0, y0, x1, y1) -> None:
        """Make a rectangle free space (a room, a corridor, a door)."""
        assert not self.walled, "carve before add_walls"
        self.grid[self._slice((x0, y0, x1, y1))] = FREE

    def is_unknown(self, r) -> bool:
        sl = self._slice(r)
        return bool(self.grid[sl].size) and bool((self.grid[sl] == UNKNOWN).all())

    def add_walls(self, thickness: float) -> None:
        """Turn unknown cells within ``thickness`` of free space into wall."""
        k = int(round(thickness / RES))
        free = (self.grid == FREE).astype(np.uint8)
        near = cv2.dilate(free, np.ones((2 * k + 1, 2 * k + 1), np.uint8)) > 0
        self.grid[near & (self.grid == UNKNOWN)] = OCCUPIED
        self.walled = True

    def is_free(self, r) -> bool:
        if r[0] < 0 or r[1] < 0 or r[2] > W_M or r[3] > H_M:
            return False
        sl = self._slice(r)
        return bool(self.grid[sl].size) and bool((self.grid[sl] == FREE).all())

    # ---- furniture

    def fits(self, r, gap: float, wall_pad: float) -> bool:
        if not self.is_free(grow(r, wall_pad)):
            return False
        if any(_overlap(r, k) for k in self.keepout):
            return False
        return all(rect_gap(r, it) >= gap for it in self.items)

    def box(self, r, gap: float = 0.9, wall_pad: float = 0.0, force: bool = False) -> bool:
        """Place a rectangular piece of furniture if it fits; returns whether it did."""
        r = tuple(snap(v) for v in r)
        if r[2] - r[0] < RES or r[3] - r[1] < RES:
            return False
        if not force and not self.fits(r, gap, wall_pad):
            return False
        self.items.append(r)
        self.grid[self._slice(r)] = OCCUPIED
        return True

    def disc(self, cx, cy, rad, gap: float = 0.9, wall_pad: float = 0.0, force: bool = False) -> bool:
        """Place a round item (a pillar, a table, a plant) if it fits."""
        r = (cx - rad, cy - rad, cx + rad, cy + rad)
        if not force and not self.fits(r, gap, wall_pad):
            return False
        self.items.append(r)
        ys, xs = np.mgrid[0:HEIGHT_PX, 0:WIDTH_PX]
        d2 = ((xs + 0.5) * RES - cx) ** 2 + ((ys + 0.5) * RES - cy) ** 2
        self.grid[d2 <= rad * rad] = OCCUPIED
        return True

    def spot(self, x, y, yaw, kind) -> None:
        self.spots.append(Spot(float(x), float(y), float(wrap(yaw)), kind))

    def endpoint(self, x, y) -> None:
        self.endpoints.append((float(x), float(y)))

    def grid_map(self) -> GridMap:
        return GridMap(name=self.name, image=np.ascontiguousarray(np.flipud(self.grid)), resolution=RES)


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def U(rng, a, b) -> float:
    """A length drawn uniformly from [a, b] (just a when b < a), on the 0.05 m grid."""
    return snap(float(rng.uniform(a, max(a, b))))


# ---- pieces shared by the families


def wall_spots(fl: Floor, rng, r, sides, kind, n, inset=0.6):
    """Spots ``inset`` in front of the given sides of room ``r``, facing that wall."""
    x0, y0, x1, y1 = r
    for _ in range(n):
        side = sides[int(rng.integers(len(sides)))]
        if side == "bottom":
            fl.spot(rng.uniform(x0 + 0.8, x1 - 0.8), y0 + inset, -math.pi / 2, kind)
        elif side == "top":
            fl.spot(rng.uniform(x0 + 0.8, x1 - 0.8), y1 - inset, math.pi / 2, kind)
        elif side == "left":
            fl.spot(x0 + inset, rng.uniform(y0 + 0.8, y1 - 0.8), math.pi, kind)
        else:
            fl.spot(x1 - inset, rng.uniform(y0 + 0.8, y1 - 0.8), 0.0, kind)


def desk_with_spot(fl: Floor, r, face: str, gap=0.7, wall_pad=0.0) -> bool:
    """A desk rectangle; a person stands 0.55 m off its ``face`` side, facing it."""
    if not fl.box(r, gap=gap, wall_pad=wall_pad):
        return False
    cx, cy = (r[0] + r[2]) / 2, (r[1] + r[3]) / 2
    if face == "bottom":
        fl.spot(cx, r[1] - 0.55, math.pi / 2, "desk")
    elif face == "top":
        fl.spot(cx, r[3] + 0.55, -math.pi / 2, "desk")
    elif face == "left":
        fl.spot(r[0] - 0.55, cy, 0.0, "desk")
    else:
        fl.spot(r[2] + 0.55, cy, math.pi, "desk")
    return True


def furnish_room(fl: Floor, rng, r, back: str, kind: str) -> None:
    """Furniture for a small room whose door is on the side opposite ``back``."""
    x0, y0, x1, y1 = r
    w, h = x1 - x0, y1 - y0
    horizontal = back in ("bottom", "top")
    along0, along1 = (x0, x1) if horizontal else (y0, y1)
    span = along1 - along0

    def rect_at_back(a0, a1, depth):
        if back == "bottom":
            return (a0, y0, a1, y0 + depth)
        if back == "top":
            return (a0, y1 - depth, a1, y1)
        if back == "left":
            return (x0, a0, x0 + depth, a1)
        return (x1 - depth, a0, x1, a1)

    opposite = {"bottom": "top", "top": "bottom", "left": "right", "right": "left"}[back]
    if kind == "lab" and span < 3.4:
        kind = "office"  # benches on both sides need a wide room
    if kind == "office":
        n = 2 if span > 4.0 and rng.random() < 0.6 else 1
        dw = U(rng, 1.3, 1.6)
        for i in range(n):
            c = along0 + span * (i + 1) / (n + 1)
            desk_with_spot(fl, rect_at_back(c - dw / 2, c + dw / 2, U(rng, 0.7, 0.8)), opposite, gap=0.3)
        side = rect_at_back(along1 - 0.5, along1, U(rng, 1.0, 1.6)) if rng.random() < 0.5 else None
        if side is not None:
            fl.box(side, gap=0.3)
        wall_spots(fl, rng, r, [back], "window", 1, inset=0.6)
    elif kind == "meeting":
        tw, td = min(w - 1.9, 2.4), min(h - 1.9, 1.1)
        if tw >= 1.0 and td >= 0.7:
            cx, cy = snap((x0 + x1) / 2), snap((y0 + y1) / 2)
            if fl.box((cx - tw / 2, cy - td / 2, cx + tw / 2, cy + td / 2), gap=0.8, wall_pad=0.8):
                fl.tables.append(Table(cx, cy, min(tw, td) / 2 + 0.1))
                fl.spot(cx, cy - td / 2 - 0.55, math.pi / 2, "table")
                fl.spot(cx, cy + td / 2 + 0.55, -math.pi / 2, "table")
        wall_spots(fl, rng, r, [back], "window", 1, inset=0.6)
    elif kind == "lab":
        for a0, a1 in ((along0, along0 + 0.65), (along1 - 0.65, along1)):
            d = U(rng, 1.2, min(2.2, (h if horizontal else w) - 1.4))
            if back == "bottom":
                rr = (a0, y0, a1, y0 + d)
            elif back == "top":
                rr = (a0, y1 - d, a1, y1)
            elif back == "left":
                rr = (x0, a0, x0 + d, a1)
            else:
                rr = (x1 - d, a0, x1, a1)
            if fl.box(rr, gap=0.3):
                cx, cy = (rr[0] + rr[2]) / 2, (rr[1] + rr[3]) / 2
                if horizontal:
                    sx = rr[2] + 0.55 if a0 == along0 else rr[0] - 0.55
                    fl.spot(sx, cy, math.pi if a0 == along0 else 0.0, "bench")
                else:
                    sy = rr[3] + 0.55 if a0 == along0 else rr[1] - 0.55
                    fl.spot(cx, sy, -math.pi / 2 if a0 == along0 else math.pi / 2, "bench")
    else:  # storage / copy room: shelves along the back wall
        fl.box(rect_at_back(along0 + 0.2, along1 - 0.2, U(rng, 0.45, 0.6)), gap=0.3)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        if back == "bottom":
            fl.spot(cx, y0 + 1.2, -math.pi / 2, "shelf")
        elif back == "top":
            fl.spot(cx, y1 - 1.2, math.pi / 2, "shelf")
        elif back == "left":
            fl.spot(x0 + 1.2, cy, math.pi, "shelf")
        else:
            fl.spot(x1 - 1.2, cy, 0.0, "shelf")


def against_wall(fl: Floor, rng, r, side: str, length: float, depth: float, gap: float = 0.9, tries: int = 8):
    """Put a cabinet, shelf, desk or counter against one wall of room ``r``; returns its rect or None."""
    x0, y0, x1, y1 = r
    for _ in range(tries):
        if side in ("bottom", "top"):
            if x1 - x0 < length + 0.6:
                return None
            a = U(rng, x0 + 0.3, x1 - 0.3 - length)
            rect = (a, y0, a + length, y0 + depth) if side == "bottom" else (a, y1 - depth, a + length, y1)
        else:
            if y1 - y0 < length + 0.6:
                return None
            a = U(rng, y0 + 0.3, y1 - 0.3 - length)
            rect = (x0, a, x0 + depth, a + length) if side == "left" else (x1 - depth, a, x1, a + length)
        if fl.box(rect, gap=gap):
            return tuple(snap(v) for v in rect)
    return None


def facing_into(side: str) -> float:
    """The yaw of someone standing at ``side``'s wall and facing it."""
    return {"bottom": -math.pi / 2, "top": math.pi / 2, "left": math.pi, "right": 0.0}[side]


def spot_in_front(fl: Floor, rect, side: str, kind: str, dist: float = 0.55) -> None:
    """A spot ``dist`` in front of furniture standing against the ``side`` wall, facing it."""
    cx, cy = (rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2
    x, y = {"bottom": (cx, rect[3] + dist), "top": (cx, rect[1] - dist), "left": (rect[2] + dist, cy)}.get(
        side, (rect[0] - dist, cy))
    fl.spot(x, y, facing_into(side), kind)


def door_keepout(fl: Floor, x0, y0, x1, y1, axis: str, depth: float = 1.3) -> None:
    """Keep furniture away from both sides of a door opening (x0..x1, y0..y1)."""
    fl.doors.append((x0, y0, x1, y1))
    if axis == "h":  # door in a horizontal wall: opening spans x
        fl.keepout.append((x0 - 0.3, y0 - depth, x1 + 0.3, y1 + depth))
    else:
        fl.keepout.append((x0 - depth, y0 - 0.3, x1 + depth, y1 + 0.3))


# --------------------------------------------------------------------------- families


def build_corridor(fl: Floor, rng, index: int) -> None:
    """A main corridor across the floor, side rooms with doors, perhaps a lobby."""
    m, t_in, t_out = 0.3, float(rng.choice([0.1, 0.15])), 0.2
    cw = U(rng, 1.8, 3.0)
    avail = H_M - 2 * m - cw - 2 * t_in
    db = U(rng, 3.2, avail - 3.4)
    y0 = snap(m + db + t_in)
    y1 = snap(y0 + cw)
    yc = (y0 + y1) / 2
    xa, xb = m, snap(W_M - m)
    fl.carve(xa, y0, xb, y1)

    lobby = ["left", "right", None][index % 3]
    rx0, rx1 = xa, xb
    lobby_r = None
    if lobby:
        lw = U(rng, 3.2, 4.4)
        ly0 = max(m, snap(y0 - U(rng, 1.6, 3.0)))
        ly1 = min(snap(H_M - m), snap(y1 + U(rng, 1.6, 3.0)))
        lobby_r = (xa, ly0, xa + lw, ly1) if lobby == "left" else (xb - lw, ly0, xb, ly1)
        fl.carve(*lobby_r)
        if lobby == "left":
            rx0 = snap(lobby_r[2] + t_in)
        else:
            rx1 = snap(lobby_r[0] - t_in)

    rooms = []  # (rect, back side, door rect)
    for side in ("bottom", "top"):
        if side == "bottom":
            ry0, ry1 = m, snap(y0 - t_in)
        else:
            ry0 = snap(y1 + t_in)
            ry1 = min(snap(H_M - m), snap(ry0 + U(rng, 3.4, 5.6)))
        x = rx0
        spans = []
        while x < rx1 - 1.0:
            w = U(rng, 2.8, 4.6)
            if rx1 - (x + w) < 2.8:
                w = rx1 - x
            spans.append((x, snap(x + w)))
            x = snap(x + w + t_in)
        open_flags = [bool(rng.random() < 0.75) for _ in spans]
        if sum(open_flags) < 2:
            open_flags = [True] * len(spans)
        for (sx0, sx1), is_open in zip(spans, open_flags):
            if not is_open:
                continue
            r = (sx0, ry0, sx1, ry1)
            fl.carve(*r)
            dw = U(rng, 0.95, 1.2)
            dx0 = U(rng, sx0 + 0.35, sx1 - 0.35 - dw)
            if side == "bottom":
                door = (dx0, ry1, dx0 + dw, y0)
                back = "bottom"
                side_x = dx0 - 0.55 if rng.random() < 0.5 else dx0 + dw + 0.55
                fl.spot(side_x, y0 + 0.65, math.atan2(-0.65, dx0 + dw / 2 - side_x), "door")
            else:
                door = (dx0, y1, dx0 + dw, ry0)
                back = "top"
                side_x = dx0 - 0.55 if rng.random() < 0.5 else dx0 + dw + 0.55
                fl.spot(side_x, y1 - 0.65, math.atan2(0.65, dx0 + dw / 2 - side_x), "door")
            fl.carve(*door)
            door_keepout(fl, *door, axis="h")
            rooms.append((r, back, door))
    fl.add_walls(t_out)

    kinds = ["office", "meeting", "lab", "storage", "office"]
    for r, back, _door in rooms:
        furnish_room(fl, rng, r, back, kinds[int(rng.integers(len(kinds)))])
    if lobby_r is not None:
        furnish_lobby(fl, rng, lobby_r, lobby)
    # corridor: benches and plants where it is wide, notice boards on its walls
    corr = (rx0, y0, rx1, y1)
    if cw >= 2.4:
        for _ in range(3):
            bl = U(rng, 1.2, 1.8)
            bx = U(rng, rx0 + 0.5, rx1 - 0.5 - bl)
            if rng.random() < 0.5:
                fl.box((bx, y0, bx + bl, y0 + 0.45), gap=1.5)
            else:
                fl.box((bx, y1 - 0.45, bx + bl, y1), gap=1.5)
    for _ in range(2):
        px = U(rng, rx0 + 0.5, rx1 - 0.5)
        py = y0 + 0.3 if rng.random() < 0.5 else y1 - 0.3
        fl.disc(px, py, U(rng, 0.2, 0.25), gap=1.5)
    wall_spots(fl, rng, corr, ["bottom", "top"], "board", 4, inset=0.6)
    for _ in range(3):
        fl.spot(rng.uniform(rx0 + 1.0, rx1 - 1.0), yc + rng.uniform(-0.3, 0.3),
                float(rng.choice([0.0, math.pi])), "corridor")

    # endpoints: both corridor ends (or the lobby), and rooms
    if lobby == "left":
        fl.endpoint((lobby_r[0] + lobby_r[2]) / 2, yc)
    else:
        fl.endpoint(xa + 0.8, yc)
    if lobby == "right":
        fl.endpoint((lobby_r[0] + lobby_r[2]) / 2, yc)
    else:
        fl.endpoint(xb - 0.8, yc)
    for r, _back, door in rooms:
        cx = (door[0] + door[2]) / 2
        cy = (r[1] + r[3]) / 2
        fl.endpoint(cx, cy)


def furnish_lobby(fl: Floor, rng, r, side: str) -> None:
    x0, y0, x1, y1 = r
    outer_x = x0 if side == "left" else x1
    sgn = 1.0 if side == "left" else -1.0
    # a sofa against the outer wall with a low table in front of it
    sl = U(rng, 1.6, 2.0)
    sy = U(rng, y0 + 0.4, y1 - 0.4 - sl)
    sofa = (outer_x, sy, outer_x + sgn * 0.8, sy + sl)
    sofa = (min(sofa[0], sofa[2]), sofa[1], max(sofa[0], sofa[2]), sofa[3])
    if fl.box(sofa, gap=0.5):
        tx = outer_x + sgn * 1.3
        fl.box((min(tx, tx + sgn * 0.55), sy + 0.3, max(tx, tx + sgn * 0.55), sy + sl - 0.3), gap=0.4)
    for cx, cy in ((x0 + 0.35, y0 + 0.35), (x1 - 0.35, y0 + 0.35), (x0 + 0.35, y1 - 0.35), (x1 - 0.35, y1 - 0.35)):
        if rng.random() < 0.6:
            fl.disc(cx, cy, U(rng, 0.2, 0.3), gap=0.8)
    wall_spots(fl, rng, r, ["left" if side == "left" else "right"], "window", 1, inset=0.7)


def build_junction(fl: Floor, rng, index: int) -> None:
    """Corridors meeting in a T, an L or a cross, perhaps widened where they meet."""
    kind = ["T", "L", "X", "T", "L", "X", "T"][index]
    m, t_out, t_in = 0.3, 0.2, 0.15
    cwh, cwv = U(rng, 1.8, 3.0), U(rng, 1.8, 3.0)
    ha = "W" if rng.random() < 0.5 else "E"  # the L's horizontal arm
    va = "N" if rng.random() < 0.5 else "S"  # the T's stem, the L's vertical arm
    xc, yc = U(rng, 5.0, 11.2), U(rng, 4.0, 8.8)
    if kind in ("T", "L"):
        yc = U(rng, 2.4, 4.6) if va == "N" else U(rng, 8.2, 10.4)
    if kind == "L":
        xc = U(rng, 10.4, 12.8) if ha == "W" else U(rng, 3.4, 5.8)
    hy0, hy1 = snap(yc - cwh / 2), snap(yc + cwh / 2)
    vx0, vx1 = snap(xc - cwv / 2), snap(xc + cwv / 2)
    left, right, down, up = m, snap(W_M - m), m, snap(H_M - m)
    arms = []  # (name, far end point, direction into the arm from the junction)
    if kind == "X":
        fl.carve(left, hy0, right, hy1)
        fl.carve(vx0, down, vx1, up)
        arms = ["W", "E", "S", "N"]
    elif kind == "T":
        fl.carve(left, hy0, right, hy1)
        stem = va
        fl.carve(vx0, hy0 if stem == "N" else down, vx1, up if stem == "N" else hy1)
        arms = ["W", "E", stem]
    else:
        fl.carve(left if ha == "W" else vx0, hy0, vx1 if ha == "W" else right, hy1)
        fl.carve(vx0, hy0 if va == "N" else down, vx1, up if va == "N" else hy1)
        arms = [ha, va]
    if rng.random() < 0.45:  # a small atrium where the corridors meet
        a = max(cwh, cwv) + U(rng, 1.0, 2.0)
        ar = (snap(xc - a / 2), snap(yc - a / 2), snap(xc + a / 2), snap(yc + a / 2))
        fl.carve(*ar)
    ends = {"W": (left + 0.8, yc), "E": (right - 0.8, yc), "S": (xc, down + 0.8), "N": (xc, up - 0.8)}
    # side rooms along the arms, where there is room
    rooms = []
    for _ in range(6):
        arm = arms[int(rng.integers(len(arms)))]
        rw, rd = U(rng, 3.0, 4.2), U(rng, 2.8, 4.0)
        dw = U(rng, 0.95, 1.2)
        if arm in ("W", "E"):
            lo, hi = (left + 0.2, vx0 - rw - 1.0) if arm == "W" else (vx1 + 1.0, right - rw - 0.2)
            if hi <= lo:
                continue
            x0 = U(rng, lo, hi)
            if rng.random() < 0.5:
                r = (x0, snap(hy1 + t_in), snap(x0 + rw), snap(hy1 + t_in + rd))
                dx = U(rng, r[0] + 0.4, r[2] - 0.4 - dw)
                door = (dx, hy1, dx + dw, r[1])
                back = "top"
            else:
                r = (x0, snap(hy0 - t_in - rd), snap(x0 + rw), snap(hy0 - t_in))
                dx = U(rng, r[0] + 0.4, r[2] - 0.4 - dw)
                door = (dx, r[3], dx + dw, hy0)
                back = "bottom"
            axis = "h"
        else:
            lo, hi = (hy1 + 1.0, up - rw - 0.2) if arm == "N" else (down + 0.2, hy0 - rw - 1.0)
            if hi <= lo:
                continue
            y0 = U(rng, lo, hi)
            if rng.random() < 0.5:
                r = (snap(vx1 + t_in), y0, snap(vx1 + t_in + rd), snap(y0 + rw))
                dy = U(rng, r[1] + 0.4, r[3] - 0.4 - dw)
                door = (vx1, dy, r[0], dy + dw)
                back = "right"
            else:
                r = (snap(vx0 - t_in - rd), y0, snap(vx0 - t_in), snap(y0 + rw))
                dy = U(rng, r[1] + 0.4, r[3] - 0.4 - dw)
                door = (r[2], dy, vx0, dy + dw)
                back = "left"
            axis = "v"
        if r[0] < m or r[1] < m or r[2] > W_M - m or r[3] > H_M - m:
            continue
        if not fl.is_unknown(grow(r, 0.1)):
            continue
        fl.carve(*r)
        fl.carve(*door)
        door_keepout(fl, *door, axis=axis)
        rooms.append((r, back))
        if len(rooms) >= 3:
            break
    fl.add_walls(t_out)
    for r, back in rooms:
        furnish_room(fl, rng, r, back, ["office", "storage", "meeting", "lab"][int(rng.integers(4))])
    # corridor furniture: plants at the junction corners, benches in wide arms, notice boards
    for sx in (-1, 1):
        for sy in (-1, 1):
            if rng.random() < 0.35:
                fl.disc(xc + sx * (cwv / 2 + 0.35), yc + sy * (cwh / 2 + 0.35), 0.22, gap=1.0)
    for arm in arms:
        wide = cwh if arm in ("W", "E") else cwv
        ex, ey = ends[arm]
        if wide >= 2.4 and rng.random() < 0.7:
            t = rng.uniform(0.35, 0.75)
            bx, by = xc + (ex - xc) * t, yc + (ey - yc) * t
            if arm in ("W", "E"):
                wy = hy0 if rng.random() < 0.5 else hy1 - 0.45
                fl.box((bx - 0.8, wy, bx + 0.8, wy + 0.45), gap=1.5)
            else:
                wx = vx0 if rng.random() < 0.5 else vx1 - 0.45
                fl.box((wx, by - 0.8, wx + 0.45, by + 0.8), gap=1.5)
        for _ in range(2):
            t = rng.uniform(0.3, 0.9)
            px, py = xc + (ex - xc) * t, yc + (ey - yc) * t
            if arm in ("W", "E"):
                top = rng.random() < 0.5
                fl.spot(px, (hy1 - 0.6) if top else (hy0 + 0.6), math.pi / 2 if top else -math.pi / 2, "board")
            else:
                rgt = rng.random() < 0.5
                fl.spot((vx1 - 0.6) if rgt else (vx0 + 0.6), py, 0.0 if rgt else math.pi, "board")
        fl.spot(ex + (xc - ex) * 0.1, ey + (yc - ey) * 0.1, math.atan2(ey - yc, ex - xc), "window")
    for arm in arms:
        ex, ey = ends[arm]
        fl.endpoint(ex, ey)
        fl.endpoint(xc + (ex - xc) * 0.45, yc + (ey - yc) * 0.45)
    for r, _back in rooms:
        fl.endpoint((r[0] + r[2]) / 2, (r[1] + r[3]) / 2)


def build_hall(fl: Floor, rng, index: int) -> None:
    """A large hall with pillars, tables, benches and plants, entered through doors."""
    t_out = 0.2
    outside = [U(rng, 1.3, 2.0) if rng.random() < 0.6 else U(rng, 0.3, 0.6) for _ in range(4)]
    if sum(o >= 1.3 for o in outside) < 2:
        outside[index % 4] = outside[(index + 2) % 4] = 1.6
    hx0, hy0 = outside[0], outside[2]
    hx1, hy1 = snap(W_M - outside[1]), snap(H_M - outside[3])
    hall = (hx0, hy0, hx1, hy1)
    fl.carve(*hall)
    entrances = []
    sides = ["left", "right", "bottom", "top"]
    for side, o in zip(sides, outside):
        if o < 1.3:
            continue
        dw = U(rng, 0.9, 1.2)
        sw = U(rng, 1.8, 2.2)
        if side in ("left", "right"):
            c = U(rng, hy0 + 1.5, hy1 - 1.5)
            wx0, wx1 = (0.3, hx0 - 0.15) if side == "left" else (hx1 + 0.15, W_M - 0.3)
            fl.carve(wx0, c - sw / 2, wx1, c + sw / 2)
            door = (wx1, c - dw / 2, hx0, c + dw / 2) if side == "left" else (hx1, c - dw / 2, wx0, c + dw / 2)
            fl.carve(*door)
            door_keepout(fl, *door, axis="v", depth=2.0)
            entrances.append(((wx0 + wx1) / 2, c, side))
        else:
            c = U(rng, hx0 + 1.5, hx1 - 1.5)
            wy0, wy1 = (0.3, hy0 - 0.15) if side == "bottom" else (hy1 + 0.15, H_M - 0.3)
            fl.carve(c - sw / 2, wy0, c + sw / 2, wy1)
            door = (c - dw / 2, wy1, c + dw / 2, hy0) if side == "bottom" else (c - dw / 2, hy1, c + dw / 2, wy0)
            fl.carve(*door)
            door_keepout(fl, *door, axis="h", depth=2.0)
            entrances.append((c, (wy0 + wy1) / 2, side))
    fl.add_walls(t_out)

    # pillars on a regular grid
    sx, sy = U(rng, 3.6, 5.0), U(rng, 3.4, 4.6)
    ps = U(rng, 0.3, 0.6)
    round_pillars = rng.random() < 0.4
    cx, cy = (hx0 + hx1) / 2 + U(rng, -0.8, 0.8), (hy0 + hy1) / 2 + U(rng, -0.6, 0.6)
    nx = int((hx1 - hx0 - 3.0) // sx) + 1
    ny = int((hy1 - hy0 - 3.0) // sy) + 1
    pillars = []
    for i in range(nx):
        for j in range(ny):
            px = snap(cx + (i - (nx - 1) / 2) * sx)
            py = snap(cy + (j - (ny - 1) / 2) * sy)
            ok = fl.disc(px, py, ps / 2, gap=1.5, wall_pad=1.4) if round_pillars else fl.box(
                (px - ps / 2, py - ps / 2, px + ps / 2, py + ps / 2), gap=1.5, wall_pad=1.4)
            if ok:
                pillars.append((px, py))
    # a reception counter against a wall without an entrance
    free_sides = [s for s, o in zip(sides, outside) if o < 1.3] or sides
    if rng.random() < 0.6:
        side = free_sides[int(rng.integers(len(free_sides)))]
        cl, cd = U(rng, 2.0, 3.0), U(rng, 0.6, 0.8)
        if side in ("bottom", "top"):
            c = U(rng, hx0 + 1.0, hx1 - 1.0 - cl)
            r = (c, hy0 + 0.9, c + cl, hy0 + 0.9 + cd) if side == "bottom" else (c, hy1 - 0.9 - cd, c + cl, hy1 - 0.9)
            if fl.box(r, gap=1.2):
                sgn = 1 if side == "bottom" else -1
                edge = r[3] if side == "bottom" else r[1]
                for k in (0.6, 1.5):
                    fl.spot(c + cl / 2, edge + sgn * k, -sgn * math.pi / 2, "counter")
        else:
            c = U(rng, hy0 + 1.0, hy1 - 1.0 - cl)
            r = (hx0 + 0.9, c, hx0 + 0.9 + cd, c + cl) if side == "left" else (hx1 - 0.9 - cd, c, hx1 - 0.9, c + cl)
            if fl.box(r, gap=1.2):
                sgn = 1 if side == "left" else -1
                edge = r[2] if side == "left" else r[0]
                for k in (0.6, 1.5):
                    fl.spot(edge + sgn * k, c + cl / 2, math.pi if side == "left" else 0.0, "counter")
    # standing tables and round tables, in the open
    for _ in range(int(rng.integers(3, 7))):
        for _try in range(20):
            tx, ty = U(rng, hx0 + 1.6, hx1 - 1.6), U(rng, hy0 + 1.6, hy1 - 1.6)
            tr = U(rng, 0.3, 0.6)
            if fl.disc(tx, ty, tr, gap=2.0, wall_pad=1.2):
                fl.tables.append(Table(tx, ty, tr))
                break
    # display stands (posters, exhibits) in the open: people stop to look at them
    for _ in range(int(rng.integers(1, 4))):
        for _try in range(20):
            dl, dd = U(rng, 0.8, 1.4), U(rng, 0.3, 0.5)
            ex, ey = U(rng, hx0 + 2.0, hx1 - 2.0), U(rng, hy0 + 2.0, hy1 - 2.0)
            if rng.random() < 0.5:
                r = (ex - dl / 2, ey - dd / 2, ex + dl / 2, ey + dd / 2)
                looks = ((ex, r[1] - 0.7, math.pi / 2), (ex, r[3] + 0.7, -math.pi / 2))
            else:
                r = (ex - dd / 2, ey - dl / 2, ex + dd / 2, ey + dl / 2)
                looks = ((r[0] - 0.7, ey, 0.0), (r[2] + 0.7, ey, math.pi))
            if fl.box(r, gap=1.8, wall_pad=1.2):
                for lx, ly, la in looks:
                    fl.spot(lx, ly, la, "display")
                break
    # benches between pillars or along walls, plants in corners and beside pillars
    for _ in range(int(rng.integers(2, 5))):
        for _try in range(20):
            bl, bd = U(rng, 1.5, 2.0), 0.5
            if pillars and rng.random() < 0.6:
                px, py = pillars[int(rng.integers(len(pillars)))]
                if rng.random() < 0.5:
                    r = (px + sx / 2 - bl / 2, py - bd / 2, px + sx / 2 + bl / 2, py + bd / 2)
                else:
                    r = (px - bd / 2, py + sy / 2 - bl / 2, px + bd / 2, py + sy / 2 + bl / 2)
                if fl.box(r, gap=1.2, wall_pad=1.0):
                    break
            else:
                side = sides[int(rng.integers(4))]
                if side in ("bottom", "top"):
                    bx = U(rng, hx0 + 0.8, hx1 - 0.8 - bl)
                    r = (bx, hy0, bx + bl, hy0 + bd) if side == "bottom" else (bx, hy1 - bd, bx + bl, hy1)
                else:
                    by = U(rng, hy0 + 0.8, hy1 - 0.8 - bl)
                    r = (hx0, by, hx0 + bd, by + bl) if side == "left" else (hx1 - bd, by, hx1, by + bl)
                if fl.box(r, gap=1.2):
                    break
    for px, py in ((hx0 + 0.4, hy0 + 0.4), (hx1 - 0.4, hy0 + 0.4), (hx0 + 0.4, hy1 - 0.4), (hx1 - 0.4, hy1 - 0.4)):
        if rng.random() < 0.7:
            fl.disc(px, py, U(rng, 0.22, 0.32), gap=0.8)
    for px, py in pillars:
        if rng.random() < 0.25:
            fl.disc(px + ps / 2 + 0.35, py, 0.22, gap=0.2)
    # where people stand: windows on walls without entrances, boards, at pillars
    wall_spots(fl, rng, hall, free_sides, "window", 5, inset=0.7)
    for px, py in pillars:
        if rng.random() < 0.4:
            a = float(rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2]))
            fl.spot(px + math.cos(a) * (ps / 2 + 0.55), py + math.sin(a) * (ps / 2 + 0.55),
                    a + rng.uniform(-0.8, 0.8), "pillar")
    for ex, ey, _side in entrances:
        fl.endpoint(ex, ey)
    for px, py in ((hx0 + 1.0, hy0 + 1.0), (hx1 - 1.0, hy0 + 1.0), (hx0 + 1.0, hy1 - 1.0), (hx1 - 1.0, hy1 - 1.0)):
        fl.endpoint(px, py)


def build_office(fl: Floor, rng, index: int) -> None:
    """An open-plan office with desk pods, a strip of walled rooms with doors and a kitchen."""
    m, t_in, t_out = 0.3, float(rng.choice([0.1, 0.15])), 0.2
    strip_top = index % 2 == 0
    ent_left = (index // 2) % 2 == 0
    vest = U(rng, 1.4, 1.9)  # room for the entrance vestibule outside the office
    X0 = snap(m + vest) if ent_left else m
    X1 = snap(W_M - m) if ent_left else snap(W_M - m - vest)
    Y0, Y1 = m, snap(H_M - m)
    dt = U(rng, 3.0, 4.0)
    if strip_top:
        sy0, sy1 = snap(Y1 - dt), Y1
        oy0, oy1 = Y0, snap(sy0 - t_in)
    else:
        sy0, sy1 = Y0, snap(Y0 + dt)
        oy0, oy1 = snap(sy1 + t_in), Y1
    fl.carve(X0, oy0, X1, oy1)  # open plan
    # the strip of rooms
    rooms = []
    x = X0
    while x < X1 - 1.0:
        w = U(rng, 3.0, 4.6)
        if X1 - (x + w) < 2.8:
            w = X1 - x
        r = (x, sy0, snap(x + w), sy1)
        fl.carve(*r)
        dw = U(rng, 0.95, 1.2)
        dx = U(rng, r[0] + 0.35, r[2] - 0.35 - dw)
        door = (dx, oy1, dx + dw, sy0) if strip_top else (dx, sy1, dx + dw, oy0)
        fl.carve(*door)
        door_keepout(fl, *door, axis="h", depth=1.4)
        rooms.append((r, "top" if strip_top else "bottom", door))
        x = snap(x + w + t_in)
    # entrance vestibule and door
    ec = U(rng, oy0 + 1.5, oy1 - 1.5)
    ew, edw = U(rng, 1.8, 2.2), U(rng, 0.9, 1.2)
    if ent_left:
        vr = (m, ec - ew / 2, X0 - t_in, ec + ew / 2)
        door = (X0 - t_in, ec - edw / 2, X0, ec + edw / 2)
    else:
        vr = (X1 + t_in, ec - ew / 2, W_M - m, ec + ew / 2)
        door = (X1, ec - edw / 2, X1 + t_in, ec + edw / 2)
    fl.carve(*vr)
    fl.carve(*door)
    door_keepout(fl, *door, axis="v", depth=1.8)
    fl.add_walls(t_out)

    kinds = ["meeting", "office", "meeting", "storage", "office"]
    for r, back, _door in rooms:
        furnish_room(fl, rng, r, back, kinds[int(rng.integers(len(kinds)))])
    # aisle in front of the room doors stays clear
    aw = U(rng, 1.8, 2.4)
    aisle = (X0, oy1 - aw, X1, oy1) if strip_top else (X0, oy0, X1, oy0 + aw)
    fl.keepout.append(aisle)
    # entrance aisle along the entrance wall
    ea = U(rng, 1.6, 2.0)
    fl.keepout.append((X0, oy0, X0 + ea, oy1) if ent_left else (X1 - ea, oy0, X1, oy1))
    # kitchen corner at the far side: a counter along the wall with spots in front
    kx = X1 if ent_left else X0
    kl = U(rng, 2.0, 3.0)
    ky0 = (oy0 + 0.4) if strip_top else (oy1 - 0.4 - kl)
    kr = (kx - 0.65, ky0, kx, ky0 + kl) if ent_left else (kx, ky0, kx + 0.65, ky0 + kl)
    if fl.box(kr, gap=0.6):
        sgn = -1 if ent_left else 1
        edge = kr[0] if ent_left else kr[2]
        fl.spot(edge + sgn * 0.55, ky0 + kl / 2, 0.0 if ent_left else math.pi, "counter")
        fl.keepout.append((kr[0] - 1.4, kr[1], kr[2] + 1.4, kr[3]))
    kitchen = fl.items[-1] if fl.items and fl.items[-1] == tuple(snap(v) for v in kr) else None
    # desk pods: up to n desks per side, back to back, in rows with walkways between
    n = int(rng.choice([2, 3]))
    dw, dd = U(rng, 1.2, 1.6), U(rng, 0.7, 0.8)
    ph = 2 * dd
    gx, gy = U(rng, 1.2, 1.6), U(rng, 1.5, 1.9)
    ax0 = X0 + (ea if ent_left else 0.0) + 0.2
    ax1 = X1 - (0.0 if ent_left else ea) - 0.2
    if kitchen is not None:
        if ent_left:
            ax1 = min(ax1, kitchen[0] - 1.3)
        else:
            ax0 = max(ax0, kitchen[2] + 1.3)
    ay0 = (oy0 + 1.0) if strip_top else (oy0 + aw + 0.2)
    ay1 = (oy1 - aw - 0.2) if strip_top else (oy1 - 1.0)
    rows, y = [], ay0
    while y + ph <= ay1:
        rows.append(y)
        y += ph + gy
    cols, x = [], ax0
    while x + 2 * dw <= ax1:
        k = min(n, int((ax1 - x) // dw))
        cols.append((x, k))
        x += k * dw + gx
    if rows and cols:
        shift_y = (ay1 - (rows[-1] + ph)) / 2
        shift_x = (ax1 - (cols[-1][0] + cols[-1][1] * dw)) / 2
        bays = [(cx0, k, ry) for cx0, k in cols for ry in rows]
        empty = int(rng.integers(len(bays))) if len(bays) > 3 and rng.random() < 0.4 else -1
        for b, (cx0, k, ry) in enumerate(bays):
            if b == empty:
                continue  # an empty bay: room to stand and talk
            px0, py0 = snap(cx0 + shift_x), snap(ry + shift_y)
            if not fl.box((px0, py0, px0 + k * dw, py0 + ph), gap=1.0):
                continue
            for j in range(k):
                cxk = px0 + (j + 0.5) * dw
                fl.spot(cxk, py0 - 0.55, math.pi / 2, "desk")
                fl.spot(cxk, py0 + ph + 0.55, -math.pi / 2, "desk")
    for cx, cy in ((X0 + 0.35, oy0 + 0.35), (X1 - 0.35, oy0 + 0.35), (X0 + 0.35, oy1 - 0.35), (X1 - 0.35, oy1 - 0.35)):
        if rng.random() < 0.6:
            fl.disc(cx, cy, U(rng, 0.2, 0.3), gap=0.6)
    opn = (X0, oy0, X1, oy1)
    wall_spots(fl, rng, opn, ["bottom" if strip_top else "top"], "window", 3, inset=0.6)

    fl.endpoint((vr[0] + vr[2]) / 2, ec)
    for r, _back, door in rooms:
        fl.endpoint((door[0] + door[2]) / 2, (r[1] + r[3]) / 2)
    far_x = X1 - 1.0 if ent_left else X0 + 1.0
    fl.endpoint(far_x, (oy0 + 1.0) if strip_top else (oy1 - 1.0))
    fl.endpoint(far_x, (oy1 - aw / 2) if strip_top else (oy0 + aw / 2))
    fl.endpoint((X0 + X1) / 2, (oy1 - aw / 2) if strip_top else (oy0 + aw / 2))


def build_doorway(fl: Floor, rng, index: int) -> None:
    """Rooms joined by doors, a wide gap or a short narrow passage."""
    kind = ["two", "three", "narrow", "two", "three", "narrow", "two"][index]
    m, t = 0.3, float(rng.choice([0.1, 0.15, 0.2]))
    Y0 = U(rng, 0.3, 1.8)
    Y1 = snap(H_M - U(rng, 0.3, 1.8))
    X0, X1 = m, snap(W_M - m)
    walls_x = []
    if kind == "two":
        walls_x = [U(rng, 6.5, 9.7)]
    elif kind == "three":
        walls_x = [U(rng, 4.8, 5.9), U(rng, 10.3, 11.4)]
    else:
        walls_x = [U(rng, 6.5, 8.0)]
    rooms = []
    xs = [X0] + walls_x + [X1]
    for i in range(len(xs) - 1):
        a = xs[i] + (t / 2 if i > 0 else 0.0)
        b = xs[i + 1] - (t / 2 if i < len(xs) - 2 else 0.0)
        if kind == "narrow" and i == 1:
            a = snap(a + U(rng, 1.6, 3.0))  # the passage runs from the wall to the next room
        r = (snap(a), Y0, snap(b), Y1)
        rooms.append(r)
        fl.carve(*r)
    doors = []
    for i, wx in enumerate(walls_x):
        lo, hi = Y0 + 0.8, Y1 - 0.8
        if kind == "narrow":
            pw = U(rng, 1.1, 1.6)
            c = U(rng, lo + 1.0, hi - 1.0)
            passage = (rooms[0][2], c - pw / 2, rooms[1][0], c + pw / 2)
            fl.carve(*passage)
            doors.append(((passage[0] + passage[2]) / 2, c, pw))
            fl.keepout.append((passage[0] - 1.6, passage[1] - 0.4, passage[2] + 1.6, passage[3] + 0.4))
            fl.doors.append(passage)
            continue
        two = kind == "two" and rng.random() < 0.6
        if two:
            cs = [U(rng, lo + 0.5, lo + (hi - lo) * 0.35), U(rng, lo + (hi - lo) * 0.65, hi - 0.5)]
        elif kind == "three":
            half = (lo + hi) / 2
            cs = [U(rng, lo + 0.5, half - 0.5)] if (i + index) % 2 == 0 else [U(rng, half + 0.5, hi - 0.5)]
        else:
            cs = [U(rng, lo + 1.0, hi - 1.0)]
        for c in cs:
            wide = rng.random() < 0.25
            dw = U(rng, 1.5, 2.0) if wide else U(rng, 0.9, 1.2)
            door = (rooms[i][2], c - dw / 2, rooms[i + 1][0], c + dw / 2)
            fl.carve(*door)
            door_keepout(fl, *door, axis="v", depth=1.5)
            doors.append((wx, c, dw))
    fl.add_walls(0.2)

    # furniture along the walls and in the middle of the rooms
    for k, r in enumerate(rooms):
        x0, y0, x1, y1 = r
        w, h = x1 - x0, y1 - y0
        walls = ["bottom", "top"] + (["left"] if k == 0 else []) + (["right"] if k == len(rooms) - 1 else [])
        kind_r = ["lounge", "desks", "meeting", "library"][int(rng.integers(4))]
        if kind_r == "lounge":
            side = walls[int(rng.integers(len(walls)))]
            sofa = against_wall(fl, rng, r, side, U(rng, 1.6, 2.2), 0.85, gap=0.6)
            if sofa is not None:
                cx, cy = (sofa[0] + sofa[2]) / 2, (sofa[1] + sofa[3]) / 2
                off = {"bottom": (0, 1.3), "top": (0, -1.3), "left": (1.3, 0), "right": (-1.3, 0)}[side]
                tx, ty = cx + off[0], cy + off[1]
                half = (0.5, 0.3) if side in ("bottom", "top") else (0.3, 0.5)
                fl.box((tx - half[0], ty - half[1], tx + half[0], ty + half[1]), gap=0.4)
            for _ in range(2):
                side = walls[int(rng.integers(len(walls)))]
                against_wall(fl, rng, r, side, U(rng, 0.8, 1.4), 0.45, gap=0.9)
        elif kind_r == "desks":
            for _ in range(int(rng.integers(3, 6))):
                side = walls[int(rng.integers(len(walls)))]
                desk = against_wall(fl, rng, r, side, U(rng, 1.2, 1.6), U(rng, 0.7, 0.8), gap=0.8)
                if desk is not None:
                    spot_in_front(fl, desk, side, "desk")
        elif kind_r == "meeting" and w >= 3.6 and h >= 4.0:
            tw, td = U(rng, 1.6, min(2.6, w - 2.2)), U(rng, 0.9, 1.2)
            tcx, tcy = U(rng, x0 + 1.2 + tw / 2, x1 - 1.2 - tw / 2), U(rng, y0 + 1.4 + td / 2, y1 - 1.4 - td / 2)
            if fl.box((tcx - tw / 2, tcy - td / 2, tcx + tw / 2, tcy + td / 2), gap=1.4, wall_pad=1.1):
                fl.tables.append(Table(tcx, tcy, td / 2 + 0.1))
            side = walls[int(rng.integers(len(walls)))]
            board = against_wall(fl, rng, r, side, U(rng, 1.2, 1.8), 0.2, gap=1.0)
            if board is not None:
                spot_in_front(fl, board, side, "board", dist=0.9)
        else:
            for _ in range(int(rng.integers(3, 6))):
                side = walls[int(rng.integers(len(walls)))]
                shelf = against_wall(fl, rng, r, side, U(rng, 1.0, 2.0), U(rng, 0.4, 0.55), gap=0.9)
                if shelf is not None and rng.random() < 0.5:
                    spot_in_front(fl, shelf, side, "shelf", dist=0.6)
        if rng.random() < 0.6:
            fl.disc(x1 - 0.35 if k % 2 else x0 + 0.35, y1 - 0.35, 0.22, gap=0.6)
        if rng.random() < 0.4:
            fl.disc(x0 + 0.35 if k % 2 else x1 - 0.35, y0 + 0.35, 0.22, gap=0.6)
        wall_spots(fl, rng, r, ["bottom", "top"], "window", 2, inset=0.6)
    # where people wait by a door: beside it, facing the room or the door
    for wx, c, dw in doors:
        for sgn in (-1, 1):
            for sy in (-1, 1):
                sx, sy_ = wx + sgn * 1.0, c + sy * (dw / 2 + 0.7)
                fl.spot(sx, sy_, math.atan2(c - sy_, wx - sx), "door")
    # endpoints deep in the first and the last room, and in between
    first, last = rooms[0], rooms[-1]
    for r in (first, last):
        cx = r[0] + 1.0 if r is first else r[2] - 1.0
        for fy in (0.25, 0.5, 0.75):
            fl.endpoint(cx, r[1] + (r[3] - r[1]) * fy)
    if len(rooms) == 3:
        mr = rooms[1]
        fl.endpoint((mr[0] + mr[2]) / 2, mr[1] + 1.0)
        fl.endpoint((mr[0] + mr[2]) / 2, mr[3] - 1.0)


FAMILIES = (
    ("corridor", build_corridor),
    ("hall", build_hall),
    ("office", build_office),
    ("doorway", build_doorway),
    ("junction", build_junction),
)


# --------------------------------------------------------------------------- routes


def wavefront(free: np.ndarray, seed: tuple[int, int]) -> np.ndarray:
    """Steps from ``seed`` (ix, iy) over ``free`` (octagonal metric); -1 unreached."""
    dist = np.full(free.shape, -1, np.int32)
    reached = np.zeros(free.shape, np.uint8)
    reached[seed[1], seed[0]] = 1
    dist[seed[1], seed[0]] = 0
    allowed = free.astype(np.uint8)
    square = np.ones((3, 3), np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    k = 0
    while True:
        k += 1
        grown = cv2.dilate(reached, square if k % 2 else cross) & allowed
        new = (grown > 0) & (reached == 0)
        if not new.any():
            return dist
        dist[new] = k
        reached = grown


def shortest_route(gm: GridMap, start, goal) -> np.ndarray | None:
    """A smoothed shortest route (M, 2) from start to goal, sampled every 0.1 m.

    Searched first in space that keeps 0.6 m from obstacles, then 0.4 m,
    then the robot's 0.2 m, so it keeps to the middle of wide passages.
    """
    s, g = gm.nearest_cell(start), gm.nearest_cell(goal)
    for thr in (0.6, 0.4, 0.2):
        free = gm.clearance >= thr
        if not (free[s[1], s[0]] and free[g[1], g[0]]):
            continue
        dist = wavefront(free, g)
        if dist[s[1], s[0]] < 0:
            continue
        cells = [s]
        ix, iy = s
        gx, gy = g
        while (ix, iy) != (gx, gy):
            best = None
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
                jx, jy = ix + dx, iy + dy
                if 0 <= jx < gm.width and 0 <= jy < gm.height and 0 <= dist[jy, jx] < dist[iy, ix]:
                    key = (int(dist[jy, jx]), (jx - gx) ** 2 + (jy - gy) ** 2)
                    if best is None or key < best[0]:
                        best = (key, (jx, jy))
            ix, iy = best[1]
            cells.append((ix, iy))
        xy = gm.cell_to_world(np.array(cells, dtype=np.float64))
        xy[0], xy[-1] = start, goal
        k = 9
        if len(xy) > 2 * k + 1:
            pad = np.concatenate([np.repeat(xy[:1], k, 0), xy, np.repeat(xy[-1:], k, 0)])
            kernel = np.ones(2 * k + 1) / (2 * k + 1)
            xy = np.stack([np.convolve(pad[:, 0], kernel, "valid"), np.convolve(pad[:, 1], kernel, "valid")], 1)
        return resample(xy, 0.1)
    return None


def resample(xy: np.ndarray, step: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(s[-1] / step)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])], axis=1)


def point_rect_distance(x, y, r) -> float:
    return math.hypot(max(r[0] - x, 0.0, x - r[2]), max(r[1] - y, 0.0, y - r[3]))


# --------------------------------------------------------------------------- people


@dataclass
class Placer:
    """Places people one element (a lone person or a group) at a time."""

    fl: Floor
    gm: GridMap
    start: tuple[float, float]
    goal: tuple[float, float]
    reach: np.ndarray
    """Cells reachable from the start (y-up grid)."""
    people: list = field(default_factory=list)
    """(x, y, yaw, group or None)."""
    groups: list = field(default_factory=list)
    """(cx, cy, r) of each placed group, in group-number order."""

    def point_ok(self, x, y, clearance) -> bool:
        c = self.gm.nearest_cell((x, y))
        if c is None or not self.reach[c[1], c[0]]:
            return False
        if self.gm.clearance[c[1], c[0]] < clearance:
            return False
        for ex, ey in (self.start, self.goal):
            if math.hypot(x - ex, y - ey) < ENDPOINT_GAP:
                return False
        if any(point_rect_distance(x, y, d) < DOOR_GAP for d in self.fl.doors):
            return False
        return all(math.hypot(x - p[0], y - p[1]) >= ELEMENT_GAP for p in self.people)

    def single(self, x, y, yaw, clearance=PERSON_WALL_CLEARANCE) -> bool:
        if not self.point_ok(x, y, clearance):
            return False
        for gx, gy, gr in self.groups:
            if math.hypot(x - gx, y - gy) < gr + ELEMENT_GAP:
                return False
        self.people.append((x, y, wrap(yaw), None))
        return True

    def group(self, cx, cy, r, size, rng, table=False) -> bool:
        """A conversation group on a circle of radius ``r`` around (cx, cy), facing its centre."""
        c = self.gm.nearest_cell((cx, cy))
        if c is None:
            return False
        if not table and self.gm.clearance[c[1], c[0]] < r + GROUP_MARGIN:
            return False  # nothing stands inside the group or right behind it
        for gx, gy, gr in self.groups:
            if math.hypot(cx - gx, cy - gy) < r + gr + ELEMENT_GAP:
                return False
        if any(point_rect_distance(cx, cy, d) < r + DOOR_GAP for d in self.fl.doors):
            return False
        if any(math.hypot(cx - p[0], cy - p[1]) < r + ELEMENT_GAP for p in self.people):
            return False  # nobody else stands at the edge of the group
        jitter = 0.1 if size == 4 else 0.22
        a0 = rng.uniform(-math.pi, math.pi)
        angles = [a0 + 2 * math.pi * i / size + rng.uniform(-jitter, jitter) for i in range(size)]
        if size == 2:
            angles[1] = angles[0] + math.pi + rng.uniform(-0.35, 0.35)
        members = [(cx + r * math.cos(a), cy + r * math.sin(a), a + math.pi + rng.uniform(-0.15, 0.15)) for a in angles]
        clear = SPOT_CLEARANCE if table else PERSON_WALL_CLEARANCE
        for i, (x, y, _) in enumerate(members):
            if not self.point_ok(x, y, clear):
                return False
            for x2, y2, _ in members[:i]:
                if math.hypot(x - x2, y - y2) < (0.7 if table else MIN_GROUP_CHORD):
                    return False
        gid = len(self.groups) + 1
        self.groups.append((cx, cy, r))
        for x, y, yaw in members:
            self.people.append((x, y, wrap(yaw), gid))
        return True

    def undo_to(self, n_people: int, n_groups: int) -> None:
        del self.people[n_people:]
        del self.groups[n_groups:]


def composition(rng) -> tuple[list[int], int]:
    """Group sizes and the number of lone people of one scenario."""
    weights = np.array([6, 9, 11, 12, 12, 11, 10, 9, 8, 6, 5], dtype=np.float64)
    n = int(rng.choice(np.arange(2, 13), p=weights / weights.sum()))
    sizes, rem, p = [], n, 0.88
    while rem >= 2 and len(sizes) < 3 and rng.random() < p:
        s = int(rng.integers(2, min(4, rem) + 1))
        sizes.append(s)
        rem -= s
        p *= 0.55
    return sizes, rem


def route_frame(route: np.ndarray, t: float):
    """Point, unit tangent and unit normal at arc fraction t."""
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    target = t * s[-1]
    k = int(np.clip(np.searchsorted(s, target), 1, len(route) - 1))
    a, b = route[max(0, k - 5)], route[min(len(route) - 1, k + 5)]
    tan = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    p = np.array([np.interp(target, s, route[:, 0]), np.interp(target, s, route[:, 1])])
    return p, tan, np.array([-tan[1], tan[0]])


def facing_wall(gm: GridMap, x, y) -> float | None:
    """Direction towards the nearest obstacle, if one lies within 2 m."""
    best = None
    for k in range(16):
        a = -math.pi + k * math.pi / 8
        for d in np.arange(0.3, 2.0, 0.05):
            if gm.is_occupied((x + d * math.cos(a), y + d * math.sin(a))):
                if best is None or d < best[0]:
                    best = (d, a)
                break
    return None if best is None else best[1]


def place_key(pl: Placer, route, t, element, rng) -> bool:
    """Put an element on or beside the route, where the social choice is made."""
    p, tan, nrm = route_frame(route, t)
    heading = math.atan2(tan[1], tan[0])
    for _ in range(40):
        if element == 1:
            off = rng.uniform(-0.7, 0.7)
            x, y = p + nrm * off + tan * rng.uniform(-0.4, 0.4)
            u = rng.random()
            if u < 0.45:  # across the route: passing in front or behind is the choice
                yaw = heading + (math.pi / 2 if rng.random() < 0.5 else -math.pi / 2) + rng.uniform(-0.3, 0.3)
            elif u < 0.75:  # along it: facing the robot, or with the back to it
                yaw = heading + (0.0 if rng.random() < 0.5 else math.pi) + rng.uniform(-0.35, 0.35)
            else:  # reading something on the nearest wall
                w = facing_wall(pl.gm, x, y)
                yaw = w + rng.uniform(-0.2, 0.2) if w is not None else rng.uniform(-math.pi, math.pi)
            if pl.single(x, y, yaw):
                return True
        else:
            r = rng.uniform(*GROUP_RADIUS[element])
            off = rng.uniform(-0.6, 0.6)
            cx, cy = p + nrm * off + tan * rng.uniform(-0.4, 0.4)
            n_p, n_g = len(pl.people), len(pl.groups)
            if pl.group(cx, cy, r, element, rng):
                if bypass_ok(pl, pl.groups[-1]):
                    return True
                pl.undo_to(n_p, n_g)
    return False


def place_background(pl: Placer, element, rng, free_cells) -> bool:
    """Put an element somewhere plausible: a desk, a window, a table, or the open floor."""
    fl = pl.fl
    for _ in range(60):
        if element == 1:
            if fl.spots and rng.random() < 0.7:
                sp = fl.spots[int(rng.integers(len(fl.spots)))]
                if pl.single(sp.x + rng.uniform(-0.1, 0.1), sp.y + rng.uniform(-0.1, 0.1),
                             sp.yaw + rng.uniform(-0.25, 0.25), clearance=SPOT_CLEARANCE):
                    return True
            else:
                iy, ix = free_cells[int(rng.integers(len(free_cells)))]
                x, y = pl.gm.cell_to_world(np.array([ix, iy], dtype=np.float64))
                w = facing_wall(pl.gm, x, y)
                yaw = w + math.pi + rng.uniform(-0.6, 0.6) if (w is not None and rng.random() < 0.5) else rng.uniform(-math.pi, math.pi)
                if pl.single(float(x), float(y), yaw, clearance=0.6):
                    return True
        else:
            n_p, n_g = len(pl.people), len(pl.groups)
            tables = [tb for tb in fl.tables if tb.r > 0]
            if tables and rng.random() < 0.5:
                tb = tables[int(rng.integers(len(tables)))]
                r = tb.r + rng.uniform(0.38, 0.48)
                if pl.group(tb.x, tb.y, r, element, rng, table=True):
                    return True
            else:
                iy, ix = free_cells[int(rng.integers(len(free_cells)))]
                x, y = pl.gm.cell_to_world(np.array([ix, iy], dtype=np.float64))
                r = rng.uniform(*GROUP_RADIUS[element])
                if pl.group(float(x), float(y), r, element, rng):
                    if bypass_ok(pl, pl.groups[-1]):
                        return True
                    pl.undo_to(n_p, n_g)
    return False


def bypass_ok(pl: Placer, grp) -> bool:
    """Whether the robot can still get from start to goal without entering the group's circle."""
    gm = pl.gm
    cx, cy, r = grp
    free = gm.robot_free.copy()
    centres = gm.cell_to_world(np.stack(np.meshgrid(np.arange(gm.width), np.arange(gm.height)), axis=-1))
    free &= (centres[..., 0] - cx) ** 2 + (centres[..., 1] - cy) ** 2 >= (r + BYPASS_MARGIN[0]) ** 2
    for x, y, _, _ in pl.people:
        free &= (centres[..., 0] - x) ** 2 + (centres[..., 1] - y) ** 2 >= BYPASS_MARGIN[1] ** 2
    s, g = gm.nearest_cell(pl.start), gm.nearest_cell(pl.goal)
    if not (free[s[1], s[0]] and free[g[1], g[0]]):
        return False
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
    return labels[s[1], s[0]] == labels[g[1], g[0]]


def populate(fl: Floor, gm: GridMap, start, goal, route, rng, reach) -> list[Pedestrian] | None:
    sizes, singles = composition(rng)
    elements = sizes + [1] * singles
    order = [int(i) for i in rng.permutation(len(elements))]
    elements = [elements[i] for i in order]
    if sizes and rng.random() < 0.7:  # most often a group stands on the route
        gi = next(i for i, e in enumerate(elements) if e > 1)
        elements.insert(0, elements.pop(gi))
    length = float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())
    n_key = min(len(elements), 1 + int(length > 9.0) + int(length > 12.0 and rng.random() < 0.5))
    reach_clear = reach & (gm.clearance >= 0.6)
    free_cells = np.argwhere(reach_clear)
    for _attempt in range(30):
        pl = Placer(fl, gm, start, goal, reach)
        bins = np.linspace(0.2, 0.82, n_key + 1)
        ok = True
        for k in range(n_key):
            if not place_key(pl, route, rng.uniform(bins[k], bins[k + 1]), elements[k], rng):
                ok = False
                break
        if not ok:
            continue
        for e in elements[n_key:]:
            if not place_background(pl, e, rng, free_cells):
                ok = False
                break
        if ok:
            return [Pedestrian(rnd(x), rnd(y), rnd(wrap(yaw)), g) for x, y, yaw, g in pl.people]
    return None


# --------------------------------------------------------------------------- scenarios


def pick_pairs(fl: Floor, n: int, rng) -> list[tuple[tuple, tuple]]:
    """``n`` (start, goal) endpoint pairs, far apart, each pair of places once
    while there are enough (then the same places the other way round)."""
    pts = fl.endpoints
    for min_d in (MIN_START_GOAL, 7.0, 6.0):
        keys = [(i, j) for i in range(len(pts)) for j in range(i + 1, len(pts)) if math.dist(pts[i], pts[j]) >= min_d]
        if 2 * len(keys) < n or (len(keys) < n and min_d > 7.0):
            continue
        chosen = []
        for k in [int(v) for v in rng.permutation(len(keys))]:
            i, j = keys[k]
            chosen.append((i, j) if rng.random() < 0.5 else (j, i))
        chosen += [(j, i) for i, j in chosen]
        return [(pts[i], pts[j]) for i, j in chosen[:n]]
    raise RuntimeError(f"{fl.name}: not enough distant endpoints ({len(pts)})")


def jitter_point(gm: GridMap, p, rng, reach) -> tuple[float, float]:
    for _ in range(50):
        q = (p[0] + rng.uniform(-0.25, 0.25), p[1] + rng.uniform(-0.25, 0.25))
        c = gm.nearest_cell(q)
        if c is not None and reach[c[1], c[0]] and gm.clearance[c[1], c[0]] >= 0.55:
            return (rnd(q[0]), rnd(q[1]))
    return (rnd(p[0]), rnd(p[1]))


def make_scenarios(fl: Floor, n: int, rng) -> list[Scenario]:
    gm = fl.grid_map()
    _, labels = cv2.connectedComponents(gm.robot_free.astype(np.uint8), connectivity=8)
    # endpoints must all be in one piece of the floor: keep the biggest connected set
    ep_labels = []
    for p in fl.endpoints:
        c = gm.nearest_cell(p)
        ok = c is not None and gm.clearance[c[1], c[0]] >= 0.4
        ep_labels.append(int(labels[c[1], c[0]]) if ok else 0)
    counts = {lab: ep_labels.count(lab) for lab in sorted(set(ep_labels)) if lab > 0}
    if not counts:
        raise RuntimeError(f"{fl.name}: no usable endpoints")
    main = max(sorted(counts), key=lambda lab: counts[lab])
    fl.endpoints = [p for p, lab in zip(fl.endpoints, ep_labels) if lab == main]
    reach = labels == main
    out = []
    for k, (a, b) in enumerate(pick_pairs(fl, n, rng)):
        for _try in range(20):
            start = jitter_point(gm, a, rng, reach)
            goal = jitter_point(gm, b, rng, reach)
            route = shortest_route(gm, start, goal)
            if route is None:
                continue
            head = route[min(len(route) - 1, 12)] - route[0]
            yaw = rnd(wrap(math.atan2(head[1], head[0]) + rng.uniform(-0.15, 0.15)))
            peds = populate(fl, gm, start, goal, route, rng, reach)
            if peds is None:
                continue
            scn = Scenario(id=f"{fl.name}_{LETTERS[k]}", map=gm, start=Pose(start[0], start[1], yaw),
                           goal=Pose(goal[0], goal[1], 0.0), pedestrians=tuple(peds))
            if check_scenario(scn):
                continue
            if not all(bypass_ok(Placer(fl, gm, start, goal, reach, [(p.x, p.y, p.yaw, p.group) for p in peds]),
                                 grp_circle(peds, gid)) for gid in sorted({p.group for p in peds if p.group})):
                continue
            out.append(scn)
            break
        else:
            raise RuntimeError(f"{fl.name}: could not populate scenario {k}")
    return out


def grp_circle(peds, gid) -> tuple[float, float, float]:
    pts = np.array([[p.x, p.y] for p in peds if p.group == gid])
    c = pts.mean(axis=0)
    return float(c[0]), float(c[1]), float(np.linalg.norm(pts - c, axis=1).min())


def generate(seed: int) -> list[Scenario]:
    """All 100 scenarios, splits assigned, in a fixed order."""
    scenarios = []
    for fi, (family, build) in enumerate(FAMILIES):
        fam = []
        for mi, n in enumerate(SCENARIOS_PER_MAP):
            rng = np.random.default_rng([seed, fi, mi])
            fl = Floor(name=f"{family}_{mi + 1:02d}", family=family)
            build(fl, rng, mi)
            fam.extend(make_scenarios(fl, n, rng))
        split_rng = np.random.default_rng([seed, fi, 99])
        test = set(int(i) for i in split_rng.choice(len(fam), TEST_PER_FAMILY, replace=False))
        for i, scn in enumerate(fam):
            fam[i] = Scenario(id=scn.id, map=scn.map, start=scn.start, goal=scn.goal,
                              pedestrians=scn.pedestrians, split="test" if i in test else "train")
        scenarios.extend(fam)
    return scenarios


def write(scenarios: list[Scenario], out: Path) -> None:
    """Write the dataset folder, replacing what an earlier run wrote there."""
    maps_dir, scn_dir = out / "maps", out / "scenarios"
    maps_dir.mkdir(parents=True, exist_ok=True)
    scn_dir.mkdir(parents=True, exist_ok=True)
    for old in sorted(maps_dir.glob("*.yaml")) + sorted(maps_dir.glob("*.png")) + sorted(scn_dir.glob("*.json")):
        old.unlink()
    written = []
    for scn in scenarios:
        if scn.map.name not in written:
            write_map(scn.map, maps_dir)
            written.append(scn.map.name)
        (scn_dir / f"{scn.id}.json").write_text(scenario_json(scn, f"../maps/{scn.map.name}.yaml"), encoding="utf-8")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="dataset folder to write (default: static_scenarios/)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"generator seed (default {DEFAULT_SEED})")
    args = ap.parse_args(argv)
    scenarios = generate(args.seed)
    write(scenarios, args.out)
    n_maps = len({s.map.name for s in scenarios})
    print(f"wrote {len(scenarios)} scenarios on {n_maps} maps to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
