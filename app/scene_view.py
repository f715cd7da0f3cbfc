"""Drawing a scenario top-down in one viser client's scene.

Shared by every role that shows a scenario (the volunteer's teleop now,
the study later): the map as a sharp ground image, standing people with a
clear facing direction, conversation groups, start and goal, a robot
marker, a growing path, and a camera fitted to the map.

Everything here draws through ``client.scene`` so that each browser has its
own scene; nothing is shared through ``server.scene``. All nodes live under
one root name so a role can clear its drawing with one ``remove()``.
"""

from __future__ import annotations

import functools
import math
import threading

import numpy as np
import viser

from app.browser_ids import client_gone
from app.palette import GOAL_COLOUR, GOAL_RIM_COLOUR, GROUP_COLOUR, PERSON_COLOUR, PERSON_HEAD_COLOUR, START_COLOUR
from planner.scenario import PEDESTRIAN_CLEARANCE, PEDESTRIAN_RADIUS, ROBOT_RADIUS, GridMap, Scenario

CAMERA_FOV = math.radians(20.0)
"""A narrow field of view from far away: viser has no orthographic camera,
and 20 degrees keeps the map's edges nearly undistorted."""
FIT_MARGIN = 1.06
CANVAS_RECHECKS_S = (1.0, 3.0)
"""After a fit, the browser is asked for its canvas's size again this many seconds later."""
FOV_NUDGE = 1e-4
"""How much each such ask moves the field of view (relative): see :func:`ask_for_canvas_later`."""

MAP_TEXTURE_PX = 1250
"""Upscale the map image (nearest neighbour) to about this many pixels on its
long side (x4 for the paper's 324 px maps): viser filters textures
bilinearly, which would blur a 324 px map drawn across a 900 px canvas;
after x4 a cell edge blurs over a quarter of a cell, under one screen pixel."""

COLORS = {
    "free": (248, 248, 245),
    "unknown": (205, 205, 205),
    "wall": (62, 64, 74),
    "robot": (30, 100, 230),
    "robot_blocked": (230, 30, 30),
    "robot_nose": (255, 255, 255),
    "person": PERSON_COLOUR,  # dark brown: the orange before was 3.9 from RRT*'s red to colour-blind eyes
    "person_head": PERSON_HEAD_COLOUR,
    "keep_out": (200, 60, 60),  # 4.7:1 on the floor (was (235, 120, 120): 2.6:1, under WCAG's 3:1 for graphics)
    "start": START_COLOUR,
    "goal": GOAL_COLOUR,
    "goal_rim": GOAL_RIM_COLOUR,
    "path": (150, 50, 200),
}
GROUP_COLOR = GROUP_COLOUR
"""Every group's patch (app/palette.py), drawn at GROUP_OPACITY."""
GROUP_OPACITY = 0.5

# Heights above the map, so that what matters most is drawn on top in a
# view straight down.
Z_GROUP, Z_MARK, Z_RING, Z_PATH, Z_PERSON = 0.004, 0.006, 0.008, 0.02, 0.03


KEEP_OUT_PX = 1.5
"""Width of a person's keep-out ring on the screen, in pixels."""
GOAL_OPACITY = 0.55
GOAL_RIM_PX = 3.0
"""Width of the goal's rim on the screen, in pixels."""
MESH_MATERIAL = "toon3"
"""The material of every mesh drawn (robot, people, goal, groups). viser's default, three.js's
physically based "standard" material, is one shader that a browser without a GPU (a virtual
machine, a remote desktop, CI: WebGL on the CPU, SwiftShader) compiles in 5-7 s, the page frozen
meanwhile: the volunteer's page appeared 5.9 s after the role click (about 1 s of it the
server's), 1.3 s with this one (``bench/page_load.py``, medians). The toon material's shader
compiles in a fraction of a second, and lit from above as these flat shapes are it shows their
colours as the palette has them (the standard material washed the robot's blue out to
(123, 168, 243)); the nose's white comes out (225, 225, 225)."""


def yaw_wxyz(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


# --------------------------------------------------------------------------- meshes


def fan_mesh(rim_xy: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """A flat convex polygon at height z, as a triangle fan from its centroid."""
    rim_xy = np.asarray(rim_xy, dtype=np.float64)
    c = rim_xy.mean(axis=0)
    verts = np.vstack([np.append(c, z), np.column_stack([rim_xy, np.full(len(rim_xy), z)])])
    n = len(rim_xy)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)], dtype=np.uint32)
    return verts.astype(np.float32), faces


