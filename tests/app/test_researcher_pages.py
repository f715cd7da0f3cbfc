"""The researcher page's tabs, driven through viser's websocket protocol:
Data (overview, replay, downloads), Compare (every planner, toggles, the
heat map, the animated robot, the metrics), Editor (clicking people onto
the map, the import's checks shown next to what is wrong, saving as a new
scenario, uploads) and Studies (create, follow, report)."""

from __future__ import annotations

import io
import math
import re
import sqlite3
import time
import zipfile

import cv2
import numpy as np
import pytest
from browser_support import APPEAR_MS
from researcher_fixtures import (
    ALICE,
    ResearcherClient,
    make_server,
    open_researcher,
    poll,
    register_models,
    sign_in,
    stop_server,
)
from teleop_fixtures import corridor_map, visible_width

from app.scene_view import camera_tilted
from planner.metrics import point_to_polyline
from storage.store import StudyClosedError


def node_points(c, name: str) -> np.ndarray:
    node = c.node(name)
    return np.asarray(node.props["points"], dtype=np.float32).reshape(-1, 3)


def node_image(c, name: str) -> np.ndarray:
    data = c.node(name).props["_data"]
    buf = data if isinstance(data, np.ndarray) else np.frombuffer(bytes(data), np.uint8)
    return cv2.imdecode(np.asarray(buf, np.uint8), cv2.IMREAD_UNCHANGED)


def visible(c, name: str) -> bool:
    vis = True
    for rec in list(c.log):
        m = rec.message
        if m["type"] == "SetSceneNodeVisibilityMessage" and m["name"] == name:
            vis = m["visible"]
    return vis


# ---------------------------------------------------------------- Data


def test_data_overview_replay_and_dataset_download(rserver):
    store = rserver.store
    with open_researcher(rserver) as c:
        sign_in(c)
        md = c.tab_markdown("Data")
        assert "**6 demonstrations** in use on 3 of 3 scenarios (5 synthetic, 1 teleop); 0 excluded." in md
        assert f"| {ALICE} | 1 | 1 | 1 teleop | 0 |" in md
        assert "| corridor_a | train | 1 | 2 | 1 | 0 |" in md

        # Replay a demo: its path is drawn and the robot drives along it, in time.
        demo = store.demos(scenario="corridor_b")[0]
        c.tab_set("Data", "Scenario", "corridor_b (2 demos)")
        c.tab_set("Data", "Demo", f"#{demo.db_id} {demo.volunteer} ({demo.source})")
        c.wait_tab_markdown("Data", f"{demo.duration:.1f} s")
        # The line above the tabs says what the map shows (viser does not tell the server which tab is open).
        c.wait_markdown(f"**Map** (Data tab): scenario **corridor_b**, demonstration **#{demo.db_id} "
                        f"{demo.volunteer} ({demo.source})** highlighted")
        # Picking it shows it on the map at once, the robot waiting at its start until Replay.
        # (the robot is drawn after the demo: wait for both)
        # (the robot's node and its position are two messages: wait for the position too)
        c.wait_for(lambda: (n := c.node("/researcher/data/layers/demo")) is not None
                   and np.allclose(node_points(c, n.name)[0, :2], demo.xy[0], atol=1e-4)
                   and (r := c.node("/researcher/data/robot")) is not None
                   and np.allclose(r.position[:2], demo.xy[0], atol=1e-4),
                   what="the picked demo drawn, the robot at its start")
        # (both of the scenario's demos start there: wait for the server to have drawn this one, or the
        # pick's redraw, run on viser's thread pool, can come after the Replay click's and stop it)
        data_tab = poll(lambda: rserver.apps["researcher"].sessions()[0].tab("data"), 5, "the Data tab")
        poll(lambda: data_tab.shown == ("corridor_b", demo.db_id), 10, "the picked demo drawn on the server")
        # the scenario's other demo, in grey (waited for: a redraw still under way, a pick's or a
        # refresh's, replaces the layer, and once in a fresh-clone CI run it was between the two)
        c.wait_for(lambda: (o := c.node("/researcher/data/layers/others")) is not None
                   and len(node_points(c, o.name)) > 0, what="the other demo drawn in grey")
        # every animation set, with who set it: in two runs (one a fresh-clone CI's) the replay never
        # moved the robot, and the server was not animating by then; the next failure says why
        app = rserver.apps["researcher"]
        animated, animate = [], app.animate

        def recorded(s, anim):
            import traceback
            animated.append((round(time.monotonic(), 2), anim is not None,
                             " <- ".join(f"{f.name}:{f.lineno}" for f in traceback.extract_stack(limit=6)[-5:-1])))
            animate(s, anim)

        app.animate = recorded
        clicked = time.monotonic()
        c.tab_click("Data", "Replay on the map")
        c.wait_for(lambda: c.node("/researcher/data/robot") is not None, what="the robot")
        poll(lambda: animated and animated[-1][1], 10, "the replay to start")
        # the pick of the same demo handled after the Replay click (viser's thread pool runs a script's
        # quick messages in either order under the session's lock): it stopped the replay at once, the
        # robot left at its start (a fresh-clone CI run); the replay goes on
        session = app.sessions()[0]
        with session.lock:
            data_tab._demo_changed()
            data_tab.show_selected()
        assert session.anim is not None
        drawn = node_points(c, "/researcher/data/layers/demo")
        assert np.allclose(drawn[0, :2], demo.xy[0], atol=1e-4)
        seen = []

        def moved():
            seen.append(np.array(c.node("/researcher/data/robot").position[:2]))
            return np.linalg.norm(seen[-1] - demo.xy[0]) > 0.3

        try:
            # the replay runs in real time on the server's animation thread: on a machine whose cores a
            # training holds it falls behind the demo's own duration (failed so in a CI run beside one)
            c.wait_for(moved, timeout=demo.duration + APPEAR_MS / 1000, what="the robot to drive off the start")
        except TimeoutError as e:  # say what the page had
            distinct = np.unique(np.round(np.array(seen), 3), axis=0)
            raise AssertionError(f"{e}: {len(seen)} robot positions read, {len(distinct)} distinct, last "
                                 f"{seen[-1].tolist()}, start {demo.xy[0].tolist()}; server animating: "
                                 f"{[x.anim is not None for x in rserver.apps['researcher'].sessions()]}; "
                                 f"clicked at {clicked:.2f}, animations set: {animated}; the tab shows {data_tab.shown}, "
                                 f"the scene's owner {rserver.apps['researcher'].sessions()[0].scene_owner}") from e
        assert max(point_to_polyline(np.array(seen), demo.xy)) < 0.05, "along the demo"
        assert c.node("/researcher/data/map").type == "ImageMessage"

        # Exclude one, then download the dataset with and without it.
        c.tab_set("Data", "Reason", "test drive")
        c.tab_click("Data", "Exclude this demo")
        c.wait_tab_markdown("Data", "**Excluded** by Ada on")
        assert "**5 demonstrations** in use" in c.tab_markdown("Data")
        # the scenario list and the line about the map say so too; the grey ones are those training uses
        c.wait_for(lambda: "corridor_b (1 demo in use, 1 excluded)" in c.element("Scenario").props["options"],
                   what="the scenario's label to count the excluded demo")
        c.wait_markdown(f"demonstration **#{demo.db_id} {demo.volunteer} ({demo.source}), excluded** highlighted")
        c.tab_click("Data", "Download the dataset (zip)")
        name, data = c.wait_download()
        assert name.startswith("ganrrt-dataset-") and name.endswith(".zip")
        files = zipfile.ZipFile(io.BytesIO(data)).namelist()
        assert "ganrrt-dataset/maps/corridor.yaml" in files and "ganrrt-dataset/scenarios/corridor_c.json" in files
        assert "ganrrt-dataset/excluded.csv" not in files
        demos_in_zip = [f for f in files if f.startswith("ganrrt-dataset/demos/")]
        assert len(demos_in_zip) == 5 and f"ganrrt-dataset/demos/{demo.id}.json" not in demos_in_zip
        c.wait_tab_markdown("Data", ": 3 scenarios, 5 demonstrations, ")
        c.tab_set("Data", "With excluded demos", True)
        n = len(c.downloads)
        c.tab_click("Data", "Download the dataset (zip)")
        c.wait_for(lambda: len(c.downloads) > n, what="the second download")
        assert c.downloads[-1][0].startswith("ganrrt-dataset-with-excluded-")  # not the first's name
        assert not name.startswith("ganrrt-dataset-with-excluded-")
        zf = zipfile.ZipFile(io.BytesIO(c.downloads[-1][1]))
        assert f"ganrrt-dataset/demos/{demo.id}.json" in zf.namelist()
        listed = zf.read("ganrrt-dataset/excluded.csv").decode().splitlines()  # which one, by whom, why
        assert len(listed) == 2 and listed[1].startswith(f"{demo.id},")
        c.wait_tab_markdown("Data", "(excluded ones too, listed in excluded.csv)")


