"""The volunteer's teleop app, driven through viser's websocket protocol.

Each test runs a real GanrrtServer on a free port with a temporary SQLite
file and the corridor dataset (start and goal 3 m apart), and talks to it
with tests/app/viser_client.py as a browser would.
"""

from __future__ import annotations

import math
import re
import sqlite3
import threading
import time

import numpy as np
import pytest
from support import poll
from teleop_fixtures import CORRIDOR_GOAL, CORRIDOR_START, WALL, visible_width
from viser_client import ViserTestClient

from app.robot import HOLD_TIMEOUT, DriveLimits
from app.server import GanrrtServer
from planner.scenario import PEDESTRIAN_CLEARANCE, ROBOT_RADIUS
from storage.checks import check_demo

ROBOT = "/teleop/robot"
BODY = "/teleop/robot/body"
VOLUNTEER = "Volunteer: drive the robot"
RED = (230, 30, 30)
BLUE = (30, 100, 230)


# ---------------------------------------------------------------- helpers


def open_page(srv: GanrrtServer, storage: dict | None = None) -> ViserTestClient:
    return ViserTestClient(srv.url, local_storage=storage).connect()


def enter_as_volunteer(c: ViserTestClient) -> str:
    c.click(VOLUNTEER)
    c.wait_markdown("Ready.")
    return scenario_of(c)


def scenario_of(c: ViserTestClient) -> str:
    m = c.wait_for(lambda: re.search(r"Scenario \*\*([A-Za-z0-9_-]+)\*\*", c.markdown()), what="scenario line")
    return m.group(1)


def robot_xy(c: ViserTestClient) -> np.ndarray:
    return np.array(c.node(ROBOT).position[:2])


def robot_yaw(c: ViserTestClient) -> float:
    w, _, _, z = c.node(ROBOT).wxyz
    return 2.0 * math.atan2(z, w)


def drive_forward_to_goal(c: ViserTestClient, timeout: float = 12.0) -> None:
    el = c.wait_element("Forward")
    end = time.monotonic() + timeout
    while "You reached the goal" not in c.markdown():
        assert time.monotonic() < end, f"never reached the goal; robot at {robot_xy(c)}"
        c.hold_once(el.uuid)
        time.sleep(0.05)


def drive_and_submit(c: ViserTestClient) -> None:
    drive_forward_to_goal(c)
    c.click("Submit")
    c.wait_markdown("Saved. Thank you!")


def wait_still(c: ViserTestClient, quiet: float = 0.4, timeout: float = 5.0) -> np.ndarray:
    """Wait until the robot's pose has not changed for ``quiet`` seconds."""
    c.wait_for(lambda: time.perf_counter() - c.node(ROBOT).updated_at > quiet, timeout, "the robot to stop")
    return robot_xy(c)


def drawn_path(c: ViserTestClient) -> np.ndarray:
    """All points of the driven path the client was sent, (N, 3)."""
    with c.cond:
        parts = [np.asarray(node.props["points"], dtype=np.float32).reshape(-1, 3)
                 for (name, _), node in c.scene.items() if name.startswith("/teleop/path/")]
    return np.concatenate(parts) if parts else np.zeros((0, 3))



def demo_times(demo) -> np.ndarray:
    return np.asarray(demo.poses)[:, 0]


# ---------------------------------------------------------------- a whole session


def test_whole_session_from_first_screen_to_stored_demos(server):
    with open_page(server) as c:
        # The first screen: who are you?
        # the three roles' buttons arrive one message each: wait for every one
        # (reading the next right after the first raced a loaded machine's server)
        for label in (VOLUNTEER, "Participant: take part in a study", "Researcher"):
            assert not c.wait_element(label).props["disabled"], label
        theme = [r.message for r in c.log if r.message["type"] == "ThemeConfigurationMessage"]
        assert theme and not theme[-1]["show_logo"] and not theme[-1]["show_share_button"]

        sid = enter_as_volunteer(c)
        vid = c.local_storage["ganrrt.volunteer"]
        assert c.local_storage["ganrrt.role"] == "volunteer"
        assert re.fullmatch(r"v-[0-9a-f]{8}", vid)

        # The view: map, people, start and goal, the robot on the start,
        # and a top-down camera with +y up.
        assert c.node("/teleop/map").type == "ImageMessage"
        scn = server.store.scenario(sid)
        for part in ("bodies", "heads"):  # one pose per person in each of two instanced meshes
            drawn = c.node(f"/teleop/people/{part}").props["batched_positions"].reshape(-1, 3)[:, :2]
            assert np.allclose(drawn, [p.xy for p in scn.pedestrians]), part
        # every keep-out ring in one node, a fixed 1.5 px wide: a node per person and 0.015 m
        # world-wide rings made a software-rendered browser's frames slow enough to lose clicks
        # (bench/browser_frames.py)
        ring = c.node("/teleop/people/keep_out").props
        assert (ring["thickness"], ring["thickness_units"]) == (1.5, "screen"), ring
        assert np.asarray(ring["points"]).size == len(scn.pedestrians) * 48 * 2 * 3
        assert c.node("/teleop/goal") is not None and c.node("/teleop/start") is not None
        assert np.allclose(robot_xy(c), CORRIDOR_START)
        assert tuple(c.camera["UpDirection"]["position"]) == (0.0, 1.0, 0.0)
        assert c.camera["Position"]["position"][2] > 5.0
        assert c.camera["LookAt"]["look_at"][:2] == pytest.approx(scn.map.bounds[0:2] + np.array(scn.map.size_m) / 2)

        # The canvas changes shape (the window is narrowed): the view is refitted
        # so the whole 5 m map still shows.
        z_wide = c.camera["Position"]["position"][2]
        c.size = (800, 800)
        c.send_camera()
        c.wait_for(lambda: c.camera["Position"]["position"][2] > 1.4 * z_wide, 5.0, "the view to be refitted")
        # "Reset view" puts the camera back after the volunteer moved it (a pan and a zoom).
        c.send_camera(position=(9.0, 9.0, 3.0), look_at=(9.0, 9.0, 0.0))
        n = sum(r.message["type"] == "SetCameraPositionMessage" for r in list(c.log))
        c.click("Reset view")
        c.wait_for(lambda: sum(r.message["type"] == "SetCameraPositionMessage" for r in c.log) > n, 5.0,
                   "the view to be reset")

        t_drive = time.time()
        drive_forward_to_goal(c)
        assert math.dist(robot_xy(c), CORRIDOR_GOAL) <= scn.goal_tolerance
        assert c.element("Submit") and c.element("Forward") is None  # driving controls gone
        # The path was drawn as it grew.
        assert any(n.startswith("/teleop/path/") for n in c.scene_names())

        # Replay: the robot goes back along the path, then the result is offered again.
        c.click("Replay")
        c.wait_markdown("Replaying")
        c.wait_for(lambda: robot_xy(c)[0] < 2.0, 5.0, "the replay to pass x = 2")
        c.wait_markdown("You reached the goal", timeout=8.0)

        c.click("Submit")
        c.wait_markdown("Saved. Thank you!")
        demos = server.store.demos(volunteer=vid)
        assert len(demos) == 1
        d = demos[0]
        assert (d.scenario, d.source) == (sid, "teleop")
        assert check_demo(d, scn) == []
        assert np.allclose(d.poses[0, 1:3], CORRIDOR_START)
        t = demo_times(d)
        assert t[0] == 0.0 and np.all(np.diff(t) > 0)
        assert np.median(np.diff(t)) <= 0.1  # 10 Hz or more
        assert 3.0 < d.duration < 8.0
        info = [i for i in server.store.demo_info(sid) if i["volunteer"] == vid][0]
        # started_at is the first motion, within the tick (50 ms) after the first command.
        assert t_drive - 0.1 <= info["started_at"] < info["finished_at"]
        assert info["finished_at"] - info["started_at"] == pytest.approx(d.duration, abs=0.3)
        assert server.store.draft(vid) is None

        # The next scenario is one this volunteer has not driven.
        c.click("Next scenario")
        c.wait_markdown("Ready.")
        sid2 = scenario_of(c)
        assert sid2 != sid
        drive_forward_to_goal(c)
        c.click("Submit")
        c.wait_markdown("Saved. Thank you!")
        c.click("Next scenario")
        c.wait_markdown("You have driven every scenario")
        assert sorted(d.scenario for d in server.store.demos(volunteer=vid)) == sorted([sid, sid2])


