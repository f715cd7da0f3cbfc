"""The participant's side of a study, driven through viser's websocket protocol.

Each test runs a real GanrrtServer on a free port with a copy of a small
study database (tests/app/study_app_fixtures.py: stage 2 in one corridor,
two Turing rooms, one Likert room) and talks to it with
tests/app/viser_client.py as a browser would. Paths are shown 25 times
faster than real time, except where the animation itself is measured.
"""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest
from study_app_fixtures import FAST, LIKERT, TURING, copy_db, make_server
from support import poll
from viser_client import ViserTestClient

from app import study_stats
from app.scene_view import camera_tilted
from app.server import default_roles
from app.studies import DEMO, QUESTIONS, answer_step, load_study, participant_plan, step_paths
from app.study_app import NOT_ANSWERED, StudyApp
from storage.store import Store

PARTICIPANT = "Participant: take part in a study"
ROBOT = "/study/robot"
REVEALING = re.compile(r"rrt|\bgan\b|gan-|demo|synthetic|nn-|planner|\bsim-|teleop", re.IGNORECASE)
"""Words that would tell a participant which planner (or person) made a path."""
RATINGS = {"rrt*": 2, "nn-rrt*": 3, "gan-rrt*": 5}


# ---------------------------------------------------------------- helpers



class Participant:
    """One browser tab of a participant, answering as scripted."""

    def __init__(self, srv, code: str, storage: dict | None = None):
        self.srv, self.code = srv, code
        self.c = ViserTestClient(srv.url, local_storage=storage).connect()
        self.study = load_study(srv.store, code)

    @property
    def pid(self) -> str:
        return self.c.local_storage["ganrrt.participant"]

    @property
    def plan(self):
        return participant_plan(self.study, self.pid)

    def enter_and_join(self, typed: str | None = None) -> None:
        self.c.click(PARTICIPANT)
        self.c.set_value("Study code", typed or self.code)
        self.c.click("Join")
        self.c.wait_for(lambda: self.c.element("I agree to take part") is not None
                        or "Question" in self.c.markdown() or "completed" in self.c.markdown(), what="the study to open")

    def answered(self, n: int) -> None:
        """``n`` steps answered (the consent is the first): question ``n`` is shown."""
        self.c.wait_markdown(f"Question {n} of {len(self.plan) - 1}")

    def next_enabled(self, label: str) -> None:
        self.c.wait_for(lambda: (e := self.c.element(label)) is not None and not e.props["disabled"],
                        what=f"{label!r} to open")

    def watched(self) -> None:
        self.c.wait_markdown("You have seen")

    def answer(self, step, *, q2="2b", q4=DEMO, turing="gan-rrt*", ratings=RATINGS, replay: int | None = None):
        """Answer ``step`` through the GUI and wait for the next screen."""
        c = self.c
        last = step.index == len(self.plan) - 1
        if step.kind == "consent":
            c.click(QUESTIONS["consent"]["options"][0][1])
        else:
            if step.kind == "choice":
                key = {"q1": "25-34", "q2": q2, "q3": "seen"}[step.trial]
                c.set_value("Your answer", step.labels[step.shown.index(key)])
            else:
                self.watched()
                if replay is not None:
                    mark = len(c.log)
                    c.click(f"Watch the {step.labels[replay]} again")
                    c.wait_shown(f"Showing **the {step.labels[replay]}** again.", mark)  # a moment at test speed
                    self.watched()
                if step.kind == "pick":
                    role = q4 if step.stage == "stage2" else turing
                    c.click(f"The {step.labels[step.shown.index(role)]}")
                else:
                    for label, role in zip(step.labels, step.shown):
                        c.set_value(f"The {label}", str(ratings[role]))
            button = "Finish" if last else "Next"
            self.next_enabled(button)
            c.click(button)
        if last:
            c.wait_markdown("completion code")
        else:
            self.answered(step.index + 1)

    def completion_code(self) -> str:
        md = self.c.wait_markdown("completion code is")
        return re.search(r"## ([A-Z0-9]{8})", md).group(1)

    def close(self) -> None:
        self.c.close()


