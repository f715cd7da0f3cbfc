"""A participant's session: the plan and its orders, answers stored the
moment they are given, resuming, completion once, two participants at once."""

from __future__ import annotations

import threading
from collections import Counter

import pytest
from study_fixtures import run_participant

from app.studies import (
    DEMO,
    LIKERT_PLANNERS,
    STAGE2_ROLES,
    TURING_ROLES,
    StudyError,
    answer_step,
    complete,
    next_step,
    participant_plan,
    progress,
)
from storage.store import Store, StoreError


def test_plan_has_the_paper_stages_in_order(study_store):
    _, study = study_store
    plan = participant_plan(study, "p-1")
    assert [s.stage for s in plan] == (["consent"] + ["stage1"] * 3 + ["stage2"] + ["stage3"] * 10
                                       + ["stage4"] * 5)
    assert [s.trial for s in plan[:5]] == ["consent", "q1", "q2", "q3", "q4"]
    assert [s.index for s in plan] == list(range(len(plan)))
    q2 = plan[2]
    assert q2.shown == ("2a", "2b") and "person" in q2.labels[1]
    assert sorted(plan[4].shown) == sorted(STAGE2_ROLES) and plan[4].scenario == study.validity_scenario
    assert sorted(s.scenario for s in plan if s.stage == "stage3") == sorted(study.turing_scenarios)
    assert sorted(s.scenario for s in plan if s.stage == "stage4") == sorted(study.likert_scenarios)
    for s in plan:
        if s.stage == "stage3":
            assert sorted(s.shown) == sorted(TURING_ROLES) and s.labels == ("first", "second", "third")
            assert s.kind == "pick" and s.trial == f"q5:{s.scenario}"
        if s.stage == "stage4":
            assert sorted(s.shown) == sorted(LIKERT_PLANNERS) and s.kind == "rate"


def test_orders_are_fixed_per_participant_and_vary_between_them(study_store):
    _, study = study_store
    assert participant_plan(study, "p-1") == participant_plan(study, "p-1")
    plans = [participant_plan(study, f"p-{i}") for i in range(30)]
    turing_orders = Counter(s.shown for p in plans for s in p if s.stage == "stage3")
    assert len(turing_orders) == 6  # all 3! orders occur
    assert Counter(s.shown[0] for p in plans for s in p if s.stage == "stage3")[DEMO] < 200
    assert len({tuple(s.scenario for s in p if s.stage == "stage3") for p in plans}) > 20
    assert len({p[4].shown for p in plans}) == 2


def test_answers_are_stored_at_once_and_a_dropped_session_resumes(study_store):
    store, study = study_store
    plan = participant_plan(study, "p-drop")
    assert next_step(store, study, "p-drop") == plan[0]
    answer_step(store, study, "p-drop", "consent", True, shown_at=100.0)
    answer_step(store, study, "p-drop", "q1", "35-44", shown_at=101.0)
    answer_step(store, study, "p-drop", "q2", "2a", shown_at=102.0)
    # the browser drops; the server restarts with a new Store on the same file
    with Store(store.path) as again:
        rows = again.answers(study.id, "p-drop")
        assert [(r["stage"], r["trial"]) for r in rows] == [("consent", "consent"), ("stage1", "q1"), ("stage1", "q2")]
        assert rows[1]["answer"] == {"choice": "35-44"} and rows[1]["shown"] == list(plan[1].shown)
        assert rows[1]["shown_at"] == 101.0
        assert next_step(again, study, "p-drop") == plan[3]
        assert progress(again, study, "p-drop") == {"answered": 3, "total": len(plan), "completed": False,
                                                    "completion_code": None}
        answer_step(again, study, "p-drop", "q3", "none")
        q4 = next_step(again, study, "p-drop")
        assert q4.trial == "q4"
        answer_step(again, study, "p-drop", "q4", 2)
        stored = again.answers(study.id, "p-drop")[-1]
        assert stored["answer"] == {"position": 2} and stored["shown"] == list(q4.shown)


