"""A volunteer's session in a real headless chromium (Playwright).

Uses Debian's /usr/bin/chromium with the flags from shared/viser-facts.md
(WebGL falls back to SwiftShader by itself). Pixel checks project world
points through the camera the browser reported to the server.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
from browser_support import APPEAR_MS, Projector, contrast_ratio, css_rgb, patch, poll, screenshot
from teleop_fixtures import CORRIDOR_GOAL, CORRIDOR_START

from app.scene_view import COLORS, camera_tilted
from app.teleop import Phase
from storage.store import Store

pytestmark = pytest.mark.browser

def behind(pose, d: float = 0.1) -> tuple[float, float]:
    """A point on the robot's body behind its centre (the white nose is in front)."""
    x, y, yaw = pose
    return x - d * math.cos(yaw), y - d * math.sin(yaw)


def is_blue(rgb) -> bool:
    return rgb[2] > rgb[0] + 60 and rgb[2] > rgb[1] + 20


def open_as_volunteer(page, server, viewport=None):
    """The volunteer's page, its session, and the projection once the view is fitted."""
    if viewport:
        page.set_viewport_size(viewport)
    page.goto(server.url)
    page.get_by_role("button", name="Volunteer: drive the robot").click(timeout=APPEAR_MS)
    page.get_by_role("button", name="Forward").wait_for(timeout=APPEAR_MS)
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()
    app = server.apps["volunteer"]
    s = poll(lambda: app.sessions() and app.sessions()[0], 10, "the volunteer's session")
    poll(lambda: s.fitted_aspect is not None and abs(s.client.camera.aspect - s.fitted_aspect) < 0.02
         and abs(s.client.camera.position[0] - 2.5) < 1e-3, 10, "the camera to be fitted")
    time.sleep(1.0)
    return s, Projector(page, s.client.camera)


def hold_key_until(page, key: str, done, what: str, timeout: float = 10.0) -> None:
    """Press ``key`` as a held key's auto-repeat does (a key-down every 30 ms) until ``done()``."""
    end = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < end, f"timed out after {timeout} s waiting for {what}"
        page.keyboard.press(key)
        time.sleep(0.03)


def test_a_volunteer_drives_to_the_goal_and_submits(page, server, tmp_path):
    page.goto(server.url)
    page.get_by_role("button", name="Volunteer: drive the robot").click(timeout=APPEAR_MS)
    page.get_by_role("button", name="Forward").wait_for(timeout=APPEAR_MS)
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
    # the robot and the people in the palette's own colours: drawn in the "standard" material the
    # robot's blue came out (123, 168, 243) and the people's orange a pale (253, 183, 85)
    p = scn.pedestrians[0]  # on a shoulder: beside the centre, across where they look
    person = patch(img, proj(p.x - 0.17 * math.sin(p.yaw), p.y + 0.17 * math.cos(p.yaw)), 1)
    assert np.abs(robot - COLORS["robot"]).max() < 30, f"robot pixel {robot}, palette {COLORS['robot']}"
    assert np.abs(person - COLORS["person"]).max() < 30, f"person pixel {person}, palette {COLORS['person']}"
    # where the goal ends stands out from the floor (WCAG's 3:1 for graphics): the disc alone had 1.8:1
    u, v = proj(CORRIDOR_GOAL[0], CORRIDOR_GOAL[1] - scn.goal_tolerance)
    rim = min((img[v + dv, u] for dv in range(-4, 5)), key=lambda px: int(px.sum()))
    assert contrast_ratio(rim, free) >= 3.0, f"goal rim {rim} on floor {free}"
    assert not is_blue(patch(img, proj(CORRIDOR_GOAL[0] - 0.5, 1.0), 3))

    # Keys: click the map (not the robot) so the page has focus, then hold
    # "i" as auto-repeat would (a key-down every 30-50 ms) until the robot has
    # gone 0.3 m: a second of it was not always enough on a loaded machine.
    page.mouse.click(*proj(2.0, 0.4))
    hold_key_until(page, "i", lambda: s.robot is not None and s.robot.x > CORRIDOR_START[0] + 0.3,
                   "the keys to drive the robot 0.3 m")
    assert s.phase is Phase.RECORDING

    # Then the on-screen hold button, pressed until the goal is reached.
    page.get_by_role("button", name="Forward").hover()
    page.mouse.down()
    try:
        poll(lambda: s.phase is Phase.ARRIVED, 30, "the robot to reach the goal")
    finally:
        page.mouse.up()
    page.get_by_text("You reached the goal").wait_for(timeout=APPEAR_MS)
    time.sleep(1.0)

    img = screenshot(page, tmp_path / "goal.png")
    at_goal = patch(img, proj(*behind(s.robot.pose)), 2)
    assert is_blue(at_goal), f"robot pixel at the goal {at_goal}"
    assert not is_blue(patch(img, proj(*behind((*CORRIDOR_START, 0.0))), 2))  # it left the start
    path = patch(img, proj(2.0, 1.0), 1)  # the driven path, purple, under where the robot passed
    assert path[0] > path[1] + 40 and path[2] > path[1] + 40, f"path pixel {path}"

    page.get_by_role("button", name="Submit").click()
    page.get_by_text("Saved. Thank you!").wait_for(timeout=APPEAR_MS)

    # The demo is in the SQLite file, as another process would read it.
    with Store(server.store.path) as other:
        demos = other.demos(volunteer=s.volunteer)
    assert len(demos) == 1 and demos[0].scenario == scn.id and demos[0].source == "teleop"
    assert math.dist(demos[0].poses[-1, 1:3], CORRIDOR_GOAL) <= scn.goal_tolerance


