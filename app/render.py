"""Pictures of a scenario: the map, people, start and goal, and what ran on it.

:func:`render_scenario` draws, in this order, the map (upscaled with nearest
neighbours so walls stay sharp), an optional RRT tree, a light circle around
each conversation group, demonstrations, planned paths, the start (robot
footprint and heading) and the goal (with its tolerance circle), and every
pedestrian as a 0.25 m body with a nose pointing where the person faces.
With ``legend`` a strip below the map names what is drawn, with a scale bar. The result is a
BGR ``uint8`` array; :func:`save_png` writes it.

World points go to the picture through ``GridMap.world_to_pixel``, scaled,
so a point lands on the upscaled copy of the map cell it lies in.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from app import palette
from app.palette import PERSON_COLOUR, PERSON_HEAD_COLOUR
from planner.scenario import PEDESTRIAN_RADIUS, ROBOT_RADIUS, GridMap, GroupCircle, Scenario

FREE_COLOUR = (255, 255, 255)
UNKNOWN_COLOUR = (215, 215, 215)
OBSTACLE_COLOUR = (60, 60, 60)
PED_COLOUR = PERSON_COLOUR[::-1]  # BGR
PED_EDGE_COLOUR = (5, 15, 35)
PED_HEAD_COLOUR = PERSON_HEAD_COLOUR[::-1]
PED_HEAD_RADIUS = 0.09
GROUP_COLOUR = palette.GROUP_COLOUR[::-1]  # the app's sand (BGR here)
GROUP_EDGE_COLOUR = palette.GROUP_EDGE_COLOUR[::-1]
START_COLOUR = palette.START_COLOUR[::-1]  # the app's start and goal (BGR here)
START_EDGE_COLOUR = (40, 40, 40)
GOAL_COLOUR = palette.GOAL_COLOUR[::-1]
GOAL_RIM_COLOUR = palette.GOAL_RIM_COLOUR[::-1]
DEMO_COLOUR = (200, 110, 20)
TREE_COLOUR = (225, 205, 185)
TEXT_COLOUR = (30, 30, 30)
LEGEND_BG_COLOUR = (245, 245, 245)

_SHIFT = 4  # cv2 fixed-point bits: coordinates are drawn to 1/16 pixel
_ONE = 1 << _SHIFT
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def render_scenario(scenario: Scenario, demos=(), paths=(), tree=None, scale: int = 3, legend: bool = True,
                    missing=()) -> np.ndarray:
    """Draw ``scenario`` and return a BGR uint8 image.

    demos: Demonstration objects or arrays of poses (N, 4: t, x, y, yaw) or
        points (N, 2), drawn as polylines.
    paths: (label, xy (N, 2), BGR colour) triples, drawn as polylines and
        named in the legend.
    tree: optional (nodes (N, 2), parents (N,) int, -1 for the root), drawn
        as thin light edges under everything else.
    scale: picture pixels per map cell (an integer >= 1).
    legend: add a strip below the map naming what is drawn, and a scale bar.
        Without it the image is exactly (map height * scale, map width * scale, 3).
    missing: (label, BGR colour) pairs of paths that were asked for and not found,
        named in the legend as "label: no path" (an absent line reads as never asked).
    """
    scale = int(scale)
    if scale < 1:
        raise ValueError(f"scale must be an integer >= 1, got {scale}")
    gm = scenario.map
    img = cv2.resize(map_colours(gm), (gm.width * scale, gm.height * scale), interpolation=cv2.INTER_NEAREST)
    px = _Transform(gm, scale)
    thick = max(1, (2 * scale) // 3)

    if tree is not None:
        _draw_tree(img, px, tree)
    groups = scenario.group_circles(min_members=1)
    for g in groups:
        _draw_group(img, px, g)
    demo_list = [_demo_xy(d) for d in demos]
    for xy in demo_list:
        _polyline(img, px, xy, DEMO_COLOUR, thick)
    path_list = [(str(label), np.asarray(xy, dtype=np.float64).reshape(-1, 2), _colour(c)) for label, xy, c in paths]
    for _, xy, colour in path_list:
        _polyline(img, px, xy, colour, thick)
    _draw_start(img, px, scenario.start.x, scenario.start.y, scenario.start.yaw, thick)
    _draw_goal(img, px, scenario.goal.x, scenario.goal.y, scenario.goal_tolerance, thick)
    for p in scenario.pedestrians:
        _draw_pedestrian(img, px, p.x, p.y, p.yaw)

    if not legend:
        return img
    entries = [("ped", "pedestrian", PED_COLOUR)] if scenario.pedestrians else []
    if groups:
        entries.append(("group", f"conversation group ({len(groups)})", GROUP_EDGE_COLOUR))
    entries += [("start", "start", START_COLOUR), ("goal", "goal", GOAL_COLOUR)]
    if demo_list:
        entries.append(("line", f"demonstration ({len(demo_list)})" if len(demo_list) > 1 else "demonstration", DEMO_COLOUR))
    entries += [("line", label, colour) for label, _, colour in path_list]
    entries += [("none", f"{label}: no path", _colour(c)) for label, c in missing]
    if tree is not None:
        entries.append(("line", "tree", TREE_COLOUR))
    metres, bar_px = scale_bar(gm.resolution, scale)
    entries.append(("scale", f"{metres:g} m", TEXT_COLOUR, bar_px))
    title = scenario.id + (f" ({scenario.split})" if scenario.split else "")
    width = max(img.shape[1], _legend_min_width(title, entries))
    if width > img.shape[1]:  # a narrow map: widen the picture so that no label is cut
        img = np.hstack([img, np.full((img.shape[0], width - img.shape[1], 3), LEGEND_BG_COLOUR, np.uint8)])
    return np.vstack([img, _legend(title, entries, width)])


def caption_strip(text: str, width: int, font_scale: float = 0.55) -> np.ndarray:
    """A white strip ``width`` pixels wide with ``text`` in it, wrapped at spaces (a title over a
    sheet of pictures)."""
    pad, row_h = 10, int(32 * font_scale) + 6
    lines: list[str] = []
    for word in text.split():
        if lines and cv2.getTextSize(lines[-1] + " " + word, _FONT, font_scale, 1)[0][0] <= width - 2 * pad:
            lines[-1] += " " + word
        else:
            lines.append(word)
    strip = np.full((2 * pad + row_h * max(1, len(lines)), width, 3), 255, np.uint8)
    for k, line in enumerate(lines):
        cv2.putText(strip, line, (pad, pad + row_h * (k + 1) - 6), _FONT, font_scale, TEXT_COLOUR, 1, cv2.LINE_AA)
    return strip


def save_png(img: np.ndarray, path) -> Path:
    """Write ``img`` (BGR or gray uint8) as a PNG, creating the folder; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        written = cv2.imwrite(str(path), np.ascontiguousarray(img))
    except cv2.error as e:  # e.g. a name without an image suffix
        raise OSError(f"cannot write {path}: {e.err}") from None
    if not written:
        raise OSError(f"cannot write {path}")
    return path