def _demo_through(scenario: str, volunteer: str, corners, step: float = 0.05):
    """A demonstration along the polyline ``corners``, a pose every ``step`` m."""
    from planner.scenario import Demonstration

    corners = np.asarray(corners, dtype=np.float64)
    pts = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        pts += [a + (b - a) * k / n for k in range(1, n + 1)]
    xy = np.array(pts)
    heading = np.arctan2(*np.diff(xy, axis=0, append=xy[-1:] + (xy[-1:] - xy[-2:-1]))[:, ::-1].T)
    return Demonstration(scenario, volunteer, "teleop", np.column_stack([0.1 * np.arange(len(xy)), xy, heading]))


def _pick_demo(c, scenario_label: str, demo) -> None:
    """Choose ``demo`` in the Data tab (its scenario listed as ``scenario_label``)."""
    c.tab_set("Data", "Scenario", scenario_label)
    c.tab_set("Data", "Demo", f"#{demo.db_id} {demo.volunteer} ({demo.source})")


def test_a_demo_that_runs_where_the_robot_may_not_be_is_flagged(rserver):
    """An imported demonstration may pass nearer a person than the planners keep (0.45 m): no
    planner can follow it there, which nothing told the researcher (the page's robot cannot)."""
    store = rserver.store
    # corridor_a's person stands at (2.5, 1.6): this passes 0.3 m from them for about 0.7 m
    store.save_demo(_demo_through("corridor_a", "eve", [[1.0, 1.0], [2.2, 1.3], [2.8, 1.3], [4.0, 1.0]]))
    store.save_demo(_demo_through("corridor_a", "fay", [[1.0, 1.0], [4.0, 1.0]]))  # 0.6 m from them
    close = store.demos(scenario="corridor_a", volunteer="eve")[0]
    clear = store.demos(scenario="corridor_a", volunteer="fay")[0]
    with open_researcher(rserver) as c:
        sign_in(c)
        _pick_demo(c, "corridor_a (4 demos)", close)
        md = c.wait_tab_markdown("Data", "run where the robot may not be")
        metres = float(re.search(r"\*\*([0-9.]+) m of it run where the robot may not be", md).group(1))
        assert 0.4 < metres < 1.0, md
        assert "(nearer than 0.45 m to a person)" in md and "wall" not in md
        c.tab_set("Data", "Demo", f"#{clear.db_id} fay (teleop)")
        c.wait_tab_markdown("Data", "**fay**")
        assert "may not be" not in c.tab_markdown("Data")


def test_a_demo_far_longer_than_the_shortest_way_is_flagged(rserver):
    """Circling drives were stored and listed like any other: nothing told the researcher to look."""
    from planner.planners import plan

    store = rserver.store
    store.save_demo(_demo_through("corridor_a", "bob", [[1.0, 1.0], [1.0, 0.6], [4.5, 0.6], [1.5, 0.6],
                                                         [4.5, 0.6], [4.0, 1.0]]))
    circling = store.demos(scenario="corridor_a", volunteer="bob")[0]
    with open_researcher(rserver) as c:
        sign_in(c)
        _pick_demo(c, "corridor_a (3 demos)", circling)
        md = c.wait_tab_markdown("Data", "times as long as the shortest way")
        shortest = plan(store.scenario("corridor_a"), "astar").length  # the corridor's 3 m, in A*'s steps
        assert 2.9 < shortest < 3.3 and circling.length > 10
        assert f"**{circling.length / shortest:.1f} times as long as the shortest way** ({shortest:.1f} m)" in md
        assert "a detour, or driving in circles? Replay it before training on it." in md
        other = store.demos(scenario="corridor_a", volunteer=ALICE)[0]  # an ordinary drive: no flag
        c.tab_set("Data", "Demo", f"#{other.db_id} {ALICE} ({other.source})")
        c.wait_tab_markdown("Data", f"{other.duration:.1f} s")
        assert "shortest way" not in c.tab_markdown("Data")


def test_the_map_is_framed_again_when_the_canvas_changes_shape(rserver):
    """A reload framed the map for the canvas size known before the browser reported its
    own, and nothing framed it again (the start sat under the panel); a zoom stays."""
    app = rserver.apps["researcher"]
    with open_researcher(rserver) as c:
        sign_in(c)
        c.wait_markdown("**Map** (Data tab)")
        s = poll(lambda: app.sessions() and app.sessions()[0], 5, "the session")
        bounds = corridor_map().bounds
        poll(lambda: s.fitted is not None and abs(s.fitted[1] - 1280 / 800) < 1e-3, 5, "the first framing")
        assert s.fitted[0] == tuple(bounds)
        wide = tuple(s.client.camera.position)
        c.send_camera(position=(2.0, 1.0, 4.0), look_at=(2.0, 1.0, 0.0))  # the researcher zooms in: kept
        poll(lambda: abs(s.client.camera.position[2] - 4.0) < 1e-6, 5, "the zoom to arrive")
        time.sleep(0.3)
        assert abs(s.client.camera.position[2] - 4.0) < 1e-6 and abs(s.fitted[1] - 1280 / 800) < 1e-3
        c.size = (400, 800)  # a portrait canvas: framed again, the whole map in view
        c.send_camera(position=(2.0, 1.0, 4.0), look_at=(2.0, 1.0, 0.0))
        poll(lambda: abs(s.fitted[1] - 0.5) < 1e-3, 5, "the map to be framed again")
        cam = s.client.camera
        xmin, ymin, xmax, ymax = bounds
        half_w = cam.position[2] * math.tan(cam.fov / 2) * 0.5  # the half height times the aspect
        assert cam.position[2] > wide[2] and half_w >= (xmax - xmin) / 2 * 0.999
        framed = tuple(cam.position)
        c.orbit_camera()  # a drag that missed: the view straight down again, on the whole map
        # (polled: a camera message of an earlier framing can arrive first and end the client's wait
        # while the orbit's own is still on its way; a CI run read the tilt in between)
        poll(lambda: not camera_tilted(s.client) and np.allclose(s.client.camera.position, framed), 5,
             "the view straight down on the whole map again")


def test_a_canvas_that_narrowed_without_saying_so_is_framed_again(rserver):
    """viser's browser can report a resized canvas with its size from before (seen after a
    reload on a loaded machine: the map framed for the whole window, its left part cut off
    and its right part under the panel, until the researcher moved the view). The page asks
    the browser for its canvas again after framing, and frames the map for what it says."""
    app = rserver.apps["researcher"]
    with open_researcher(rserver, report_on_fov=True) as c:
        c.narrow_after_first_fit((896, 800))  # the panel docked; the browser's report said 1280 x 800
        sign_in(c)
        s = poll(lambda: app.sessions() and app.sessions()[0], 5, "the session")
        poll(lambda: s.fitted is not None and abs(s.fitted[1] - 896 / 800) < 1e-3, 10, "the map framed again")
        xmin, ymin, xmax, ymax = corridor_map().bounds
        c.wait_for(lambda: visible_width(c, 896 / 800) >= (xmax - xmin) * 0.999, 5, "the whole width in view")


def test_another_researchers_change_refreshes_the_lists_but_leaves_the_map_alone(rserver):
    """A's Data tab lists are refreshed when B excludes a demo; what A looks at on the map (Compare) stays."""
    with open_researcher(rserver) as a, open_researcher(rserver) as b:
        sign_in(a, name="Ada")
        sign_in(b, name="Bob")
        pick_compare_scenario(a, "corridor_b")
        a.tab_click("Compare", "Show and plan")
        a.wait_tab_markdown("Compare", "planned path(s)", timeout=30)
        a.wait_for(lambda: not any(n.startswith("/researcher/data") for n in a.scene_names()), what="Data's map gone")
        a.wait_markdown("**Map** (Compare tab): scenario **corridor_b**")
        compare_nodes = sorted(n for n in a.scene_names() if n.startswith("/researcher/compare"))
        b.tab_set("Data", "Reason", "a test")
        b.tab_click("Data", "Exclude this demo")
        b.wait_tab_markdown("Data", "**Excluded** by Bob on")
        a.wait_tab_markdown("Data", "**5 demonstrations** in use")
        assert not any(n.startswith("/researcher/data") for n in a.scene_names())
        assert sorted(n for n in a.scene_names() if n.startswith("/researcher/compare")) == compare_nodes
        assert "**Map** (Compare tab): scenario **corridor_b**" in a.markdown()