def test_a_role_clicked_while_the_welcome_screen_is_still_being_built_is_taken(server, monkeypatch):
    """The role buttons reach the browser one by one; a click on the first while the server was
    still adding the others found no welcome screen registered and was lost (seen as a CI test
    and the load bench waiting forever). The last note is made slow here to hold that moment."""
    import viser._gui_api as gui_api

    from app.server import ROLE_CHOICES

    real = gui_api.GuiApi.add_markdown
    last_note = ROLE_CHOICES[-1].about

    def slow(self, content, *a, **kw):
        if content.startswith(last_note):
            time.sleep(1.0)
        return real(self, content, *a, **kw)

    monkeypatch.setattr(gui_api.GuiApi, "add_markdown", slow)
    with open_page(server) as c:
        c.click(VOLUNTEER)  # as soon as the button is there: the screen is still being built
        c.wait_markdown("Ready.")
        assert c.element("Researcher") is None, "the welcome screen is gone"


def test_a_role_clicked_the_moment_its_button_arrives_is_taken(server, monkeypatch):
    """viser drops a click on a button whose callback is not registered yet; the button reached
    the browser before its callback was registered, and a CI run's researcher test clicked in
    between (its "Sign in" never came). Registering is made slow here to hold that moment."""
    import viser._gui_handles as gui_handles

    from app.server import ROLE_CHOICES

    real = gui_handles.GuiButtonHandle.on_click
    roles = {choice.label for choice in ROLE_CHOICES}

    def slow(self, func):
        if self.label in roles:
            time.sleep(0.5)
        return real(self, func)

    monkeypatch.setattr(gui_handles.GuiButtonHandle, "on_click", slow)
    with open_page(server) as c:
        c.click(VOLUNTEER)  # as soon as the button is shown
        c.wait_markdown("Ready.")


def test_keyboard_drives_like_teleop_twist_keyboard(server):
    with open_page(server) as c:
        enter_as_volunteer(c)
        assert c.command("I")[1]["disabled"] is False
        # Auto-repeat: a key-down every 33 ms for 1 s.
        for _ in range(30):
            c.press("I")
            time.sleep(1 / 30)
        # (waited for: on a loaded machine the server may still be working through the presses)
        c.wait_for(lambda: robot_xy(c)[0] - CORRIDOR_START[0] > 0.2, 5.0, "the presses to drive the robot 0.2 m")
        # When the repeats stop the robot brakes and stops by itself.
        x_stop = wait_still(c)[0]
        lim = DriveLimits()
        # At most: 1 s of presses, the last one's 0.3 s, then braking.
        assert x_stop - CORRIDOR_START[0] < lim.max_speed * 1.3 + lim.max_speed**2 / (2 * lim.max_decel) + 0.05
        assert "Recording" in c.markdown()
        # J turns left on the spot.
        for _ in range(15):
            c.press("J")
            time.sleep(1 / 30)
        wait_still(c)
        assert robot_yaw(c) > 0.3
        assert robot_xy(c)[0] == pytest.approx(x_stop, abs=1e-6)
        # K stops a turn at once (braking at the limit): measured from the yaw the server
        # had when it took the K, which on a loaded machine comes after the client sent it
        s = server.apps["volunteer"].sessions()[0]
        yaw_at_k = []
        stop = s.robot.stop
        s.robot.stop = lambda: (yaw_at_k.append(s.robot.yaw), stop())
        for _ in range(10):
            c.press("L")
            time.sleep(1 / 30)
        c.press("K")
        poll(lambda: yaw_at_k, 5.0, "the server to take the K")
        wait_still(c)
        assert abs(robot_yaw(c) - yaw_at_k[0]) < 0.5