def map_colours(gm: GridMap) -> np.ndarray:
    """The map at one pixel per cell, BGR, row 0 on top: free, unknown and obstacle."""
    img = gm.image.astype(np.float64)
    p = img / 255.0 if gm.negate else (255.0 - img) / 255.0
    out = np.empty(gm.image.shape + (3,), np.uint8)
    out[:] = FREE_COLOUR
    out[p > gm.free_thresh] = UNKNOWN_COLOUR
    out[p > gm.occupied_thresh] = OBSTACLE_COLOUR
    return out


class _Transform:
    """World metres to fixed-point picture coordinates (and lengths)."""

    def __init__(self, gm: GridMap, scale: int):
        self.gm, self.scale = gm, scale

    def points(self, xy) -> np.ndarray:
        cr = self.gm.world_to_pixel(np.asarray(xy, dtype=np.float64))
        return np.round(((cr + 0.5) * self.scale - 0.5) * _ONE).astype(np.int32)

    def point(self, x, y) -> tuple[int, int]:
        q = self.points([x, y])
        return int(q[0]), int(q[1])

    def length(self, metres: float) -> int:
        return max(1, int(round(metres / self.gm.resolution * self.scale * _ONE)))


def _colour(c) -> tuple[int, int, int]:
    c = tuple(int(v) for v in c)
    if len(c) != 3 or not all(0 <= v <= 255 for v in c):
        raise ValueError(f"a colour is three BGR values in 0..255, got {c}")
    return c


def _demo_xy(d) -> np.ndarray:
    if hasattr(d, "xy"):
        return np.asarray(d.xy, dtype=np.float64)
    a = np.asarray(d, dtype=np.float64)
    if a.ndim == 2 and a.shape[1] == 4:
        return a[:, 1:3]
    if a.ndim == 2 and a.shape[1] == 2:
        return a
    raise ValueError(f"a demonstration is a Demonstration, (N, 4) poses or (N, 2) points, got shape {a.shape}")


def _polyline(img, px: _Transform, xy: np.ndarray, colour, thick: int) -> None:
    if len(xy) < 2:
        return
    cv2.polylines(img, [px.points(xy).reshape(-1, 1, 2)], False, colour, thick, cv2.LINE_AA, _SHIFT)