def test_a_demo_excluded_on_another_page_is_said_excluded_in_the_line_over_this_pages_map(rserver):
    """Both on the Data tab with the same demo on the map: when B excluded it, A's lists said
    "excluded", the line above A's tabs still named it as included (a QA pass with two researchers)."""
    with open_researcher(rserver) as a, open_researcher(rserver) as b:
        sign_in(a, name="Ada")
        sign_in(b, name="Bob")
        a.wait_markdown("**Map** (Data tab): scenario")
        line = next(m for m in a.markdown().splitlines() if m.startswith("**Map** (Data tab)"))
        assert "highlighted" in line and "excluded" not in line
        b.tab_set("Data", "Reason", "a test")
        b.tab_click("Data", "Exclude this demo")
        b.wait_tab_markdown("Data", "**Excluded** by Bob on")
        a.wait_tab_markdown("Data", "**Excluded** by Bob on")
        a.wait_markdown(line.replace(")** highlighted", "), excluded** highlighted"))


def test_what_other_processes_store_reaches_the_lists_without_a_reload(rserver):
    """A volunteer's drive, a terminal's training or import: the Data tab's counts, the model
    lists and the scenario lists follow within seconds; the map stays as it is."""
    store = rserver.store
    with open_researcher(rserver) as c:
        sign_in(c)
        md = c.wait_tab_markdown("Data", "demonstrations** in use")
        before = re.search(r"\*\*(\d+) demonstrations\*\* in use", md).group(1)
        store.save_demo(_demo_through("corridor_a", "gus", [[1.0, 1.0], [2.0, 0.6], [3.0, 0.6], [4.0, 1.0]]))
        c.wait_tab_markdown("Data", f"**{int(before) + 1} demonstrations** in use", timeout=10)
        c.wait_for(lambda: any(o.startswith("corridor_a (") and "demos" in o
                               for o in c.in_tab("Data", "Scenario").props["options"]), what="corridor_a listed")
        assert list(c.in_tab("Compare", "Heat map").props["options"]) == ["off"]
        register_models(store)
        c.wait_for(lambda: "GAN-RTIRL gan-rtirl:1 (the app's)" in c.in_tab("Compare", "Heat map").props["options"],
                   timeout=10, what="the model trained elsewhere offered for the heat map")
        excluded = store.demos(scenario="corridor_a", volunteer="gus")[0]
        store.exclude_demo(excluded.db_id, by="Bob", reason="a test")
        c.wait_tab_markdown("Data", f"**{before} demonstrations** in use", timeout=10)


# ---------------------------------------------------------------- Compare


def pick_compare_scenario(c, sid: str) -> None:
    """Pick ``sid`` in Compare and wait for the pick's own redraw: viser runs callbacks on a
    thread pool, so a Show and plan sent right behind the pick can run first, and the pick's
    redraw then drops the plans it started."""
    if c.in_tab("Compare", "Scenario").value == sid:
        return  # no change, no redraw
    c.tab_set("Compare", "Scenario", sid)
    c.wait_tab_markdown("Compare", f"**{sid}**: ")


def test_a_pick_that_runs_after_its_show_and_plan_keeps_the_plan(rserver):
    """viser runs the Scenario dropdown's callback and the Show and plan click's on a pool: a
    click right behind a pick can run first. The pick's redraw then dropped the plan the click
    had started (the status stayed "Planning with ..."). Run in that order here."""
    app = rserver.apps["researcher"]
    with open_researcher(rserver) as c:
        sign_in(c)
        s = app.sessions()[0]
        tab = s.tab("compare")
        cid = s.client.client_id
        with s.lock:
            tab.scenario.value = "corridor_c"  # what the pick's message set, before either callback ran
        app._act(cid, lambda _s: tab.show_and_plan(), "Show and plan")
        app._act(cid, lambda _s: tab.picked(), "Scenario")  # the pick's own callback, last
        c.wait_tab_markdown("Compare", "planned path(s)", timeout=30)
        assert tab.view.scenario.id == "corridor_c" and tab.planned


def test_compare_planners_toggles_heat_map_robot_and_metrics(rserver):
    store = rserver.store
    with open_researcher(rserver) as c:
        sign_in(c)
        # Picking a scenario shows its map and demonstrations at once; planning waits for the button.
        demos_a = [d.xy for d in store.demos(scenario="corridor_c")]
        c.tab_set("Compare", "Scenario", "corridor_c")  # not the one the list opens on: a change
        c.wait_tab_markdown("Compare", f"**corridor_c**: {len(demos_a)} demonstration(s). **Show and plan** plans it.")
        c.wait_for(lambda: c.node("/researcher/compare/map") is not None, what="the map")
        c.wait_markdown("**Map** (Compare tab): scenario **corridor_c**")
        drawn = node_points(c, "/researcher/compare/layers/demo")
        assert np.allclose(drawn[0, :2], demos_a[0][0], atol=1e-4)
        assert not [n for n in c.scene_names() if n.startswith("/researcher/compare/layers/") and
                    not n.endswith("/demo")]  # no planned path yet
        # Without models the learned planners are skipped, with a note each.
        pick_compare_scenario(c, "corridor_b")
        c.tab_click("Compare", "Show and plan")
        md = c.wait_tab_markdown("Compare", "planned path(s)", timeout=30)
        assert "3 planned path(s)" in md
        assert "RTIRL: skipped: no rtirl model is stored" in md and "GAN-RRT*: skipped" in md
        c.click("Sign out")

        register_models(store)
        sign_in(c)
        pick_compare_scenario(c, "corridor_b")
        c.tab_click("Compare", "Show and plan")
        md = c.wait_tab_markdown("Compare", "6 planned path(s)", timeout=30)
        scn = store.scenario("corridor_b")
        for layer in ("rrt", "astar", "rrt_", "rtirl", "nn-rrt_", "gan-rrt_", "demo"):
            pts = node_points(c, f"/researcher/compare/layers/{layer}")
            assert len(pts) >= 2
            if layer != "demo":
                assert math.dist(pts[0, :2], scn.start.xy) < 1e-3
                assert math.dist(pts[-1, :2], scn.goal.xy) <= scn.goal_tolerance + 1e-6
        # where NN-RRT* and GAN-RRT* plan the same path, the green shows round the pink (it lay under it):
        # GAN-RRT* narrower and above, both under the people
        from app.scene_view import Z_PERSON

        nn, gan = (c.node(f"/researcher/compare/layers/{k}") for k in ("nn-rrt_", "gan-rrt_"))
        assert gan.props["thickness"] < nn.props["thickness"]
        z_nn, z_gan = (float(node_points(c, f"/researcher/compare/layers/{k}")[0, 2]) for k in ("nn-rrt_", "gan-rrt_"))
        assert z_nn < z_gan < Z_PERSON
        # The metrics table: each planner against the two demos (sent after the status line).
        table = c.wait_tab_markdown("Compare", "| demo #")
        for label in ("RRT", "A*", "RRT*", "RTIRL (rtirl:1)", "NN-RRT* (nn-rtirl:1)", "GAN-RRT* (gan-rtirl:1)"):
            row = next(r for r in table.splitlines() if r.startswith(f"| {label} |"))
            assert " of 2 |" in row, row
        assert "| demo #" in table

        # Toggled off and on again.
        c.tab_set("Compare", "RRT (grey)", False)
        c.wait_for(lambda: not visible(c, "/researcher/compare/layers/rrt"), what="RRT hidden")
        assert visible(c, "/researcher/compare/layers/gan-rrt_")
        c.tab_set("Compare", "RRT (grey)", True)
        c.wait_for(lambda: visible(c, "/researcher/compare/layers/rrt"), what="RRT shown")

        # The GAN model's cost as a heat map: free cells coloured, walls clear.
        c.tab_set("Compare", "Heat map", "GAN-RTIRL gan-rtirl:1 (the app's)")
        c.wait_tab_markdown("Compare", "Cost of **gan-rtirl:1**", timeout=20)
        heat = node_image(c, "/researcher/compare/heat")
        assert heat.shape == (40, 100, 4)
        assert heat[0, 50, 3] == 0 and heat[20, 50, 3] > 100  # wall row on top, corridor in the middle
        tab = rserver.apps["researcher"].sessions()[0].tab("compare")
        poll(lambda: tab.shown_heat is not None, 5, "the server to note the heat map shown")  # set after its line
        assert np.array_equal(cv2.cvtColor(heat, cv2.COLOR_BGRA2RGBA), tab.shown_heat.rgba)
        # its colour bar under it: the words had the range, nothing showed which colour is which
        from app.researcher_scene import heat_colours, heat_legend

        c.wait_for(lambda: c.element("Cost colours") is not None, what="the colour bar on the page")
        bar = heat_legend(tab.shown_heat)
        assert np.array_equal(tab.heat_bar.image, bar)
        assert (bar[10, 6] == heat_colours(0.0)).all() and (bar[10, -7] == heat_colours(1.0)).all()
        # above the map (the node and its position are two messages)
        c.wait_for(lambda: c.node("/researcher/compare/heat").position[2] > 0, what="the heat map above the map")

        # The robot along the GAN-RRT* path.
        c.tab_set("Compare", "Follow", "GAN-RRT* path")
        c.tab_click("Compare", "Animate the robot")
        path = node_points(c, "/researcher/compare/layers/gan-rrt_")[:, :2]
        # (the robot's node and its position are two messages: a node just made reads the origin)
        c.wait_for(lambda: (r := c.node("/researcher/compare/robot")) is not None
                   and point_to_polyline(np.array([r.position[:2]]), path)[0] < 0.02, what="the robot on its path")
        seen = []

        def moved():
            seen.append(np.array(c.node("/researcher/compare/robot").position[:2]))
            return np.linalg.norm(seen[-1] - path[0]) > 0.3

        c.wait_for(moved, timeout=5, what="the robot to drive along the path")
        assert max(point_to_polyline(np.array(seen), path)) < 0.02