def test_the_letter_keys_can_be_switched_off(server):
    """WCAG 2.1.4: single-letter shortcuts can be turned off (a screen reader's own letter keys,
    or typing elsewhere, must not drive the robot); the buttons drive on."""
    with open_page(server) as c:
        enter_as_volunteer(c)
        c.set_value("Letter keys drive the robot", False)
        c.wait_for(lambda: c.command("I")[1]["disabled"] and c.command("K")[1]["disabled"],
                   what="the letter keys disabled")
        s = server.apps["volunteer"].sessions()[0]
        for _ in range(10):
            c.press("I")  # as a forged or late trigger would
            time.sleep(1 / 30)
        c.click("Forward")  # a click on a drive button, as from the keyboard's Enter
        poll(lambda: s.robot.x > CORRIDOR_START[0] + 0.02, 5.0, "the Forward button to drive")
        time.sleep(0.3)  # (viser runs callbacks on a pool: any I still under way)
        assert s.last_key is None, "no letter key was taken"
        c.set_value("Letter keys drive the robot", True)
        c.wait_for(lambda: not c.command("I")[1]["disabled"], what="the letter keys back")


def test_the_letter_keys_switch_is_kept_over_a_reload(server):
    """Switched off, the letter keys stay off when the volunteer reloads or comes back (and on
    again, on); a browser that never switched them has them on."""
    with open_page(server) as c:
        enter_as_volunteer(c)
        assert not c.command("I")[1]["disabled"]
        c.set_value("Letter keys drive the robot", False)
        c.wait_for(lambda: c.local_storage.get("ganrrt.letter_keys") == "off", what="the switch kept")
        storage = dict(c.local_storage)
    with open_page(server, storage) as c:  # the reload: the role is remembered
        c.wait_markdown("Ready.")
        assert c.wait_element("Letter keys drive the robot").value is False
        assert c.command("I")[1]["disabled"] and c.command("K")[1]["disabled"]
        c.set_value("Letter keys drive the robot", True)
        c.wait_for(lambda: c.local_storage.get("ganrrt.letter_keys") == "on", what="the switch kept on")
        storage = dict(c.local_storage)
    with open_page(server, storage) as c:
        c.wait_markdown("Ready.")
        assert c.wait_element("Letter keys drive the robot").value is True
        assert not c.command("I")[1]["disabled"]


def test_dragging_the_robot_follows_the_pointer_without_jumps(server):
    with open_page(server) as c:
        enter_as_volunteer(c)
        seen = []  # (arrival time, x, y) of each robot pose message
        c.listeners.append(lambda rec: rec.message["type"] == "SetPositionMessage"
                           and rec.message["name"] == ROBOT
                           and seen.append((rec.at, *rec.message["position"][:2])))
        vid = c.local_storage["ganrrt.volunteer"]
        grab = (*CORRIDOR_START, 0.11)
        path = [(CORRIDOR_START[0] + k * 0.15, CORRIDOR_START[1]) for k in range(1, 21)]
        t0 = time.perf_counter()
        c.drag(BODY, path, grab=grab)  # the pointer reaches the goal in 1 s
        assert robot_xy(c)[0] < CORRIDOR_GOAL[0] - 0.5  # the robot follows; it does not teleport
        c.wait_markdown("You reached the goal", timeout=10.0)
        lim = DriveLimits()
        seen = np.array(seen)
        # Between any two pose messages it moved no faster than its speed
        # limit allows (plus one tick of slack for message batching).
        dist = np.linalg.norm(np.diff(seen[:, 1:], axis=0), axis=1)
        assert np.all(dist <= lim.max_speed * (np.diff(seen[:, 0]) + 0.1))
        assert seen[-1, 0] - t0 > 3.0 / lim.max_speed  # 3 m at 0.8 m/s at best
        # And the recording says the same, exactly.
        c.click("Submit")
        c.wait_markdown("Saved. Thank you!")
        poses = server.store.demos(volunteer=vid)[0].poses
        speed = np.linalg.norm(np.diff(poses[:, 1:3], axis=0), axis=1) / np.diff(poses[:, 0])
        assert speed.max() <= lim.max_speed * (1 + 1e-6)



def test_a_drag_held_into_a_wall_stays_blocked_and_says_so_until_released(server):
    """A key held into a wall keeps the robot red and the message up; a drag held
    still beyond the wall did too little: the bump dropped its target, and the
    message went after 0.6 s while the pointer still pulled."""
    with open_page(server) as c:
        enter_as_volunteer(c)
        grab = (*CORRIDOR_START, 0.11)
        beyond = [(CORRIDOR_START[0], CORRIDOR_START[1] + k * 0.1) for k in range(1, 16)]  # through the upper wall
        c.drag(BODY, beyond, grab=grab, release=False)
        c.wait_markdown("Blocked:", timeout=5.0)
        time.sleep(2.0)  # the pointer held still, well past the 0.6 s a bump shows for
        assert "Blocked:** a wall is in the way" in c.markdown()
        # the line is under the drive buttons: above them, growing from "Recording" to "Blocked" it
        # moved them down under a held pointer (a QA pass)
        with c.cond:
            line = next(el for el in c.gui.values() if el.type == "GuiMarkdownMessage"
                        and "Blocked:" in el.props.get("_markdown", "") and c.shown(el))
        stop = c.element("Stop")
        assert line.container == stop.container and line.props["order"] > stop.props["order"]
        y_held = robot_xy(c)[1]
        assert 1.6 < y_held < 1.9 - ROBOT_RADIUS + 0.01  # against the wall, not through it
        app = server.apps["volunteer"]
        with app.sessions()[0].lock:
            assert app.sessions()[0].marker.blocked
        c.release_drag(BODY, beyond[-1], grab=grab)
        c.wait_for(lambda: "Blocked" not in c.markdown(), 3.0, "the message to go once the drag is released")
        assert abs(robot_xy(c)[1] - y_held) < 0.05