def test_dragging_the_robot_with_the_mouse_drives_it(page, server, tmp_path):
    s, proj = open_as_volunteer(page, server)

    # A drag that misses the robot orbits viser's camera (it cannot be locked): the map tilted
    # until it showed mirrored. The view comes back straight down on the whole map.
    page.mouse.move(*proj(1.4, 1.5))
    page.mouse.down()
    for k in range(1, 8):
        page.mouse.move(*proj(1.4 + 0.2 * k, 1.5 - 0.1 * k), steps=2)
    page.mouse.up()
    poll(lambda: not camera_tilted(s.client) and abs(s.client.camera.position[0] - 2.5) < 1e-3, 10,
         "the view straight down again")
    time.sleep(1.0)  # the browser's own reports after the drag
    assert not camera_tilted(s.client) and abs(s.client.camera.position[0] - 2.5) < 1e-3, s.client.camera.position
    img = screenshot(page, tmp_path / "after-orbit.png")
    assert patch(img, proj(2.5, 0.04), 1).max() < 110 and patch(img, proj(1.5, 0.5)).min() > 220, "the map as before"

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


def test_the_robots_nose_points_where_it_drives(page, server, tmp_path):
    """Turned to an oblique heading, the white nose on the robot is a wedge
    clearly longer than wide whose long axis, towards its tip, is the heading
    on screen (the first nose, near-equilateral, read 120 degrees off)."""
    s, proj = open_as_volunteer(page, server)
    page.mouse.click(*proj(2.0, 0.4))  # focus the page, off the robot
    # One press turns left on the spot by about 41 degrees (the first press lasts
    # KEY_FIRST_TIMEOUT): oblique whatever the machine's load. Presses held for a
    # fixed wall time turned a loaded run to 96 degrees, on an axis.
    page.keyboard.press("j")
    poll(lambda: s.robot is not None and 0.3 < s.robot.pose[2] < 1.3, APPEAR_MS / 1000,
         "the robot to turn to an oblique heading")
    def settled():  # the same pose over more than a few of the server's steps
        before = s.robot.pose
        time.sleep(0.3)
        return s.robot.pose == before
    poll(settled, 5, "the turn to coast to a stop")
    time.sleep(0.3)  # a few frames
    x, y, yaw = s.robot.pose
    assert all(abs(yaw - k * math.pi / 2) > 0.2 for k in range(4)), yaw
    img = screenshot(page, tmp_path / "turned.png")
    cu, cv = proj(x, y)
    r_px = proj(x + 0.2, y)[0] - cu
    vv, uu = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    on_body = (uu - cu) ** 2 + (vv - cv) ** 2 < (0.9 * r_px) ** 2
    assert is_blue(patch(img, proj(*behind((x, y, yaw))), 2)), "the robot is where the server has it"
    white = on_body & (img.min(axis=2) > 200)  # the nose's white is drawn (225, 225, 225), lit from above
    pts = np.column_stack([uu[white] - cu, cv - vv[white]]).astype(float)  # screen y up
    assert len(pts) > 30, f"{len(pts)} nose pixels"
    centred = pts - pts.mean(axis=0)
    evals, evecs = np.linalg.eigh(centred.T @ centred / len(pts))
    assert math.sqrt(evals[1] / evals[0]) > 1.6, "the nose must read as an arrow, not a triangle of no direction"
    axis = evecs[:, 1]
    if axis @ pts[np.argmax(np.hypot(*pts.T))] < 0:
        axis = -axis  # towards the tip, the nose pixel farthest from the centre
    on_screen = math.atan2(axis[1], axis[0])
    assert abs(math.remainder(on_screen - yaw, 2 * math.pi)) < math.radians(12), (math.degrees(on_screen),
                                                                                 math.degrees(yaw))


