"""Loss-augmented planning: plans that training has to beat by a margin.

Max-margin planning (Ratliff, Bagnell and Zinkevich, 2006) asks of a learned
cost not only that the demonstration be the cheapest path but that it be
cheaper than every other path by a margin that grows with how far that path
strays from the demonstration. In a planning loop this becomes a change of
what the trainer plans with: during training the planner searches a cost
grid on which cells away from the demonstrations are made cheaper,

    c_aug(x) = c(x) * (1 - margin * l(x)),  l(x) = min(d(x, demos) / reach, 1),

d the distance from the cell to the nearest demonstration of the scenario.
The planned path the RTIRL signal then compares the demonstration with is the
*most violating* one: a path that only wins because of the discount is still
pushed up. Without it, a scene whose demonstration is cheapest by a hair
stops contributing to the update, and the next step elsewhere can tip it
over; with it the learned cost keeps a relative margin of about ``margin`` on
the stretches where the classes differ.

The product form keeps the cost positive and, because the planner only
sees cost ratios, makes ``margin`` a relative margin whatever the cost's
scale. Only training scenarios are augmented (their demonstrations are the
training data); evaluation and the app plan on the plain cost.
"""

from __future__ import annotations

import cv2
import numpy as np

from planner.costs import CostGrid
from planner.scenario import Scenario


def demo_distance(scn: Scenario, demo_paths) -> np.ndarray:
    """Distance (m) from every cell centre (``[iy, ix]``, y-up) to the nearest demonstration polyline."""
    m = scn.map
    mask = np.full((m.height, m.width), 255, np.uint8)
    for xy in demo_paths:
        ij = np.rint(m.world_to_cell(np.asarray(xy, dtype=np.float64))).astype(np.int32)
        cv2.polylines(mask, [ij.reshape(-1, 1, 2)], isClosed=False, color=0, thickness=1)
    return cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64) * m.resolution


def augment(grid: CostGrid, distance: np.ndarray, margin: float, reach: float) -> CostGrid:
    """``grid`` discounted by up to ``margin`` (a share) away from the demonstrations."""
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"margin: must be in [0, 1), got {margin}")
    if reach <= 0:
        raise ValueError(f"margin_reach: must be positive, got {reach}")
    if distance.shape != grid.values.shape:
        raise ValueError(f"distance grid {distance.shape} does not match the cost grid {grid.values.shape}")
    return CostGrid.from_values(grid.values * (1.0 - margin * np.minimum(distance / reach, 1.0)),
                                grid.origin, grid.resolution)
