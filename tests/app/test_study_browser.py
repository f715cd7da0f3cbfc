"""A participant's study session in a real headless chromium (Playwright).

Debian's /usr/bin/chromium with the flags of shared/viser-facts.md, as in
test_teleop_browser.py (its page fixture and pixel helpers are reused). The
study is the short one of study_app_fixtures.py: stage 2, one Turing room,
one Likert room; paths are shown four times faster than in real time,
except the one the screenshot is taken of.
"""

from __future__ import annotations

import re
import time
import types

import numpy as np
import pytest
from browser_support import APPEAR_MS, Projector, patch, poll, screenshot
from study_app_fixtures import copy_db, make_server

from app.scene_view import CAMERA_FOV
from app.studies import DEMO, answer_step, load_study, participant_plan

pytestmark = pytest.mark.browser

SPEED = 4.0


@pytest.fixture
def short_study(study_db_template, tmp_path):
    path, (_code, short) = study_db_template
    srv = make_server(copy_db(path, tmp_path / "app.db"), SPEED)
    yield srv, short
    srv.close()


def choose(page, label: str, option: str) -> None:
    """Pick ``option`` in the dropdown labelled ``label``."""
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def tap(page, label: str, option: str) -> None:
    """Tap ``option`` in the row of answer buttons labelled ``label`` (its label is the row's first text)."""
    page.get_by_role("button", name=f"{label}: {option}", exact=True).click()  # (app/accessible_names.py)


def is_purple(rgb) -> bool:
    return rgb[0] > rgb[1] + 40 and rgb[2] > rgb[1] + 40


def robot_now(s, app) -> tuple[str | None, int | None, float]:
    """(trial shown, index of the path being driven, its playback time), from the server's own state."""
    with s.lock:
        p = s.play
        if p is None or not p.begun:
            return None, None, -1.0
        return s.step.trial, p.current, (app.clock() - p.start_at) * app.speed


def camera_fitted(s) -> bool:
    """The browser reports the top-down view fitted to the corridor (5 x 2 m, centred on (2.5, 1))."""
    cam = s.client.camera
    return (s.fitted_aspect is not None and abs(cam.aspect - s.fitted_aspect) < 0.02
            and np.allclose(cam.position[:2], (2.5, 1.0), atol=1e-3)
            and np.allclose(cam.look_at, (2.5, 1.0, 0.0), atol=1e-3)
            and abs(cam.fov - CAMERA_FOV) < 1e-3 and cam.position[2] > 5.0)


def project(box: dict, camera):
    """World (x, y, 0) -> page pixel, as test_teleop_browser.Projector, from a canvas box read earlier."""
    class Page:
        def locator(self, _):
            return self

        first = property(lambda self: self)

        def bounding_box(self):
            return box

    return Projector(Page(), camera)