def test_on_a_phone_the_map_is_above_the_control_sheet(page, server, tmp_path):
    """At 390 x 844 viser lays the controls over the lower part of the canvas;
    the start, the robot and the goal are still to be seen above them."""
    s, proj = open_as_volunteer(page, server, {"width": 390, "height": 844})
    img = screenshot(page, tmp_path / "phone.png")
    goal = patch(img, proj(CORRIDOR_GOAL[0], CORRIDOR_GOAL[1] - 0.2))
    assert goal[1] > goal[0] + 25 and goal[1] > goal[2] + 25, f"goal pixel {goal}"
    # the goal's rim stands out on a phone's small map too (there it is fewer pixels from the disc)
    free = patch(img, proj(1.5, 0.5))
    u, v = proj(CORRIDOR_GOAL[0], CORRIDOR_GOAL[1] - s.scenario.goal_tolerance)
    rim = min((img[v + dv, u] for dv in range(-4, 5)), key=lambda px: int(px.sum()))
    assert contrast_ratio(rim, free) >= 3.0, f"goal rim {rim} on floor {free}"
    assert is_blue(patch(img, proj(*behind((*CORRIDOR_START, 0.0))), 2)), "robot at the start"
    assert proj(0.0, 0.0)[1] < 0.4 * 844, "the map's lower edge above the control sheet's highest reach"
    # and the controls work there: hold Forward and the robot drives
    page.get_by_role("button", name="Forward").hover()
    page.mouse.down()
    try:
        poll(lambda: s.robot is not None and s.robot.x > CORRIDOR_START[0] + 0.3, 10, "the robot to drive")
    finally:
        page.mouse.up()


def test_the_buttons_labels_are_readable_on_their_colour(page, server):
    """WCAG AA asks 4.5:1 for text: the primary buttons' white labels had 3.6-3.7:1 on the blue
    they were filled with (an accessibility pass measured it from screenshots), Stop's 3.3:1 on red."""
    page.goto(server.url)
    buttons = ["Volunteer: drive the robot"]
    page.get_by_role("button", name=buttons[0]).wait_for(timeout=APPEAR_MS)

    def ratio(name):
        el = page.get_by_role("button", name=name).first.element_handle()
        style = page.evaluate("(el) => [getComputedStyle(el).backgroundColor, getComputedStyle(el).color]", el)
        return contrast_ratio(css_rgb(style[0]), css_rgb(style[1]))

    ratios = {buttons[0]: ratio(buttons[0])}
    page.get_by_role("button", name=buttons[0]).click()
    for name in ("Forward", "Turn left", "Stop"):
        page.get_by_role("button", name=name).wait_for(timeout=APPEAR_MS)
        ratios[name] = ratio(name)
    # and a control's label on the panel: viser writes them in Mantine's dimmed grey, 3.3:1 on white
    label = page.locator("label", has_text="Letter keys drive the robot").first.element_handle()
    ratios["a control's label"] = contrast_ratio(*(css_rgb(c) for c in page.evaluate(
        "(el) => { let n = el; while (n && getComputedStyle(n).backgroundColor === 'rgba(0, 0, 0, 0)') n = n.parentElement;"
        " return [getComputedStyle(el).color, n ? getComputedStyle(n).backgroundColor : 'rgb(255, 255, 255)']; }", label)))
    assert all(r >= 4.5 for r in ratios.values()), ratios


