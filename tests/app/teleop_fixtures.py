"""A short corridor dataset for the web app's tests and the load benchmark.

The corridor is 5 x 2 m at 0.05 m per pixel with 0.1 m walls all round;
start and goal lie 3 m apart on its centre line, so a drive takes about
4 s. Scenarios are written through storage.formats, exactly as a
researcher's dataset folder would be.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planner.scenario import GridMap, Pedestrian, Pose, Scenario
from storage.formats import write_dataset

CORRIDOR_START = (1.0, 1.0)
CORRIDOR_GOAL = (4.0, 1.0)
WALL = 0.1
"""Wall thickness (m): the free corridor spans 0.1 < x < 4.9, 0.1 < y < 1.9."""


def corridor_map() -> GridMap:
    img = np.full((40, 100), 254, np.uint8)
    img[:2, :] = img[-2:, :] = 0
    img[:, :2] = img[:, -2:] = 0
    return GridMap(name="corridor", image=img, resolution=0.05)


def corridor_scenarios(n: int = 2) -> list[Scenario]:
    gm = corridor_map()
    people = [
        # One person by the upper wall, looking across the corridor.
        (Pedestrian(2.5, 1.6, -math.pi / 2),),
        # Two people talking, facing each other.
        (Pedestrian(2.1, 1.6, 0.0, group=1), Pedestrian(2.8, 1.6, math.pi, group=1)),
        # One person by the lower wall.
        (Pedestrian(3.0, 0.45, math.pi / 2),),
    ]
    return [
        Scenario(id=f"corridor_{'abc'[k]}", map=gm, start=Pose(*CORRIDOR_START, 0.0), goal=Pose(*CORRIDOR_GOAL),
                 pedestrians=people[k], split="train")
        for k in range(n)
    ]


def write_corridor_dataset(root: Path, n: int = 2) -> Path:
    write_dataset(root, corridor_scenarios(n), [])
    return root


def visible_width(c, aspect: float) -> float:
    """How wide a strip of the ground the top-down camera the server set last on test client ``c``
    shows on a canvas of ``aspect``."""
    from app.scene_view import CAMERA_FOV

    return 2 * c.camera["Position"]["position"][2] * math.tan(CAMERA_FOV / 2) * aspect


# Fixtures live here rather than in a tests/app/conftest.py: other test
# folders import the top-level tests/conftest.py as the module "conftest",
# and a second conftest.py would shadow it. Test modules import these.


@pytest.fixture
def corridor_dataset(tmp_path) -> Path:
    return write_corridor_dataset(tmp_path / "dataset")


@pytest.fixture
def server(tmp_path, corridor_dataset):
    from app.server import GanrrtServer

    srv = GanrrtServer(tmp_path / "app.db", host="127.0.0.1", port=0, bundled=corridor_dataset, verbose=False)
    yield srv
    srv.close()