def test_answers_out_of_order_or_malformed_are_refused(study_store):
    store, study = study_store
    with pytest.raises(StudyError, match="out of order: the next step is consent/consent"):
        answer_step(store, study, "p", "q1", "18-24")
    with pytest.raises(StudyError, match="has to agree"):
        answer_step(store, study, "p", "consent", False)
    answer_step(store, study, "p", "consent", True)
    with pytest.raises(StudyError, match="'17' is not one of"):
        answer_step(store, study, "p", "q1", "17")
    with pytest.raises(StudyError, match="no step 'q9'"):
        answer_step(store, study, "p", "q9", "x")
    for trial, ans in (("q1", "18-24"), ("q2", "2b"), ("q3", "used"), ("q4", 1)):
        answer_step(store, study, "p", trial, ans)
    turing = next_step(store, study, "p")
    with pytest.raises(StudyError, match="position 1-3"):
        answer_step(store, study, "p", turing.trial, 4)
    answer_step(store, study, "p", turing.trial, "third")  # the label the participant saw
    assert store.answers(study.id, "p")[-1]["answer"] == {"position": 3}
    likert = [s for s in participant_plan(study, "p") if s.stage == "stage4"][0]
    with pytest.raises(StudyError, match="out of order"):
        answer_step(store, study, "p", likert.trial, [1, 2, 3])
    # the same answer again is a no-op; a changed one is refused
    answer_step(store, study, "p", "q2", "2b")
    with pytest.raises(StoreError, match="answers are final"):
        answer_step(store, study, "p", "q2", "2a")
    assert len(store.answers(study.id, "p")) == 6


def test_ratings_must_be_three_values_from_1_to_5(study_store):
    store, study = study_store
    plan = participant_plan(study, "r")
    for step in plan:
        if step.stage == "stage4":
            for bad in ([3, 3], [0, 3, 3], [3, 3, 6], [3, 3.5, 3], "3,3,3"):
                with pytest.raises(StudyError, match="3 ratings 1-5"):
                    answer_step(store, study, "r", step.trial, bad)
            answer_step(store, study, "r", step.trial, [5, 1, 3])
            row = store.answers(study.id, "r")[-1]
            assert dict(zip(row["shown"], row["answer"]["ratings"])) == dict(zip(step.shown, [5, 1, 3]))
            return
        answer_step(store, study, "r", step.trial, {"consent": True, "choice": step.shown[0], "pick": 1}[step.kind])


def test_completion_once_and_nothing_after_it(study_store):
    store, study = study_store
    run_participant(store, study, "early")
    answer_step(store, study, "late", "consent", True)
    with pytest.raises(StudyError, match="has not answered stage1/q1 yet"):
        complete(store, study, "late")
    assert store.study_participant(study.id, "late")["completed_at"] is None
    code = complete(store, study, "early")
    assert progress(store, study, "early")["completion_code"] == code
    assert next_step(store, study, "early") is None
    with pytest.raises(StoreError, match="already completed"):
        complete(store, study, "early")
    with pytest.raises(StoreError, match="no further answers"):
        store.record_answer(study.id, "early", "stage9", "extra", 1, [])
    listed = [s for s in store.studies() if s["id"] == study.id][0]
    assert listed["participants_started"] == 2 and listed["participants_finished"] == 1


def test_two_participants_at_once(study_store):
    store, study = study_store
    codes, errors = {}, []

    def session(pid):
        try:
            codes[pid] = run_participant(store, study, pid, complete=True)
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=session, args=(f"t{i}",)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert len(set(codes.values())) == 2
    for pid in codes:
        rows = store.answers(study.id, pid)
        assert len(rows) == len(participant_plan(study, pid))
        assert [(r["stage"], r["trial"]) for r in rows] == [s.key for s in participant_plan(study, pid)]


def test_the_orders_come_from_a_secret_of_the_study_not_its_seed(study_store):
    """A participant who knew the seed (0 by default) and their anonymous id (shown on their page)
    computed every step's order offline: which path was the person's (a security review). A
    study's orders come from a random secret of its own; one created before keeps its seed's."""
    import dataclasses

    from study_fixtures import TEST_NODES

    from app.studies import create_study

    store, study = study_store
    secret = study.config["order_secret"]
    assert isinstance(secret, str) and len(secret) == 32 and study.order_key == secret
    plan = participant_plan(study, "p-0123456789ab")
    older = dataclasses.replace(study, config={k: v for k, v in study.config.items() if k != "order_secret"})
    assert older.order_key == study.seed  # a study stored before the secret: its orders as they were
    old_plan = participant_plan(older, "p-0123456789ab")
    assert [s.shown for s in old_plan] != [s.shown for s in plan]  # 16 shuffles: the secret's are others
    # two studies of one seed and one participant id get different orders
    other = create_study(store, name="again", turing_scenarios=study.turing_scenarios[:2], likert_scenarios=[],
                         validity_scenario=study.validity_scenario, seed=study.seed, nodes=TEST_NODES)
    assert other.config["order_secret"] != secret
    orders = lambda s: [x.shown for x in participant_plan(s, "p-0123456789ab") if x.kind == "pick"]  # noqa: E731
    runs = [orders(create_study(store, name=f"s{i}", turing_scenarios=study.turing_scenarios[:2], likert_scenarios=[],
                                validity_scenario=study.validity_scenario, seed=study.seed, nodes=TEST_NODES))
            for i in range(3)]
    assert len({tuple(r) for r in runs + [orders(other)]}) > 1