def test_the_keyboard_drives_by_the_buttons_and_the_letter_keys_can_be_switched_off(page, server):
    """Tab to a drive button and press Enter (held: the keyboard repeats it): the robot drives
    (viser sent such a button's holds only for a pointer, so this did nothing). WCAG 2.1.4: with
    the letter keys switched off a letter does nothing, the buttons still drive, and the browser
    keeps the choice (a reload reads it back: test_teleop_server); switched on, the letter drives.
    And a folder opens from the keyboard."""
    s, _ = open_as_volunteer(page, server)
    # what the status line says is told to a screen reader as it changes, through a live region
    # (viser's markdown has none: the words changed unannounced; app/announcer.py)
    live = page.get_by_role("status").and_(page.locator("#live-status"))
    assert live.get_attribute("aria-live") == "polite"
    poll(lambda: live.text_content() == "Ready to drive.", 10, "the live region to say Ready")
    # "Your id" opens from the keyboard: Tab never reached a folder's header, so a volunteer
    # without a mouse could not type an id a researcher gave them (app/accessible_names.py)
    page.get_by_role("button", name="Reset view").focus()
    page.keyboard.press("Tab")
    header = page.get_by_role("button", name="Your id", exact=True)
    assert header.evaluate("el => el === document.activeElement")
    # and shows it has the focus (its outline was none: app/page_style.py)
    assert header.evaluate("el => getComputedStyle(el).outlineStyle") == "solid"
    # every button has a name (viser's icon buttons were read as "button" alone: app/accessible_names.py)
    unnamed = page.evaluate("() => [...document.querySelectorAll('button, [role=button]')].filter(e => !("
                            "e.getAttribute('aria-label') || e.textContent.trim() || e.getAttribute('title')))"
                            ".map(e => e.outerHTML.slice(0, 120))")
    assert unnamed == [], unnamed
    assert header.get_attribute("aria-expanded") == "false"
    assert page.get_by_role("textbox", name="Volunteer id", exact=True).count() == 0 \
        or not page.get_by_role("textbox", name="Volunteer id", exact=True).is_visible()
    page.keyboard.press("Enter")
    page.get_by_role("textbox", name="Volunteer id", exact=True).wait_for(timeout=APPEAR_MS)
    poll(lambda: header.get_attribute("aria-expanded") == "true", 5, "the header to say it is open")

    switch = page.get_by_role("checkbox", name="Letter keys drive the robot")
    switch.uncheck(timeout=APPEAR_MS)
    poll(lambda: not s.gui.letter_keys.value, 10, "the server to see the switch off")
    page.evaluate("document.activeElement && document.activeElement.blur()")  # keys go to the page, not the box
    end = time.monotonic() + 0.7
    while time.monotonic() < end:
        page.keyboard.press("i")
        time.sleep(0.03)
    time.sleep(0.3)
    assert s.robot.x == pytest.approx(CORRIDOR_START[0], abs=1e-9) and s.last_key is None
    poll(lambda: page.evaluate("localStorage.getItem('viser-user:ganrrt.letter_keys')") == "off", 5,
         "the browser to keep the switch")

    page.get_by_role("button", name="Forward").focus()
    hold_key_until(page, "Enter", lambda: s.robot is not None and s.robot.x > CORRIDOR_START[0] + 0.2,
                   "Enter on the focused Forward button to drive the robot 0.2 m")
    assert s.phase is Phase.RECORDING
    # told once: the clock ticking on in the status line is not news
    poll(lambda: live.text_content() == "Recording.", 10, "the live region to say Recording")
    page.evaluate("window.__liveSaid = []; const say = window.__liveSay;"
                  " window.__liveSay = function (t) { window.__liveSaid.push(t); say(t); }; 0")
    time.sleep(2.5)  # the status line's seconds go on
    assert page.evaluate("window.__liveSaid") == []
    assert re.match(r"\*\*Recording:\*\* [1-9]", s.gui.drive_status_md.content)  # while the line's clock went on

    switch.check()
    poll(lambda: s.gui.letter_keys.value, 10, "the server to see the switch on")
    page.evaluate("document.activeElement && document.activeElement.blur()")
    x = s.robot.x
    hold_key_until(page, "i", lambda: s.robot.x > x + 0.2, "the I key to drive the robot 0.2 m")

