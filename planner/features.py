"""The five navigation features of ``docs/design.md``, as grids per scenario.

``FeatureParams.group_space`` (off) is a variant of f3 that also covers a
conversation group's space; it was measured and not adopted
(docs/results.md, "Group space"). Stored models record the definitions
they were trained on (``feature_params_dict``), so a change of any
constant here makes old models refuse to load instead of reading other
numbers.

Every feature is a function of position only (the people stand still), so
the whole map is computed once, with array expressions over all cells and
all people at the same time, and the planners look points up by bilinear
interpolation instead of recomputing features per tree node.

Feature order (the column order everywhere in the project):

====  ========  =====================================================
0     f1 goal   ``min(|goal - p| / D, 1)``, D the map diagonal
1     f2 obst.  ``s / (d + s)``, d = distance to obstacle - robot radius
2     f3 front  half-Gaussian in front of each person, or a conversation
              group's space (max over people and groups)
3     f4 back   half-Gaussian behind each person
4     f5 right  half-Gaussian to each person's right
====  ========  =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.scenario import ROBOT_RADIUS, Scenario

FEATURE_NAMES = ("goal", "obstacle", "front", "back", "right")
N_FEATURES = len(FEATURE_NAMES)


@dataclass(frozen=True)
class FeatureParams:
    """Every constant of the feature definitions, in one place.

    The sigmas are those of the public RTIRL feature set (robotics-upo
    navigation_features, "featureset 1"): ``*_sx`` along the half-Gaussian's
    own axis (the side of the person it covers), ``*_sy`` across it.
    """

    obstacle_scale: float = 0.2
    """s in f2 = s / (d + s): f2 is 1/2 at s metres from the inflated obstacle."""
    front_sx: float = 1.2
    front_sy: float = 0.8
    back_sx: float = 0.8
    back_sy: float = 0.8
    right_sx: float = 0.8
    right_sy: float = 0.32
    group_space: bool = False
    """Also count a conversation group's space as "front" (see ``group_space``).
    Off: tried on 2026-12-13 and not adopted (docs/results.md, "Group space")."""
    group_s: float = 0.8
    """How fast the group's space fades outside the circle of its members (m)."""

    def __post_init__(self):
        for name in ("obstacle_scale", "front_sx", "front_sy", "back_sx", "back_sy", "right_sx", "right_sy",
                     "group_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FeatureParams.{name} must be positive, got {getattr(self, name)!r}")


DEFAULT_FEATURE_PARAMS = FeatureParams()

LEGACY_FEATURE_PARAMS = FeatureParams(obstacle_scale=0.2, front_sx=1.2, front_sy=0.8, back_sx=0.8, back_sy=0.8,
                                      right_sx=0.8, right_sy=0.32, group_space=False, group_s=0.8)
"""The definitions models stored before 2026-12-13 were trained on (they
carry no ``feature_params``): design.md's, spelled out so that a later change
of a default does not change what those models are taken to mean."""


def feature_params_dict(params: FeatureParams = DEFAULT_FEATURE_PARAMS) -> dict:
    """The definitions as a JSON-able dict (what a stored model records)."""
    return dict(params.__dict__)


def feature_params_mismatch(stored: dict | None) -> dict[str, tuple]:
    """``{field: (stored value, current value)}`` where a model's recorded
    feature definitions differ from the ones this code computes (empty when
    they agree). ``None`` stands for a model stored before they were recorded."""
    base = feature_params_dict(LEGACY_FEATURE_PARAMS)
    if stored is not None:
        base.update(stored)
    now = feature_params_dict()
    return {k: (base.get(k), v) for k, v in now.items() if base.get(k) != v}


@dataclass(frozen=True, eq=False)
class FeatureGrid:
    """Five feature grids ``data[k, iy, ix]`` (float32, y-up) plus the map transform.

    Cell ``[iy, ix]`` is the value at the cell centre
    ``(ox + (ix + 0.5) * res, oy + (iy + 0.5) * res)``, as in
    :class:`planner.scenario.GridMap`.
    """

    data: np.ndarray
    origin: tuple[float, float]
    resolution: float

    def __post_init__(self):
        if self.data.ndim != 3 or self.data.shape[0] != N_FEATURES:
            raise ValueError(f"FeatureGrid.data must have shape (5, H, W), got {self.data.shape}")

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of each grid."""
        return int(self.data.shape[1]), int(self.data.shape[2])

    def at(self, points) -> np.ndarray:
        """Bilinear feature values ``(N, 5)`` at world points ``(N, 2)``.

        Points beyond the outermost cell centres take the edge values
        (coordinates are clamped), so a lookup never fails near the border.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        h, w = self.shape
        ix0, iy0, fx, fy = _bilinear_weights(pts, self.origin, self.resolution, h, w)
        ix1 = np.minimum(ix0 + 1, w - 1)
        iy1 = np.minimum(iy0 + 1, h - 1)
        d = self.data
        out = (
            d[:, iy0, ix0] * ((1 - fx) * (1 - fy))
            + d[:, iy0, ix1] * (fx * (1 - fy))
            + d[:, iy1, ix0] * ((1 - fx) * fy)
            + d[:, iy1, ix1] * (fx * fy)
        )
        return out.T.astype(np.float64)

    def cells(self) -> np.ndarray:
        """All cells as a ``(H * W, 5)`` feature matrix (row-major over [iy, ix])."""
        return self.data.reshape(N_FEATURES, -1).T