def _draw_tree(img, px: _Transform, tree) -> None:
    nodes, parents = tree
    nodes = np.asarray(nodes, dtype=np.float64).reshape(-1, 2)
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    if len(parents) != len(nodes):
        raise ValueError(f"tree has {len(nodes)} nodes but {len(parents)} parents")
    child = np.nonzero(parents >= 0)[0]
    if not len(child):
        return
    a, b = px.points(nodes[child]), px.points(nodes[parents[child]])
    edges = np.stack([a, b], axis=1).reshape(-1, 2, 1, 2)
    cv2.polylines(img, list(edges), False, TREE_COLOUR, 1, cv2.LINE_8, _SHIFT)


def _draw_group(img, px: _Transform, g: GroupCircle) -> None:
    c, r = px.point(g.x, g.y), px.length(g.radius + PEDESTRIAN_RADIUS + 0.15)
    layer = img.copy()
    cv2.circle(layer, c, r, GROUP_COLOUR, -1, cv2.LINE_AA, _SHIFT)
    cv2.addWeighted(layer, 0.6, img, 0.4, 0.0, dst=img)
    cv2.circle(img, c, r, GROUP_EDGE_COLOUR, max(1, px.scale // 2), cv2.LINE_AA, _SHIFT)


def _draw_pedestrian(img, px: _Transform, x, y, yaw) -> None:
    d = np.array([np.cos(yaw), np.sin(yaw)])
    n = np.array([-d[1], d[0]])
    base = np.array([x, y])
    nose = np.array([base + d * (PEDESTRIAN_RADIUS + 0.17),
                     base + d * (PEDESTRIAN_RADIUS * 0.55) + n * PEDESTRIAN_RADIUS * 0.75,
                     base + d * (PEDESTRIAN_RADIUS * 0.55) - n * PEDESTRIAN_RADIUS * 0.75])
    cv2.fillPoly(img, [px.points(nose).reshape(-1, 1, 2)], PED_EDGE_COLOUR, cv2.LINE_AA, _SHIFT)
    c, r = px.point(x, y), px.length(PEDESTRIAN_RADIUS)
    cv2.circle(img, c, r, PED_COLOUR, -1, cv2.LINE_AA, _SHIFT)
    cv2.circle(img, c, r, PED_EDGE_COLOUR, 1, cv2.LINE_AA, _SHIFT)
    cv2.circle(img, c, px.length(PED_HEAD_RADIUS), PED_HEAD_COLOUR, -1, cv2.LINE_AA, _SHIFT)  # not a pillar


def _draw_start(img, px: _Transform, x, y, yaw, thick: int) -> None:
    c, r = px.point(x, y), px.length(ROBOT_RADIUS)
    cv2.circle(img, c, r, START_COLOUR, -1, cv2.LINE_AA, _SHIFT)
    cv2.circle(img, c, r, START_EDGE_COLOUR, 1, cv2.LINE_AA, _SHIFT)
    d = np.array([np.cos(yaw), np.sin(yaw)])
    a = px.point(*(np.array([x, y]) + d * ROBOT_RADIUS * 0.5))
    b = px.point(*(np.array([x, y]) + d * (ROBOT_RADIUS + 0.35)))
    cv2.arrowedLine(img, a, b, START_EDGE_COLOUR, thick, cv2.LINE_AA, _SHIFT, 0.4)


def _draw_goal(img, px: _Transform, x, y, tolerance: float, thick: int) -> None:
    c = px.point(x, y)
    cv2.circle(img, c, px.length(tolerance), GOAL_RIM_COLOUR, thick, cv2.LINE_AA, _SHIFT)
    cv2.circle(img, c, px.length(0.1), GOAL_COLOUR, -1, cv2.LINE_AA, _SHIFT)


_LEGEND_FONT_SCALE, _LEGEND_PAD, _LEGEND_SWATCH = 0.45, 8, 26


def _text_width(text: str) -> int:
    return cv2.getTextSize(text, _FONT, _LEGEND_FONT_SCALE, 1)[0][0]


def _swatch_width(entry) -> int:
    """An entry's drawing left of its label: a scale bar is as long as it says."""
    return entry[3] if len(entry) > 3 else _LEGEND_SWATCH


def _entry_width(entry) -> int:
    """An entry's swatch and label with the gap after it."""
    return _swatch_width(entry) + 6 + _text_width(entry[1]) + 2 * _LEGEND_PAD


SCALE_BAR_METRES = (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100)
SCALE_BAR_MAX_PX = 100


def scale_bar(resolution: float, scale: int) -> tuple[float, int]:
    """(metres, pixels) of the legend's scale bar: the longest round length that fits in
    ``SCALE_BAR_MAX_PX`` pixels at ``scale`` pixels per cell of ``resolution`` metres."""
    px_per_m = scale / resolution
    fitting = [m for m in SCALE_BAR_METRES if m * px_per_m <= SCALE_BAR_MAX_PX] or [SCALE_BAR_METRES[0]]
    metres = fitting[-1]
    return metres, max(1, int(round(metres * px_per_m)))


def _legend_min_width(title: str, entries) -> int:
    """The narrowest strip in which the title and every entry fit, each on a line of its own."""
    pad = _LEGEND_PAD
    return max([pad + _text_width(title) + pad] + [pad + _entry_width(e) + pad for e in entries])


def _legend_rows(title: str, entries, width: int) -> list[list[tuple[int, tuple]]]:
    """The entries' places, row by row: after the title on its row while they fit, then on rows of
    their own, wrapped to ``width`` (an entry that does not fit after the title starts the next row)."""
    pad = _LEGEND_PAD
    rows: list[list[tuple[int, tuple]]] = [[]]
    x = pad + _text_width(title) + 2 * pad
    for e in entries:
        w = _entry_width(e)
        if x + w > width - pad and x > pad:
            rows.append([])
            x = pad
        rows[-1].append((x, e))
        x += w
    return rows


def _legend(title: str, entries, width: int) -> np.ndarray:
    """A strip with the title and one swatch and label per entry, wrapped to ``width``."""
    font_scale, pad, row_h, sw = _LEGEND_FONT_SCALE, _LEGEND_PAD, 20, _LEGEND_SWATCH
    rows = _legend_rows(title, entries, width)
    strip = np.empty((pad + row_h * len(rows) + pad // 2, width, 3), np.uint8)
    strip[:] = LEGEND_BG_COLOUR
    cv2.line(strip, (0, 0), (width - 1, 0), OBSTACLE_COLOUR, 1)
    base = pad + 14
    cv2.putText(strip, title, (pad, base), _FONT, font_scale, TEXT_COLOUR, 1, cv2.LINE_AA)
    for k, row in enumerate(rows):
        yb = base + k * row_h
        ym = yb - 5
        for x0, entry in row:
            kind, label, colour = entry[:3]
            cx = x0 + sw // 2
            if kind == "ped":
                cv2.circle(strip, (cx, ym), 6, PED_COLOUR, -1, cv2.LINE_AA)
                cv2.circle(strip, (cx, ym), 6, PED_EDGE_COLOUR, 1, cv2.LINE_AA)
                cv2.circle(strip, (cx, ym), 2, PED_HEAD_COLOUR, -1, cv2.LINE_AA)
                cv2.fillPoly(strip, [np.array([[cx + 11, ym], [cx + 4, ym - 5], [cx + 4, ym + 5]], np.int32)],
                             PED_EDGE_COLOUR, cv2.LINE_AA)
            elif kind == "group":
                cv2.circle(strip, (cx, ym), 8, GROUP_COLOUR, -1, cv2.LINE_AA)
                cv2.circle(strip, (cx, ym), 8, colour, 1, cv2.LINE_AA)
            elif kind == "start":
                cv2.circle(strip, (cx, ym), 6, START_COLOUR, -1, cv2.LINE_AA)
                cv2.arrowedLine(strip, (cx, ym), (cx + 12, ym), START_EDGE_COLOUR, 2, cv2.LINE_AA, 0, 0.4)
            elif kind == "goal":
                cv2.circle(strip, (cx, ym), 7, GOAL_RIM_COLOUR, 2, cv2.LINE_AA)
                cv2.circle(strip, (cx, ym), 2, GOAL_COLOUR, -1, cv2.LINE_AA)
            elif kind == "none":  # asked for, not found: a broken line
                for a in range(x0, x0 + sw, 9):
                    cv2.line(strip, (a, ym), (min(a + 4, x0 + sw), ym), colour, 3, cv2.LINE_AA)
            elif kind == "scale":  # a bar with end ticks, as long as the label says on the map
                w = _swatch_width(entry)
                cv2.line(strip, (x0, ym), (x0 + w, ym), colour, 2, cv2.LINE_AA)
                for a in (x0, x0 + w):
                    cv2.line(strip, (a, ym - 4), (a, ym + 4), colour, 2, cv2.LINE_AA)
            else:
                cv2.line(strip, (x0, ym), (x0 + sw, ym), colour, 3, cv2.LINE_AA)
            cv2.putText(strip, label, (x0 + _swatch_width(entry) + 6, yb), _FONT, font_scale, TEXT_COLOUR, 1,
                        cv2.LINE_AA)
    return strip