def test_the_heat_map_colours_only_where_the_robot_can_go_from_the_start():
    """The unknown grey round a building and a room no door leads to are free to map_server: the
    heat map covered them, and their costs stretched its colour scale."""
    from app.researcher_compare import heat_cells
    from app.researcher_scene import heat_map
    from planner.scenario import GridMap, Pose, Scenario

    img = np.full((60, 100), 205, np.uint8)  # unknown grey all round
    img[10:50, 10:90] = 0  # the building's walls
    img[12:48, 12:60] = 254  # the room with the start and the goal
    img[12:48, 62:88] = 254  # a room no door leads to
    gm = GridMap(name="building", image=img, resolution=0.05, origin=(0.0, 0.0, 0.0))
    scn = Scenario(id="building_a", map=gm, start=Pose(1.0, 1.5, 0.0), goal=Pose(2.5, 1.5, 0.0))
    cells = heat_cells(scn)
    assert cells[30, 30] and not cells[30, 70] and not cells[2, 2] and not cells[30, 11]
    assert np.array_equal(cells, np.flipud(img == 254) & (np.arange(100) < 61)[None, :])
    values = np.where(np.flipud(img == 205), 100.0, 1.0) + np.linspace(0, 1, 100)[None, :]
    heat = heat_map(values, cells)
    alpha = np.flipud(heat.rgba[..., 3])  # back to y up
    assert np.array_equal(alpha > 0, cells)
    assert heat.high < 3  # the grey's costly cells no longer set the top of the scale


def test_a_plan_of_under_a_millisecond_is_not_said_to_take_none():
    """RRT's 0.4 ms read "0" in Compare's time column (a QA pass)."""
    from app.researcher_compare import plan_ms

    assert (plan_ms(0.0004), plan_ms(0.0094), plan_ms(0.0316)) == ("0.4", "9.4", "32")


def test_compares_choices_are_kept_over_a_reload(rserver):
    """A reload lost the scenario, seed and toggles chosen (the tab's state is per connection)."""
    with open_researcher(rserver) as c:
        sign_in(c)
        pick_compare_scenario(c, "corridor_b")
        c.tab_set("Compare", "Seed", 7)
        c.tab_set("Compare", "RRT (grey)", False)
        c.tab_click("Compare", "Show and plan")
        c.wait_tab_markdown("Compare", "planned path(s)", timeout=30)
        storage = dict(c.local_storage)
    with ResearcherClient(rserver.url, local_storage=storage).connect() as c:  # the reload
        c.wait_markdown("Signed in as **Ada**", timeout=15)
        c.wait_tab_markdown("Compare", "Your choices are back (scenario **corridor_b**, seed 7); **Show and plan**")
        assert c.in_tab("Compare", "Scenario").value == "corridor_b" and c.in_tab("Compare", "Seed").value == 7
        assert c.in_tab("Compare", "RRT (grey)").value is False and c.in_tab("Compare", "A* (orange)").value is True
        c.click("Sign out")
        c.wait_markdown("Signed out.")
    with open_researcher(rserver) as c:  # a new session: the tab as it opens
        sign_in(c)
        c.wait_tab_markdown("Compare", "Pick a scenario, then **Show and plan**.")


# ---------------------------------------------------------------- Editor


def click_mode(c, mode: str) -> None:
    """Set what a click on the Editor's map does, and wait until the server has it
    (a click is read with the mode set when its callback runs)."""
    c.tab_set("Editor", "Clicking the map", mode)
    c.wait_tab_markdown("Editor", f"Clicking the map **{mode}**")


def drawn_people(c) -> list[tuple[float, float]]:
    """Where the Editor's map shows people (one pose each in the instanced heads mesh)."""
    node = c.node("/researcher/editor/people/heads")
    return [] if node is None else [tuple(xy) for xy in node.props["batched_positions"].reshape(-1, 3)[:, :2]]


def new_corridor_draft(c) -> None:
    """Signed in, a new draft on the corridor map with its start and goal, clicks adding people."""
    sign_in(c)
    c.tab_set("Editor", "Map", "corridor")
    c.tab_click("Editor", "New scenario on this map")
    c.wait_tab_markdown("Editor", "Editing a new scenario on map **corridor**")
    place_start_and_goal(c, (1.0, 1.0), (4.0, 1.0))
    click_mode(c, "adds a person")


def place_start_and_goal(c, start, goal) -> None:
    """Click the start (the draft's first mode), then the goal; the draft is valid after."""
    c.click_map(*start)
    c.wait_tab_markdown("Editor", f"Start ({start[0]:g}, {start[1]:g}), heading 0 deg.")
    click_mode(c, "sets the goal")
    c.click_map(*goal)
    c.wait_tab_markdown("Editor", "Valid: passes the same checks as an import.")