def _bilinear_weights(pts: np.ndarray, origin, res: float, h: int, w: int):
    """Lower-left cell index and fractional offsets for bilinear lookups."""
    u = np.clip((pts[:, 0] - origin[0]) / res - 0.5, 0.0, w - 1)
    v = np.clip((pts[:, 1] - origin[1]) / res - 0.5, 0.0, h - 1)
    ix0 = np.minimum(np.floor(u).astype(np.int64), max(w - 2, 0))
    iy0 = np.minimum(np.floor(v).astype(np.int64), max(h - 2, 0))
    return ix0, iy0, u - ix0, v - iy0


def group_space(scenario: Scenario, px: np.ndarray, py: np.ndarray, s: float) -> np.ndarray:
    """1 inside the circle a conversation group stands on, fading as a
    Gaussian of the distance beyond it (max over groups; 0 without groups).

    In Kendon's F-formation the o-space, the circle the members face, is
    where their transactional segments (what f3 measures for one person)
    overlap, and the ring they stand on belongs to the group as a whole:
    people walk round a group, not between or just behind its members. The
    max of the members' own half-Gaussians cannot say that (behind a member
    it is 0, as behind a lone person), so the group's space is added to f3.
    The circle: :meth:`planner.scenario.Scenario.group_circles`.
    """
    out = np.zeros(np.broadcast_shapes(px.shape, py.shape))
    for g in scenario.group_circles():
        beyond = np.maximum(np.hypot(px - g.x, py - g.y) - g.radius, 0.0)
        out = np.maximum(out, np.exp(-(beyond**2) / (2 * s**2)))
    return out


def compute_features(scenario: Scenario, params: FeatureParams = DEFAULT_FEATURE_PARAMS) -> FeatureGrid:
    """The five feature grids of ``scenario`` in one pass over the map."""
    m = scenario.map
    h, w = m.height, m.width
    ox, oy = m.origin[0], m.origin[1]
    xs = ox + (np.arange(w) + 0.5) * m.resolution
    ys = oy + (np.arange(h) + 0.5) * m.resolution
    px, py = xs[None, :], ys[:, None]  # broadcast to (H, W)

    data = np.zeros((N_FEATURES, h, w), dtype=np.float64)
    gx, gy = scenario.goal.x, scenario.goal.y
    data[0] = np.minimum(np.hypot(px - gx, py - gy) / m.diagonal_m, 1.0)

    # clearance is inf on a map without obstacles, which gives f2 = 0 there.
    d = np.maximum(m.clearance.astype(np.float64) - ROBOT_RADIUS, 0.0)
    s = params.obstacle_scale
    data[1] = np.minimum(s / (d + s), 1.0)

    peds = scenario.pedestrian_array
    # Person frame: x' along the facing direction, y' to the person's left. Each feature is the
    # max over people, kept as a running max one person at a time: (P, H, W) arrays at once
    # took about 47 bytes per cell per person (2.3 GB for 10 people on a 100 m map at 0.05 m).
    cos, sin = np.cos(peds[:, 2]), np.sin(peds[:, 2])
    for k, (x0, y0, _) in enumerate(peds):
        c, sn = cos[k], sin[k]
        dx = px - x0
        dy = py - y0
        xf = dx * c + dy * sn
        yf = -dx * sn + dy * c
        # front: the person's own frame, x' >= 0.
        front = np.exp(-(xf**2 / (2 * params.front_sx**2) + yf**2 / (2 * params.front_sy**2)))
        np.maximum(data[2], np.where(xf >= 0, front, 0.0), out=data[2])
        # back: the frame turned by pi, so x'' = -x', y'' = -y'; only x'' > 0.
        back = np.exp(-(xf**2 / (2 * params.back_sx**2) + yf**2 / (2 * params.back_sy**2)))
        np.maximum(data[3], np.where(-xf > 0, back, 0.0), out=data[3])
        # right: the frame turned by -pi/2, so x'' = -y' (towards the right)
        # and y'' = x'; only x'' > 0.
        right = np.exp(-(yf**2 / (2 * params.right_sx**2) + xf**2 / (2 * params.right_sy**2)))
        np.maximum(data[4], np.where(-yf > 0, right, 0.0), out=data[4])
    if len(peds) and params.group_space:
        data[2] = np.maximum(data[2], group_space(scenario, px, py, params.group_s))

    out = data.astype(np.float32)
    out.setflags(write=False)
    return FeatureGrid(out, (float(ox), float(oy)), float(m.resolution))
