"""What every planner returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STATUS_OK = "ok"
STATUS_NO_PATH = "no_path"


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned path with its cost, the search tree for drawing, and statistics.

    "No path" is a status, not an exception: ``path`` is then empty
    (shape ``(0, 2)``), ``cost`` is ``inf`` and ``error`` says why.
    """

    path: np.ndarray
    """``(N, 2)`` world points from the start to the goal."""
    cost: float
    """Cost of ``path`` under the planner's own cost grid (path length for c = 1)."""
    status: str
    iterations: int
    """Samples drawn (RRT family) or cells expanded (A*)."""
    nodes: int
    """Tree nodes (RRT family) or cells reached (A*)."""
    time_s: float
    """Planning time, excluding feature and cost grid evaluation."""
    tree_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """``(M, 2)`` tree node coordinates (empty for A*)."""
    tree_parent: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))
    """``(M,)`` parent index of each node, -1 at the root."""
    planner: str = ""
    error: str | None = None
    warning: str | None = None
    """Said of a plan that may be worse than its budget promises (RRT* stopped short of its nodes)."""

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def length(self) -> float:
        if len(self.path) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum())