def test_editor_rejects_a_person_in_a_wall_and_saves_a_new_scenario(rserver):
    store = rserver.store
    with open_researcher(rserver) as c:
        sign_in(c)
        c.tab_set("Editor", "Map", "corridor")
        c.tab_click("Editor", "New scenario on this map")
        c.wait_tab_markdown("Editor", "Editing a new scenario on map **corridor**")
        c.wait_markdown("**Map** (Editor tab): the draft on map **corridor**")
        # the map's image is a message of its own, after the line (late on a loaded machine)
        c.wait_for(lambda: c.node("/researcher/editor/map") is not None, timeout=APPEAR_MS / 1000,
                   what="the Editor's map")
        assert c.in_tab("Editor", "Clicking the map").value == "sets the start"
        place_start_and_goal(c, (1.0, 1.0), (4.0, 1.0))

        # A click off the map says so, until the next action (it had stayed for good).
        c.click_map(8.0, -5.0)
        c.wait_tab_markdown("Editor", "**(8, -5) is outside the map.**")

        # A person clicked into the lower wall (0 < y < 0.1): refused, next to the person.
        click_mode(c, "adds a person")
        assert "is outside the map" not in c.tab_markdown("Editor")
        c.click_map(2.5, 0.05)
        c.wait_tab_markdown("Editor", "**Person 1** at (2.5, 0.05): stands inside an obstacle")
        # the panel's markdown blocks arrive one message each: wait for the problems list too (a
        # snapshot taken between them once read the list before its update, in a CI run)
        c.wait_tab_markdown("Editor", "`person 1`: stands inside an obstacle")
        c.wait_for(lambda: c.in_tab("Editor", "Save as a new scenario").props["disabled"],
                   what="Save disabled (sent after the problems list)")
        ring = c.wait_for(lambda: c.node("/researcher/editor/overlay/problems/0"), what="the red ring")
        assert tuple(np.asarray(ring.props["colors"]).reshape(-1, 3)[0]) == (230, 30, 30)
        assert np.allclose(node_points(c, "/researcher/editor/overlay/problems/0")[:, :2].mean(axis=0),
                           (2.5, 0.05), atol=0.05)
        label = c.wait_for(lambda: c.node("/researcher/editor/overlay/problems/0_label"), what="the ring's label")
        assert label.props["text"] == "person 1: stands inside an obstacle"
        # The server checks again on save, whatever the browser's button state.
        c.click_uuid(c.in_tab("Editor", "Save as a new scenario").uuid)
        c.wait_tab_markdown("Editor", "**Not saved:** fix the problems")
        assert store.scenario("corridor_s1") is None

        # Moved into the corridor, turned and grouped with a second person: valid.
        click_mode(c, "moves the selected person")
        c.click_map(2.5, 1.6)
        c.wait_tab_markdown("Editor", "Valid: passes")
        assert c.node("/researcher/editor/overlay/problems/0") is None
        c.tab_set("Editor", "Facing (deg)", 180)
        c.tab_set("Editor", "Group", 1)
        c.wait_for(lambda: rserver.apps["researcher"].sessions()[0].tab("editor").draft.pedestrians[0].group == 1,
                   what="the person grouped")
        click_mode(c, "adds a person")
        c.click_map(3.2, 1.6)
        c.wait_tab_markdown("Editor", "2 people; person 2 selected.")
        c.click_map(3.2, 1.6)  # a double click's second click: it had added person 3 where person 2 stands
        c.wait_tab_markdown("Editor", "**Person 2 stands there already (selected).**")
        assert "2 people; person 2 selected." in c.tab_markdown("Editor")
        c.click_map(3.4, 1.6)  # a person 0.2 m from person 2: named as the panel numbers them
        md = c.wait_tab_markdown("Editor", "3 people; person 3 selected.")
        assert "**Person 3** at (3.4, 1.6): stands 0.20 m from person 2; two people need at least 0.3 m " \
               "between them (chest to back)" in md and "pedestrians[" not in md
        label = c.wait_for(lambda: c.node("/researcher/editor/overlay/problems/0_label"), what="the label")
        assert label.props["text"] == "person 3: stands 0.20 m from person 2"  # short beside the ring
        c.wait_for(lambda: len(drawn_people(c)) == 3, what="three people on the map")
        assert not c.in_tab("Editor", "Remove this person").props["disabled"]
        c.tab_click("Editor", "Remove this person")
        c.wait_tab_markdown("Editor", "2 people; none selected.")
        c.wait_for(lambda: c.in_tab("Editor", "Remove this person").props["disabled"], what="Remove disabled")
        c.wait_for(lambda: np.allclose(drawn_people(c), [(2.5, 1.6), (3.2, 1.6)]), what="person 3 gone from the map")
        c.tab_set("Editor", "Person", "person 2")
        c.wait_tab_markdown("Editor", "2 people; person 2 selected.")
        click_mode(c, "turns the selected person toward it")
        c.click_map(2.5, 1.6)
        c.wait_tab_markdown("Editor", "Valid: passes")  # (already shown: the turn redraws the overlay)
        c.wait_for(lambda: c.node("/researcher/editor/overlay/groups/1") is not None, what="the group drawn")
        assert c.in_tab("Editor", "New scenario id").value == "corridor_s1"
        save = c.in_tab("Editor", "Save as a new scenario").uuid
        c.click_uuid(save)
        c.click_uuid(save)  # a double click: the second found the id moved on, and stored a copy
        c.wait_tab_markdown("Editor", "Saved as **corridor_s1**; change something to save another")
        c.wait_for(lambda: c.in_tab("Editor", "Save as a new scenario").props["disabled"], what="Save disabled")
        c.tab_set("Editor", "Split", "train")  # an action after both clicks: they have been handled
        c.wait_tab_markdown("Editor", "**Saved as corridor_s1** (2 people, split train)")
        assert store.scenario("corridor_s1_e1") is None
        c.tab_set("Editor", "Facing (deg)", 90)  # a change: Save again makes the next copy
        c.wait_tab_markdown("Editor", "Valid: passes")
        c.tab_click("Editor", "Save as a new scenario")
        c.wait_tab_markdown("Editor", "**Saved as corridor_s1_e1**")

    assert math.isclose(store.scenario("corridor_s1_e1").pedestrians[1].yaw, math.pi / 2)  # person 2, selected
    scn = store.scenario("corridor_s1")
    assert [(p.x, p.y, p.group) for p in scn.pedestrians] == [(2.5, 1.6, 1), (3.2, 1.6, 1)]
    assert math.isclose(scn.pedestrians[0].yaw, math.pi) and math.isclose(abs(scn.pedestrians[1].yaw), math.pi)
    assert (scn.start.xy, scn.goal.xy, scn.split) == ((1.0, 1.0), (4.0, 1.0), "train")
    origin = sqlite3.connect(store.path).execute("SELECT origin FROM scenarios WHERE id = 'corridor_s1'").fetchone()
    assert origin == ("editor",)


def test_problem_labels_side_by_side_do_not_write_over_each_other(rserver):
    """Two people in a wall side by side got a label each at the same height: the two texts overlapped."""
    with open_researcher(rserver) as c:
        new_corridor_draft(c)
        c.click_map(2.7, 0.05)  # both right of the middle: their labels go to the left of their rings
        c.wait_tab_markdown("Editor", "`person 1`: stands inside an obstacle")
        c.click_map(3.3, 0.05)
        md = c.wait_tab_markdown("Editor", "`person 2`: stands inside an obstacle")
        assert "`person 1`: stands inside an obstacle" in md  # the panel names both
        c.wait_for(lambda: c.node("/researcher/editor/overlay/problems/1"), what="the second red ring")
        assert c.node("/researcher/editor/overlay/problems/0") is not None
        labels = [c.node(f"/researcher/editor/overlay/problems/{k}_label") for k in (0, 1)]
        assert [lb is not None for lb in labels] == [True, False], "one label, beside the first ring"
        click_mode(c, "moves the selected person")
        c.click_map(3.3, 1.6)  # person 2 into the corridor: its ring goes; person 1 keeps ring and label
        c.wait_for(lambda: "`person 2`" not in c.tab_markdown("Editor"), what="person 2's problem gone")
        # the overlay is drawn again node by node (removed, then each ring and label): wait for each
        c.wait_for(lambda: c.node("/researcher/editor/overlay/problems/1") is None, what="person 2's ring gone")
        label = c.wait_for(lambda: c.node("/researcher/editor/overlay/problems/0_label"), what="person 1's label")
        assert label.props["text"] == "person 1: stands inside an obstacle"


def test_an_unsaved_draft_is_kept_over_a_reload_until_sign_out(rserver):
    """A reload lost the draft (the tab's state is per connection): minutes of placing people gone."""
    with open_researcher(rserver) as c:
        new_corridor_draft(c)
        c.click_map(2.5, 1.6)
        c.wait_tab_markdown("Editor", "1 person; person 1 selected.")
        c.tab_set("Editor", "New scenario id", "kept_draft")
        poll(lambda: rserver.apps["researcher"].sessions()[0].tab("editor").new_id.value == "kept_draft", 5,
             "the id on the server")
        storage = dict(c.local_storage)

    with ResearcherClient(rserver.url, local_storage=storage).connect() as c:  # the reload
        c.wait_markdown("Signed in as **Ada**", timeout=15)
        c.wait_tab_markdown("Editor", "Your unsaved draft is back")
        # each waited for: the panel's lines are messages of their own, applied by this client one by one
        # (read once right after the first, a CI run found the next ones not yet there)
        c.wait_tab_markdown("Editor", "1 person; person 1 selected.")
        c.wait_tab_markdown("Editor", "Start (1, 1), heading 0 deg; goal (4, 1).")
        assert c.in_tab("Editor", "New scenario id").value == "kept_draft"
        assert c.in_tab("Editor", "Clicking the map").value == "adds a person"
        c.wait_markdown("**Map** (Data tab)")  # the page opens on the Data tab; the draft waits for Show
        c.tab_click("Editor", "Show the draft on the map")
        c.wait_markdown("**Map** (Editor tab): the draft on map **corridor**")
        c.wait_for(lambda: len(drawn_people(c)) == 1, what="the kept person drawn")
        sent: list[str] = []  # what the next click draws: the people as one layer, not a node per person
        c.listeners.append(lambda rec: sent.append(rec.message.get("name", "")))
        c.click_map(3.5, 0.6)  # and it goes on being edited: a second person
        c.wait_tab_markdown("Editor", "2 people; person 2 selected.")
        c.wait_for(lambda: len(drawn_people(c)) == 2, what="person 2 drawn")
        assert np.allclose(drawn_people(c), [(2.5, 1.6), (3.5, 0.6)])
        people_nodes = sorted({n for n in sent if n.startswith("/researcher/editor/people")})
        assert people_nodes == ["/researcher/editor/people", "/researcher/editor/people/bodies",
                                "/researcher/editor/people/heads", "/researcher/editor/people/keep_out"]
        assert "Your unsaved draft is back" not in c.tab_markdown("Editor")
        c.tab_click("Editor", "Save as a new scenario")
        c.wait_tab_markdown("Editor", "**Saved as kept_draft**")
        c.click("Sign out")
        c.wait_markdown("Signed out.")
    scn = rserver.store.scenario("kept_draft")
    assert [p.xy for p in scn.pedestrians] == [(2.5, 1.6), (3.5, 0.6)] and scn.start.xy == (1.0, 1.0)

    with open_researcher(rserver) as c:  # signed out: a new session starts without a draft
        sign_in(c)
        c.wait_tab_markdown("Editor", "No draft yet")


