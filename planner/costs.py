"""Cost models: features -> positive node cost, and the one edge-cost rule.

A cost model maps a feature vector to a node cost ``c(p) > 0``. The planners
never call a model per node: :func:`cost_grid` evaluates it once over every
cell of a :class:`~planner.features.FeatureGrid`, and the tree search only
reads the resulting :class:`CostGrid` (bilinear between cell centres).

An edge a->b costs ``(c(a) + c(b)) / 2 * |a - b|`` (RTIRL's trapezoid rule,
:func:`edge_cost`). An edge longer than the grid step is split into equal
sub-steps of at most ``step`` and the same rule is summed over them (the
composite trapezoid rule, :func:`segment_cost`); with a constant cost ``c``
both give ``c * |a - b|``, so RRT* on path length is the constant case.

This module must not import torch: a network reaches it as any object with
``predict(features) -> np.ndarray`` (see ``training/``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from planner.features import N_FEATURES, FeatureGrid

BLOCK = 8
"""Side (cells) of the blocks of :attr:`CostGrid.block_min`."""
DEFAULT_FLOOR = 0.05
"""Added to the linear and network costs so that no edge is free: RTIRL's weights and the cost
networks are trained with it (``training.rtirl.FLOOR``, ``training.networks.COST_FLOOR``), and a
stored model without a floor of its own has it. (A bare ``LinearFeatureCost`` had 0.01 here.)"""


@runtime_checkable
class CostModel(Protocol):
    """Anything that gives a positive cost per feature vector, batched."""

    def state_cost(self, features: np.ndarray) -> np.ndarray:
        """``(N, 5)`` features -> ``(N,)`` costs, every one finite and > 0."""
        ...


class PathLength:
    """The Euclidean model of RRT, RRT* and A*: c = 1, so cost = path length."""

    def state_cost(self, features: np.ndarray) -> np.ndarray:
        return np.ones(len(features), dtype=np.float64)

    def __repr__(self) -> str:
        return "PathLength()"


class LinearFeatureCost:
    """RTIRL's cost ``c = w . f + floor`` with ``w >= 0`` summing to 1."""

    def __init__(self, weights, floor: float = DEFAULT_FLOOR):
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.shape != (N_FEATURES,):
            raise ValueError(f"weights: expected {N_FEATURES} values, got {w.shape[0]}")
        if not np.all(np.isfinite(w)) or (w < 0).any():
            raise ValueError(f"weights: must be finite and >= 0, got {w.tolist()}")
        if not math.isclose(float(w.sum()), 1.0, abs_tol=1e-6):
            raise ValueError(f"weights: must sum to 1 (RTIRL normalises them), got sum {w.sum():.6g}")
        if not floor > 0:
            raise ValueError(f"floor: must be > 0 so that no edge is free, got {floor!r}")
        self.weights = w
        self.weights.setflags(write=False)
        self.floor = float(floor)

    def state_cost(self, features: np.ndarray) -> np.ndarray:
        # einsum, not `@`: a (N, 5) x (5,) product is memory-bound anyway, and
        # BLAS would leave its worker threads spinning next to the planner
        # that runs right after (measured: ~5% slower plans on the 2-core machine).
        return np.einsum("ij,j->i", np.asarray(features, dtype=np.float64), self.weights) + self.floor

    def __repr__(self) -> str:
        return f"LinearFeatureCost({np.round(self.weights, 4).tolist()}, floor={self.floor:g})"


class NetworkCost:
    """A learned model: wraps any ``predict(features (N, 5)) -> (N,) or (N, 1)``.

    The NN-RRT* network and the GAN generator (``training/``) both make their
    output positive themselves (softplus + floor); this wrapper checks that
    promise rather than hiding a broken model behind a clamp.
    """

    def __init__(self, predictor):
        if not callable(getattr(predictor, "predict", None)):
            raise TypeError(f"NetworkCost needs an object with predict(features), got {type(predictor).__name__}")
        self.predictor = predictor

    def state_cost(self, features: np.ndarray) -> np.ndarray:
        f = np.ascontiguousarray(features, dtype=np.float32)
        out = np.asarray(self.predictor.predict(f), dtype=np.float64)
        if out.shape not in ((len(f),), (len(f), 1)):
            raise ValueError(f"predict() returned shape {out.shape} for {len(f)} feature rows; expected ({len(f)},)")
        out = out.reshape(-1)
        bad = ~(np.isfinite(out) & (out > 0))
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(
                f"predict() gave cost {out[k]!r} for features {f[k].tolist()}; a cost model must be finite "
                f"and > 0 everywhere (end the network with softplus + a floor)"
            )
        return out

    def __repr__(self) -> str:
        return f"NetworkCost({type(self.predictor).__name__})"