def ellipse_rim(a: float, b: float, n: int = 32, centre=(0.0, 0.0)) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.column_stack([centre[0] + a * np.cos(t), centre[1] + b * np.sin(t)])


def circle_segments(centre, radius: float, z: float, n: int = 48) -> np.ndarray:
    """A circle outline as (n, 2, 3) line segments."""
    rim = ellipse_rim(radius, radius, n, centre)
    pts = np.column_stack([rim, np.full(n, z)])
    return np.stack([pts, np.roll(pts, -1, axis=0)], axis=1).astype(np.float32)


@functools.lru_cache(maxsize=8)
def map_texture(gm: GridMap) -> np.ndarray:
    """The map as an RGB image (row 0 on top), walls dark, upscaled without blur.

    Cached per map, read-only: viser keeps the array of every image node it
    sends (ImageHandle._image), so without sharing each connected browser
    would hold its own copy (6 MB for a 324 x 257 map). GridMap is frozen
    and the store hands out one object per map, so identity is the key.
    """
    img = gm.image.astype(np.float64)
    p = img / 255.0 if gm.negate else (255.0 - img) / 255.0
    rgb = np.empty(gm.image.shape + (3,), np.uint8)
    rgb[:] = COLORS["unknown"]
    rgb[p < gm.free_thresh] = COLORS["free"]
    rgb[p > gm.occupied_thresh] = COLORS["wall"]
    k = max(1, min(8, math.ceil(MAP_TEXTURE_PX / max(gm.width, gm.height))))
    out = np.repeat(np.repeat(rgb, k, axis=0), k, axis=1)
    out.setflags(write=False)
    return out


# --------------------------------------------------------------------------- scenario


def draw_scenario(scene: viser.SceneApi, scn: Scenario, root: str) -> None:
    """Map, people, groups, start and goal under ``root``."""
    draw_map(scene, scn.map, f"{root}/map")
    draw_groups(scene, scn, f"{root}/groups")
    draw_people(scene, scn.pedestrians, f"{root}/people")
    draw_start_goal(scene, scn, root)


def draw_map(scene: viser.SceneApi, gm: GridMap, name: str) -> None:
    xmin, ymin, xmax, ymax = gm.bounds
    # wxyz (0, 1, 0, 0), 180 degrees about x, shows image row 0 at the top
    # when seen from +z with +y up (measured, see shared/viser-facts.md).
    scene.add_image(name, map_texture(gm), render_width=xmax - xmin, render_height=ymax - ymin,
                    format="png", wxyz=(0.0, 1.0, 0.0, 0.0),
                    position=((xmin + xmax) / 2, (ymin + ymax) / 2, 0.0),
                    cast_shadow=False, receive_shadow=False)


def _person_meshes() -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """A person seen from above, facing +x: shoulders (a dark ellipse across the facing
    direction) whose front comes to a point where they look; a light head with a wedge the same
    way, ending at the body's edge (light on the dark body; beyond it, on the light floor, a light
    wedge would not be seen, so the body's own point goes on)."""
    body_v, body_f = fan_mesh(ellipse_rim(0.6 * PEDESTRIAN_RADIUS, PEDESTRIAN_RADIUS), Z_PERSON)
    tip_v, tip_f = fan_mesh(np.array([[0.33, 0.0], [0.08, 0.1], [0.08, -0.1]]), Z_PERSON)  # 18 cm beyond the body
    body = np.vstack([body_v, tip_v]), np.vstack([body_f, tip_f + len(body_v)])
    head_v, head_f = fan_mesh(ellipse_rim(0.08, 0.08), Z_PERSON + 0.01)
    nose_v, nose_f = fan_mesh(np.array([[0.6 * PEDESTRIAN_RADIUS - 0.01, 0.0], [0.03, 0.075], [0.03, -0.075]]),
                              Z_PERSON + 0.012)
    return body, (np.vstack([head_v, nose_v]), np.vstack([head_f, nose_f + len(head_v)]))


