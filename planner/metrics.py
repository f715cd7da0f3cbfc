"""The paper's metrics (Section IV) and the social-navigation extras.

Used alike by evaluation, training and the app. Every path is resampled
every 0.1 m of arc length first (``RESAMPLE_STEP``), as ``design.md`` fixes,
so numbers from different planners and from demonstrations compare.

Definitions (design.md, "Metrics"):

* homotopy: two paths with the same start and goal are in the same class
  iff the loop "a, then b backwards" winds zero times around every obstacle
  (one point inside each connected obstacle component that does not touch
  the map border) and every pedestrian centre;
* dissimilarity: the paper's trapezoid sum of point-to-polyline distances
  divided by the number of segments of the planned path, and the mean
  separation (the same sum divided by the planned path's length);
* feature counts F(z) and the feature difference F_fd;
* length, minimum distance to a pedestrian, and the share of length inside
  the intimate (< 0.45 m) and personal (0.45-1.2 m) zones, on the path
  itself (its vertices kept), not on the resampling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from planner.poses import wrap_angle
from planner.scenario import GridMap, Scenario

RESAMPLE_STEP = 0.1
INTIMATE_ZONE = 0.45
PERSONAL_ZONE = 1.2


# ----------------------------------------------------------------- resampling


def path_length(path) -> float:
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def resample(path, step: float = RESAMPLE_STEP) -> np.ndarray:
    """Points every ``step`` metres of arc length, first and last point kept.

    Repeated points are dropped first (a robot standing still).
    """
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-12])
    p = p[keep]
    if len(p) < 2:
        return p[:1].copy()
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    total = s[-1]
    n = max(1, int(np.ceil(total / step - 1e-9)))
    t = np.linspace(0.0, total, n + 1)
    return np.stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])], axis=1)


def densify(path, step: float = RESAMPLE_STEP) -> np.ndarray:
    """The path itself, every vertex kept, each segment cut into equal pieces
    of at most ``step``: the same polyline, sampled finely enough for zone shares.

    Unlike :func:`resample` (points at equal arc length, which cut every corner
    they straddle), lengths and distances measured on it are the path's own.
    """
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    pieces = np.maximum(1, np.ceil(seg / step - 1e-9).astype(int))
    parts = [p[i] + (p[i + 1] - p[i]) * (np.arange(k)[:, None] / k) for i, k in enumerate(pieces)]
    return np.concatenate([*parts, p[-1:]])


def join_endpoints(path, start, goal) -> np.ndarray:
    """The path with the exact start prepended and the exact goal appended
    (paths end anywhere inside the goal tolerance)."""
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    parts = []
    if np.hypot(*(p[0] - start)) > 1e-9:
        parts.append(np.asarray(start, dtype=np.float64).reshape(1, 2))
    parts.append(p)
    if np.hypot(*(p[-1] - goal)) > 1e-9:
        parts.append(np.asarray(goal, dtype=np.float64).reshape(1, 2))
    return np.concatenate(parts, axis=0)


# ----------------------------------------------------------------- homotopy


def obstacle_representatives(grid_map: GridMap) -> np.ndarray:
    """One world point inside every obstacle component that can be encircled.

    The point is the component's cell deepest inside it (largest distance to
    free space), which lies inside the component even when the centroid
    does not (a U-shaped counter, an L-shaped wall). Components touching the
    map border are left out: a loop inside the map cannot wind around them.
    """
    return _obstacle_representatives(grid_map)


def _obstacle_representatives(grid_map: GridMap) -> np.ndarray:
    key = id(grid_map)
    hit = _REP_CACHE.get(key)
    if hit is not None and hit[0] is grid_map:
        return hit[1]
    occ = grid_map.occupied.astype(np.uint8)
    n, labels = cv2.connectedComponents(occ, connectivity=8)
    depth = cv2.distanceTransform(occ, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    border = np.zeros_like(occ, dtype=bool)
    border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
    border_labels = set(np.unique(labels[border & (occ > 0)]).tolist())
    pts = []
    flat_labels = labels.ravel()
    flat_depth = depth.ravel()
    order = np.argsort(-flat_depth, kind="stable")
    seen = set(border_labels) | {0}
    for idx in order:
        lab = int(flat_labels[idx])
        if lab in seen:
            continue
        seen.add(lab)
        iy, ix = divmod(int(idx), occ.shape[1])
        pts.append(grid_map.cell_to_world([ix, iy]))
        if len(seen) == n:
            break
    out = np.array(pts, dtype=np.float64).reshape(-1, 2)
    _REP_CACHE[key] = (grid_map, out)
    return out


_REP_CACHE: dict[int, tuple[GridMap, np.ndarray]] = {}


def winding_numbers(loop: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Winding number of the closed polygon ``loop`` around each point (undefined, and whatever
    the rounding gives, for a point on the loop)."""
    loop = np.asarray(loop, dtype=np.float64)
    if not np.allclose(loop[0], loop[-1]):
        loop = np.vstack([loop, loop[:1]])
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    d = loop[None, :, :] - points[:, None, :]  # (P, L, 2)
    ang = np.arctan2(d[..., 1], d[..., 0])
    dang = np.diff(ang, axis=1)
    dang = wrap_angle(dang)
    return np.rint(dang.sum(axis=1) / (2 * np.pi)).astype(np.int64)


