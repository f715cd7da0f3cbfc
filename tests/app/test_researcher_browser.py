"""The researcher's page in a real headless chromium (Playwright): sign in,
train a small model and watch its curves grow, then compare planners on a
scenario with the new model's cost as a heat map, checked in a screenshot.

Debian's /usr/bin/chromium with the flags from shared/viser-facts.md.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest
from browser_support import APPEAR_MS, Projector, patch, screenshot
from researcher_fixtures import PASSPHRASE, poll

from app.palette import PLANNER_COLOURS
from app.scene_view import COLORS

pytestmark = pytest.mark.browser

def text_input(page, label: str):
    """viser's text inputs have no id for their label: the input in the label's row."""
    return page.locator(f"xpath=//label[normalize-space(.)='{label}']/ancestor::div[.//input][1]//input").first


def shown(page, label: str):
    """The visible control labelled ``label`` (number inputs and dropdowns carry the label's id)."""
    return page.get_by_label(label, exact=True).filter(visible=True).first


def choose(page, label: str, option: str) -> None:
    shown(page, label).click()
    page.get_by_role("option", name=option, exact=True).click()


def close_notifications(page) -> None:
    for close in page.locator(".mantine-Notification-closeButton").all():
        try:
            close.click(timeout=1000)
        except Exception:
            pass


def quiet_points(compare, heat, gm, n: int = 6) -> list[tuple[float, float]]:
    """Free places where nothing else is drawn and the heat map is locally uniform
    (the texture is filtered bilinearly, so a pixel on a colour edge mixes cells)."""
    from planner.metrics import point_to_polyline

    scn = compare.view.scenario
    lines = [p.path for p in compare.planned.values() if p.ok] + [d.xy for d in compare.demos]
    out = []
    for y in np.arange(0.3, 1.75, 0.15):
        for x in np.arange(0.3, 4.75, 0.15):
            xy = (round(float(x), 2), round(float(y), 2))
            col, row = np.floor(gm.world_to_pixel(np.array(xy)) + 0.5).astype(int)
            block = heat.rgba[row - 1:row + 2, col - 1:col + 2].reshape(-1, 4).astype(int)
            centre = block[4, :3]
            # no colour edge nearby: the centre is the mean of its neighbours (a linear ramp is fine)
            if block[:, 3].min() == 0 or np.abs(block[:, :3].mean(axis=0) - centre).max() > 3 \
                    or np.ptp(block[:, :3], axis=0).max() > 30:
                continue
            if min(point_to_polyline(np.array([xy]), ln)[0] for ln in lines) < 0.2:
                continue
            if min(math.dist(xy, p.xy) for p in scn.pedestrians) < 0.9:
                continue
            if math.dist(xy, scn.start.xy) < 0.6 or math.dist(xy, scn.goal.xy) < 0.7:
                continue
            out.append(xy)
    # spread over the corridor
    return out[:: max(1, len(out) // n)][:n]


def test_sign_in_train_watch_the_curves_and_compare_with_a_heat_map(page, rserver, tmp_path):
    app = rserver.apps["researcher"]
    page.goto(rserver.url)
    page.get_by_role("button", name="Researcher").click(timeout=APPEAR_MS)
    text_input(page, "Your name").fill("Ada")
    pw = text_input(page, "Passphrase")
    pw.fill(PASSPHRASE)
    poll(lambda: pw.get_attribute("type") == "password", 5, "the passphrase field to be masked")
    page.get_by_role("button", name="Sign in").click()
    page.get_by_text("Signed in as").wait_for(timeout=APPEAR_MS)

    # A reload keeps the researcher signed in: the page again, no passphrase asked.
    page.reload()
    page.get_by_role("tab", name="Retraining").wait_for(timeout=APPEAR_MS)
    assert "Signed in as Ada" in page.get_by_text("Signed in as").inner_text()
    assert text_input(page, "Passphrase").count() == 0
    poll(lambda: len(app.sessions()) == 1, 10, "the session of the page before the reload to end")
    close_notifications(page)

    # The page opens on the Data tab, and its map shows the selected demonstration at once (no click).
    s = app.sessions()[0]
    data = s.tab("data")
    demo = rserver.store.demo(data._current()["id"])
    poll(lambda: data.view is not None and data.view.robot is not None, 10, "the Data tab's map")
    # framed for the canvas the reloaded browser has (it reports its size after the page was
    # built: the map had stayed framed for another shape, part of it under the panel)
    poll(lambda: s.fitted is not None and abs(s.client.camera.aspect - s.fitted[1]) < 0.01 * s.fitted[1], 10,
         "the map framed for this canvas")
    xmin, ymin, xmax, ymax = data.view.scenario.map.bounds

    def corners_outside():
        """The map's corners the camera the server knows puts outside the canvas, with where."""
        proj = Projector(page, s.client.camera)
        return [(corner, proj(*corner)) for corner in ((xmin, ymin), (xmin, ymax), (xmax, ymin), (xmax, ymax))
                if not (proj.x0 - 1 <= proj(*corner)[0] <= proj.x0 + proj.w + 1
                        and proj.y0 - 1 <= proj(*corner)[1] <= proj.y0 + proj.h + 1)]
    # polled: once, in a run of the browser tests together, the camera the server knew put a
    # corner 156 px outside the canvas just after the refit (cause not found; it passed alone)
    poll(lambda: not corners_outside(), 10, "all four map corners inside the canvas")
    time.sleep(1.0)  # the camera and the drawing reach the browser
    img = screenshot(page, tmp_path / "data-first.png")
    assert not corners_outside(), f"map corners outside the canvas: {corners_outside()}"
    proj = Projector(page, s.client.camera)
    on_demo = [patch(img, proj(*xy), 1) for xy in demo.xy[len(demo.xy) // 4:: max(1, len(demo.xy) // 6)]]
    demo_rgb = np.array(PLANNER_COLOURS["demo"])
    assert sum(np.abs(c - demo_rgb).max() < 40 for c in on_demo) >= len(on_demo) - 1, \
        f"the demonstration is drawn in its colour: {on_demo}"
    assert np.allclose(data.view.robot.frame.position[:2], demo.xy[0], atol=1e-6)  # the robot waits at its start

    # Retraining: a short GAN-RTIRL run.
    page.get_by_role("tab", name="Retraining").click()
    shown(page, "Epochs").fill("3")
    page.get_by_text("Advanced", exact=True).click()
    shown(page, "Plans per scenario").fill("1")
    shown(page, "RRT* nodes").fill("1000")
    s = poll(lambda: app.sessions() and app.sessions()[0], 5, "the session")
    tab = s.tab("training")
    poll(lambda: (tab.epochs.value, tab.runs.value, tab.nodes.value) == (3, 1, 1000), 5, "the inputs to arrive")
    page.get_by_role("button", name="Start training").click()
    page.get_by_text("Run 1 started").wait_for(timeout=APPEAR_MS)

    # The curves: an image in the panel, replaced as epochs finish.
    page.get_by_text("running: epoch", exact=False).wait_for(timeout=60_000)
    chart = page.locator("img").filter(visible=True).first
    chart.wait_for(timeout=APPEAR_MS)
    first_src = chart.get_attribute("src")
    first_png = chart.screenshot(path=str(tmp_path / "curves-first.png"))
    page.get_by_text("finished: epoch 3 of 3").wait_for(timeout=90_000)
    poll(lambda: chart.get_attribute("src") != first_src, 15, "the curves to be redrawn")
    time.sleep(0.5)
    last_png = chart.screenshot(path=str(tmp_path / "curves-last.png"))
    assert first_png != last_png
    curves = cv2.imdecode(np.frombuffer(last_png, np.uint8), cv2.IMREAD_COLOR)
    blue = (curves[..., 0] > 150) & (curves[..., 2] < 80)  # the train series (BGR)
    assert curves.shape[0] > 150 and blue.sum() > 30, "coloured curves in the chart"
    model = rserver.store.active_model("gan-rtirl")
    assert model is not None and model["ref"] == "gan-rtirl:1"

    # Compare planners on corridor_b with the new model's cost as a heat map.
    page.get_by_role("tab", name="Compare").click()
    choose(page, "Scenario", "corridor_b")
    page.get_by_role("button", name="Show and plan").click()
    page.get_by_text("planned path(s)", exact=False).wait_for(timeout=APPEAR_MS)
    # the metrics tables fit the panel: in one table of ten columns the last were cut off at its edge
    page.get_by_text("closest person (m)", exact=False).wait_for(timeout=APPEAR_MS)
    overflow = page.evaluate("""() => Math.max(0, ...[...document.querySelectorAll('table')]
        .filter(t => t.offsetParent !== null).map(t => t.getBoundingClientRect().right - window.innerWidth))""")
    assert overflow <= 1, f"a metrics table runs {overflow:.0f} px past the panel's edge"
    choose(page, "Heat map", "GAN-RTIRL gan-rtirl:1 (the app's)")
    page.get_by_text("Cost of gan-rtirl:1", exact=False).wait_for(timeout=APPEAR_MS)
    compare = s.tab("compare")
    heat = poll(lambda: compare.shown_heat, 10, "the heat map")
    poll(lambda: abs(s.client.camera.position[0] - 2.5) < 1e-3 and abs(s.client.camera.look_at[1] - 1.0) < 1e-3,
         10, "the camera on the corridor")
    close_notifications(page)
    time.sleep(1.5)  # a few frames of software rendering
    proj = Projector(page, s.client.camera)
    img = screenshot(page, tmp_path / "compare-heat.png")

    gm = compare.view.scenario.map
    floor = np.array(COLORS["free"], float)
    points = quiet_points(compare, heat, gm)
    assert len(points) >= 4, "enough free places away from paths, people and labels"
    for xy in points:
        rgb, alpha = heat.colour_at(gm, xy)
        expected = alpha * rgb + (1 - alpha) * floor
        got = patch(img, proj(*xy))
        assert np.abs(expected - floor).max() > 40, "the heat colour differs from the bare floor"
        assert np.abs(got - expected).max() < 20, f"at {xy}: screen {got}, heat map {expected}"
    wall = patch(img, proj(2.5, 0.04), 1)
    assert wall.max() < 110, f"walls stay uncovered: {wall}"


def test_the_evaluation_tab_runs_the_papers_comparison_and_shows_its_table_and_charts(page, rserver, tmp_path):
    from researcher_fixtures import register_models

    register_models(rserver.store)
    page.goto(rserver.url)
    page.get_by_role("button", name="Researcher").click(timeout=APPEAR_MS)
    text_input(page, "Your name").fill("Ada")
    text_input(page, "Passphrase").fill(PASSPHRASE)
    page.get_by_role("button", name="Sign in").click()
    page.get_by_role("tab", name="Evaluation").click(timeout=APPEAR_MS)
    close_notifications(page)
    page.get_by_text("No evaluation is stored yet.").wait_for(timeout=APPEAR_MS)
    choose(page, "Scenarios", "all scenarios")
    shown(page, "Planning runs").fill("1")
    shown(page, "RRT node budget").fill("1000")
    tab = poll(lambda: rserver.apps["researcher"].sessions() and rserver.apps["researcher"].sessions()[0], 5,
               "the session").tab("evaluation")
    poll(lambda: (tab.split.value, tab.runs.value, tab.nodes.value) == ("all scenarios", 1, 1000), 5,
         "the inputs to arrive")
    page.get_by_role("button", name="Run the evaluation").click()
    page.get_by_text("Evaluation started", exact=False).wait_for(timeout=APPEAR_MS)
    page.get_by_text("stored as evaluation 1 (shown below)", exact=False).wait_for(timeout=120_000)
    page.get_by_role("heading", name="Evaluation 1", exact=False).wait_for(timeout=APPEAR_MS)
    table = page.locator("table").filter(visible=True).filter(has_text="homotopy rate").first
    table.wait_for(timeout=APPEAR_MS)
    rows = table.locator("tr").all_inner_texts()
    assert any(r.startswith("gan-rrt* (gan-rtirl:1)") for r in rows) and any(r.startswith("astar") for r in rows), rows
    # the two charts, drawn: images of some size with more than one colour in them
    poll(lambda: page.locator("img").filter(visible=True).count() >= 2, 30, "the two charts")
    for k in range(2):
        img = page.locator("img").filter(visible=True).nth(k)
        box = img.bounding_box()
        assert box["width"] > 150 and box["height"] > 80, box
    shot = screenshot(page, tmp_path / "evaluation.png")
    assert shot.std() > 10


def test_both_fields_filled_at_once_and_enter_sign_in(page, rserver):
    """viser's page sends only the last of the control messages that come within 50 ms of the one
    before: with both fields filled and Enter pressed at once (a password manager), the submit went
    out in place of the passphrase, which the server checked as empty: "Wrong passphrase" (seen in
    CI). Enter now submits once every value has gone out (app/form_enter.py)."""
    page.goto(rserver.url)
    page.get_by_role("button", name="Researcher").click(timeout=APPEAR_MS)
    name, passphrase = text_input(page, "Your name"), text_input(page, "Passphrase")
    passphrase.wait_for(timeout=APPEAR_MS)
    page.wait_for_function("() => window.__ganrrtEnter === true", timeout=APPEAR_MS)
    fill_at_once = """([name, passphrase, values]) => {
        const set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
        [name, passphrase].forEach((el, k) => { set.call(el, values[k]); el.dispatchEvent(new Event('input', {bubbles: true})); });
        passphrase.focus();
    }"""
    page.evaluate(fill_at_once, [name.element_handle(), passphrase.element_handle(), ["Ada", PASSPHRASE]])
    page.keyboard.press("Enter")  # within 50 ms of the two fields' values
    page.get_by_role("tab", name="Editor").wait_for(timeout=APPEAR_MS)
    assert rserver.store.researcher_attempts(failed_only=True) == []  # no refused attempt logged


def test_a_long_unbroken_word_in_a_message_wraps_inside_the_panel(page, rserver):
    """An id typed far longer than the 64 characters allowed is quoted in the Editor's problem:
    one unbroken word, it ran past the panel's edge, the rest of the line out of sight. (Signed
    in with Enter in the passphrase's field, which did nothing before.)"""
    page.goto(rserver.url)
    page.get_by_role("button", name="Researcher").click(timeout=APPEAR_MS)
    text_input(page, "Your name").fill("Ada")
    text_input(page, "Passphrase").fill(PASSPHRASE)
    text_input(page, "Passphrase").press("Enter")
    page.get_by_role("tab", name="Editor").click(timeout=APPEAR_MS)
    close_notifications(page)
    page.get_by_role("button", name="New scenario on this map").click(timeout=APPEAR_MS)
    page.get_by_text("Editing a new scenario", exact=False).wait_for(timeout=APPEAR_MS)
    long_id = "corridor_" + "x" * 150
    text_input(page, "New scenario id").fill(long_id)
    text_input(page, "New scenario id").press("Tab")
    problem = page.get_by_text("must be 1-64 ASCII letters", exact=False).filter(visible=True).first
    problem.wait_for(timeout=APPEAR_MS)
    panel_right = page.evaluate("""() => Math.max(...[...document.querySelectorAll('input')]
        .filter(i => i.offsetParent !== null).map(i => i.getBoundingClientRect().right))""")
    box = problem.bounding_box()
    assert box["x"] + box["width"] <= panel_right + 2, (box, panel_right)
    widest = page.evaluate("""() => Math.max(...[...document.querySelectorAll('p, li')]
        .filter(e => e.offsetParent !== null).map(e => e.scrollWidth - e.clientWidth))""")
    assert widest <= 1, f"a paragraph's text runs {widest} px past its box"


def test_a_number_field_emptied_and_left_shows_the_value_the_server_holds(page, rserver):
    """viser sends nothing for an emptied number field: the field showed nothing while the server
    kept its last value, and a training started then ran with a number the page did not show (a
    QA pass). Left empty, the field shows that value again (app/number_fields.py)."""
    app = rserver.apps["researcher"]
    page.goto(rserver.url)
    page.get_by_role("button", name="Researcher").click(timeout=APPEAR_MS)
    text_input(page, "Your name").fill("Ada")
    text_input(page, "Passphrase").fill(PASSPHRASE)
    page.get_by_role("button", name="Sign in").click()
    page.get_by_text("Signed in as").wait_for(timeout=APPEAR_MS)
    close_notifications(page)
    page.get_by_role("tab", name="Retraining").click()
    epochs = shown(page, "Epochs")
    epochs.fill("7")
    tab = poll(lambda: app.sessions() and app.sessions()[0], 5, "the session").tab("training")
    poll(lambda: tab.epochs.value == 7, 5, "7 to reach the server")
    epochs.fill("")
    epochs.press("Tab")  # left empty
    poll(lambda: epochs.input_value() == "7", 5, "the field to show 7 again")
    assert tab.epochs.value == 7
    epochs.fill("-")  # no number either
    shown(page, "Seed").click()
    poll(lambda: epochs.input_value() == "7", 5, "the field to show 7 again")
    epochs.fill("12")  # a number is kept as typed
    epochs.press("Tab")
    poll(lambda: tab.epochs.value == 12, 5, "12 to reach the server")
    assert epochs.input_value() == "12"