def test_a_move_into_a_wall_is_blocked_visibly(server):
    with open_page(server) as c:
        enter_as_volunteer(c)
        colours = []
        c.listeners.append(lambda rec: rec.message["type"] == "SceneNodeUpdateMessage"
                           and rec.message["name"] == BODY and "color" in rec.message["updates"]
                           and colours.append(tuple(rec.message["updates"]["color"])))
        # Drag the pointer through the lower wall: the robot turns, drives and stops at the wall.
        c.drag(BODY, [(1.0, 0.6), (1.0, 0.2), (1.0, -0.3)], grab=(*CORRIDOR_START, 0.11))
        c.wait_markdown("a wall is in the way", timeout=8.0)
        assert RED in colours
        y = wait_still(c)[1]
        assert WALL + ROBOT_RADIUS <= y <= WALL + ROBOT_RADIUS + 0.05
        # Keep pushing with the Forward button (the robot now faces the wall): still blocked.
        assert abs(robot_yaw(c) + math.pi / 2) < 0.3
        c.hold("Forward", 1.0)
        c.wait_markdown("a wall is in the way")  # shown for 0.6 s after each push the server takes
        assert robot_xy(c)[1] >= WALL + ROBOT_RADIUS
        # The flash ends once nothing pushes.
        c.wait_for(lambda: colours[-1] == BLUE, 3.0, "the robot to turn blue again")
        c.wait_markdown("Recording")
        # "Start again" throws this drive away: back on the start, nothing recorded.
        vid = c.local_storage["ganrrt.volunteer"]
        c.click("Start again")
        c.wait_markdown("Ready.")
        assert np.allclose(robot_xy(c), CORRIDOR_START) and abs(robot_yaw(c)) < 1e-9
        poll(lambda: server.store.draft(vid) is None, 5.0, "the draft to be deleted")


def test_a_move_into_a_person_is_blocked_at_their_clearance(server):
    with open_page(server) as c:
        sid = enter_as_volunteer(c)
        person = server.store.scenario(sid).pedestrians[0]
        c.drag(BODY, [person.xy], grab=(*CORRIDOR_START, 0.11))
        c.wait_markdown("too close to a person", timeout=10.0)
        xy = wait_still(c)
        assert math.dist(xy, person.xy) >= PEDESTRIAN_CLEARANCE
        assert math.dist(xy, person.xy) < PEDESTRIAN_CLEARANCE + 0.06


# ---------------------------------------------------------------- drafts


def test_a_dropped_connection_keeps_the_drive_as_a_draft(server):
    app = server.apps["volunteer"]
    c = open_page(server)
    sid = enter_as_volunteer(c)
    vid = c.local_storage["ganrrt.volunteer"]
    # Drafts are written at least every second while recording.
    el = c.wait_element("Forward")
    gaps = []
    end = time.monotonic() + 2.5
    while time.monotonic() < end:
        c.hold_once(el.uuid)
        d = server.store.draft(vid)
        if d is not None:
            gaps.append(time.time() - d["updated_at"])
        time.sleep(0.05)
    assert gaps and max(gaps) < 1.3
    # The network drops mid-recording, the robot still rolling.
    xy_drop = robot_xy(c)
    c.drop()
    poll(lambda: not app.sessions(), 10.0, "the server to notice the drop")
    draft = server.store.draft(vid)
    assert draft["scenario"] == sid
    assert np.allclose(draft["poses"][0, 1:3], CORRIDOR_START)
    # The drive up to the drop (and the few centimetres the robot rolled on
    # before the server noticed) is in the draft.
    assert xy_drop[0] - 0.01 <= draft["poses"][-1, 1] <= xy_drop[0] + 0.5
    saved_t = draft["poses"][-1, 0]

    # The same browser comes back: the role is remembered, the draft offered.
    with open_page(server, storage=c.local_storage) as c2:
        c2.wait_element("Continue")
        assert c2.element("Discard") is not None and c2.element(VOLUNTEER, shown=None) is None
        assert "unfinished drive" in c2.markdown()
        assert np.allclose(robot_xy(c2), draft["poses"][-1, 1:3], atol=1e-6)
        c2.wait_for(lambda: any(n.startswith("/teleop/path/") for n in c2.scene_names()), 3.0,
                    "the draft's path to be drawn")
        c2.click("Continue")
        c2.wait_markdown("Recording")
        c2.hold("Forward", 1.0)
        # The path goes on growing as the robot drives on from the draft.
        x_draft = draft["poses"][-1, 1]
        c2.wait_for(lambda: drawn_path(c2)[:, 0].max() > x_draft + 0.3, 2.0, "the path to grow after continuing")
        drive_forward_to_goal(c2)
        c2.click("Submit")
        c2.wait_markdown("Saved. Thank you!")
        # the window said "Saved" itself: its next scenario does not say it again (a window opened
        # on a draft offer said "Your drive on scenario ... is saved (a moment ago)" here, a QA pass)
        c2.click("Next scenario")
        c2.wait_markdown("Ready.")
        assert "is saved" not in c2.markdown()
    d = server.store.demos(volunteer=vid)[0]
    t = demo_times(d)
    assert np.all(np.diff(t) > 0)
    assert np.allclose(d.poses[: len(draft["poses"])], draft["poses"])  # the draft, then the rest
    assert t[len(draft["poses"])] - saved_t < 0.2  # no gap for the time away
    assert check_demo(d, server.store.scenario(sid)) == []
    assert server.store.draft(vid) is None



def test_a_drive_that_reached_the_goal_is_offered_back_as_finished_not_unfinished(server):
    """Reload after arriving, before Submit: the offer says the drive reached the
    goal (not "unfinished", which asks for more driving), Continue leads to Submit."""
    app = server.apps["volunteer"]
    c = open_page(server)
    sid = enter_as_volunteer(c)
    vid = c.local_storage["ganrrt.volunteer"]
    drive_forward_to_goal(c)
    c.drop()
    poll(lambda: not app.sessions(), 10.0, "the server to notice the drop")
    assert server.store.draft(vid)["scenario"] == sid
    with open_page(server, storage=c.local_storage) as c2:
        c2.wait_element("Continue")
        md = c2.markdown()
        assert "reached the goal" in md and "not submitted yet" in md and "unfinished" not in md
        c2.click("Continue")
        c2.wait_markdown("You reached the goal")
        c2.click("Submit")
        c2.wait_markdown("Saved. Thank you!")
    assert [d.scenario for d in server.store.demos(volunteer=vid)] == [sid]