def strings(value):
    """Every string in a decoded message (keys and values)."""
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield str(k)
            yield from strings(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from strings(v)


def path_points(c: ViserTestClient) -> np.ndarray:
    with c.cond:
        parts = [np.asarray(n.props["points"], dtype=np.float32).reshape(-1, 3)
                 for (name, _), n in c.scene.items() if name.startswith("/study/path/")]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


# ---------------------------------------------------------------- a whole session


def progress_bar(c) -> float | None:
    """The value of the progress bar shown, or None when none is."""
    with c.cond:
        return next((el.value for el in c.gui.values()
                     if el.type == "GuiProgressBarMessage" and c.shown(el)), None)


def test_whole_participant_session_from_first_screen_to_completion_code(study_server):
    srv, code = study_server
    assert StudyApp in [getattr(make, "func", make) for make in default_roles()]  # `ganrrt serve` offers it
    app = srv.apps["participant"]
    t0 = time.time()
    p = Participant(srv, code)
    c = p.c
    try:
        # The first screen offers the study; the participant gets an anonymous id.
        assert not c.wait_element(PARTICIPANT).props["disabled"]
        c.click(PARTICIPANT)
        c.wait_element("Study code")
        assert c.local_storage["ganrrt.role"] == "participant"
        pid = p.pid
        assert re.fullmatch(r"p-[0-9a-f]{12}", pid)
        c.wait_markdown(f"anonymous id **{pid}**")
        n_log = len(c.log)

        # A wrong code, an empty one, and a study id instead of a code are refused.
        for typed, says in (("ZZZZZZ", "No study has the code 'ZZZZZZ'"), ("", "Type the study code first"),
                            (str(p.study.id), "**A study code has 6 characters;**")):
            c.set_value("Study code", typed)
            c.click("Join")
            c.wait_markdown(says)
        assert c.element("Study code") is not None and srv.store.study_participant(p.study.id, pid) is None

        # The code as typed by hand: lower case, with a dash.
        c.set_value("Study code", f"{code[:3].lower()}-{code[3:].lower()}")
        c.click("Join")
        c.wait_element("I agree to take part")
        assert c.local_storage["ganrrt.study"] == code
        assert p.study.questions["consent"]["text"] in c.markdown()
        assert "Your answers, and how long each took, are stored" in c.markdown()  # the times are stored too
        assert "have your answers deleted later" in c.markdown()  # ganrrt study withdraw
        # the id the consent speaks of is under every step (it was on the join screen alone, gone
        # for good once joined: a participant who stopped half-way could not name it)
        assert "the anonymous id shown under each question" in c.markdown()
        assert "An answer is final once confirmed" in c.markdown()  # there is no going back
        c.wait_markdown(f"Your anonymous id: **{pid}** (to stop and have your answers deleted")
        plan = p.plan
        # The consent is not a question: no progress on it; the questions count from 1 after it.
        assert "Question" not in c.markdown() and progress_bar(c) is None
        assert [s.trial for s in plan] == ["consent", "q1", "q2", "q3", "q4",
                                           *[s.trial for s in plan if s.stage == "stage3"], f"q6:{LIKERT[0]}"]
        p.answer(plan[0])

        # Question 1: "Next" stays shut until an answer is chosen, a forged
        # click stores nothing, a value that is not offered is put back.
        c.wait_markdown(plan[1].text)
        c.wait_markdown(f"Question 1 of {len(plan) - 1}")
        assert progress_bar(c) == 0.0
        assert f"Your anonymous id: **{pid}**" in c.markdown()
        nxt = c.wait_element("Next")
        assert nxt.props["disabled"] and c.element("Your answer").value == NOT_ANSWERED
        c.click_uuid(nxt.uuid)
        c.wait_markdown("Answer the question first")
        c.set_value("Your answer", "17")
        c.wait_for(lambda: c.element("Your answer").value == NOT_ANSWERED, what="the forged value to be undone")
        assert len(srv.store.answers(p.study.id, pid)) == 1
        c.set_value("Your answer", "25-34")
        c.wait_markdown("Your answer: **25-34**")
        p.answer(plan[1])
        p.answer(plan[2])          # q2: 2b, "like a person"
        # stage 2 at a sixth of the test speed: the checks below run while the paths play
        # (at 25x the first lasts about 0.25 s, which a loaded machine's test thread can outlast)
        app.speed = FAST / 6
        p.answer(plan[3])

        # Stage 2: the robot drives both paths, one after the other, drawn as
        # it goes; nothing can be answered or replayed until both were shown.
        q4 = plan[4]
        c.wait_markdown("Now showing: **the first**")
        assert "You can replay and answer once all of them have been shown." in c.markdown()  # why greyed out
        assert c.node("/study/map") is not None and c.node(ROBOT) is not None
        c.orbit_camera()  # a drag on the map: the view straight down again
        poll(lambda: not camera_tilted(app.sessions()[0].client), 5, "the view straight down again")
        first, second = c.element("The first"), c.element("The second")
        assert first.props["disabled"] and second.props["disabled"]  # the pick buttons, greyed out
        s = app.sessions()[0]
        with s.lock:
            assert s.step.trial == "q4" and s.play is not None and not s.all_watched
        c.click_uuid(first.uuid)  # a forged early tap
        c.click_uuid(c.element("Watch the second again", shown=None).uuid)
        p.watched()
        with s.lock:
            assert s.chosen == {}  # the early choice was refused, not kept
        c.wait_for(lambda: not c.element("The first").props["disabled"], what="the pick buttons to open")
        assert c.element("The first").props["color"] is None  # none marked
        # One tap picks, and the picked button says so (green, a check); another tap moves it.
        c.click("The second")
        c.wait_markdown("Your answer: **The second**")
        c.wait_for(lambda: c.element("The second").props["color"] == "green", what="the pick marked")
        assert c.element("The second").props["_icon_html"] and c.element("The first").props["color"] is None
        c.click("The first")
        c.wait_markdown("Your answer: **The first**")
        c.wait_for(lambda: c.element("The second").props["color"] is None, what="the mark to move")
        assert c.element("The first").props["color"] == "green"
        paths = step_paths(srv.store, p.study, q4)
        drawn = path_points(c)
        last_xy = paths[-1].xy[-1]
        assert np.linalg.norm(drawn[-1, :2] - last_xy) < 0.05  # the second path, drawn to its end
        assert f"The map shows **the {q4.labels[1]}**." in c.markdown()  # and said which it is
        mark = len(c.log)
        c.click("Watch the first again")
        c.wait_shown(f"Showing **the {q4.labels[0]}** again.", mark)
        c.wait_markdown(f"The map shows **the {q4.labels[0]}**.")
        assert np.linalg.norm(path_points(c)[-1, :2] - paths[0].xy[-1]) < 0.05
        app.speed = FAST
        p.answer(q4, q4=DEMO)

        # Stage 3: two rooms, three paths each; one replay.
        for k, step in enumerate(plan[5:7]):
            assert c.wait_for(lambda: c.element("Watch the third again", shown=None), what="stage 3")
            p.answer(step, turing="gan-rrt*", replay=1 if k == 0 else None)

        # Stage 4: every path rated; "Finish" stays shut until all three are.
        step = plan[7]
        p.watched()
        scale = dict(QUESTIONS["q6"]["scale"])
        for label, role in list(zip(step.labels, step.shown))[:2]:
            c.set_value(f"The {label}", str(RATINGS[role]))
            c.wait_markdown(f"The {label}: **{RATINGS[role]}: {scale[RATINGS[role]]}**")
        # The first path's rating changed with one tap (the mark moves), then put back.
        first = f"The {step.labels[0]}"
        c.set_value(first, "1")
        c.wait_markdown(f"{first}: **1: {scale[1]}**")
        assert list(c.element(first).props["options"]) == ["1 \u2713", "2", "3", "4", "5"]
        c.set_value(first, str(RATINGS[step.shown[0]]))
        c.wait_markdown(f"{first}: **{RATINGS[step.shown[0]]}: {scale[RATINGS[step.shown[0]]]}**")
        c.wait_markdown("*not rated yet*")
        c.click_uuid(c.element("Finish").uuid)
        c.wait_markdown("Answer the question first")
        assert len(srv.store.answers(p.study.id, pid)) == 7
        p.answer(step)
        shown_code = p.completion_code()
        assert not [n for n in c.scene_names() if n.startswith("/study")]

        # Nothing the participant was sent names a planner or a person's drive.
        # (the app's own name, in its localStorage keys, aside)
        # (nor the random completion code, which can happen to spell "RRT" or "GAN")
        leaks = {x for r in c.log[n_log:] for x in strings(r.message)
                 if REVEALING.search(x.replace("ganrrt.", "").replace(shown_code, ""))}
        assert not leaks, leaks
    finally:
        p.close()

    # The store: one row per step in plan order, the order shown, the timing.
    rows = srv.store.answers(p.study.id, pid)
    assert [(r["stage"], r["trial"]) for r in rows] == [s.key for s in plan]
    assert [r["shown"] for r in rows] == [list(s.shown) for s in plan]
    assert rows[1]["answer"] == {"choice": "25-34"} and rows[2]["answer"] == {"choice": "2b"}
    assert rows[4]["answer"] == {"position": q4.shown.index(DEMO) + 1}
    for r, s in zip(rows[5:7], plan[5:7]):
        assert r["answer"] == {"position": s.shown.index("gan-rrt*") + 1}
    assert rows[7]["answer"] == {"ratings": [RATINGS[role] for role in plan[7].shown]}
    for prev, r, s in zip([None, *rows], rows, plan):
        assert t0 <= r["shown_at"] <= r["answered_at"] <= time.time()
        if prev is not None:
            assert r["shown_at"] >= prev["answered_at"] - 0.05  # shown when the last one was answered
        if s.kind in ("pick", "rate"):
            # Not answerable before every path was shown once.
            shown_for = sum(app_trajectory_duration(srv, p.study, s)) / FAST
            assert r["answered_at"] - r["shown_at"] >= shown_for
    part = srv.store.study_participant(p.study.id, pid)
    assert part["completed_at"] is not None and part["completion_code"] == shown_code

    st = study_stats.study_stats(rows, turing_scenarios=TURING, likert_scenarios=LIKERT)
    assert st.validity == {pid: True} and st.valid == [pid]
    assert st.turing.trials == 2 and st.turing.f_ac.k == 2 and st.turing.f_ac.share == 1.0
    assert st.likert.means[LIKERT[0]] == pytest.approx({k: float(v) for k, v in RATINGS.items()})


def app_trajectory_duration(srv, study, step):
    from app.study_timing import path_trajectory

    scn = srv.store.scenario(step.scenario)
    return [path_trajectory(sp.xy, scn.start.yaw).duration
            for sp in step_paths(srv.store, study, step)]


def test_wrong_study_codes_lock_joining_for_that_client_for_a_while(study_template, tmp_path):
    from app.attempt_limits import JoinLimits

    path, code = study_template
    srv = make_server(copy_db(path, tmp_path / "app.db"), FAST, join_limits=JoinLimits(per_client=3, window_s=2.0))
    c = ViserTestClient(srv.url).connect()
    try:
        c.click(PARTICIPANT)
        c.set_value("Study code", "")
        c.click("Join")
        c.wait_markdown("Type the study code first")  # an empty field is not a guess
        # nor a code of another length: no study has one (and the browser may have sent only the
        # first letters of a code typed or pasted with Enter at once), so none of these counts
        for typed in ("Y", "ZZZZZ", "ZZZ-ZZZZ"):
            c.set_value("Study code", typed)
            c.click("Join")
            c.wait_markdown(f"**A study code has 6 characters;** {Store.normalise_study_code(typed)!r} has")
        for k, says in enumerate(("type it again.", "(1 more try before joining is locked",
                                  "Too many wrong study codes: joining is locked for 2 s.")):
            c.set_value("Study code", f"ZZZZZ{k}")
            c.click("Join")
            c.wait_markdown(f"No study has the code 'ZZZZZ{k}'.** " + ("Check the code" if k == 0 else ""))
            c.wait_markdown(says)
        t_locked = time.monotonic()
        # while locked, even the right code is refused (else guessing would go on, unseen)
        c.set_value("Study code", code)
        c.click("Join")
        c.wait_markdown("**Too many wrong study codes.** Joining is locked; try again in")
        assert c.element("Study code") is not None
        assert srv.store.study_participant(load_study(srv.store, code).id, c.local_storage["ganrrt.participant"]) is None
        # once the oldest wrong code has left the window, the right code opens the study
        time.sleep(max(0.0, 2.05 - (time.monotonic() - t_locked)))
        c.click("Join")
        c.wait_element("I agree to take part")
    finally:
        c.close()
        srv.close()


# ---------------------------------------------------------------- resuming and completing once


def test_a_steps_showings_before_a_server_restart_count_in_its_answer(study_template, tmp_path):
    """times_shown and first_shown_at were in the server's memory: an answer after a restart said
    the step was shown once, from the restart on (a QA pass)."""
    path, code = study_template
    db = copy_db(path, tmp_path / "app.db")
    srv = make_server(db, FAST)
    try:
        p = Participant(srv, code)
        p.enter_and_join()
        plan = p.plan
        p.answer(plan[0])  # the consent; question 1 is shown
        storage = dict(p.c.local_storage)
        study_id = p.study.id
        poll(lambda: srv.store._read("SELECT times_shown FROM study_showings WHERE trial = ?", (plan[1].trial,)),
             5, "the showing noted")
        p.close()
    finally:
        srv.close()  # a restart
    t_restart = time.time()
    srv = make_server(db, FAST)
    try:
        again = Participant(srv, code, storage=storage)
        again.answered(1)
        again.answer(plan[1])
        again.close()
        row = next(r for r in srv.store.answers(study_id, storage["ganrrt.participant"]) if r["trial"] == plan[1].trial)
        assert row["times_shown"] == 2 and row["first_shown_at"] < t_restart <= row["shown_at"]
        assert not srv.store._read("SELECT 1 FROM study_showings WHERE trial = ?", (plan[1].trial,))  # taken over
    finally:
        srv.close()


def test_a_dropped_session_resumes_at_the_next_unanswered_step(study_server):
    srv, code = study_server
    app = srv.apps["participant"]
    p = Participant(srv, code)
    p.enter_and_join()
    plan = p.plan
    for step in plan[:5]:
        p.answer(step)
    app.speed = FAST / 6  # the second room's show lasts long enough to be dropped in on a loaded machine
    p.answer(plan[5])
    # Dropped while the second Turing room is being shown.
    p.c.wait_markdown("Now showing")
    storage = dict(p.c.local_storage)
    p.c.drop()
    poll(lambda: not app.sessions(), 10, "the server to notice the drop")
    rows = srv.store.answers(p.study.id, storage["ganrrt.participant"])
    assert [r["trial"] for r in rows] == [s.trial for s in plan[:6]]

    # The same browser comes back: straight into the study, at step 7 of 8.
    t_back = time.time()
    again = Participant(srv, code, storage=storage)
    try:
        assert again.pid == p.pid
        again.answered(6)
        again.c.wait_markdown("Welcome back")
        assert again.c.element("I agree to take part") is None and again.c.element("Study code") is None
        assert again.c.wait_element("Watch the third again", shown=None)
        s = poll(lambda: app.sessions() and app.sessions()[0], 5, "the resumed session")
        with s.lock:
            assert s.step == plan[6]
        again.watched()  # the welcome back goes with the first answer given (it stayed the whole step)
        again.c.click(f"The {plan[6].labels[0]}")
        again.c.wait_for(lambda: "Welcome back" not in again.c.markdown(), 5.0, "the welcome back to go")
        again.answer(plan[6])
        again.answer(plan[7])
        again.completion_code()
    finally:
        again.close()
    rows = srv.store.answers(p.study.id, p.pid)
    assert [(r["stage"], r["trial"]) for r in rows] == [s.key for s in plan]
    assert rows[6]["shown_at"] >= t_back  # shown again in the resumed session, and timed from then
    # ... and said so: the CSV's seconds of such a step read as answered too fast
    assert rows[6]["times_shown"] == 2 and rows[6]["first_shown_at"] < t_back
    assert rows[5]["times_shown"] == 1 and rows[5]["first_shown_at"] == rows[5]["shown_at"]
    from app.study_report import study_report

    csv_row = next(r for r in study_report(srv.store, p.study).rows
                   if r["participant"] == p.pid and r["trial"] == plan[6].trial)
    assert csv_row["times_shown"] == 2 and csv_row["seconds_since_first"] > csv_row["seconds"]


def test_a_reload_does_not_show_again_the_paths_already_shown(study_template, tmp_path):
    """A reload mid-step shows only the paths not yet shown to the end; a reload after all
    were shown opens the answers at once. A minute of watching is not asked for twice."""
    path, code = study_template
    srv = make_server(copy_db(path, tmp_path / "app.db"), 4.0)
    app = srv.apps["participant"]
    study = load_study(srv.store, code)
    pid = "p-0000000beef0"
    plan = participant_plan(study, pid)
    script = {"consent": True, "q1": "18-24", "q2": "2b", "q3": "none", "q4": 1}
    for step in plan[:5]:
        answer_step(srv.store, study, pid, step.trial, script[step.trial], shown_at=time.time())
    storage = {"ganrrt.role": "participant", "ganrrt.participant": pid, "ganrrt.study": code}
    room = plan[5]

    def session():
        return poll(lambda: app.sessions() and app.sessions()[0], 10, "the participant's session")

    def drop(p):
        p.c.drop()
        poll(lambda: not app.sessions(), 10, "the server to notice the drop")

    try:
        # Dropped after the first path was shown to the end, the second not.
        p = Participant(srv, code, dict(storage))
        s = session()
        poll(lambda: s.watched == {0}, 30, "the first path shown")
        drop(p)
        p = Participant(srv, code, dict(storage))
        s = session()
        p.c.wait_markdown(f"**the {room.labels[1]}** of three ways of moving")
        with s.lock:
            assert s.step == room and s.watched == {0}
            assert s.play is not None and s.play.current == 1 and s.play.queue == [2]
        p.watched()
        picked = f"The {room.labels[room.shown.index('gan-rrt*')]}"
        p.c.click(picked)  # chosen, not confirmed with Next
        p.c.wait_markdown(f"Your answer: **{picked}**")
        drop(p)

        # Back after all three were shown: the answers are open at once, nothing plays,
        # and the answer chosen is still chosen.
        p = Participant(srv, code, dict(storage))
        s = session()
        p.c.wait_markdown("You have seen all three ways of moving")
        p.c.wait_markdown(f"Your answer: **{picked}**")
        p.c.wait_markdown(f"The map shows **the {room.labels[2]}**.")  # drawn as it was left
        last = step_paths(srv.store, study, room)[2].xy[-1]
        p.c.wait_for(lambda: len(path_points(p.c)) and np.linalg.norm(path_points(p.c)[-1, :2] - last) < 0.05,
                     what="the last path shown drawn again")
        assert p.c.element(picked).props["color"] == "green"
        p.next_enabled("Next")
        with s.lock:
            assert s.play is None and s.all_watched
        p.answer(room)
        # The next room starts from its first path, as every step does.
        p.c.wait_markdown(f"**the {plan[6].labels[0]}** of three ways of moving")
        with s.lock:
            assert s.step == plan[6] and s.watched == set()
        with app._lock:
            assert (study.id, pid, room.index) not in app._kept  # forgotten once answered
        p.close()
        rows = srv.store.answers(study.id, pid)
        assert [r["trial"] for r in rows] == [st.trial for st in plan[:6]]
    finally:
        srv.close()


def test_a_closed_study_takes_no_new_participants_and_lets_started_ones_finish(study_server):
    srv, code = study_server
    study = load_study(srv.store, code)
    started = "p-00000000cafe"
    answer_step(srv.store, study, started, "consent", True, shown_at=time.time())
    # Someone reads the consent while the researcher closes the study.
    reading = Participant(srv, code)
    reading.enter_and_join()
    srv.store.set_study_closed(study.id, True)
    newcomer = Participant(srv, code)
    back = Participant(srv, code, {"ganrrt.role": "participant", "ganrrt.participant": started,
                                   "ganrrt.study": code})
    try:
        newcomer.c.click(PARTICIPANT)
        newcomer.c.set_value("Study code", code)
        newcomer.c.click("Join")
        newcomer.c.wait_markdown("**This study is closed:** it takes no new participants.")
        assert newcomer.c.element("I agree to take part") is None and newcomer.c.element("Study code")
        assert "ganrrt.study" not in newcomer.c.local_storage  # a reload does not try it again

        reading.c.click(QUESTIONS["consent"]["options"][0][1])  # agrees after the closing
        reading.c.wait_markdown("**This study is closed:** it takes no new participants.")
        assert reading.c.element("Study code") is not None

        back.answered(1)  # the one who had started goes on at question 1
        back.answer(back.plan[1])
        back.answered(2)
    finally:
        for p in (reading, newcomer, back):
            p.close()
    assert srv.store.study_participant(study.id, newcomer.pid) is None
    assert srv.store.study_participant(study.id, reading.pid) is None
    assert [r["trial"] for r in srv.store.answers(study.id, started)] == ["consent", "q1"]


def test_a_participant_who_withdrew_gives_the_study_nothing_more(study_server):
    """Withdrawn (by the researcher, from the participant's code) while their page is open: their
    next answer is not stored and the page says why; a browser coming back is told the same."""
    srv, code = study_server
    study = load_study(srv.store, code)
    p = Participant(srv, code)
    try:
        p.enter_and_join()
        p.answer(p.plan[0])
        p.answered(1)
        pid = p.pid
        srv.store.withdraw_participant(study.id, pid)
        step = p.plan[1]  # the page still shows question 1
        p.c.set_value("Your answer", step.labels[step.shown.index("25-34")])
        p.next_enabled("Next")
        p.c.click("Next")
        p.c.wait_markdown("**You withdrew from this study:** your answers were deleted")
        assert p.c.element("Study code") is not None
        assert "ganrrt.study" not in p.c.local_storage
    finally:
        p.close()
    assert srv.store.answers(study.id, pid) == [] and srv.store.study_participant(study.id, pid) is None
    back = Participant(srv, code, {"ganrrt.role": "participant", "ganrrt.participant": pid, "ganrrt.study": code})
    try:
        back.c.wait_markdown("**You withdrew from this study:**")
        back.c.set_value("Study code", code)  # joining again by hand: the same answer
        back.c.click("Join")
        back.c.wait_for(lambda: back.c.markdown().count("**You withdrew from this study:**") >= 1
                        and back.c.element("I agree to take part") is None, what="the refusal")
    finally:
        back.close()
    assert srv.store.study_participant(study.id, pid) is None


def test_a_second_completion_is_refused_with_a_clear_message(study_server):
    srv, code = study_server
    study = load_study(srv.store, code)
    pid = "p-00000000abcd"
    plan = participant_plan(study, pid)
    # Everything but the last step answered already; the participant has the
    # study open in two windows (the same browser storage).
    script = {"consent": True, "q1": "18-24", "q2": "2a", "q3": "none"}
    for step in plan[:-1]:
        ans = script.get(step.trial, 1)
        answer_step(srv.store, study, pid, step.trial, ans, shown_at=time.time())
    storage = {"ganrrt.role": "participant", "ganrrt.participant": pid, "ganrrt.study": code}
    a, b = Participant(srv, code, dict(storage)), Participant(srv, code, dict(storage))
    try:
        for w in (a, b):
            w.answered(len(plan) - 1)
        a.answer(plan[-1])
        first = a.completion_code()
        assert "Thank you!" in a.c.markdown()

        # The second window finishes too: refused, and told why.
        b.watched()
        for label in plan[-1].labels:
            b.c.set_value(f"The {label}", "1")
        b.next_enabled("Finish")
        b.c.click("Finish")
        b.c.wait_markdown("You have completed this study")
        assert "Each participant takes part once" in b.c.markdown() and b.completion_code() == first

        # Joining the study again is refused the same way.
        b.c.click("Join another study")
        b.c.set_value("Study code", code)
        b.c.click("Join")
        b.c.wait_markdown("You have completed this study")
        assert b.c.element("I agree to take part") is None
    finally:
        a.close()
        b.close()
    # A reload shows it again; nothing more was stored.
    again = Participant(srv, code, dict(storage))
    try:
        again.c.wait_markdown("You have completed this study")
    finally:
        again.close()
    rows = srv.store.answers(study.id, pid)
    assert len(rows) == len(plan) and rows[-1]["answer"]["ratings"] == [RATINGS[r] for r in plan[-1].shown]
    part = srv.store.study_participant(study.id, pid)
    assert part["completion_code"] == first


# ---------------------------------------------------------------- two at once


def test_two_participants_at_once_get_their_own_orders_and_state(study_server):
    srv, code = study_server
    study = load_study(srv.store, code)
    # Two ids whose stage-3 orders differ (the plan is fixed per id).
    ids = [f"p-{k:012x}" for k in range(1, 40)]
    first = ids[0]

    def orders(pid):
        return [(s.scenario, s.shown) for s in participant_plan(study, pid) if s.stage == "stage3"]

    second = next(pid for pid in ids[1:] if orders(pid) != orders(first)
                  and participant_plan(study, pid)[4].shown != participant_plan(study, first)[4].shown)
    people = [Participant(srv, code, {"ganrrt.participant": pid}) for pid in (first, second)]
    codes, errors = {}, []

    def run(p, q2, q4, turing):
        try:
            p.enter_and_join()
            for step in p.plan:
                p.answer(step, q2=q2, q4=q4, turing=turing)
            codes[p.pid] = p.completion_code()
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=run, args=(people[0], "2b", DEMO, "gan-rrt*")),
               threading.Thread(target=run, args=(people[1], "2b", "rrt", DEMO))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    try:
        assert not errors, errors
        assert set(codes) == {first, second} and codes[first] != codes[second]
        shown = {pid: [(r["trial"], r["shown"]) for r in srv.store.answers(study.id, pid) if r["stage"] != "stage1"]
                 for pid in (first, second)}
        assert shown[first] != shown[second]  # each saw their own orders
        for p, other in ((people[0], people[1]), (people[1], people[0])):
            rows = srv.store.answers(study.id, p.pid)
            assert [(r["trial"], r["shown"]) for r in rows] == [(s.trial, list(s.shown)) for s in p.plan]
            # Nothing of the other participant reached this one.
            sent = {x for r in p.c.log for x in strings(r.message)}
            assert not any(other.pid in x or codes[other.pid] in x for x in sent)
        st = study_stats.study_stats(srv.store.answers(study.id))
        assert st.validity == {first: True, second: False}
        assert st.turing.trials == 2 and st.turing.f_ac.k == 2
    finally:
        for p in people:
            p.close()


