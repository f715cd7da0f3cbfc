"""A volunteer's session in a real headless chromium (Playwright).

Uses Debian's /usr/bin/chromium with the flags from shared/viser-facts.md
(WebGL falls back to SwiftShader by itself). Pixel checks project world
points through the camera the browser reported to the server.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from browser_support import Projector, patch, poll, screenshot
from teleop_fixtures import CORRIDOR_GOAL, CORRIDOR_START

from app.teleop import Phase
from storage.store import Store

pytestmark = pytest.mark.browser

def behind(pose, d: float = 0.1) -> tuple[float, float]:
    """A point on the robot's body behind its centre (the white nose is in front)."""
    x, y, yaw = pose
    return x - d * math.cos(yaw), y - d * math.sin(yaw)


def is_blue(rgb) -> bool:
    return rgb[2] > rgb[0] + 60 and rgb[2] > rgb[1] + 20


def test_a_volunteer_drives_to_the_goal_and_submits(page, server, tmp_path):
    t_start = time.monotonic()
    page.goto(server.url)
    page.get_by_role("button", name="Volunteer: drive the robot").click(timeout=20_000)
    page.get_by_role("button", name="Forward").wait_for(timeout=20_000)
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()  # the "software WebGL" notice would cover the map

    app = server.apps["volunteer"]
    s = poll(lambda: app.sessions() and app.sessions()[0], 10, "the volunteer's session")
    scn = s.scenario
    # The view is fitted once the docked panel has given the canvas its final
    # size and the browser reports the fitted camera back.
    poll(lambda: s.fitted_aspect is not None and abs(s.client.camera.aspect - s.fitted_aspect) < 0.02
         and abs(s.client.camera.position[2] - 0) > 1 and abs(s.client.camera.look_at[0] - 2.5) < 1e-3
         and abs(s.client.camera.position[0] - 2.5) < 1e-3, 10, "the camera to be fitted")
    time.sleep(1.0)  # a few frames of software rendering
    proj = Projector(page, s.client.camera)

    # The map, the robot and the goal are on screen where they should be.
    img = screenshot(page, tmp_path / "start.png")
    wall = patch(img, proj(2.5, 0.04), 1)        # lower wall, 0.1 m thick
    free = patch(img, proj(1.5, 0.5))
    robot = patch(img, proj(*behind((*CORRIDOR_START, 0.0))), 2)
    goal = patch(img, proj(CORRIDOR_GOAL[0], CORRIDOR_GOAL[1] - 0.2))
    assert wall.max() < 110, f"wall pixel {wall}"
    assert free.min() > 220, f"floor pixel {free}"
    assert is_blue(robot), f"robot pixel {robot}"
    assert goal[1] > goal[0] + 25 and goal[1] > goal[2] + 25, f"goal pixel {goal}"
    assert not is_blue(patch(img, proj(CORRIDOR_GOAL[0] - 0.5, 1.0), 3))

    # Keys: click the map (not the robot) so the page has focus, then hold
    # "i" as auto-repeat would (one key-down every 50 ms).
    page.mouse.click(*proj(2.0, 0.4))
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        page.keyboard.press("i")
        time.sleep(0.03)
    poll(lambda: s.robot is not None and s.robot.x > CORRIDOR_START[0] + 0.3, 5, "the keys to drive the robot")
    assert s.phase is Phase.RECORDING

    # Then the on-screen hold button, pressed until the goal is reached.
    page.get_by_role("button", name="Forward").hover()
    page.mouse.down()
    try:
        poll(lambda: s.phase is Phase.ARRIVED, 15, "the robot to reach the goal")
    finally:
        page.mouse.up()
    page.get_by_text("You reached the goal").wait_for(timeout=10_000)
    time.sleep(1.0)

    img = screenshot(page, tmp_path / "goal.png")
    at_goal = patch(img, proj(*behind(s.robot.pose)), 2)
    assert is_blue(at_goal), f"robot pixel at the goal {at_goal}"
    assert not is_blue(patch(img, proj(*behind((*CORRIDOR_START, 0.0))), 2))  # it left the start
    path = patch(img, proj(2.0, 1.0), 1)  # the driven path, purple, under where the robot passed
    assert path[0] > path[1] + 40 and path[2] > path[1] + 40, f"path pixel {path}"

    page.get_by_role("button", name="Submit").click()
    page.get_by_text("Saved. Thank you!").wait_for(timeout=10_000)

    # The demo is in the SQLite file, as another process would read it.
    with Store(server.store.path) as other:
        demos = other.demos(volunteer=s.volunteer)
    assert len(demos) == 1 and demos[0].scenario == scn.id and demos[0].source == "teleop"
    assert math.dist(demos[0].poses[-1, 1:3], CORRIDOR_GOAL) <= scn.goal_tolerance
    assert time.monotonic() - t_start < 60


def test_dragging_the_robot_with_the_mouse_drives_it(page, server):
    page.goto(server.url)
    page.get_by_role("button", name="Volunteer: drive the robot").click(timeout=20_000)
    page.get_by_role("button", name="Forward").wait_for(timeout=20_000)
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()
    app = server.apps["volunteer"]
    s = poll(lambda: app.sessions() and app.sessions()[0], 10, "the volunteer's session")
    poll(lambda: s.fitted_aspect is not None and abs(s.client.camera.aspect - s.fitted_aspect) < 0.02
         and abs(s.client.camera.position[0] - 2.5) < 1e-3, 10, "the camera to be fitted")
    time.sleep(1.0)
    proj = Projector(page, s.client.camera)

    # Grab the robot's body (behind its nose) and pull the pointer to the goal.
    grab = behind((*CORRIDOR_START, 0.0), 0.08)
    page.mouse.move(*proj(*grab))
    page.mouse.down()
    for k in range(1, 16):
        x = grab[0] + (CORRIDOR_GOAL[0] + 0.1 - grab[0]) * k / 15
        page.mouse.move(*proj(x, CORRIDOR_START[1]), steps=2)
        time.sleep(0.05)
    page.mouse.up()
    poll(lambda: s.phase is Phase.ARRIVED, 15, "the dragged robot to reach the goal")
    # It drove there under its limits; it was never moved to the pointer.
    poses = np.array(s.poses)
    speed = np.linalg.norm(np.diff(poses[:, 1:3], axis=0), axis=1) / np.diff(poses[:, 0])
    assert speed.max() <= 0.8 * (1 + 1e-6)
    assert poses[-1, 0] > 3.0 / 0.8