def test_a_drive_that_goes_on_past_the_limit_is_stopped_and_started_over(server, monkeypatch):
    """A page left recording (driving in circles, or forgotten) grew its recording and the draft
    rewritten every second without end; past the limit the drive starts over, and says so."""
    import app.teleop

    monkeypatch.setattr(app.teleop, "MAX_DRIVE_S", 3.0)  # 10 minutes in use
    monkeypatch.setattr(app.teleop, "DRIVE_LIMIT_FACTOR", 0.1)  # the corridor's 3 m would allow 37.5 s
    c = open_page(server)
    enter_as_volunteer(c)
    vid = c.local_storage["ganrrt.volunteer"]
    c.hold("Forward", 0.6)
    c.wait_markdown("The drive stops at 3 s if it has not reached the goal.")  # the warning, while recording
    poll(lambda: server.store.draft(vid) is not None, 5.0, "a draft")
    md = c.wait_markdown("This drive was stopped after 3 s", timeout=10)
    assert "not kept" in md and "Drive it again from the start" in md
    assert np.allclose(wait_still(c), CORRIDOR_START, atol=1e-6)  # back at the start, ready
    poll(lambda: server.store.draft(vid) is None, 5.0, "the draft to be dropped")
    assert c.element("Start again") is None  # ready, nothing recorded: the recording's button is hidden
    c.hold("Forward", 0.3)  # driving again starts a new recording, and the notice goes
    c.wait_markdown("Recording:")
    assert "was stopped" not in c.markdown()
    assert server.store.demos(volunteer=vid) == []


def test_a_restarted_server_offers_the_draft_and_discard_starts_over(tmp_path, corridor_dataset):
    db = tmp_path / "restart.db"
    srv = GanrrtServer(db, host="127.0.0.1", port=0, bundled=corridor_dataset, verbose=False)
    try:
        c = open_page(srv)
        sid = enter_as_volunteer(c)
        c.hold("Forward", 1.0)
        storage = dict(c.local_storage)
    finally:
        srv.close()  # a restart: unfinished drives are saved on the way down
    c.close()
    srv = GanrrtServer(db, host="127.0.0.1", port=0, bundled=corridor_dataset, verbose=False)
    try:
        vid = storage["ganrrt.volunteer"]
        assert srv.store.draft(vid)["scenario"] == sid
        with open_page(srv, storage=storage) as c2:
            c2.click("Discard")
            c2.wait_markdown("Ready.")
            assert scenario_of(c2) == sid
            assert np.allclose(robot_xy(c2), CORRIDOR_START)
            assert not any(n.startswith("/teleop/path/") for n in c2.scene_names())
            poll(lambda: srv.store.draft(vid) is None, 5.0, "the draft to be deleted")
    finally:
        srv.close()


def test_a_volunteer_is_told_when_nothing_can_be_saved(server, capfd):
    """A newer ganrrt upgraded the database under this server: the page went on "Recording" as if
    all were kept, and the log took a traceback a second (a QA pass). Said on the page, logged once."""
    from app.teleop import STORE_REFUSED_STATUS
    from storage.schema import MIGRATIONS

    with open_page(server) as c:
        enter_as_volunteer(c)
        c.hold("Forward", 0.5)
        c.wait_markdown("Recording:")
        with sqlite3.connect(server.store.path) as newer:
            newer.execute(f"PRAGMA user_version = {len(MIGRATIONS) + 1}")
        c.hold("Forward", 2.5)  # a draft is written every second
        c.wait_markdown(STORE_REFUSED_STATUS.split(":**")[0])
        time.sleep(1.5)
    err = capfd.readouterr().err
    assert err.count("drafts and drives are not saved from now on") == 1, err
    assert "a background write failed" not in err


def test_a_window_opened_soon_after_a_saved_drive_says_it_was_saved(server):
    """A Submit stored just before the server restarted (or the page reloaded) was never shown as
    saved: the next window gave the next scenario without a word (a QA pass)."""
    with open_page(server) as c:
        sid = enter_as_volunteer(c)
        drive_and_submit(c)
        storage = dict(c.local_storage)
    with open_page(server, storage=storage) as again:
        again.wait_markdown(f"Your drive on scenario {sid} is saved** (a moment ago). Here is your next scenario")
        assert scenario_of(again) != sid
        again.hold("Forward", 0.5)  # said until the next drive begins
        again.wait_markdown("Recording:")
        assert "is saved" not in again.markdown()
    poll(lambda: server.store.draft(storage["ganrrt.volunteer"]) is not None, 5.0, "the short drive's draft")
    server.store.delete_draft(storage["ganrrt.volunteer"])
    with sqlite3.connect(server.store.path) as db:  # an hour later
        db.execute("UPDATE demos SET created_at = created_at - 3600")
    with open_page(server, storage=storage) as later:
        later.wait_markdown("Ready.")
        assert "is saved" not in later.markdown()


def test_a_window_opened_after_the_last_scenario_was_saved_says_both(server):
    with open_page(server) as c:
        enter_as_volunteer(c)
        drive_and_submit(c)
        c.click("Next scenario")
        c.wait_markdown("Ready.")
        last = scenario_of(c)
        drive_and_submit(c)
        storage = dict(c.local_storage)
    with open_page(server, storage=storage) as again:
        again.wait_markdown(f"Your drive on scenario {last} is saved** (a moment ago). **You have driven every "
                            "scenario. Thank you for your help!**")


# ---------------------------------------------------------------- several volunteers


def test_two_volunteers_at_once_get_different_scenarios_and_their_own_robots(server):
    clients = [open_page(server), open_page(server)]
    try:
        for c in clients:
            c.wait_element(VOLUNTEER)
        threads = [threading.Thread(target=c.click, args=(VOLUNTEER,)) for c in clients]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        sids = [scenario_of(c) for c in clients]
        vids = [c.local_storage["ganrrt.volunteer"] for c in clients]
        assert vids[0] != vids[1]
        assert sids[0] != sids[1]
        assert [server.store.current_assignment(v) for v in vids] == sids
        # One drives; the other's robot (in its own scene) does not move.
        clients[0].hold("Forward", 1.0)
        clients[0].wait_for(lambda: robot_xy(clients[0])[0] > CORRIDOR_START[0] + 0.3, 5.0, "the robot to drive")
        assert np.allclose(robot_xy(clients[1]), CORRIDOR_START)
        assert "Ready." in clients[1].markdown()
    finally:
        for c in clients:
            c.close()