def test_editing_a_scenario_with_demos_saves_a_copy(rserver):
    store = rserver.store
    before = store.scenario("corridor_a")
    spec = sqlite3.connect(store.path).execute("SELECT spec FROM scenarios WHERE id = 'corridor_a'").fetchone()
    with open_researcher(rserver) as c:
        sign_in(c)
        c.tab_set("Editor", "Scenario", "corridor_a")
        c.tab_click("Editor", "Edit a copy of it")
        c.wait_tab_markdown("Editor", "a copy of **corridor_a**, which has 2 demonstration(s) and stays as it is")
        assert c.in_tab("Editor", "New scenario id").value == "corridor_a_e1"
        click_mode(c, "selects a person")
        c.click_map(2.45, 1.55)
        c.wait_tab_markdown("Editor", "person 1 selected.")
        click_mode(c, "moves the selected person")
        c.click_map(2.0, 1.6)
        c.wait_for(lambda: rserver.apps["researcher"].sessions()[0].tab("editor").draft.pedestrians[0].x == 2.0,
                   what="the person moved")
        # The original id is refused: a stored scenario is never changed.
        c.tab_set("Editor", "New scenario id", "corridor_a")
        c.wait_tab_markdown("Editor", "`id`: 'corridor_a' is already used by a stored scenario")
        c.tab_set("Editor", "New scenario id", "Corridor_A")  # the same file on macOS or Windows
        c.wait_tab_markdown("Editor", "`id`: 'Corridor_A' differs from the stored 'corridor_a' only in letter case")
        c.click_uuid(c.in_tab("Editor", "Save as a new scenario").uuid)
        c.wait_tab_markdown("Editor", "**Not saved:**")
        # A start next to the wall is shown at the start.
        c.tab_set("Editor", "New scenario id", "corridor_a_e1")
        click_mode(c, "sets the start")
        c.click_map(1.0, 0.2)
        md = c.wait_tab_markdown("Editor", "**Start:** (1, 0.2) is 0.1")
        assert "m from an obstacle; the robot, of radius 0.2 m, does not fit there" in md
        c.click_map(1.0, 1.0)
        c.wait_tab_markdown("Editor", "Valid: passes")
        c.tab_click("Editor", "Save as a new scenario")
        c.wait_tab_markdown("Editor", "**Saved as corridor_a_e1**")
        c.wait_for(lambda: c.in_tab("Editor", "New scenario id").value == "corridor_a_e2",
                   what="further edits to become another copy")
        # Compare planners on it from the editor.
        c.tab_click("Editor", "Compare planners on it")
        c.wait_tab_markdown("Compare", "**corridor_a_e1**: 0 demonstration(s)", timeout=30)

    after = sqlite3.connect(store.path).execute("SELECT spec FROM scenarios WHERE id = 'corridor_a'").fetchone()
    assert after == spec and len(store.demos(scenario="corridor_a")) == 2
    assert store.scenario("corridor_a").pedestrians == before.pedestrians
    copy = store.scenario("corridor_a_e1")
    assert copy.pedestrians[0].xy == (2.0, 1.6) and copy.map.name == "corridor"


def test_a_saved_scenario_outside_the_volunteers_scenarios_says_they_are_not_offered_it(tmp_path, training_dataset):
    """With `ganrrt serve --volunteer-scenarios`, a saved scenario those patterns leave out was said
    to be offered to volunteers (a QA pass)."""
    srv = make_server(tmp_path / "app.db", training_dataset, volunteer_scenarios=["corridor_a*"])
    try:
        with open_researcher(srv) as c:
            sign_in(c)
            c.tab_set("Editor", "Scenario", "corridor_a")
            c.tab_click("Editor", "Edit a copy of it")
            c.wait_tab_markdown("Editor", "a copy of **corridor_a**")
            click_mode(c, "sets the start")
            for new_id, y, words in (("corridor_a_e1", 1.1, "volunteers are offered it from now on."),
                                     ("lab_1", 0.9, "this server's volunteers are not offered it (they drive "
                                                    "corridor_a*, as `ganrrt serve --volunteer-scenarios` was given).")):
                c.click_map(1.0, y)  # each save a scenario of its own
                c.wait_tab_markdown("Editor", f"Start (1, {y:g}), heading")
                c.tab_set("Editor", "New scenario id", new_id)
                c.wait_for(lambda n=new_id: c.in_tab("Editor", "New scenario id").value == n, what="the id")
                c.wait_tab_markdown("Editor", "Valid: passes")
                c.tab_click("Editor", "Save as a new scenario")
                c.wait_tab_markdown("Editor", f"**Saved as {new_id}**")
                assert words in c.tab_markdown("Editor")
    finally:
        stop_server(srv)