def test_a_participant_takes_part_from_the_first_screen_to_the_completion_code(page, short_study, tmp_path):
    srv, code = short_study
    app = srv.apps["participant"]
    page.goto(srv.url)
    page.get_by_role("button", name="Participant: take part in a study").click(timeout=APPEAR_MS)
    # by its accessible name: viser's text inputs had none (app/accessible_names.py)
    page.get_by_role("textbox", name="Study code", exact=True).fill(code.lower(), timeout=APPEAR_MS)
    page.get_by_role("textbox", name="Study code", exact=True).press("Enter")  # joins, as Join does (it did not)
    page.get_by_role("button", name="I agree to take part").click(timeout=APPEAR_MS)

    s = poll(lambda: app.sessions() and app.sessions()[0], 10, "the participant's session")
    study = load_study(srv.store, code)
    plan = s.plan
    n = len(plan)
    for step, answer in zip(plan[1:4], ("25-34", "Like a person: the way a person would walk there", "None")):
        page.get_by_text(f"Question {step.index} of {n - 1}", exact=True).wait_for(timeout=APPEAR_MS)
        choose(page, "Your answer", answer)
        page.get_by_text(f"Your answer: {answer}").wait_for(timeout=APPEAR_MS)
        if step.index == 1:
            # While the page is idle: close the "software WebGL" notice (it
            # would cover the map) and measure the map's canvas.
            notice = page.locator(".mantine-Notification-closeButton")
            try:
                notice.first.wait_for(timeout=3_000)
            except Exception:  # noqa: BLE001 - a GPU browser shows none
                pass
            for close in notice.all():
                close.click()
            box = page.locator("canvas").first.bounding_box()
        page.get_by_role("button", name="Next").click()

    # Stage 2: while the robot drives the second path, the screenshot shows
    # it on the path, the path drawn behind it and nothing drawn ahead of it.
    # The first path is shown fast: software WebGL compiles its shaders then,
    # which stalls the page for seconds. The second slower than real time: a
    # screenshot of a changing scene takes the best part of a second (more
    # on a loaded machine, where one outlasted the rest of the path).
    poll(lambda: s.step is not None and s.step.trial == "q4", 10, "stage 2")
    app.speed = 0.5  # from the next path on: half real time, so a screenshot slowed by a loaded machine ends on it
    poll(lambda: camera_fitted(s), 10, "the camera to be fitted")
    # The view as fitted, to project with: the camera viser's server keeps for a client is
    # the last one the browser reported, and once, in a full run on a loaded machine, a late
    # report of viser's default camera (3, 3, 3) replaced it while the page showed the fitted
    # view (its screenshot). The screenshot below checks the page against this projection.
    fitted = types.SimpleNamespace(position=np.array(s.client.camera.position), fov=s.client.camera.fov)

    def in_window():
        trial, k, t = robot_now(s, app)
        if (trial, k) != ("q4", 1):
            return False
        traj = s.trajectories[k]
        return 1.0 < np.linalg.norm(traj.pose_at(t)[:2] - traj.poses[0, :2]) < 1.4

    poll(in_window, 30, "the robot to be a third of the way along the second path")
    traj = s.trajectories[1]
    start = traj.poses[0, :2]
    along = lambda t: np.array(traj.pose_at(t)[:2])  # noqa: E731
    proj = project(box, fitted)
    t0 = robot_now(s, app)[2]
    img = screenshot(page, tmp_path / "driving.png")
    assert robot_now(s, app)[:2] == ("q4", 1), "the path ended during the screenshot"
    t1 = robot_now(s, app)[2]
    app.speed = SPEED

    x0, y0 = int(box["x"]), int(box["y"])
    canvas = img[y0:y0 + int(box["height"]), x0:x0 + int(box["width"])]
    blue = (canvas[..., 2] > canvas[..., 0] + 60) & (canvas[..., 2] > canvas[..., 1] + 20)
    vs, us = np.nonzero(blue)
    assert len(us) > 50, "no robot on screen"
    robot_px = np.array([us.mean() + x0, vs.mean() + y0])
    # Where the path put the robot from a little before the screenshot to its end.
    ts = np.linspace(max(0.0, t0 - 0.5), t1, 60)
    on_path_px = np.array([proj(*along(t)) for t in ts])
    assert np.min(np.linalg.norm(on_path_px - robot_px, axis=1)) < 12, f"robot drawn at {robot_px}"
    assert np.linalg.norm(robot_px - np.array(proj(*start))) > 60  # it has left the start
    robot_xy = along(t0)
    # Behind it: the path it drove, drawn. Ahead: not drawn yet.
    behind = [t for t in np.linspace(0.0, t0, 40)
              if np.linalg.norm(along(t) - start) > 0.3 and np.linalg.norm(along(t) - robot_xy) > 0.45]
    ahead = [t for t in np.linspace(t1, traj.duration, 40) if np.linalg.norm(along(t) - along(t1)) > 0.5]
    assert behind and ahead, (t0, t1, traj.duration)
    drawn = [is_purple(patch(img, proj(*along(t)), 1)) for t in behind]
    assert np.mean(drawn) > 0.8, f"{sum(drawn)} of {len(drawn)} points behind the robot drawn"
    assert not any(is_purple(patch(img, proj(*along(t)), 1)) for t in ahead)

    # The rest of the session: pick, pick (with a replay), rate, finish.
    ratings = {"rrt*": "2", "nn-rrt*": "3", "gan-rrt*": "5"}
    for step in plan[4:]:
        page.get_by_text(f"Question {step.index} of {n - 1}", exact=True).wait_for(timeout=APPEAR_MS)
        seen = page.get_by_text("both ways of moving" if step.stage == "stage2" else "all three ways of moving")
        seen.wait_for(timeout=APPEAR_MS)
        if step.stage == "stage3":
            page.get_by_role("button", name="Watch the second again").click()
            page.get_by_text("Showing the second again.").wait_for(timeout=APPEAR_MS)
            seen.wait_for(timeout=APPEAR_MS)
        if step.kind == "pick":
            role = DEMO if step.stage == "stage2" else "gan-rrt*"
            picked = f"The {step.labels[step.shown.index(role)]}"
            page.get_by_role("button", name=picked, exact=True).click()
            page.get_by_text(f"Your answer: {picked}").wait_for(timeout=APPEAR_MS)
        else:
            for label, role in zip(step.labels, step.shown):
                tap(page, f"The {label}", ratings[role])
            for label, role in zip(step.labels, step.shown):  # each row shows its own choice
                page.get_by_text(f"The {label}: {ratings[role]}:").wait_for(timeout=APPEAR_MS)
        page.get_by_role("button", name="Finish" if step is plan[-1] else "Next").click()
    page.get_by_text("Thank you!").wait_for(timeout=APPEAR_MS)
    shown_code = re.search(r"\b[A-Z2-9]{8}\b", page.get_by_role("heading", level=2).inner_text()).group(0)

    rows = srv.store.answers(study.id, s.participant)
    assert [r["trial"] for r in rows] == [st.trial for st in plan]
    assert rows[2]["answer"] == {"choice": "2b"}
    assert rows[4]["answer"] == {"position": plan[4].shown.index(DEMO) + 1}
    assert rows[5]["answer"] == {"position": plan[5].shown.index("gan-rrt*") + 1}
    assert rows[6]["answer"] == {"ratings": [int(ratings[r]) for r in plan[6].shown]}
    assert srv.store.study_participant(study.id, s.participant)["completion_code"] == shown_code


