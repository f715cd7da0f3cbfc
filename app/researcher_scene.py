"""What the researcher's page draws in its browser's scene.

A :class:`ScenarioView` is one scenario drawn under a root of its own (the
map, people, start and goal, as the volunteer sees them), plus named layers
of paths that can be switched on and off, an optional cost heat map
between the map and everything else, and a robot that can be animated
along a path. Everything goes through ``client.scene``: no other browser
sees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

from app.palette import PLANNER_NAMES
from app.scene_view import RobotMarker, draw_scenario, fit_camera
from planner.poses import pose_at
from planner.scenario import Scenario

ROOT = "/researcher"

PLANNER_LABELS = {"demo": "Demonstrations", **PLANNER_NAMES}
"""The map's legend: every demonstration of a scenario is drawn at once."""
HIGHLIGHT = (255, 200, 0)

Z_HEAT = 0.003
"""The heat map lies just above the map (z = 0) and under people, marks and paths."""
Z_LINE = 0.02
HEAT_ALPHA = 0.62
ANIMATION_SPEED = 0.7
"""m/s of the robot along a planned path (demonstrations replay at their own timing)."""
CAMERA_NEAR = 0.25
"""Near plane (m): the default 0.01 m leaves too little depth precision 30 m
away to keep the heat map 3 mm above the map from flickering through it."""


def polyline_segments(xy, z: float = Z_LINE) -> np.ndarray:
    """(N, 2) points -> (N - 1, 2, 3) line segments at height z."""
    pts = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
    pts3 = np.concatenate([pts, np.full((len(pts), 1), z, np.float32)], axis=1)
    return np.stack([pts3[:-1], pts3[1:]], axis=1)


def fit_view(client: viser.ClientHandle, bounds) -> float:
    """The volunteer's top-down framing, with a near plane that keeps thin layers apart."""
    aspect = fit_camera(client, bounds)
    client.camera.near = CAMERA_NEAR
    client.camera.min_orbit_distance = 4 * CAMERA_NEAR
    return aspect


# --------------------------------------------------------------------------- heat map


def heat_colours(t: np.ndarray) -> np.ndarray:
    """Viridis RGB (uint8) for values in [0, 1]: dark purple (low cost) to yellow (high)."""
    from matplotlib import colormaps

    rgba = colormaps["viridis"](np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0))
    return np.round(np.asarray(rgba)[..., :3] * 255).astype(np.uint8)


@dataclass(frozen=True)
class HeatMap:
    """A cost grid as an RGBA image (row 0 on top) and the range its colours span."""

    rgba: np.ndarray
    low: float
    high: float

    def colour_at(self, gm, xy) -> tuple[np.ndarray, float]:
        """(RGB, alpha) drawn at world point ``xy`` (for checks against a screenshot)."""
        col, row = np.floor(gm.world_to_pixel(np.asarray(xy, dtype=np.float64)) + 0.5).astype(int)
        px = self.rgba[row, col]
        return px[:3].astype(float), float(px[3]) / 255.0


def heat_map(values: np.ndarray, free: np.ndarray, alpha: float = HEAT_ALPHA) -> HeatMap:
    """``values`` and ``free`` are ``[iy, ix]`` grids, y up (a CostGrid's layout).

    Colours span the costs of free cells from the lowest to the 98th
    percentile (a few very high cells next to people would otherwise wash
    everything else out); walls stay uncovered.
    """
    v = np.asarray(values, dtype=np.float64)
    mask = np.asarray(free, dtype=bool)
    inside = v[mask] if mask.any() else v.ravel()
    lo, hi = float(inside.min()), float(np.percentile(inside, 98))
    t = np.full(v.shape, 0.5) if hi <= lo else (v - lo) / (hi - lo)
    rgb = heat_colours(t)
    a = np.where(mask, int(round(alpha * 255)), 0).astype(np.uint8)
    rgba = np.flipud(np.concatenate([rgb, a[..., None]], axis=2)).copy()
    return HeatMap(rgba, lo, hi)


def heat_legend(heat: HeatMap, width: int = 360, height: int = 44) -> np.ndarray:
    """The heat map's colour bar (RGB uint8): the colours from cheap to costly, the cost at each
    end under it (the top one "and above": colours stop at the 98th percentile)."""
    import cv2

    bar_h, pad = 16, 6
    img = np.full((height, width, 3), 255, np.uint8)
    img[2:2 + bar_h, pad:width - pad] = heat_colours(np.linspace(0.0, 1.0, width - 2 * pad))[None, :, :]
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.45
    low, high = f"{heat.low:.4g} (cheap)", f"{heat.high:.4g} and above (costly)"
    y = 2 + bar_h + 18
    cv2.putText(img, low, (pad, y), font, scale, (30, 30, 30), 1, cv2.LINE_AA)
    w = cv2.getTextSize(high, font, scale, 1)[0][0]
    cv2.putText(img, high, (width - pad - w, y), font, scale, (30, 30, 30), 1, cv2.LINE_AA)
    return img