# ---------------------------------------------------------------- the animation


def test_paths_are_driven_at_about_25_hz_in_their_own_timing(study_template, tmp_path):
    """At real speed the robot is updated 20-30 times a second, always where
    the path's trajectory puts it at that time since it set off (the
    demonstration's recorded timing, or the walking pace of a planned path;
    tests/app/test_study_playback.py checks the trajectories themselves)."""
    from app.study_timing import path_trajectory

    path, code = study_template
    srv = make_server(copy_db(path, tmp_path / "app.db"), 1.0)
    try:
        study = load_study(srv.store, code)
        pid = "p-0000000000aa"
        for trial, ans in (("consent", True), ("q1", "18-24"), ("q2", "2a"), ("q3", "none")):
            answer_step(srv.store, study, pid, trial, ans)
        q4 = participant_plan(study, pid)[4]
        scn = srv.store.scenario(q4.scenario)
        trajs = [path_trajectory(sp.xy, scn.start.yaw)
                 for sp in step_paths(srv.store, study, q4)]
        moves, set_off, lock = [], [], threading.Lock()

        def listen(rec):
            m = rec.message
            with lock:
                if m["type"] == "SetPositionMessage" and m["name"] == ROBOT:
                    moves.append((rec.at, *m["position"][:2]))
                elif "Now showing: **the first**" in str(m.get("updates", {}).get("_markdown", "")):
                    set_off.append(rec.at)  # sent in the tick the robot sets off

        p = Participant(srv, code, {"ganrrt.role": "participant", "ganrrt.participant": pid, "ganrrt.study": code})
        try:
            p.c.listeners.append(listen)
            p.c.wait_markdown("Now showing: **the first**")
            time.sleep(2.5)
        finally:
            p.close()
    finally:
        srv.close()
    with lock:
        moves = np.array(moves)
    # The robot waits at the start during the pause (and a demonstration's
    # driver may wait and turn on the spot first; viser sends no unchanged
    # position), then sets off.
    start = np.array([scn.start.x, scn.start.y])
    moving = moves[next(i for i, m in enumerate(moves) if np.linalg.norm(m[1:] - start) > 1e-6):]
    rate = (len(moving) - 1) / (moving[-1, 0] - moving[0, 0])
    assert 20.0 <= rate <= 30.0, rate
    # When did it set off, by the trajectory? The best fit to what arrived,
    # which is when the status said so.
    traj = trajs[0]
    _, t_ref = min((np.mean([np.linalg.norm(np.array(traj.pose_at(t - t_ref)[:2]) - (x, y)) for t, x, y in moving]),
                    t_ref) for t_ref in set_off[0] + np.arange(-0.5, 0.5, 0.005))
    assert abs(t_ref - set_off[0]) < 0.1
    dev = [np.linalg.norm(np.array(traj.pose_at(t - t_ref)[:2]) - (x, y)) for t, x, y in moving]
    assert max(dev) < 0.06, max(dev)
    # It kept moving through the wait and got somewhere (how far depends on the
    # path's own timing and on when the updates stop on a loaded machine: the
    # fit above is what pins where it is).
    assert moving[-1, 0] - moving[0, 0] > 1.5
    assert np.linalg.norm(moving[-1, 1:] - start) > 0.25