def _linear_rgb(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    """An sRGB colour as viser's instanced meshes want it: their client takes the colour's
    components as linear (three.js ``Color.setRGB``) where every other node takes sRGB, so
    COLORS as they are came out washed out (the people's orange a pale yellow)."""
    def channel(c: int) -> int:
        s = c / 255.0
        lin = s / 12.92 if s <= 0.04045 else ((s + 0.055) / 1.055) ** 2.4
        return int(round(255.0 * lin))
    return channel(rgb[0]), channel(rgb[1]), channel(rgb[2])


def draw_people(scene: viser.SceneApi, people, name: str) -> None:
    """Everyone standing in a scene, under ``name``: bodies and heads as two instanced meshes
    (one pose per person) and every keep-out ring (how close the robot may come) in one set
    of line segments, drawn again whole on a change.

    Three nodes however many people, and rings 1.5 px wide on the screen rather than
    0.015 m in the world: viser draws world-wide lines twice with a costlier shader. With
    60 people a software-rendered browser took 0.3-0.5 s a frame with four nodes per person
    and world-wide rings, long enough that the Editor lost most clicks 0.35 s apart (viser's
    client throttles scene clicks, the latest wins); ``bench/browser_frames.py``."""
    people = list(people)
    if not people:
        scene.remove_by_name(name)
        return
    positions = np.array([(p.x, p.y, 0.0) for p in people], dtype=np.float32)
    wxyzs = np.array([yaw_wxyz(p.yaw) for p in people], dtype=np.float32)
    scene.add_frame(name, show_axes=False)
    for part, (v, f), color in zip(("bodies", "heads"), _person_meshes(), ("person", "person_head")):
        scene.add_batched_meshes_simple(f"{name}/{part}", v, f, batched_wxyzs=wxyzs, batched_positions=positions,
                                        batched_colors=_linear_rgb(COLORS[color]), lod="off", side="double",
                                        material=MESH_MATERIAL, cast_shadow=False, receive_shadow=False)
    rings = np.concatenate([circle_segments(p.xy, PEDESTRIAN_CLEARANCE, Z_RING) for p in people])
    scene.add_line_segments(f"{name}/keep_out", rings, colors=COLORS["keep_out"], thickness=KEEP_OUT_PX,
                            thickness_units="screen")


def draw_groups(scene: viser.SceneApi, scn: Scenario, root: str) -> None:
    """A shaded patch under each group of people talking to each other."""
    for g in scn.group_circles(min_members=1):
        if g.members < 2:
            continue
        r = g.radius + PEDESTRIAN_RADIUS + 0.15
        v, f = fan_mesh(ellipse_rim(r, r, 48, (g.x, g.y)), Z_GROUP)
        scene.add_mesh_simple(f"{root}/{g.group}", v, f, color=GROUP_COLOR, opacity=GROUP_OPACITY,
                              side="double", material=MESH_MATERIAL, cast_shadow=False, receive_shadow=False)


def draw_start_goal(scene: viser.SceneApi, scn: Scenario, root: str) -> None:
    s, g = scn.start, scn.goal
    scene.add_line_segments(f"{root}/start", circle_segments(s.xy, ROBOT_RADIUS + 0.05, Z_MARK),
                            colors=COLORS["start"], thickness=0.04)
    scene.add_label(f"{root}/start_label", "Start", position=(s.x, s.y - ROBOT_RADIUS - 0.1, 0.1),
                    anchor="top-center")
    draw_goal(scene, g.xy, scn.goal_tolerance, root)


def draw_goal(scene: viser.SceneApi, xy, tolerance: float, root: str) -> None:
    """The goal: a light disc of the goal tolerance (the robot stays visible on it), a rim that
    stands out from the floor where the disc alone would not, and its label."""
    v, f = fan_mesh(ellipse_rim(tolerance, tolerance, 48, xy), Z_MARK)
    scene.add_mesh_simple(f"{root}/goal", v, f, color=COLORS["goal"], opacity=GOAL_OPACITY, side="double",
                          material=MESH_MATERIAL, cast_shadow=False, receive_shadow=False)
    scene.add_line_segments(f"{root}/goal_rim", circle_segments(xy, tolerance, Z_MARK), colors=COLORS["goal_rim"],
                            thickness=GOAL_RIM_PX, thickness_units="screen")
    scene.add_label(f"{root}/goal_label", "Goal", position=(xy[0], xy[1] + tolerance + 0.05, 0.1),
                    anchor="bottom-center")


# --------------------------------------------------------------------------- robot and path


# The robot's nose: a slender wedge from just behind the centre to the rim,
# twice as long as it is wide. A wedge about as wide as long (the first one was
# 0.17 by 0.18 m) is near-equilateral, and an equilateral triangle looks the same
# turned by 120 degrees: volunteers read a heading of 30 degrees as straight down.
ROBOT_NOSE = np.array([[ROBOT_RADIUS - 0.01, 0.0], [-0.01, 0.05], [-0.01, -0.05]])


class RobotMarker:
    """The robot: a blue disc with a white nose; red while a move is blocked."""

    def __init__(self, scene: viser.SceneApi, name: str, pose: tuple[float, float, float]):
        self.name = name
        self.frame = scene.add_frame(name, show_axes=False, position=(pose[0], pose[1], 0.0),
                                     wxyz=yaw_wxyz(pose[2]))
        self.body = scene.add_cylinder(f"{name}/body", radius=ROBOT_RADIUS, height=0.1,
                                       color=COLORS["robot"], position=(0.0, 0.0, 0.06), material=MESH_MATERIAL,
                                       cast_shadow=False, receive_shadow=False)
        v, f = fan_mesh(ROBOT_NOSE, 0.115)
        self.nose = scene.add_mesh_simple(f"{name}/nose", v, f, color=COLORS["robot_nose"], side="double",
                                          material=MESH_MATERIAL, cast_shadow=False, receive_shadow=False)
        self.blocked = False

    def set_pose(self, client: viser.ClientHandle, pose: tuple[float, float, float]) -> None:
        with client.atomic():
            self.frame.position = (pose[0], pose[1], 0.0)
            self.frame.wxyz = yaw_wxyz(pose[2])

    def set_blocked(self, blocked: bool) -> None:
        if blocked != self.blocked:
            self.blocked = blocked
            self.body.color = COLORS["robot_blocked"] if blocked else COLORS["robot"]


class PathDrawing:
    """A path that grows as the robot drives.

    Re-sending the whole polyline every tick would cost O(length) bytes per
    update, so it is drawn in chunks: full chunks stay as they are and only
    the last one is re-sent, at most ``every`` seconds apart.
    """

    CHUNK = 64
    MIN_STEP = 0.02

    def __init__(self, scene: viser.SceneApi, root: str, every: float = 0.2):
        self.scene = scene
        self.root = root
        self.every = every
        self.points: list[tuple[float, float]] = []
        self._sent_chunks = 0     # chunks that are full and drawn for good
        self._sent_len = 0        # points drawn so far
        self._last_sent = -math.inf
        self._handles: list = []

    def add(self, xy) -> None:
        p = (float(xy[0]), float(xy[1]))
        if not self.points or math.dist(p, self.points[-1]) >= self.MIN_STEP:
            self.points.append(p)

    def set(self, xy: np.ndarray) -> None:
        self.clear()
        for p in np.asarray(xy, dtype=np.float64).reshape(-1, 2):
            self.add(p)
        self.flush(force=True)

    def clear(self) -> None:
        for h in self._handles:
            h.remove()
        self._handles = []
        self.points = []
        self._sent_chunks = self._sent_len = 0

    def flush(self, now: float = math.inf, force: bool = False) -> None:
        """Draw what was added since the last flush (throttled unless forced)."""
        if len(self.points) == self._sent_len or (not force and now - self._last_sent < self.every):
            return
        if math.isfinite(now):
            self._last_sent = now
        step = self.CHUNK
        # Chunk k covers points [k*step, (k+1)*step]: one shared point keeps
        # the line continuous across chunk borders.
        while True:
            k = self._sent_chunks
            lo, hi = k * step, min((k + 1) * step, len(self.points) - 1)
            if hi <= lo:
                break
            pts = np.array(self.points[lo:hi + 1], dtype=np.float32)
            seg = np.stack([pts[:-1], pts[1:]], axis=1)
            seg = np.concatenate([seg, np.full(seg.shape[:2] + (1,), Z_PATH, np.float32)], axis=2)
            h = self.scene.add_line_segments(f"{self.root}/{k}", seg, colors=COLORS["path"], thickness=0.05)
            if k < len(self._handles):
                self._handles[k] = h
            else:
                self._handles.append(h)
            if hi - lo == step:
                self._sent_chunks += 1
            else:
                break
        self._sent_len = len(self.points)


# --------------------------------------------------------------------------- camera


def fit_camera(client: viser.ClientHandle, bounds: tuple[float, float, float, float],
               fov: float = CAMERA_FOV, margin: float = FIT_MARGIN,
               rechecks: tuple[float, ...] = CANVAS_RECHECKS_S) -> float:
    """Look straight down on ``bounds`` so all of it fits the canvas; +y up.

    On a portrait canvas the map sits at the top of the canvas, not in its
    middle: on a phone viser shows the controls as a sheet over the lower part
    of the canvas (up to 60% of its height), which would hide a centred map, and
    a map fitted to a portrait canvas's width leaves room below it anyway.

    Returns the canvas aspect ratio the view was fitted for (the canvas
    changes size when the panel docks; callers refit when it differs). The
    browser is asked for its canvas's size again ``rechecks`` seconds later
    (see :func:`ask_for_canvas_later`).
    """
    xmin, ymin, xmax, ymax = bounds
    cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
    aspect = client.camera.aspect
    visible_h = max(ymax - ymin, (xmax - xmin) / aspect) * margin
    if aspect < 1.0:
        cy -= (visible_h - (ymax - ymin) * margin) / 2.0  # the room below the map, none above
    dist = visible_h / (2.0 * math.tan(fov / 2.0))
    cam = client.camera
    with client.atomic():
        # Order matters (shared/viser-facts.md): up first, so the look-at
        # straight down along -z is not degenerate.
        cam.up_direction = (0.0, 1.0, 0.0)
        cam.position = (cx, cy, dist)
        cam.look_at = (cx, cy, 0.0)
        cam.fov = fov
        cam.far = max(1000.0, 4.0 * dist)
        cam.max_orbit_distance = 3.0 * dist
    ask_for_canvas_later(client, fov, rechecks)
    return aspect


def ask_for_canvas_later(client: viser.ClientHandle, fov: float, delays: tuple[float, ...]) -> None:
    """Have the browser report its camera, with its canvas's size, ``delays`` seconds from now.

    Why: once, in a fresh-clone CI run on a loaded machine, a researcher's page after a reload
    kept a view framed for the whole window (1280 px) while its canvas was 896 px wide beside
    the docked panel: the map cut off on the left and under the panel on the right. The
    server's camera said the old shape, so the browser's last report had carried the canvas's
    size from before, and nothing reported again until the camera moved. What in viser 1.1.1's
    client let that happen is not known here (a resize alone reported its new size in every try
    on this machine). The client answers a field-of-view message with a fresh camera report
    (its ``SetCameraFovMessage`` handler), and a report of a reshaped canvas makes each role
    refit (``canvas_reshaped``). The server sends a field of view only when it changes, so each
    ask moves it by one part in 10,000 (0.002 degrees, nothing on screen) and the next ask, or
    the next fit, moves it back."""
    for delay in delays:
        timer = threading.Timer(delay, _ask_for_canvas, (client, fov))
        timer.daemon = True
        timer.start()


def _ask_for_canvas(client: viser.ClientHandle, fov: float) -> None:
    if not client_gone(client):
        cam = client.camera
        cam.fov = fov * (1.0 + FOV_NUDGE) if math.isclose(cam.fov, fov, rel_tol=FOV_NUDGE / 2) else fov


def needs_refit(client: viser.ClientHandle, fitted_aspect: float | None) -> bool:
    """Whether the view fitted for ``fitted_aspect`` is to be fitted again: the canvas changed
    shape, or the camera no longer looks straight down. A zoom or pan is left alone."""
    return canvas_reshaped(client, fitted_aspect) or (fitted_aspect is not None and camera_tilted(client))


def canvas_reshaped(client: viser.ClientHandle, fitted_aspect: float | None) -> bool:
    """Whether the canvas changed shape since the view was fitted for ``fitted_aspect``
    (the panel docked, the window was resized, a reload reported its size): the old
    framing would crop the map. A zoom or pan leaves the shape, and the view, alone."""
    return fitted_aspect is not None and abs(client.camera.aspect - fitted_aspect) > 0.01 * fitted_aspect


TILT_TOLERANCE = math.radians(2.0)


def camera_tilted(client: viser.ClientHandle) -> bool:
    """Whether the camera looks more than ``TILT_TOLERANCE`` away from straight down. viser's
    camera cannot be locked: a drag on the map that misses the robot (or a touch that misses a
    person in the Editor) orbits it, tilting the map until it shows mirrored and the robot and
    the people, seen edge-on, vanish; each role fits the view again on the next camera report
    (viser-facts.md measured the browser settling after such resets)."""
    cam = client.camera
    d = np.asarray(cam.look_at, dtype=np.float64) - np.asarray(cam.position, dtype=np.float64)
    n = float(np.linalg.norm(d))
    return n > 0.0 and -d[2] / n < math.cos(TILT_TOLERANCE)
