"""A simulated volunteer: demonstrations where no person has driven yet.

It stands in for people in tests, benchmarks and the bundled first models.
What it does, and why it is not a weighted sum of the five features:

* **Route.** A least-cost grid route (16-connected A*) over a *social
  field* built from rules about people, not from the features:
  - a no-go wedge in front of every person (an ellipse ahead of them: the
    volunteer does not cut through someone's line of sight at close range),
    with a soft fringe beyond it;
  - a personal ring around everyone, stiffer in front than behind, so that
    passing behind is preferred to passing in front;
  - the o-space of a conversation group (the circle the members face) is
    forbidden outright: it never cuts through a group;
  - a hinge penalty near walls (keeps off them) and plain length elsewhere
    (shortens the path where nothing social is at stake).
  Thresholds, hard exclusions and group geometry are exactly what a linear
  cost on (goal, obstacle, front, back, right) cannot express; the learners
  have to approximate them.
* **Driving.** The route is smoothed, then driven: a turn on the spot
  toward the route, acceleration from standstill, slowing in curves,
  braking to a stop at the goal, 10 Hz timestamps and a small wandering
  lateral wobble, so trajectories look driven, not planned.
* **Styles.** Four volunteer styles (careful, relaxed, brisk, polite) with
  their own margins and speeds, each drawn with jitter; they mostly but not
  always choose the same way round.

Everything is deterministic for a (seed, scenario id).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace

import numpy as np

from planner.astar import astar
from planner.collision import Workspace
from planner.costs import CostGrid
from planner.metrics import resample
from planner.poses import wrap_angle
from planner.scenario import Demonstration, Scenario
from storage.checks import check_demo

SAMPLE_HZ = 10.0


@dataclass(frozen=True)
class VolunteerStyle:
    name: str
    front_reach: float
    """Length (m) of the no-go ellipse ahead of a person."""
    front_halfwidth: float
    """Half width (m) of that ellipse."""
    personal_front: float
    """Radius (m) of the stiff personal ring on the person's front half."""
    personal_back: float
    """Radius (m) of the personal ring behind the person."""
    group_margin: float
    """Added to a group's member radius to give the forbidden o-space (m)."""
    wall_margin: float
    """Distance (m) from walls below which the volunteer pays extra."""
    front_penalty: float
    ring_penalty: float
    wall_penalty: float
    speed: float
    """Cruise speed (m/s)."""
    accel: float
    lateral_accel: float
    wobble: float
    """Amplitude (m) of the lateral wobble."""
    smoothing: float
    """Smoothing length (m) applied to the grid route."""


STYLES: tuple[VolunteerStyle, ...] = (
    VolunteerStyle("careful", front_reach=2.2, front_halfwidth=0.85, personal_front=1.1, personal_back=0.7,
                   group_margin=0.55, wall_margin=0.5, front_penalty=8.0, ring_penalty=1.6, wall_penalty=1.0,
                   speed=0.55, accel=0.6, lateral_accel=0.35, wobble=0.03, smoothing=0.35),
    VolunteerStyle("relaxed", front_reach=1.9, front_halfwidth=0.8, personal_front=1.0, personal_back=0.65,
                   group_margin=0.5, wall_margin=0.45, front_penalty=7.0, ring_penalty=1.3, wall_penalty=0.8,
                   speed=0.65, accel=0.8, lateral_accel=0.45, wobble=0.05, smoothing=0.3),
    VolunteerStyle("brisk", front_reach=1.8, front_halfwidth=0.75, personal_front=0.95, personal_back=0.6,
                   group_margin=0.45, wall_margin=0.4, front_penalty=6.0, ring_penalty=1.1, wall_penalty=0.6,
                   speed=0.78, accel=1.0, lateral_accel=0.6, wobble=0.04, smoothing=0.25),
    VolunteerStyle("polite", front_reach=2.1, front_halfwidth=0.85, personal_front=1.05, personal_back=0.7,
                   group_margin=0.55, wall_margin=0.5, front_penalty=9.0, ring_penalty=1.5, wall_penalty=0.9,
                   speed=0.6, accel=0.7, lateral_accel=0.4, wobble=0.035, smoothing=0.35),
)
FORBIDDEN_COST = 500.0
"""Cell cost inside a group's o-space: far above any detour the maps allow."""


def _rng_for(seed: int, *parts) -> np.random.Generator:
    h = hashlib.sha256(("/".join([str(seed), *map(str, parts)])).encode()).digest()
    return np.random.default_rng(int.from_bytes(h[:8], "little"))