def _lock_out(c, wrong: int) -> None:
    """Type ``wrong`` wrong study codes on ``c`` (a participant's start screen)."""
    c.click(PARTICIPANT)
    for k in range(wrong):
        c.set_value("Study code", f"WRG{k:03d}")  # six characters, as every study code has
        c.click("Join")
        c.wait_markdown(f"No study has the code 'WRG{k:03d}'.")
    c.wait_markdown("joining is locked for")


@pytest.mark.parametrize("trusted", [["127.0.0.1"], []], ids=["behind-a-trusted-proxy", "header-not-believed"])
def test_behind_a_trusted_proxy_each_browser_has_its_own_join_limit(study_template, tmp_path, trusted):
    """With ``--trusted-proxy``, browsers behind one proxy are told apart by the
    X-Forwarded-For header it adds; without it, the header (which any browser
    can send) is ignored and all of them count as the one address."""
    from app.attempt_limits import JoinLimits
    from app.server import GanrrtServer

    path, code = study_template
    srv = GanrrtServer(copy_db(path, tmp_path / "app.db"), host="127.0.0.1", port=0, load_bundled=False,
                       verbose=False, trusted_proxies=trusted)
    guesser = ViserTestClient(srv.url, headers={"X-Forwarded-For": "198.51.100.1"}).connect()
    other = ViserTestClient(srv.url, headers={"X-Forwarded-For": "198.51.100.2"}).connect()
    try:
        _lock_out(guesser, JoinLimits().per_client)
        other.click(PARTICIPANT)
        other.set_value("Study code", code)
        other.click("Join")
        if trusted:
            other.wait_element("I agree to take part")
        else:
            other.wait_markdown("**Too many wrong study codes.** Joining is locked; try again in")
    finally:
        guesser.close()
        other.close()
        srv.close()


def test_the_progress_kept_for_participants_who_left_mid_step_is_bounded(study_server, monkeypatch):
    """Kept in memory for each participant who left in the middle of a step, until they answer
    it: one who never came back stayed there until a restart, so a study running for weeks
    grew the server without end. Past the bound the least recently touched goes first."""
    import types

    import app.study_app as study_app

    srv, _code = study_server
    app = srv.apps["participant"]
    monkeypatch.setattr(study_app, "KEPT_STEPS", 3)

    def left_mid_step(pid, watched=frozenset({0})):
        app._remember(types.SimpleNamespace(study=types.SimpleNamespace(id=1), participant=pid,
                                            step=types.SimpleNamespace(index=5), watched=watched,
                                            chosen={}, on_map=None, shown_at=1.0))
    for pid in ("p-a", "p-b", "p-c"):
        left_mid_step(pid)
    left_mid_step("p-a", frozenset({0, 1}))  # p-a came back and watched another path
    left_mid_step("p-d")
    assert list(app._kept) == [(1, "p-c", 5), (1, "p-a", 5), (1, "p-d", 5)]  # p-b, untouched longest, went
    assert app._kept[(1, "p-a", 5)].watched == {0, 1}