def test_the_same_volunteer_in_a_second_window_takes_over(server):
    with open_page(server) as c1:
        enter_as_volunteer(c1)
        c1.hold("Forward", 0.6)
        with open_page(server, storage=c1.local_storage) as c2:
            c2.wait_element("Continue")  # the first window's drive, as a draft
            c1.wait_markdown("You continued in another window")
            assert c1.element("Forward") is None
            # The paused window cannot drive any more. (First the second window's robot must stand where the
            # draft ended: its position arrives after the node itself, which starts at the origin.)
            last = np.asarray(server.store.draft(c1.local_storage["ganrrt.volunteer"])["poses"])[-1, 1:3]
            c2.wait_for(lambda: np.allclose(robot_xy(c2), last, atol=1e-6), what="the robot where the draft ended")
            xy = robot_xy(c2)
            c1.hold_once(c1.element("Forward", shown=None).uuid)
            time.sleep(0.3)
            assert np.allclose(robot_xy(c2), xy)


# ---------------------------------------------------------------- the server checks every action


def test_actions_are_checked_against_server_state(server):
    with open_page(server) as c:
        welcome = c.wait_element(VOLUNTEER)
        sid = enter_as_volunteer(c)
        vid = c.local_storage["ganrrt.volunteer"]
        app = server.apps["volunteer"]
        # A second (forged) click on the first screen's button does not attach again.
        c.click_uuid(welcome.uuid)
        # Submit, Replay and Continue are hidden while on the start; forged clicks do nothing.
        for label in ("Submit", "Replay", "Continue", "Next scenario"):
            c.click_uuid(c.element(label, shown=None).uuid)
        time.sleep(0.3)
        assert len(app.sessions()) == 1
        assert server.store.demos(volunteer=vid) == []
        assert "Ready." in c.markdown()
        assert np.allclose(robot_xy(c), CORRIDOR_START)

        drive_forward_to_goal(c)
        xy = robot_xy(c)
        # Arrived: the driving controls are gone, and forged hold messages,
        # hotkeys (disabled in the browser) and drags move nothing.
        assert c.command("I")[1]["disabled"]
        forward = c.element("Forward", shown=None).uuid
        for _ in range(10):
            c.hold_once(forward)
            time.sleep(0.02)
        c.drag(BODY, [(4.5, 1.0)], grab=(*xy, 0.11))
        time.sleep(0.5)
        assert np.allclose(robot_xy(c), xy)
        assert server.store.demos(volunteer=vid) == []
        # "Drive it again": back to the start of the same scenario, the drive dropped.
        assert server.store.draft(vid) is not None  # the arrived drive, kept until submitted
        c.click("Drive it again")
        c.wait_markdown("Ready.")
        assert scenario_of(c) == sid and np.allclose(robot_xy(c), CORRIDOR_START)
        poll(lambda: server.store.draft(vid) is None, 5.0, "the draft to be deleted")
        assert drawn_path(c).size == 0


def test_an_orbited_camera_is_put_back_straight_down_and_a_pan_or_zoom_is_kept(server):
    """viser's camera cannot be locked: a drag that misses the robot orbits it, and the map
    tilted until it showed mirrored, the robot and the people edge-on and gone (a QA pass)."""
    with open_page(server) as c:
        enter_as_volunteer(c)
        s = server.apps["volunteer"].sessions()[0]
        poll(lambda: s.fitted_aspect is not None, 5, "the first framing")
        fitted = tuple(c.camera["Position"]["position"])
        n = len(c.log)
        c.send_camera(position=(2.0, 1.0, 3.0), look_at=(2.0, 1.0, 0.0))  # a pan and a zoom: kept
        poll(lambda: tuple(s.client.camera.position) == (2.0, 1.0, 3.0), 5, "the zoom to arrive")
        time.sleep(0.5)
        assert not any(r.message["type"] == "SetCameraPositionMessage" for r in list(c.log)[n:])
        assert tuple(s.client.camera.position) == (2.0, 1.0, 3.0)
        c.orbit_camera()
        # (polled: the orbit's camera messages are more than one, and the client's wait ends at the first)
        c.wait_for(lambda: tuple(c.camera["Position"]["position"]) == fitted
                   and tuple(c.camera["LookAt"]["look_at"])[:2] == fitted[:2], 5, "the view set back")
        poll(lambda: np.allclose(s.client.camera.position, fitted), 5,
             "straight down on the whole map, as fitted")


def test_a_canvas_that_narrowed_without_saying_so_is_framed_again(server):
    """The volunteer's view, as the researcher's (test_researcher_pages): the browser's
    report of a narrowed canvas may carry its size from before, so the page asks again."""
    with ViserTestClient(server.url, report_on_fov=True).connect() as c:
        c.narrow_after_first_fit((896, 800))  # and said 1280 x 800
        enter_as_volunteer(c)
        s = server.apps["volunteer"].sessions()[0]
        poll(lambda: abs(s.fitted_aspect - 896 / 800) < 1e-3, 10, "the view fitted again")
        c.wait_for(lambda: visible_width(c, 896 / 800) >= 5.0 * 0.999, 5, "the 5 m corridor's whole width in view")


def test_a_drive_button_pressed_from_the_keyboard_drives(server):
    """viser sends a hold button's holds only for a pointer: Enter or Space on the focused
    button sends a click alone, which did nothing (an accessibility pass). A click with no
    hold before it drives as a key press does; the click that ends a pointer's press does not
    drive on after its holds."""
    app = server.apps["volunteer"]
    with open_page(server) as c:
        enter_as_volunteer(c)
        s = app.sessions()[0]
        c.click("Forward")
        c.wait_for(lambda: robot_xy(c)[0] > CORRIDOR_START[0] + 0.05, 5.0, "one press to drive the robot")
        wait_still(c)
        assert "Recording" in c.markdown()
        # a pointer's press: holds, then its release's click
        timeouts, clicks = [], []
        drive, pressed = s.robot.drive, app._pressed
        s.robot.drive = lambda *a: (timeouts.append(a[3]), drive(*a))
        app._pressed = lambda *a: (pressed(*a), clicks.append(a))
        c.hold("Forward", 0.3)
        c.click("Forward")
        poll(lambda: clicks, 5.0, "the server to take the click")
        assert timeouts and set(timeouts) == {HOLD_TIMEOUT}, timeouts  # the holds' drives only