def jittered(style: VolunteerStyle, rng: np.random.Generator, amount: float = 0.08) -> VolunteerStyle:
    """The style with every margin and speed scaled by a factor in [1 - amount, 1 + amount]."""
    changes = {}
    for f in ("front_reach", "front_halfwidth", "personal_front", "personal_back", "group_margin", "wall_margin",
              "front_penalty", "ring_penalty", "speed", "wobble"):
        changes[f] = getattr(style, f) * float(rng.uniform(1 - amount, 1 + amount))
    return replace(style, **changes)


# --------------------------------------------------------------------------- the social field


def social_field(scn: Scenario, style: VolunteerStyle) -> np.ndarray:
    """Cost per metre at every cell centre (``[iy, ix]``, y-up), >= 1."""
    m = scn.map
    ix, iy = np.meshgrid(np.arange(m.width), np.arange(m.height))
    xy = m.cell_to_world(np.stack([ix, iy], axis=-1))
    x, y = xy[..., 0], xy[..., 1]
    cost = np.ones((m.height, m.width))

    for p in scn.pedestrians:
        dx, dy = x - p.x, y - p.y
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        ahead = dx * c + dy * s          # along the person's facing
        left = -dx * s + dy * c
        d = np.hypot(dx, dy)
        in_wedge = (ahead > 0) & ((ahead / style.front_reach) ** 2 + (left / style.front_halfwidth) ** 2 < 1.0)
        fringe = (ahead > 0) & ((ahead / (1.4 * style.front_reach)) ** 2 + (left / (1.3 * style.front_halfwidth)) ** 2 < 1.0)
        cost += np.where(in_wedge, style.front_penalty, np.where(fringe, 0.3 * style.front_penalty, 0.0))
        ring = np.where(ahead >= 0, style.personal_front, style.personal_back)
        cost += np.where(d < ring, style.ring_penalty, 0.0)

    for g in scn.group_circles():
        cost = np.where(np.hypot(x - g.x, y - g.y) < g.radius + style.group_margin, FORBIDDEN_COST, cost)

    clearance = m.clearance
    near_wall = np.clip((style.wall_margin - clearance) / style.wall_margin, 0.0, 1.0)
    cost += style.wall_penalty * near_wall
    return cost


def field_grid(scn: Scenario, field: np.ndarray) -> CostGrid:
    """A social field (or any per-cell cost of ``scn``'s map) as a grid the planners read."""
    return CostGrid.from_values(field, scn.map.origin, scn.map.resolution)


def route(scn: Scenario, style: VolunteerStyle) -> np.ndarray:
    """The least-cost grid route over the social field (start to goal)."""
    res = astar(scn, field_grid(scn, social_field(scn, style)), connectivity=16)
    if not res.ok:
        raise RuntimeError(f"scenario {scn.id}: the volunteer found no route ({res.error})")
    return res.path


# --------------------------------------------------------------------------- driving


def _smooth(path: np.ndarray, length: float, step: float = 0.05) -> np.ndarray:
    """A Gaussian moving average along arc length, ends pinned."""
    p = resample(path, step)
    if len(p) < 5 or length <= 0:
        return p
    sigma = length / step
    k = np.arange(-int(3 * sigma), int(3 * sigma) + 1)
    w = np.exp(-0.5 * (k / sigma) ** 2)
    w /= w.sum()
    pad = len(k) // 2
    padded = np.vstack([np.repeat(p[:1], pad, 0), p, np.repeat(p[-1:], pad, 0)])
    out = np.stack([np.convolve(padded[:, j], w, mode="valid") for j in range(2)], axis=1)
    out[0], out[-1] = p[0], p[-1]
    return out


def _path_free(ws: Workspace, path: np.ndarray) -> bool:
    return all(ws.segment_free(path[k], path[k + 1]) for k in range(len(path) - 1))


