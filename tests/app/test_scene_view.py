"""What the map views share (app/scene_view.py): the camera fit and the robot's marker."""

from __future__ import annotations

import contextlib
import math
from types import SimpleNamespace

import numpy as np
import pytest

from app.scene_view import CAMERA_FOV, FIT_MARGIN, ROBOT_NOSE, fit_camera
from planner.scenario import ROBOT_RADIUS


def fitted(aspect: float, bounds=(0.0, 0.0, 16.2, 12.9)):
    """(camera, visible height, visible width) after fit_camera on a canvas of ``aspect``."""
    cam = SimpleNamespace(aspect=aspect)
    client = SimpleNamespace(camera=cam, atomic=contextlib.nullcontext)
    assert fit_camera(client, bounds, rechecks=()) == aspect
    visible_h = 2.0 * cam.position[2] * math.tan(CAMERA_FOV / 2.0)
    return cam, visible_h, visible_h * aspect


@pytest.mark.parametrize("aspect", [1.6, 2.2, 1.1])
def test_a_landscape_canvas_shows_the_whole_map_centred(aspect):
    cam, h, w = fitted(aspect)
    assert cam.up_direction == (0.0, 1.0, 0.0)
    assert cam.position[:2] == cam.look_at[:2] == (8.1, 6.45)  # straight down on the centre
    assert h >= 12.9 and w >= 16.2 and (h == pytest.approx(12.9 * FIT_MARGIN) or w == pytest.approx(16.2 * FIT_MARGIN))


@pytest.mark.parametrize("aspect", [390 / 844, 0.75])
def test_a_portrait_canvas_shows_the_map_at_its_top_clear_of_a_phones_control_sheet(aspect):
    """viser's phone layout lays the controls over the lower part of the canvas
    (up to 60% of it); the map, fitted to the width, sits at the top."""
    cam, h, w = fitted(aspect)
    assert w == pytest.approx(16.2 * FIT_MARGIN)
    assert cam.position[0] == cam.look_at[0] == 8.1 and cam.position[1] == cam.look_at[1]
    top, bottom = cam.position[1] + h / 2, cam.position[1] - h / 2
    assert 12.9 < top < 12.9 + 0.05 * 12.9  # the map's upper edge just below the canvas's
    assert bottom < 0.0                     # and the spare room all below it
    if aspect < 0.5:                        # a phone: the whole map in the top 40%
        assert (top - 0.0) / h <= 0.4


def test_the_robots_nose_is_a_slender_wedge_from_the_centre_to_the_rim():
    """A wedge about as wide as long reads as pointing 120 degrees off (an
    equilateral triangle looks the same turned by 120): the first nose,
    0.17 m long and 0.18 m wide, showed a heading of 30 degrees as straight down."""
    xs, ys = ROBOT_NOSE[:, 0], ROBOT_NOSE[:, 1]
    tip = ROBOT_NOSE[np.argmax(xs)]
    assert tip[1] == 0.0 and ROBOT_RADIUS - 0.03 <= tip[0] <= ROBOT_RADIUS  # pointing +x, ending at the rim
    assert (xs.max() - xs.min()) >= 1.8 * (ys.max() - ys.min())
    assert xs.min() > -0.05  # nothing of it far behind the centre, where the body is grabbed to drag it


def test_the_keep_out_ring_stands_out_from_the_floor():
    """WCAG 2.2 asks 3:1 for the graphics needed to understand a picture: the ring marks how near
    the robot may come to a person, and it had 2.6:1 on the floor (an accessibility pass)."""
    from browser_support import contrast_ratio

    from app.scene_view import COLORS

    assert contrast_ratio(COLORS["keep_out"], COLORS["free"]) >= 3.0