def test_skipping_a_scenario_assigns_another(server):
    with open_page(server) as c:
        sid = enter_as_volunteer(c)
        vid = c.local_storage["ganrrt.volunteer"]
        # A skip is for good: one tap only asks; "No" keeps the scenario; a forged "Yes"
        # while nothing was asked does nothing.
        c.click_uuid(c.element("Yes, skip it", shown=None).uuid)
        c.click("Skip this scenario")
        c.wait_markdown("It will not be offered to you again.")
        assert c.element("Skip this scenario") is None and scenario_of(c) == sid
        c.click("No, keep it")
        c.wait_element("Skip this scenario")  # shown before the question is hidden (two messages)
        c.wait_for(lambda: c.element("Yes, skip it") is None, 5.0, "the question to go")
        assert scenario_of(c) == sid
        assert server.store.current_assignment(vid) == sid
        c.click("Skip this scenario")
        c.click("Yes, skip it")
        c.wait_for(lambda: scenario_of(c) != sid, 5.0, "another scenario")
        # the skip is said (the map just changed before, without a word)
        c.wait_markdown(f"**Skipped {sid}**: it is not offered to you again. Here is another scenario")
        assert server.store.current_assignment(vid) == scenario_of(c)
        assert c.element("Yes, skip it") is None and c.element("Skip this scenario") is not None
        # Skipping the last one too: the end says so, not "you have driven every scenario"
        c.click("Skip this scenario")
        c.click("Yes, skip it")
        c.wait_markdown("No scenario is left for you")
        md = c.markdown()
        assert "You drove 0 of the 2 scenarios and skipped the others" in md and "driven every" not in md
        assert "Scenario **" not in md  # no line naming the last skipped one, whose map is gone


def test_a_volunteer_may_use_an_id_a_researcher_gave_them(server):
    def beside_the_box():  # the markdown in the id's folder (the status line is out of view there)
        box = c.element("Volunteer id")
        return "\n".join(el.props.get("_markdown", "") for el in list(c.gui.values())
                         if el.type == "GuiMarkdownMessage" and el.container == box.container)

    with open_page(server) as c:
        enter_as_volunteer(c)
        for typed, says in (("bad id!", "An id may use letters"), ("", "Type an id first.")):
            c.set_value("Volunteer id", typed)
            c.click("Use this id")
            c.wait_for(lambda says=says: f"**Not changed:** {says}" in beside_the_box(), what=f"{says!r} beside the box")
            c.wait_markdown(says)  # and in the status line
        c.set_value("Volunteer id", "__lab__")  # an id may hold underscores: they read as typed, not as bold
        c.click("Use this id")
        c.wait_markdown(r"volunteer **\_\_lab\_\_**")
        assert "**Changed.** The scenario above is now this id's" in beside_the_box()
        assert "Not changed" not in beside_the_box()
        c.set_value("Volunteer id", "lab-07")
        c.click("Use this id")
        c.wait_markdown("volunteer **lab-07**")
        assert c.local_storage["ganrrt.volunteer"] == "lab-07"
        # the page of lab-07's own scenario ("Ready." may still be the one of __lab__'s, a step before)
        poll(lambda: server.store.current_assignment("lab-07") == scenario_of(c), 10, "lab-07's scenario shown")
        c.wait_markdown("Ready.")
        drive_forward_to_goal(c)
        c.click("Submit")
        c.wait_markdown("Saved. Thank you!")
        assert len(server.store.demos(volunteer="lab-07")) == 1


def test_a_typed_id_open_in_another_window_is_refused_and_ids_change_a_few_times_a_minute(server):
    """Typing an id paused the window driving it, anyone's (an id guessed), and took over its drive;
    a script changed ids 100 times in 14 s, each a person stored and a scenario handed out (a
    security review)."""
    from app.teleop import ID_CHANGES_PER_MINUTE

    def beside_the_box(c):
        box = c.element("Volunteer id")
        return "\n".join(el.props.get("_markdown", "") for el in list(c.gui.values())
                         if el.type == "GuiMarkdownMessage" and el.container == box.container)

    with open_page(server) as a, open_page(server) as b:
        enter_as_volunteer(a)
        a.set_value("Volunteer id", "lab-07")
        a.click("Use this id")
        a.wait_markdown("volunteer **lab-07**")
        a.wait_markdown("Ready.")
        enter_as_volunteer(b)
        b.set_value("Volunteer id", "lab-07")
        b.click("Use this id")
        b.wait_for(lambda: "**Not changed:** That id is open in another window now" in beside_the_box(b),
                   what="the refusal")
        assert "paused" not in a.markdown() and b.local_storage.get("ganrrt.volunteer") != "lab-07"
        people = lambda: server.store._read("SELECT COUNT(*) AS n FROM people")[0]["n"]  # noqa: E731
        before = people()
        for k in range(ID_CHANGES_PER_MINUTE):
            b.set_value("Volunteer id", f"many-{k}")
            b.click("Use this id")
            b.wait_markdown(f"volunteer **many-{k}**")
        b.set_value("Volunteer id", "one-too-many")
        b.click("Use this id")
        b.wait_for(lambda: "**Not changed:** Too many id changes in a minute" in beside_the_box(b), what="the cap")
        assert b.local_storage["ganrrt.volunteer"] == f"many-{ID_CHANGES_PER_MINUTE - 1}"
        assert people() == before + ID_CHANGES_PER_MINUTE  # the refused ones stored no one


def test_back_to_the_start_screen_forgets_the_role(server):
    with open_page(server) as c:
        enter_as_volunteer(c)
        c.click("Back to the start screen")
        c.wait_element(VOLUNTEER)
        assert "ganrrt.role" not in c.local_storage
        assert c.node(ROBOT) is None
        assert c.element("Forward", shown=None) is None
        assert not c.commands
        enter_as_volunteer(c)  # and back in, same id
        assert c.node(ROBOT) is not None
        c.click("Back to the start screen")
        c.click("Participant: take part in a study")  # another role, then the tab closes
        c.wait_element("Join")
    # every role this tab was in lets go of it (the volunteer's camera hook stayed)
    poll(lambda: not any(app._camera_hooked or app.sessions() for app in server.apps.values()), 10,
         "every role to forget the closed tab")