def _wobble(path: np.ndarray, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """A slow lateral wander (sum of three sines along arc length), zero at both ends."""
    if amplitude <= 0 or len(path) < 3:
        return path
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    offset = np.zeros_like(s)
    for _ in range(3):
        wavelength = rng.uniform(1.2, 4.0)
        offset += rng.normal(0, 1) * np.sin(2 * np.pi * s / wavelength + rng.uniform(0, 2 * np.pi))
    offset *= amplitude / 1.7
    offset *= np.sin(np.pi * np.clip(s / max(total, 1e-9), 0, 1)) ** 0.5
    tangent = np.gradient(path, s, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return path + normal * offset[:, None]


def _speed_profile(path: np.ndarray, style: VolunteerStyle) -> np.ndarray:
    """Speed at each point: cruise, slower in curves, accelerating from 0 and braking to 0."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    heading = np.arctan2(np.diff(path[:, 1]), np.diff(path[:, 0]))
    dtheta = np.abs(wrap_angle(np.diff(heading)))
    kappa = np.zeros(len(path))
    kappa[1:-1] = dtheta / np.maximum((seg[:-1] + seg[1:]) / 2, 1e-6)
    # curvature from a 5 cm grid is noisy: average over ~0.5 m
    kappa = np.convolve(kappa, np.ones(9) / 9, mode="same")
    v = np.minimum(style.speed, np.sqrt(style.lateral_accel / np.maximum(kappa, 1e-6)))
    v = np.maximum(v, 0.12)
    v[0] = 0.0
    for i in range(1, len(v)):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * style.accel * seg[i - 1]))
    v[-1] = 0.0
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * style.accel * seg[i]))
    return v


def drive(path: np.ndarray, start_yaw: float, style: VolunteerStyle, rng: np.random.Generator) -> np.ndarray:
    """Poses [t, x, y, yaw] at 10 Hz along ``path`` (already smoothed and checked)."""
    p = resample(path, 0.02)
    v = _speed_profile(p, style)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    vm = np.maximum((v[:-1] + v[1:]) / 2, 0.03)
    t_along = np.concatenate([[0.0], np.cumsum(seg / vm)])
    heading = np.arctan2(np.diff(p[:, 1]), np.diff(p[:, 0]))
    heading = np.concatenate([heading, heading[-1:]])
    heading = np.unwrap(heading)

    # a short pause and a turn on the spot toward the route, as a person at the keys does
    pause = float(rng.uniform(0.2, 0.8))
    turn = wrap_angle(heading[0] - start_yaw)
    turn_time = abs(turn) / 1.2
    t0 = pause + turn_time
    n_total = int(math.ceil((t0 + t_along[-1]) * SAMPLE_HZ)) + 1
    t = np.arange(n_total) / SAMPLE_HZ
    poses = np.empty((n_total, 4))
    for k, tk in enumerate(t):
        if tk <= pause:
            poses[k] = (tk, p[0, 0], p[0, 1], start_yaw)
        elif tk <= t0:
            a = (tk - pause) / max(turn_time, 1e-9)
            poses[k] = (tk, p[0, 0], p[0, 1], start_yaw + a * turn)
        else:
            s = tk - t0
            poses[k] = (tk, np.interp(s, t_along, p[:, 0]), np.interp(s, t_along, p[:, 1]),
                        np.interp(s, t_along, heading) - heading[0] + start_yaw + turn)
    poses[-1, 1:3] = p[-1]
    poses[:, 3] = wrap_angle(poses[:, 3])
    return poses


# --------------------------------------------------------------------------- demonstrations


def demonstrate(scn: Scenario, style: VolunteerStyle, rng: np.random.Generator, volunteer: str) -> Demonstration:
    """One synthetic demonstration of ``scn`` in ``style``."""
    ws = Workspace.of(scn)
    raw = route(scn, style)
    driven = None
    for smooth_len, wobble in ((style.smoothing, style.wobble), (style.smoothing / 2, style.wobble / 2), (0.0, 0.0)):
        cand = _wobble(_smooth(raw, smooth_len), wobble, rng)
        cand[0], cand[-1] = raw[0], raw[-1]
        if _path_free(ws, cand):
            driven = cand
            break
    assert driven is not None  # the raw A* route itself is free
    poses = drive(driven, scn.start.yaw, style, rng)
    # round to what a logger writes (mm, ms, mrad); keeps files small and exact on re-read
    poses = np.round(poses, 3)
    demo = Demonstration(scenario=scn.id, volunteer=volunteer, source="synthetic", poses=poses)
    problems = check_demo(demo, scn)
    if problems:
        raise RuntimeError(f"scenario {scn.id}: synthetic demo invalid: {problems[0]}")
    return demo


def demo_styles(scn: Scenario, seed: int = 0, count: int | None = None) -> list[tuple[str, VolunteerStyle]]:
    """(base style name, jittered style) of each demonstration :func:`demonstrations_for` makes of ``scn``.

    The exact costs the simulated volunteers routed on, for measuring how
    close a planner can come to them (``tools/ceiling.py``).
    """
    rng = _rng_for(seed, scn.id)
    n = int(count if count is not None else rng.integers(1, 4))
    return [(STYLES[int(si)].name, jittered(STYLES[int(si)], _rng_for(seed, scn.id, "style", k)))
            for k, si in enumerate(rng.permutation(len(STYLES))[:n])]


def demonstrations_for(scn: Scenario, seed: int = 0, count: int | None = None) -> list[Demonstration]:
    """1-3 demonstrations of ``scn`` by different volunteer styles."""
    out = []
    for k, (name, style) in enumerate(demo_styles(scn, seed, count)):
        demo = demonstrate(scn, style, _rng_for(seed, scn.id, "drive", k), volunteer=f"sim-{name}")
        out.append(Demonstration(demo.scenario, demo.volunteer, demo.source, demo.poses,
                                 id=f"{scn.id}__sim-{name}"))
    return out