@dataclass(frozen=True, eq=False)
class CostGrid:
    """Node costs at the cell centres of a map (float64, ``[iy, ix]``, y-up)."""

    values: np.ndarray
    origin: tuple[float, float]
    resolution: float
    uniform: float | None = None
    """The constant cost when every cell has the same value (lets the planner skip lookups)."""

    @classmethod
    def from_values(cls, values, origin, resolution: float, uniform: float | None = None) -> CostGrid:
        """A grid over ``values`` as contiguous float64 (what the planner's numba kernels
        read), made read-only because grids are cached and shared. No copy when
        ``values`` already is such an array: that array is then frozen too."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        values.setflags(write=False)
        return cls(values, (float(origin[0]), float(origin[1])), float(resolution), uniform=uniform)

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.values.shape[0]), int(self.values.shape[1])

    def at(self, points) -> np.ndarray:
        """Bilinear cost at world points ``(N, 2)`` -> ``(N,)``, clamped at the border."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        return _bilinear_many(self.values, self.origin[0], self.origin[1], self.resolution, pts)

    @cached_property
    def block_min(self) -> np.ndarray:
        """Minimum cost over blocks of ``BLOCK`` x ``BLOCK`` cells (for :func:`segment_cost_lower_bound`)."""
        h, w = self.shape
        bh, bw = -(-h // BLOCK), -(-w // BLOCK)
        padded = np.full((bh * BLOCK, bw * BLOCK), np.inf)
        padded[:h, :w] = self.values
        out = np.ascontiguousarray(padded.reshape(bh, BLOCK, bw, BLOCK).min(axis=(1, 3)))
        out.setflags(write=False)
        return out


def cost_grid(model: CostModel, features: FeatureGrid) -> CostGrid:
    """Evaluate ``model`` once over every cell of ``features``."""
    h, w = features.shape
    c = np.asarray(model.state_cost(features.cells()), dtype=np.float64)
    if c.shape != (h * w,):
        raise ValueError(f"{model!r}.state_cost returned shape {c.shape}; expected ({h * w},)")
    bad = ~(np.isfinite(c) & (c > 0))
    if bad.any():
        raise ValueError(f"{model!r} gave {int(bad.sum())} non-positive or non-finite cell costs (e.g. {c[bad][0]!r})")
    lo, hi = float(c.min()), float(c.max())
    return CostGrid.from_values(c.reshape(h, w), features.origin, features.resolution, uniform=lo if lo == hi else None)


def uniform_cost_grid(features_or_shape, origin=(0.0, 0.0), resolution: float = 1.0, value: float = 1.0) -> CostGrid:
    """A constant cost grid (path length when ``value`` is 1) without evaluating a model."""
    if isinstance(features_or_shape, FeatureGrid):
        shape, origin, resolution = features_or_shape.shape, features_or_shape.origin, features_or_shape.resolution
    else:
        shape = tuple(features_or_shape)
    return CostGrid.from_values(np.full(shape, float(value)), origin, resolution, uniform=float(value))


# ----------------------------------------------------------------- compiled rules
# Shared by RRT*, A*, path_cost and the benchmark's OMPL objective, so every
# planner is judged by exactly the same functional.


@njit(cache=True)
def edge_cost(c_a, c_b, length):
    """The trapezoid rule: the cost of a straight piece with end costs c_a, c_b."""
    return 0.5 * (c_a + c_b) * length


@njit(cache=True)
def bilinear_cell(values, u, v):
    """Bilinear value at continuous cell coordinates (u, v) (centres at integers), clamped."""
    h, w = values.shape
    u = min(max(u, 0.0), w - 1.0)
    v = min(max(v, 0.0), h - 1.0)
    i0 = min(int(u), max(w - 2, 0))
    j0 = min(int(v), max(h - 2, 0))
    i1 = min(i0 + 1, w - 1)
    j1 = min(j0 + 1, h - 1)
    fx = u - i0
    fy = v - j0
    return (values[j0, i0] * (1.0 - fx) * (1.0 - fy) + values[j0, i1] * fx * (1.0 - fy)
            + values[j1, i0] * (1.0 - fx) * fy + values[j1, i1] * fx * fy)


@njit(cache=True)
def bilinear(values, ox, oy, res, x, y):
    """Cost at world point (x, y) from cell-centre values, clamped at the border."""
    return bilinear_cell(values, (x - ox) / res - 0.5, (y - oy) / res - 0.5)


@njit(cache=True)
def n_substeps(length, step):
    """Sub-steps of at most ``step`` for a piece of ``length`` (the 1e-9 keeps an
    exact one-cell move at one sub-step despite rounding in the coordinates)."""
    return max(1, int(math.ceil(length / step - 1e-9)))


@njit(cache=True)
def segment_cost(values, ox, oy, res, ax, ay, bx, by, step):
    """Composite trapezoid rule along a->b with ``n`` equal sub-steps of at most ``step``.

    It is :func:`edge_cost` refined: a long edge cannot jump over a
    high-cost zone that lies between its two end points. The sample points
    are stepped in cell coordinates (the map transform is affine), which
    saves two divisions per sample in the planners' innermost loop.
    """
    length = math.hypot(bx - ax, by - ay)
    n = n_substeps(length, step)
    h = length / n
    ua = (ax - ox) / res - 0.5
    va = (ay - oy) / res - 0.5
    du = ((bx - ox) / res - 0.5 - ua) / n
    dv = ((by - oy) / res - 0.5 - va) / n
    total = 0.0
    c_prev = bilinear_cell(values, ua, va)
    for k in range(1, n + 1):
        c_next = bilinear_cell(values, ua + k * du, va + k * dv)
        total += edge_cost(c_prev, c_next, h)
        c_prev = c_next
    return total


@njit(cache=True)
def segment_cost_lower_bound(block_min, ox, oy, res, ax, ay, bx, by):
    """A cheap lower bound on :func:`segment_cost` (any step): length times the
    least cell cost in the blocks under the segment's bounding box.

    Every bilinear value on the segment mixes cells in the index range
    [floor(u_min), floor(u_max) + 1] (and the same in v; one lower near the far border), and each trapezoid
    piece is at least the least value times its length. The planners use it
    to skip the exact integral for edges that cannot win.
    """
    bh, bw = block_min.shape
    u0 = (min(ax, bx) - ox) / res - 0.5
    u1 = (max(ax, bx) - ox) / res - 0.5
    v0 = (min(ay, by) - oy) / res - 0.5
    v1 = (max(ay, by) - oy) / res - 0.5
    # One extra cell on the low side covers the clamping at the far border.
    i0 = min(max(int(math.floor(u0)) - 1, 0), bw * BLOCK - 1) // BLOCK
    i1 = min(max(int(math.floor(u1)) + 1, 0), bw * BLOCK - 1) // BLOCK
    j0 = min(max(int(math.floor(v0)) - 1, 0), bh * BLOCK - 1) // BLOCK
    j1 = min(max(int(math.floor(v1)) + 1, 0), bh * BLOCK - 1) // BLOCK
    c = math.inf
    for j in range(j0, j1 + 1):
        for i in range(i0, i1 + 1):
            c = min(c, block_min[j, i])
    return c * math.hypot(bx - ax, by - ay)


@njit(cache=True)
def _polyline_cost(values, ox, oy, res, path, step):
    total = 0.0
    for k in range(path.shape[0] - 1):
        total += segment_cost(values, ox, oy, res, path[k, 0], path[k, 1], path[k + 1, 0], path[k + 1, 1], step)
    return total


@njit(cache=True)
def _bilinear_many(values, ox, oy, res, pts):
    out = np.empty(pts.shape[0])
    for k in range(pts.shape[0]):
        out[k] = bilinear(values, ox, oy, res, pts[k, 0], pts[k, 1])
    return out


def path_cost(grid: CostGrid, path, step: float | None = None) -> float:
    """The cost of a polyline under ``grid``: composite trapezoid per segment.

    ``step`` (default one cell) bounds the sub-step length. Every planner's
    own edge costs use this same rule at one cell, so a planner's reported
    cost equals ``path_cost(grid, result.path)`` and paths of different
    planners (and demonstrations) are compared under one functional.
    """
    xy = np.ascontiguousarray(np.asarray(path, dtype=np.float64).reshape(-1, 2))
    step = grid.resolution if step is None else float(step)
    if not step > 0:
        raise ValueError(f"step must be > 0, got {step!r}")
    if len(xy) < 2:
        return 0.0
    return float(_polyline_cost(grid.values, grid.origin[0], grid.origin[1], grid.resolution, xy, step))