def test_on_a_phone_a_path_is_picked_and_each_path_rated_with_one_tap(page, short_study, tmp_path):
    """At 390 x 844 the answers sit at the bottom of viser's control sheet, where a
    dropdown's option list opened below the screen. The Turing pick: one full-size button
    per path; the ratings: a row of buttons each, each a finger's size; one tap each, every
    button inside the screen's width."""
    srv, code = short_study
    study = load_study(srv.store, code)
    pid = "p-0000000fade0"
    plan = participant_plan(study, pid)
    script = {"consent": True, "q1": "18-24", "q2": "2b", "q3": "none"}
    for step in plan[:-2]:  # everything but the Turing and the Likert room: the page resumes there
        answer_step(srv.store, study, pid, step.trial, script.get(step.trial, 1), shown_at=time.time())
    page.set_viewport_size({"width": 390, "height": 844})
    # the browser's stored ids, under the prefix viser's client gives the server's keys
    page.add_init_script(f"localStorage.setItem('viser-user:ganrrt.participant', '{pid}');"
                         f"localStorage.setItem('viser-user:ganrrt.study', '{code}');")
    # every text the live region is given, in order (app/announcer.py's window.__liveSay, watched)
    page.add_init_script("window.__said = []; let say; Object.defineProperty(window, '__liveSay', {configurable: true,"
                         " get: function () { return say && function (t) { window.__said.push(t); say(t); }; },"
                         " set: function (f) { say = f; }});")
    page.goto(srv.url)
    page.get_by_role("button", name="Participant: take part in a study").click(timeout=APPEAR_MS)
    turing = plan[-2]
    page.get_by_text("all three ways of moving").wait_for(timeout=60_000)
    # a screen reader was told each path start and when answering opened (it was told nothing)
    poll(lambda: page.evaluate("window.__said")[-1:] == ["All three shown: watch any again, or answer."],
         10, "the live region to say answering is open")
    said = page.evaluate("window.__said")
    # the first told with the question it opens (the page's change was silent)
    assert said[-4].startswith(f"Welcome back. Next question, {turing.index} of {len(plan) - 1}: The robot will cross this room "
                               "three times.") and said[-4].endswith(" The first of three starts."), said
    assert said[-3:] == ["The second of three starts.", "The third of three starts.",
                         "All three shown: watch any again, or answer."], said
    assert page.locator("#live-status").text_content() == said[-1]  # what the region holds, to be read
    bar = page.get_by_role("progressbar").filter(visible=True)  # viser's bar had no name
    assert bar.count() == 1 and bar.get_attribute("aria-label") == "Progress", bar.count()
    picked = f"The {turing.labels[turing.shown.index('gan-rrt*')]}"
    button = page.get_by_role("button", name=picked, exact=True)
    box = button.bounding_box()
    # as wide as the sheet (a row's buttons were about 69 x 18 px), inside the screen
    assert box["width"] >= 200 and box["height"] >= 20 and 0 <= box["x"] and box["x"] + box["width"] <= 390, box
    others = [page.get_by_role("button", name=f"The {label}", exact=True) for label in turing.labels
              if f"The {label}" != picked]
    # a toggle's state said to a screen reader (the green and the check icon were all that showed it)
    assert [b.get_attribute("aria-pressed") for b in [button, *others]] == ["false"] * 3
    button.click()
    page.get_by_text(f"Your answer: {picked}").wait_for(timeout=APPEAR_MS)
    assert page.evaluate("window.__said")[-1] == f"Chosen: {picked[0].lower()}{picked[1:]}."  # told, not only green
    poll(lambda: button.get_attribute("aria-pressed") == "true", 5, "the picked button marked pressed")
    assert [b.get_attribute("aria-pressed") for b in others] == ["false", "false"]
    others[0].click()  # another pick: the state follows
    poll(lambda: others[0].get_attribute("aria-pressed") == "true" and button.get_attribute("aria-pressed") == "false",
         5, "the pressed state to follow the new pick")
    button.click()
    poll(lambda: button.get_attribute("aria-pressed") == "true", 5, "the first pick pressed again")
    page.get_by_text(f"Your answer: {picked}").wait_for(timeout=APPEAR_MS)
    page.get_by_role("button", name=f"Watch the {turing.labels[0]} again").click()  # a replay: its end told
    poll(lambda: page.evaluate("window.__said")[-1] == f"The {turing.labels[0]} has ended: watch any again, or answer.",
         30, "the end of the replay told")
    assert page.evaluate("window.__said")[-2] == f"The {turing.labels[0]} again."
    screenshot(page, tmp_path / "phone_picked.png")
    page.get_by_role("button", name="Next").click()
    step = plan[-1]
    page.get_by_text("Part 4 of 4").wait_for(timeout=APPEAR_MS)
    # the focus goes to the new question's header (Next went with the old one: the keyboard started
    # again from the top of the panel)
    poll(lambda: page.evaluate("document.activeElement.textContent.trim()").startswith("Part 4 of 4"), 5,
         "the focus on the new question's header")
    assert page.evaluate("document.activeElement.getAttribute('role')") == "button"
    page.get_by_text("all three ways of moving").wait_for(timeout=60_000)
    ratings = {"rrt*": "1", "nn-rrt*": "4", "gan-rrt*": "5"}
    for label, role in zip(step.labels, step.shown):
        tap(page, f"The {label}", ratings[role])
        page.get_by_text(f"The {label}: {ratings[role]}:").wait_for(timeout=APPEAR_MS)
        row = page.get_by_text(f"The {label}", exact=True).locator("xpath=ancestor::*[.//button][1]")
        for button in row.get_by_role("button").all():
            box = button.bounding_box()
            assert box is not None and 0 <= box["x"] and box["x"] + box["width"] <= 390, box
            # a finger's size (viser's row: 18 px high, and 22 px wide beside its label; the label goes above)
            assert box["height"] >= 43 and box["width"] >= 40, box
    screenshot(page, tmp_path / "phone_rated.png")
    assert page.evaluate("window.__said")[-1] == f"The {step.labels[-1]} rated {ratings[step.shown[-1]]}."
    page.get_by_role("button", name="Finish").click()
    page.get_by_text("Thank you!").wait_for(timeout=APPEAR_MS)
    poll(lambda: page.evaluate("window.__said")[-1].startswith("Study complete. The completion code: "), 10,
         "the completion code told")
    rows = srv.store.answers(study.id, pid)
    assert rows[-2]["answer"] == {"position": turing.shown.index("gan-rrt*") + 1}
    assert rows[-1]["answer"] == {"ratings": [int(ratings[r]) for r in step.shown]}