ON_PATH = 1e-6
"""An anchor nearer than this (m) to a path lies on it: that path has no side of it."""


def homotopy_anchors(scn: Scenario) -> np.ndarray:
    """Obstacle representatives and pedestrian centres, one row each."""
    peds = scn.pedestrian_array[:, :2] if scn.pedestrians else np.zeros((0, 2))
    return np.vstack([obstacle_representatives(scn.map), peds])


def homotopy_signature(path, scn: Scenario, reference=None) -> np.ndarray:
    """Winding numbers of (path, then reference backwards) around every anchor.

    With no reference the straight start-goal segment is used, so two paths
    are in the same class iff their signatures are equal.
    """
    start, goal = np.array(scn.start.xy), np.array(scn.goal.xy)
    a = join_endpoints(path, start, goal)
    b = join_endpoints(reference, start, goal) if reference is not None else np.vstack([start, goal])
    return _signature(a, b, homotopy_anchors(scn))


def _signature(a: np.ndarray, b: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Winding numbers round ``anchors`` of the loop out along ``a`` and back along ``b``."""
    return winding_numbers(np.vstack([a, b[::-1][1:]]), anchors)


def same_homotopy(path_a, path_b, scn: Scenario) -> bool:
    """Whether two paths from the scenario's start to its goal are in one class.

    An anchor that lies on either path (an imported demonstration may run through a pedestrian's
    centre) tells nothing: the loop's winding number round it is rounding, and it depended on
    which path came first. Such anchors are left out, so the answer does not.
    """
    start, goal = np.array(scn.start.xy), np.array(scn.goal.xy)
    a, b = join_endpoints(path_a, start, goal), join_endpoints(path_b, start, goal)
    anchors = homotopy_anchors(scn)
    sig = _signature(a, b, anchors)
    if len(anchors):
        sig = sig[(point_to_polyline(anchors, a) >= ON_PATH) & (point_to_polyline(anchors, b) >= ON_PATH)]
    return bool(np.all(sig == 0))


# ----------------------------------------------------------------- distances


def point_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each point to the polyline (segments, not only vertices)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    poly = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
    if len(poly) == 1:
        return np.linalg.norm(points - poly[0], axis=1)
    a = poly[:-1][None, :, :]
    ab = (poly[1:] - poly[:-1])[None, :, :]
    ap = points[:, None, :] - a
    denom = np.maximum((ab**2).sum(-1), 1e-18)
    t = np.clip((ap * ab).sum(-1) / denom, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.sqrt(((points[:, None, :] - closest) ** 2).sum(-1)).min(axis=1)


@dataclass(frozen=True)
class Dissimilarity:
    dissimilarity: float
    """The paper's value: trapezoid area between the paths / number of segments."""
    mean_separation: float
    """The same area divided by the planned path's length (metres)."""


def dissimilarity(z1, z2, step: float = RESAMPLE_STEP) -> Dissimilarity:
    """z1 the planned path, z2 the demonstration; both resampled every ``step``."""
    p = resample(z1, step)
    q = resample(z2, step)
    if len(p) < 2 or len(q) == 0:
        # no segment to average over: undefined, not "identical" (0)
        return Dissimilarity(math.nan, math.nan)
    d = point_to_polyline(p, q)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    area = float(((d[:-1] + d[1:]) * seg / 2.0).sum())
    return Dissimilarity(area / len(seg), area / float(seg.sum()))


# ----------------------------------------------------------------- features


def feature_counts(path, feature_grid, step: float = RESAMPLE_STEP) -> np.ndarray:
    """F(z): the trapezoid integral of the five features along the path.

    ``feature_grid.at(points (N, 2)) -> (N, 5)`` looks the features up.
    """
    p = resample(path, step)
    if len(p) < 2:
        return np.zeros(5)
    f = np.asarray(feature_grid.at(p), dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return (((f[:-1] + f[1:]) / 2.0) * seg[:, None]).sum(axis=0)


def feature_abs_difference(f_plan, demo_counts) -> float:
    """sum_j |F_j(demo) - F_j(plan)| of one planned path, the mean over its scenario's
    demonstrations (``demo_counts``: one 5-vector of ``feature_counts`` each). F_fd is this over 5,
    the mean over the plans (design.md); the evaluation, the trainers' logs and Compare all take it
    from here."""
    f_plan = np.asarray(f_plan, dtype=np.float64)
    return float(np.mean([np.abs(np.asarray(fd) - f_plan).sum() for fd in demo_counts]))


# ----------------------------------------------------------------- social extras


@dataclass(frozen=True)
class SocialMetrics:
    length: float
    min_pedestrian_distance: float
    intimate_share: float
    personal_share: float


def social_metrics(path, scn: Scenario, step: float = RESAMPLE_STEP) -> SocialMetrics:
    """Length, closest approach to any person, and the share of the path's length
    whose segment midpoints lie in someone's intimate or personal zone.

    Measured on the path itself (:func:`densify`), not on the 0.1 m resampling
    of the similarity metrics: that cuts corners, which shortened A*'s and RRT's
    many-cornered paths by about 1.6% and could put a corner's closest approach
    a centimetre further out."""
    p = densify(path, step)
    length = path_length(p)
    if not scn.pedestrians or len(p) == 0:
        return SocialMetrics(length, float("inf"), 0.0, 0.0)
    peds = scn.pedestrian_array[:, :2]
    dmin_pts = np.linalg.norm(p[:, None, :] - peds[None, :, :], axis=-1).min(axis=1)
    if len(p) < 2:  # a robot that stays where it is: still this far from the people
        return SocialMetrics(length, float(dmin_pts.min()), 0.0, 0.0)
    mid = (p[:-1] + p[1:]) / 2.0
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    dmid = np.linalg.norm(mid[:, None, :] - peds[None, :, :], axis=-1).min(axis=1)
    # closest approach along segments, not only at samples
    dseg = min(float(point_to_polyline(peds[i : i + 1], p)[0]) for i in range(len(peds)))
    intimate = float(seg[dmid < INTIMATE_ZONE].sum()) / length if length > 0 else 0.0
    personal = float(seg[(dmid >= INTIMATE_ZONE) & (dmid < PERSONAL_ZONE)].sum()) / length if length > 0 else 0.0
    return SocialMetrics(length, min(float(dmin_pts.min()), dseg), intimate, personal)