def test_share_url_requests_are_refused(server):
    with open_page(server) as c:
        c.wait_element(VOLUNTEER)
        c.send({"type": "ShareUrlRequest"})
        time.sleep(0.5)
        assert not any(r.message["type"] == "ShareUrlUpdated" for r in c.log)
        assert server.viser._share_tunnel is None  # no tunnel to viser's share service was opened


def test_serve_is_a_ganrrt_subcommand():
    from app.cli import build_parser

    args = build_parser().parse_args(["--db", "lab.db", "serve", "--port", "0"])
    # The top-level --db survives the subcommand (its own --db is only for `python -m app.server`).
    assert (args.db, args.port, args.host) == ("lab.db", 0, "127.0.0.1")
    assert args.func.__name__ == "run_serve"
    assert build_parser().parse_args(["serve", "--db", "other.db"]).db == "other.db"
    assert args.trusted_proxy == []
    proxied = build_parser().parse_args(["serve", "--trusted-proxy", "127.0.0.1", "--trusted-proxy", "10.0.0.0/8"])
    assert proxied.trusted_proxy == ["127.0.0.1", "10.0.0.0/8"]


def test_a_bad_trusted_proxy_is_refused_before_anything_starts(tmp_path, capsys):
    from app.cli import main

    with pytest.raises(SystemExit) as e:
        main(["--db", str(tmp_path / "g.db"), "serve", "--port", "0", "--trusted-proxy", "proxy.lan"])
    assert e.value.code == 2
    assert "argument --trusted-proxy: 'proxy.lan' is not an IP address or network" in capsys.readouterr().err
    assert not (tmp_path / "g.db").exists()
    with pytest.raises(ValueError, match="'10.0.0.256'"):
        GanrrtServer(tmp_path / "g.db", port=0, verbose=False, trusted_proxies=["10.0.0.256"])
    assert not (tmp_path / "g.db").exists()



def test_serve_on_a_port_in_use_is_refused_not_moved_to_the_next_one(server, tmp_path, capsys, corridor_dataset):
    """viser would take the next free port: a second server beside the first,
    on a port nobody asked for, with the volunteers' pages still on the first."""
    from app.cli import main

    busy = server.port
    rc = main(["--db", str(tmp_path / "second.db"), "serve", "--port", str(busy), "--bundled", str(corridor_dataset)])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"--port {busy}: the port is in use" in err
    with open_page(server) as c:  # the first server goes on serving
        c.wait_element(VOLUNTEER)

def test_volunteers_can_be_given_only_some_scenarios(tmp_path, corridor_dataset, capsys):
    """A researcher serving their own scenarios beside the bundled ones: every scenario without
    a human drive tied, so volunteers were given bundled ones by chance (a QA pass)."""
    from app.cli import main

    srv = GanrrtServer(tmp_path / "app.db", host="127.0.0.1", port=0, bundled=corridor_dataset, verbose=False,
                       volunteer_scenarios=["corridor_b*"])
    assert srv.load_message.endswith("; volunteers drive 1 of the 2 scenarios (corridor_b*)")
    try:
        for _ in range(2):  # two volunteers, both on the one scenario of the pool
            with open_page(srv) as c:
                c.click(VOLUNTEER)
                assert scenario_of(c) == "corridor_b"
        # one who skips it has none left (of the pool: the other scenario is not offered)
        with open_page(srv) as c:
            c.click(VOLUNTEER)
            assert scenario_of(c) == "corridor_b"
            c.click("Skip this scenario")
            c.click("Yes, skip it")
            c.wait_markdown("You drove 0 of the 1 scenarios and skipped the others")
    finally:
        srv.close()
    rc = main(["--db", str(tmp_path / "app.db"), "serve", "--port", "0", "--volunteer-scenarios", "corridor_a, lab_*"])
    assert rc == 2
    assert "--volunteer-scenarios: no stored scenario matches 'lab_*' (see `ganrrt scenarios`)" in capsys.readouterr().err


def test_no_stored_scenarios_says_so(tmp_path):
    srv = GanrrtServer(tmp_path / "empty.db", host="127.0.0.1", port=0, bundled=tmp_path / "nothing",
                       verbose=False)
    try:
        assert "not loaded" in srv.load_message
        with open_page(srv) as c:
            c.click(VOLUNTEER)
            c.wait_markdown("No scenarios are stored yet")
    finally:
        srv.close()


@pytest.mark.parametrize("role, key", [(None, "ganrrt.role"), ("volunteer", "ganrrt.volunteer"),
                                       ("participant", "ganrrt.participant"), ("researcher", "ganrrt.researcher")])
def test_a_visitor_gone_while_their_page_is_built_leaves_nothing_behind(server, role, key):
    """viser runs the connect and disconnect callbacks side by side: a tab that went away
    while the server read its localStorage (a reload, a phone losing signal) was cleaned up
    before its page was registered, and the registration then stayed for good (the welcome
    screen's handles; a volunteer's session ticked at 20 Hz forever)."""
    assert role is None or role in server.apps
    people = server.store.counts()["people"]
    seen_gone = set()  # each page's build ends by asking whether its client left (app/server.py _gone)
    asked = server._gone

    def gone(client):
        if asked(client):
            seen_gone.add(client.client_id)
            return True
        return False
    server._gone = gone
    for k in range(5):
        c = ViserTestClient(server.url, local_storage={"ganrrt.role": role, "ganrrt.volunteer": f"v-gone{k}"}
                            if role else None, drop_on_read=key)
        c.connect()
        poll(lambda: c.closed, 10, "the client to cut its connection")  # noqa: B023
        c.drop()

    def held():
        return {"welcome screens": len(server._welcome),
                **{f"{r} sessions": len(app.sessions()) for r, app in server.apps.items()},
                **{f"{r} camera hooks": len(app._camera_hooked) for r, app in server.apps.items()}}

    poll(lambda: len(seen_gone) == 5, 20, "the five pages' builds to see their client gone")
    end = time.monotonic() + 5.0  # the clean-up that follows, on a loaded machine not at once
    while any(held().values()) and time.monotonic() < end:
        time.sleep(0.05)
    assert not any(held().values()), held()
    assert server.store.counts()["people"] == people, "a person stored for a visit that never was"
    # and the page still works for the next visitor
    with ViserTestClient(server.url) as c:
        c.wait_element("Volunteer: drive the robot", timeout=20)