def test_on_a_touch_phone_a_question_is_answered_from_its_list(study_db_template, tmp_path):
    """With touch (a phone, not a narrow desktop window) a question's option list opened below
    and beside the screen once a style sheet widened viser's control sheet: nothing could be
    picked. The list opens on the screen, and a tap on an option answers."""
    from browser_support import CHROMIUM, CHROMIUM_ARGS
    from playwright.sync_api import sync_playwright

    path, (_code, code) = study_db_template
    srv = make_server(copy_db(path, tmp_path / "app.db"), SPEED)
    try:
        study = load_study(srv.store, code)
        pid = "p-00000000f00d"
        plan = participant_plan(study, pid)
        answer_step(srv.store, study, pid, plan[0].trial, True, shown_at=time.time())  # consented: question 1
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            try:
                ctx = browser.new_context(viewport={"width": 390, "height": 844}, has_touch=True, is_mobile=True)
                page = ctx.new_page()
                page.add_init_script(f"localStorage.setItem('viser-user:ganrrt.participant', '{pid}');"
                                     f"localStorage.setItem('viser-user:ganrrt.study', '{code}');")
                page.goto(srv.url)
                page.get_by_role("button", name="Participant: take part in a study").tap(timeout=APPEAR_MS)
                page.get_by_text("Question 1 of").wait_for(timeout=APPEAR_MS)
                box = page.get_by_label("Your answer", exact=True).bounding_box()
                page.touchscreen.tap(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
                option = page.get_by_role("option", name="18-24", exact=True)
                option.wait_for(timeout=APPEAR_MS)
                o = option.bounding_box()
                assert 0 <= o["x"] and o["x"] + o["width"] <= 390 and 0 <= o["y"] and o["y"] + o["height"] <= 844, o
                option.tap()
                page.get_by_text("Your answer: 18-24").wait_for(timeout=APPEAR_MS)
                assert page.evaluate("window.innerWidth") == 390  # the page did not widen under the list
            finally:
                browser.close()
    finally:
        srv.close()


def test_a_participant_withdraws_the_researcher_deletes_their_answers_and_their_page_says_so(
        study_db_template, tmp_path):
    """The whole withdrawal in two browsers: the participant reads their anonymous id off the
    join screen and asks to withdraw; the researcher finds it on the Studies tab and deletes the
    answers on a second click; the participant's page, still open on a question, says they
    withdrew at their next answer and stores nothing; the study code again says the same."""
    import functools

    from browser_support import CHROMIUM, CHROMIUM_ARGS
    from playwright.sync_api import sync_playwright
    from researcher_fixtures import PASSPHRASE

    from app.researcher import ResearcherApp
    from app.server import GanrrtServer
    from app.study_app import StudyApp
    from app.teleop import TeleopApp

    path, (_code, code) = study_db_template
    srv = GanrrtServer(copy_db(path, tmp_path / "app.db"), host="127.0.0.1", port=0, load_bundled=False,
                       verbose=False, roles=[TeleopApp, lambda store: StudyApp(store, speed=SPEED),
                                             functools.partial(ResearcherApp, train_workers=1)])
    srv.store.set_researcher_passphrase(PASSPHRASE)
    try:
        study = load_study(srv.store, code)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            try:
                # each person in a browser of their own (their own localStorage)
                part = browser.new_context(viewport={"width": 1280, "height": 800}).new_page()
                part.goto(srv.url)
                part.get_by_role("button", name="Participant: take part in a study").click(timeout=APPEAR_MS)
                part.get_by_text("Study code", exact=True).wait_for(timeout=APPEAR_MS)
                pid = re.search(r"anonymous id (p-[0-9a-f]{12})", part.locator("body").inner_text()).group(1)
                label = part.get_by_text("Study code", exact=True)
                label.locator("xpath=ancestor::*[.//input][1]//input").fill(code)
                part.get_by_role("button", name="Join", exact=True).click()
                part.get_by_role("button", name="I agree to take part").click(timeout=APPEAR_MS)
                n = len(participant_plan(study, pid))
                part.get_by_text(f"Question 1 of {n - 1}", exact=True).wait_for(timeout=APPEAR_MS)
                choose(part, "Your answer", "25-34")
                part.get_by_role("button", name="Next").click()
                part.get_by_text(f"Question 2 of {n - 1}", exact=True).wait_for(timeout=APPEAR_MS)
                assert len(srv.store.answers(study.id, pid)) == 2
                assert f"Your anonymous id: {pid}" in part.locator("body").inner_text()  # on every question

                res = browser.new_context(viewport={"width": 1280, "height": 800}).new_page()
                res.goto(srv.url)
                res.get_by_role("button", name="Researcher").click(timeout=APPEAR_MS)
                for name, value in (("Your name", "Ada"), ("Passphrase", PASSPHRASE)):
                    res.locator(f"xpath=//label[normalize-space(.)='{name}']/ancestor::div[.//input][1]//input")\
                        .first.fill(value)
                res.get_by_role("button", name="Sign in").click()
                res.get_by_role("tab", name="Studies").click(timeout=APPEAR_MS)
                res.get_by_text(f"Join code: {code}").wait_for(timeout=APPEAR_MS)  # the newest study, chosen
                res.get_by_text("A participant withdrew", exact=True).click()
                res.get_by_role("textbox", name="Participant id or code", exact=True).fill(pid)
                res.get_by_role("textbox", name="Participant id or code", exact=True).press("Enter")  # finds
                res.get_by_text("2 answer(s) stored. Delete them?", exact=False).wait_for(timeout=APPEAR_MS)
                assert len(srv.store.answers(study.id, pid)) == 2  # the first click deletes nothing
                res.get_by_role("button", name="Delete their answers").click()
                res.get_by_text("withdrawn: 2 answer(s) deleted", exact=False).wait_for(timeout=APPEAR_MS)
                assert srv.store.answers(study.id, pid) == [] and srv.store.withdrawal(study.id, pid)

                # The participant's page, still on question 2, answers on: nothing is stored.
                choose(part, "Your answer", "Like a person: the way a person would walk there")
                part.get_by_role("button", name="Next").click()
                part.get_by_text("You withdrew from this study:", exact=False).wait_for(timeout=APPEAR_MS)
                part.get_by_text("Study code", exact=True).wait_for(timeout=APPEAR_MS)  # back at the join screen
                label = part.get_by_text("Study code", exact=True)
                label.locator("xpath=ancestor::*[.//input][1]//input").fill(code)
                part.get_by_role("button", name="Join", exact=True).click()
                part.get_by_text("You withdrew from this study:", exact=False).wait_for(timeout=APPEAR_MS)
                assert part.get_by_role("button", name="I agree to take part").count() == 0
                assert srv.store.answers(study.id, pid) == []
            finally:
                browser.close()
    finally:
        srv.close()