# --------------------------------------------------------------------------- animation


def timed_path(xy, speed: float = ANIMATION_SPEED) -> np.ndarray:
    """Poses (t, x, y, yaw) along a path at constant speed, facing along it."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return np.array([[0.0, *p[0], 0.0]]) if len(p) else np.zeros((0, 4))
    seg = np.diff(p, axis=0)
    yaw = np.arctan2(seg[:, 1], seg[:, 0])
    yaw = np.append(yaw, yaw[-1])
    t = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))]) / speed
    return np.column_stack([t, p, yaw])


@dataclass
class Animation:
    """The robot moving through ``poses`` (t, x, y, yaw), t from 0, started at ``t0``."""

    marker: RobotMarker
    poses: np.ndarray
    t0: float
    label: str = ""

    def pose_at(self, now: float) -> tuple[tuple[float, float, float], bool]:
        p = self.poses
        t = now - self.t0 + p[0, 0]
        return pose_at(p[:, 0], p[:, 1:4], t), bool(t >= p[-1, 0] or len(p) == 1)


# --------------------------------------------------------------------------- a scenario with layers


class ScenarioView:
    """One scenario under ``ROOT/<name>`` with switchable layers."""

    def __init__(self, client: viser.ClientHandle, name: str, scn: Scenario):
        """Draws ``scn``; the caller frames it (``ResearcherApp.fit``)."""
        self.client = client
        self.scenario = scn
        self.base = f"{ROOT}/{name}"
        scene = client.scene
        self.root = scene.add_frame(self.base, show_axes=False)
        draw_scenario(scene, scn, self.base)
        self.layers: dict[str, object] = {}
        self.heat = None
        self.robot: RobotMarker | None = None

    def set_layer(self, key: str, paths, colour, thickness: float = 0.05, z: float = Z_LINE,
                  visible: bool = True) -> None:
        """Draw ``paths`` (a list of (N, 2) arrays) as one layer, replacing what ``key`` showed."""
        self.remove_layer(key)
        segs = [polyline_segments(p, z) for p in paths if len(np.asarray(p).reshape(-1, 2)) >= 2]
        if not segs:
            return
        name = f"{self.base}/layers/{_node_name(key)}"
        self.layers[key] = self.client.scene.add_line_segments(
            name, np.concatenate(segs), colors=tuple(int(c) for c in colour), thickness=thickness, visible=visible)

    def show_layer(self, key: str, visible: bool) -> None:
        h = self.layers.get(key)
        if h is not None:
            h.visible = bool(visible)

    def remove_layer(self, key: str) -> None:
        h = self.layers.pop(key, None)
        if h is not None:
            h.remove()

    def set_heat(self, heat: HeatMap | None) -> None:
        if self.heat is not None:
            self.heat.remove()
            self.heat = None
        if heat is None:
            return
        xmin, ymin, xmax, ymax = self.scenario.map.bounds
        self.heat = self.client.scene.add_image(
            f"{self.base}/heat", heat.rgba, render_width=xmax - xmin, render_height=ymax - ymin, format="png",
            wxyz=(0.0, 1.0, 0.0, 0.0), position=((xmin + xmax) / 2, (ymin + ymax) / 2, Z_HEAT),
            cast_shadow=False, receive_shadow=False)

    def robot_marker(self, pose) -> RobotMarker:
        if self.robot is None:
            self.robot = RobotMarker(self.client.scene, f"{self.base}/robot", pose)
        else:
            self.robot.set_pose(self.client, pose)
        return self.robot

    def remove_robot(self) -> None:
        if self.robot is not None:
            self.robot.frame.remove()  # its body and nose are children of the frame
            self.robot = None

    def remove(self) -> None:
        self.root.remove()
        self.layers.clear()
        self.heat = self.robot = None


def _node_name(key: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in key)


def ring_segments(x: float, y: float, radius: float, z: float, n: int = 40) -> np.ndarray:
    t = np.linspace(0.0, 2 * math.pi, n + 1)
    pts = np.column_stack([x + radius * np.cos(t), y + radius * np.sin(t), np.full(n + 1, z)]).astype(np.float32)
    return np.stack([pts[:-1], pts[1:]], axis=1)