def test_editor_takes_an_uploaded_map_server_map(rserver):
    store = rserver.store
    img = corridor_map().image.copy()
    img[16:24, 48:52] = 0  # a pillar, so it is not the stored corridor map
    png = cv2.imencode(".png", img)[1].tobytes()
    with open_researcher(rserver) as c:
        sign_in(c)
        c.upload("Upload map YAML", "lab.yaml", b"image: lab.png\nresolution: -0.05\norigin: [0, 0, 0]\n")
        c.upload("Upload map image", "lab.png", png)
        c.wait_tab_markdown("Editor", "**Not a usable map:** lab.yaml: field 'resolution': must be positive")
        c.upload("Upload map YAML", "lab.yaml", b"image: lab.png\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n"
                                                b"negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
        c.wait_tab_markdown("Editor", "Map **lab**: 100 x 40 px at 0.05 m (5.0 x 2.0 m).")
        c.tab_click("Editor", "New scenario on the uploaded map")
        c.wait_tab_markdown("Editor", "a new scenario on the uploaded map **lab**")
        place_start_and_goal(c, (1.0, 1.0), (4.0, 1.0))
        c.tab_set("Editor", "Split", "test")
        c.wait_for(lambda: rserver.apps["researcher"].sessions()[0].tab("editor").draft.split == "test",
                   what="the split")
        c.tab_click("Editor", "Save as a new scenario")
        c.wait_tab_markdown("Editor", "**Saved as lab_s1**")
    gm = store.map("lab")
    assert gm is not None and np.array_equal(gm.image, img) and store.scenario("lab_s1").split == "test"


# ---------------------------------------------------------------- Studies


def fill_small_study(c, name: str) -> None:
    """The Studies tab's form for a study of one scenario per stage at 1000 nodes."""
    c.tab_set("Studies", "Name", name)
    c.tab_set("Studies", "Turing scenarios", "corridor_c")
    c.tab_set("Studies", "Likert scenarios", "corridor_b")
    c.tab_set("Studies", "Validity scenario", "corridor_a")
    c.tab_set("Studies", "RRT nodes", 1000)


def test_create_a_study_follow_it_and_read_its_report(rserver):
    from app.studies import answer_step, load_study, participant_plan

    store = rserver.store
    register_models(store)
    with open_researcher(rserver) as c:
        sign_in(c)
        fill_small_study(c, "Pilot")
        c.tab_click("Studies", "Create the study")
        md = c.wait_tab_markdown("Studies", "**Study created. Join code: ", timeout=60)
        code = md.split("Join code: ")[1][:6]
        # (not capitalised: a note may begin with a scenario id, whose case matters)
        assert "**Note:** the demonstrations shown are the synthetic volunteer's" in md
        study = load_study(store, code)
        assert study.name == "Pilot" and study.turing_scenarios == ["corridor_c"]
        assert study.config["models"]["gan-rrt*"]["ref"] == "gan-rtirl:1"
        # the list of studies is redrawn just after the confirmation: wait for it, do not race it
        c.wait_tab_markdown("Studies", f"### Join code: {code}", timeout=10)
        c.wait_tab_markdown("Studies", "0 started, 0 finished", timeout=10)

        # A participant starts: the count follows within a few seconds.
        step = participant_plan(study, "p-1")[0]
        answer_step(store, study, "p-1", step.trial, True)
        c.wait_tab_markdown("Studies", "1 started, 0 finished", timeout=10)

        c.tab_click("Studies", "Open the report")
        c.wait_tab_markdown("Studies", f"# Study {code}: Pilot", timeout=20)
        assert "## Participants" in c.tab_markdown("Studies")

        c.tab_click("Studies", "Download answers (CSV)")
        name, data = c.wait_download()
        assert name == f"study-{code}-answers.csv" and data.decode().startswith("study,participant,valid")
        assert "p-1" in data.decode()
        answers = data
        # the report's files, as ganrrt study-report writes them (had only on the server's machine)
        c.tab_click("Studies", "Download the report (ZIP)")
        name, data = c.wait_for(lambda: len(c.downloads) == 2 and c.downloads[-1], 30, "the report's ZIP")
        assert name == f"study-{code}-report.zip"
        zf = zipfile.ZipFile(io.BytesIO(data))
        assert sorted(zf.namelist()) == [f"study-{code}/answers.csv", f"study-{code}/report.md"]  # no rating yet: no chart
        assert zf.read(f"study-{code}/answers.csv") == answers
        assert zf.read(f"study-{code}/report.md").decode().startswith(f"# Study {code}: Pilot")

        # Closed: no one new starts, who started goes on; reopened: new participants again.
        assert "**Open**: participants join with the code" in c.tab_markdown("Studies")
        assert "Open to new participants (close it" in c.tab_markdown("Studies")  # the report says it too
        c.tab_click("Studies", "Close to new participants")
        c.wait_tab_markdown("Studies", "**Closed** to new participants since", timeout=10)
        # the report open below is made again: it had gone on saying "Open to new participants"
        c.wait_tab_markdown("Studies", "Closed to new participants since 20", timeout=20)
        assert "Open to new participants (close it" not in c.tab_markdown("Studies")
        assert store.study(study.id)["closed_at"] is not None
        with pytest.raises(StudyClosedError, match="closed: it takes no new participants"):
            answer_step(store, study, "p-2", step.trial, True)
        answer_step(store, study, "p-1", participant_plan(study, "p-1")[1].trial, "18-24")
        c.tab_click("Studies", "Reopen to new participants")
        c.wait_tab_markdown("Studies", "**Open**: participants join with the code", timeout=10)
        answer_step(store, study, "p-2", step.trial, True)
        # Closed meanwhile elsewhere (another researcher, the command line), before this page
        # refreshed: its "Close" closes, it does not reopen.
        store.set_study_closed(study.id, True)
        c.tab_click("Studies", "Close to new participants")
        c.wait_tab_markdown("Studies", "**Closed** to new participants since", timeout=10)
        assert store.study(study.id)["closed_at"] is not None
        c.wait_tab_markdown("Studies", "2 started, 0 finished", timeout=10)

        # Another study chosen: the first one's report goes (it read as the chosen study's)
        from app.studies import create_study

        other = create_study(store, name="Second", turing_scenarios=["corridor_c"], likert_scenarios=["corridor_b"],
                             validity_scenario="corridor_a", nodes=1000)
        c.tab_click("Studies", "Open the report")  # the Pilot's, made again
        c.wait_tab_markdown("Studies", f"# Study {code}: Pilot", timeout=20)
        # made outside any page (a terminal's `ganrrt study create`): listed within seconds, on
        # the Data tab too (it was listed only after a reload)
        c.wait_for(lambda: any(o.startswith(other.code) for o in c.in_tab("Studies", "Study").props["options"]),
                   timeout=10, what="the second study listed")
        c.wait_for(lambda: any(o.startswith(other.code) for o in c.in_tab("Data", "Study").props["options"]),
                   timeout=10, what="the second study in the Data tab's list")
        c.tab_set("Studies", "Study", f"{other.code}: Second")
        c.wait_tab_markdown("Studies", f"### Join code: {other.code}", timeout=10)
        c.wait_for(lambda: f"# Study {code}: Pilot" not in c.tab_markdown("Studies"), what="the Pilot's report gone")


def test_a_participant_who_withdrew_is_found_and_their_answers_deleted_after_a_second_click(rserver):
    """The Studies tab's withdrawal, as ``ganrrt study withdraw``: the first click shows whom the
    text names and what is stored; only the second deletes, and only the one shown."""
    from app.studies import answer_step, create_study, participant_plan

    store = rserver.store
    register_models(store)
    study = create_study(store, name="Pilot", turing_scenarios=["corridor_c"], likert_scenarios=["corridor_b"],
                         validity_scenario="corridor_a", nodes=1000)
    for pid in ("p-00000000aaa1", "p-00000000aaa2"):
        for step in participant_plan(study, pid)[:2]:
            answer_step(store, study, pid, step.trial, True if step.kind == "consent" else "18-24")
    with open_researcher(rserver) as c:
        sign_in(c)
        c.wait_tab_markdown("Studies", "2 started, 0 finished")
        # the page's times carry their zone, as the terminal's do (it wrote none)
        assert re.search(r"created 20\d\d-\d\d-\d\d \d\d:\d\d [A-Z][A-Za-z+-]+", c.tab_markdown("Studies"))
        c.tab_set("Studies", "Participant id or code", "p-00000000fff0")
        c.tab_click("Studies", "Find the participant")
        c.wait_tab_markdown("Studies", f"**Study {study.code} has no participant p-00000000fff0.**")
        c.tab_set("Studies", "Participant id or code", " p-00000000aaa1 ")
        c.tab_click("Studies", "Find the participant")
        c.wait_tab_markdown("Studies", "2 answer(s) stored. Delete them?")
        assert "p-00000000aaa1" in c.tab_markdown("Studies") and "not finished" in c.tab_markdown("Studies")
        assert store.answers(study.id, "p-00000000aaa1") != []  # nothing deleted by the first click
        # the text changed after finding: the delete button goes, nobody is deleted by it
        c.tab_set("Studies", "Participant id or code", "p-00000000aaa2")
        c.wait_for(lambda: c.in_tab("Studies", "Delete their answers", shown=None).props["visible"] is False,
                   what="the delete button hidden")
        c.tab_set("Studies", "Participant id or code", "p-00000000aaa1")
        c.tab_click("Studies", "Find the participant")
        c.tab_click("Studies", "Delete their answers")
        c.wait_tab_markdown("Studies", "Participant **p-00000000aaa1** withdrawn: 2 answer(s) deleted")
        c.wait_tab_markdown("Studies", "1 started, 0 finished")
        assert store.answers(study.id, "p-00000000aaa1") == [] and store.withdrawal(study.id, "p-00000000aaa1")
        assert len(store.answers(study.id, "p-00000000aaa2")) == 2
        c.tab_set("Studies", "Participant id or code", "p-00000000aaa1")
        c.tab_click("Studies", "Find the participant")
        c.wait_tab_markdown("Studies", "**p-00000000aaa1 withdrew already**")


def test_scenarios_are_picked_into_a_new_studys_lists(rserver):
    """The Turing, Likert and validity scenarios were ids typed from memory or from another tab."""
    with open_researcher(rserver) as c:
        sign_in(c)
        pick = c.wait_element("Pick a scenario", shown=None)
        options = list(pick.props["options"])
        # the test split first, each with its split and demonstrations
        assert options[1] == "corridor_c (test; 2 synthetic, 0 teleop)", options
        assert "corridor_a (train; 1 synthetic, 1 teleop)" in options
        add = c.element("Add it to", shown=None)
        c.set_value_uuid(add.uuid, "Turing")  # nothing picked yet: said, and gone with the next add
        c.wait_tab_markdown("Studies", "Pick a scenario first, then add it.")
        c.set_value_uuid(pick.uuid, "corridor_c (test; 2 synthetic, 0 teleop)")
        c.set_value_uuid(add.uuid, "Turing")
        c.wait_for(lambda: c.element("Turing scenarios", shown=None).value == "corridor_c", what="corridor_c added")
        c.wait_for(lambda: "Pick a scenario first" not in c.tab_markdown("Studies"), what="the reminder gone")
        c.set_value_uuid(add.uuid, "Turing")  # twice: listed once
        c.set_value_uuid(pick.uuid, "corridor_a (train; 1 synthetic, 1 teleop)")
        c.set_value_uuid(add.uuid, "Turing")
        c.wait_for(lambda: c.element("Turing scenarios", shown=None).value == "corridor_c, corridor_a",
                   what="corridor_a added after it")
        c.set_value_uuid(add.uuid, "Validity")
        c.wait_for(lambda: c.element("Validity scenario", shown=None).value == "corridor_a", what="the validity one")
        c.tab_set("Studies", "Likert scenarios", "none")
        c.set_value_uuid(add.uuid, "Likert")  # "none" (no Likert stage) becomes the scenario picked
        c.wait_for(lambda: c.element("Likert scenarios", shown=None).value == "corridor_a", what="Likert's")
        # The counts follow an exclusion made elsewhere (they stayed as first drawn, a QA pass), and
        # the scenario picked stays picked under its new label.
        teleop = next(d for d in rserver.store.demos(scenario="corridor_a") if d.source == "teleop")
        rserver.store.exclude_demo(teleop.db_id, by="Bob", reason="elsewhere")
        c.wait_for(lambda: "corridor_a (train; 1 synthetic, 0 teleop)" in
                   c.element("Pick a scenario", shown=None).props["options"], what="the new count")
        assert c.element("Pick a scenario", shown=None).value == "corridor_a (train; 1 synthetic, 0 teleop)"


def test_a_study_being_created_is_shown_on_other_pages_refused_twice_and_can_be_stopped(rserver, monkeypatch):
    """A creation at a large node budget ran for hours with no way to stop it but a restart; a page
    reloaded meanwhile showed an empty form and an enabled Create, and a second click stored a
    second, identical study (a QA pass). Other pages (and a reloaded one) say it is under way, a
    second creation of its name is refused, and Stop ends it after the path being planned."""
    import planner.planners

    register_models(rserver.store)
    real = planner.planners.plan

    def slow(*a, **k):  # six paths: six seconds, for the other page to look meanwhile
        time.sleep(1.0)
        return real(*a, **k)

    monkeypatch.setattr(planner.planners, "plan", slow)
    with open_researcher(rserver) as ada, open_researcher(rserver) as bob:
        sign_in(ada, name="Ada")
        sign_in(bob, name="Bob")
        for c in (ada, bob):
            fill_small_study(c, "Slow")
        ada.tab_click("Studies", "Create the study")
        ada.wait_tab_markdown("Studies", "Planning ", timeout=20)
        bob.wait_tab_markdown("Studies", "A study is being created: **Slow**, by Ada since ", timeout=10)
        bob.tab_click("Studies", "Create the study")
        bob.wait_tab_markdown("Studies", "**A study named Slow is being created already**")
        assert "A study is being created" not in ada.tab_markdown("Studies")  # its own is its progress
        ada.tab_click("Studies", "Stop creating it")
        ada.wait_tab_markdown("Studies", "**Not created:** stopped, as asked; nothing was stored.", timeout=20)
        bob.wait_for(lambda: "A study is being created" not in bob.tab_markdown("Studies"), timeout=10,
                     what="Bob's line to go")
        assert rserver.store.studies() == []
        assert rserver.apps["researcher"].creations.running_items() == []


def test_a_study_that_cannot_be_created_says_why(rserver):
    with open_researcher(rserver) as c:
        sign_in(c)
        c.tab_set("Studies", "Name", "Broken")
        c.tab_set("Studies", "Turing scenarios", "corridor_c, corridor_c")
        c.tab_click("Studies", "Create the study")
        c.wait_tab_markdown("Studies", "**Not created:** Turing scenarios: scenario 'corridor_c' is listed twice")
    assert rserver.store.studies() == []


def test_an_uploaded_image_that_cannot_be_decoded_is_named_as_uploaded():
    """The Editor uses the uploaded image whatever the YAML names; a truncated upload was
    called by the YAML's name, a file the researcher may never have had."""
    import types

    from app.researcher_editor import parse_upload
    from storage.formats import FormatError

    ok, png = cv2.imencode(".png", np.full((40, 60), 254, np.uint8))
    yaml_file = types.SimpleNamespace(name="hall.yaml", content=b"image: hall.png\nresolution: 0.05\n"
                                      b"origin: [0.0, 0.0, 0.0]\nnegate: 0\n")
    image = types.SimpleNamespace(name="hall-2024-05-01.png", content=png.tobytes()[:60])
    with pytest.raises(FormatError) as e:
        parse_upload(yaml_file, image, store=None)
    assert "cannot decode hall-2024-05-01.png: truncated" in str(e.value), str(e.value)


def test_outside_text_shows_as_typed_and_carries_no_html_images_or_links(rserver):
    """viser renders a markdown element's raw HTML, script included, and fetches its images.
    A volunteer field in an imported dataset ran a script in the signed-in researcher's page
    (an iframe read the sign-in token) and made it fetch from another machine (QA pass,
    reproduced in Chromium; the browser check is the QA script, this is what reaches it)."""
    from dataclasses import replace

    from app.markdown_guard import neutralise, text

    hostile = {"iframe": '<iframe srcdoc="<script>top.t=localStorage.getItem(1)</script>"></iframe>',
               "img": '<img src="http://10.0.0.9/leak">', "mdimg": "![x](http://10.0.0.9/leak-md)",
               "jslink": "[me](javascript:alert(1))", "www": "www.evil.example", "bold": "__SIGNED_IN__",
               "entity": "&copy; &amp;"}
    demo = rserver.store.demos()[0]
    for k, v in enumerate(hostile.values()):
        later = demo.poses + np.array([1e-3 * (k + 1), 0.0, 0.0, 0.0])  # the same drive, another time
        rserver.store.save_demo(replace(demo, volunteer=v, poses=later))
    c = open_researcher(rserver)
    sign_in(c)
    md = c.wait_for(lambda: "evil" in c.markdown() and c.markdown(), what="the volunteers' table")
    for bad in ("<iframe", "<script", "<img", "](http", "](javascript", "www.evil", "http://"):
        assert bad not in md, bad
    assert "&lt;iframe" in md and r"\_\_SIGNED\_IN\_\_" in md  # shown as typed, not as markup
    assert "&amp;copy; &amp;amp;" in md
    c.close()
    # the guard on its own: what the pages' own markdown uses passes unchanged
    own = "**Bold** and _it_: 3 < 4, a table | x |, `code`"
    assert neutralise(own) == own
    # a reference definition made ![a][r] an image and [a][r] a link, with no "](" anywhere
    refs = neutralise("![a][r] and [b][r]\n\n[r]: //10.0.0.9/x.png\n   [s]: http://10.0.0.9/y")
    assert "\n&#91;r]: //10.0.0.9" in refs and "\n   &#91;s]: " in refs
    import markdown_it  # (a CommonMark parser, as viser's page's: no image, no link left)

    html = markdown_it.MarkdownIt("commonmark").render(refs)
    assert "<img" not in html and "<a " not in html, html
    assert text("a_b | c & d") == r"a\_b \| c &amp; d"


def test_an_uploaded_image_declaring_more_than_the_editor_takes_is_refused_before_decoding(monkeypatch):
    import types

    from support import png_declaring

    import storage.formats as formats
    from app.researcher_editor import parse_upload
    from storage.formats import FormatError

    def never(buf):
        raise AssertionError("decoded")
    monkeypatch.setattr(formats, "_quiet_imdecode", never)
    yaml_file = types.SimpleNamespace(name="big.yaml", content=b"image: big.png\nresolution: 0.05\n"
                                      b"origin: [0.0, 0.0, 0.0]\n")
    with pytest.raises(FormatError, match="5000 x 300 px is larger than 4096 px on a side"):
        parse_upload(yaml_file, types.SimpleNamespace(name="big.png", content=png_declaring(5000, 300)), store=None)


def test_a_server_stopping_during_a_compare_plan_does_not_wait_for_it(tmp_path, training_dataset, monkeypatch):
    """Ctrl+C during a Show and plan at 200000 nodes: the stop waited for the plan on the page's
    worker pool, past the 15 s limit, and the process ended with status 1 without closing the store
    (a QA pass). A plan stores nothing: it runs on the daemon pool and the stop goes on without it."""
    import threading

    import app.researcher_compare as compare

    release, planning = threading.Event(), threading.Event()

    def endless(*_a, **_k):
        planning.set()
        release.wait(120)
        return {}

    monkeypatch.setattr(compare, "plan_all", endless)
    srv = make_server(tmp_path / "c.db", training_dataset)
    try:
        with open_researcher(srv) as c:
            sign_in(c)
            pick_compare_scenario(c, "corridor_b")
            c.tab_click("Compare", "Show and plan")
            assert planning.wait(30)
            t0 = time.monotonic()
            srv.close()
            assert time.monotonic() - t0 < 10, "the stop waited for the plan"
    finally:
        release.set()
