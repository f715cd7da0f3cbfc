"""The studies section of the Store: a study and its frozen paths in one
transaction, answers stored at once and final, one completion per participant."""

from __future__ import annotations

import numpy as np
import pytest

from storage.store import Store, StoreError, StudyClosedError

LINE = np.array([[0.6, 2.0], [3.0, 2.6], [5.4, 2.0]])


@pytest.fixture
def hall_store(fresh_store, small_dataset):
    fresh_store.import_folder(small_dataset)
    return fresh_store


def make_study(store, name="s"):
    return store.create_study(name, {"seed": 1}, [
        {"scenario": "hall_a", "planner": "rrt", "path": LINE, "seed": 1, "nodes": 100},
        {"scenario": "hall_a", "planner": "gan-rrt*", "path": LINE[::-1], "cost": 2.5},
    ])


def test_create_study_freezes_paths_and_config(hall_store):
    rec = make_study(hall_store)
    assert rec["config"]["seed"] == 1
    ids = rec["config"]["path_ids"]["hall_a"]
    rrt = hall_store.planned_path(ids["rrt"])
    assert rrt["purpose"] == "study" and rrt["planner"] == "rrt" and rrt["seed"] == 1 and rrt["nodes"] == 100
    np.testing.assert_allclose(rrt["path"], LINE)
    np.testing.assert_allclose(hall_store.planned_path(ids["gan-rrt*"])["path"], LINE[::-1])
    assert len(rec["code"]) == Store.STUDY_CODE_LENGTH
    assert set(rec["code"]) <= set(Store.STUDY_CODE_ALPHABET)
    assert not set(rec["code"]) & set("0O1I")


def test_study_by_code_any_case_or_id(hall_store):
    rec = make_study(hall_store)
    code = rec["code"]
    assert hall_store.study(code.lower())["id"] == rec["id"]
    assert hall_store.study(f"{code[:3]}-{code[3:]}")["id"] == rec["id"]
    assert hall_store.study(rec["id"])["code"] == code
    assert hall_store.study(str(rec["id"]))["code"] == code
    assert hall_store.study("ZZZZZZ") is None
    second = make_study(hall_store, "other")
    assert second["code"] != code
    assert [s["name"] for s in hall_store.studies()] == ["s", "other"]


def test_create_study_is_all_or_nothing(hall_store):
    before = hall_store.counts()
    with pytest.raises(StoreError, match="unknown scenario 'nowhere'"):
        hall_store.create_study("s", {}, [
            {"scenario": "hall_a", "planner": "rrt", "path": LINE},
            {"scenario": "nowhere", "planner": "rrt", "path": LINE},
        ])
    assert hall_store.counts() == before
    with pytest.raises(ValueError, match="a second rrt path"):
        hall_store.create_study("s", {}, [{"scenario": "hall_a", "planner": "rrt", "path": LINE}] * 2)
    assert hall_store.counts() == before


def test_answers_are_stored_at_once_and_are_final(hall_store, tmp_path):
    sid = make_study(hall_store)["id"]
    row = hall_store.record_answer(sid, "p1", "stage1", "q1", {"choice": "18-24"}, ["18-24", "65+"], shown_at=10.0)
    assert row["shown"] == ["18-24", "65+"] and row["shown_at"] == 10.0 and row["answered_at"] >= 10.0
    # visible to another connection (committed) straight away
    with Store(hall_store.path) as other:
        assert [a["trial"] for a in other.answers(sid, "p1")] == ["q1"]
    # the same answer again (a retried request) is a no-op returning the stored row
    again = hall_store.record_answer(sid, "p1", "stage1", "q1", {"choice": "18-24"}, ["18-24", "65+"], shown_at=99.0)
    assert again["id"] == row["id"] and again["shown_at"] == 10.0
    with pytest.raises(StoreError, match="already answered stage1/q1.*final"):
        hall_store.record_answer(sid, "p1", "stage1", "q1", {"choice": "65+"}, ["18-24", "65+"])
    assert len(hall_store.answers(sid)) == 1
    part = hall_store.study_participant(sid, "p1")
    assert part["started_at"] == 10.0 and part["completed_at"] is None


def test_a_steps_showings_go_into_its_answer_per_stage(hall_store):
    """Noted as the step is shown (kept over a server restart), taken over by its answer: one
    scenario may be a trial of the Turing and of the Likert stage, each counted on its own."""
    sid = make_study(hall_store)["id"]
    for stage, at in (("stage3", 20.0), ("stage3", 5.0), ("stage4", 30.0)):
        hall_store.note_showing(sid, "p1", stage, "hall_a", at)
    turing = hall_store.record_answer(sid, "p1", "stage3", "hall_a", {"pick": 1}, ["a", "b"], shown_at=40.0,
                                      first_shown_at=35.0, times_shown=1)
    assert (turing["times_shown"], turing["first_shown_at"]) == (2, 5.0)
    likert = hall_store.record_answer(sid, "p1", "stage4", "hall_a", {"ratings": [1]}, ["a"], shown_at=50.0)
    assert (likert["times_shown"], likert["first_shown_at"]) == (1, 30.0)
    assert hall_store._read("SELECT * FROM study_showings") == []


def test_one_completion_per_participant(hall_store):
    sid = make_study(hall_store)["id"]
    with pytest.raises(StoreError, match="has not answered anything"):
        hall_store.complete_participant(sid, "p1")
    hall_store.record_answer(sid, "p1", "stage1", "q1", {"choice": "a"}, ["a"])
    hall_store.record_answer(sid, "p2", "stage1", "q1", {"choice": "a"}, ["a"])
    code = hall_store.complete_participant(sid, "p1")
    assert len(code) == Store.COMPLETION_CODE_LENGTH and set(code) <= set(Store.STUDY_CODE_ALPHABET)
    assert hall_store.study_participant(sid, "p1")["completion_code"] == code
    with pytest.raises(StoreError, match="already completed"):
        hall_store.complete_participant(sid, "p1")
    with pytest.raises(StoreError, match="has completed study .*no further answers"):
        hall_store.record_answer(sid, "p1", "stage1", "q2", {"choice": "a"}, ["a"])
    listed = {s["id"]: s for s in hall_store.studies()}[sid]
    assert listed["participants_started"] == 2 and listed["participants_finished"] == 1


def test_bad_ids_are_refused(hall_store):
    sid = make_study(hall_store)["id"]
    with pytest.raises(StoreError, match="no study with id 999"):
        hall_store.record_answer(999, "p1", "stage1", "q1", "a", ["a"])
    with pytest.raises(ValueError, match="participant"):
        hall_store.record_answer(sid, "", "stage1", "q1", "a", ["a"])
    with pytest.raises(ValueError, match="participant"):
        hall_store.record_answer(sid, "x" * 129, "stage1", "q1", "a", ["a"])
    assert hall_store.answers(sid) == []


def test_a_closed_study_refuses_new_participants_only(hall_store):
    sid = make_study(hall_store)["id"]
    hall_store.record_answer(sid, "p1", "stage1", "q1", {"choice": "a"}, ["a"])
    assert hall_store.study(sid)["closed_at"] is None
    first = hall_store.set_study_closed(sid, True)["closed_at"]
    assert first is not None
    assert hall_store.set_study_closed(sid, True)["closed_at"] == first  # closing again keeps when
    with pytest.raises(StudyClosedError, match=f"study {sid} is closed"):
        hall_store.record_answer(sid, "p2", "stage1", "q1", {"choice": "a"}, ["a"])
    assert hall_store.study_participant(sid, "p2") is None and len(hall_store.answers(sid)) == 1
    hall_store.record_answer(sid, "p1", "stage1", "q2", {"choice": "a"}, ["a"])  # who started goes on
    hall_store.complete_participant(sid, "p1")
    assert hall_store.set_study_closed(sid, False)["closed_at"] is None
    hall_store.record_answer(sid, "p2", "stage1", "q1", {"choice": "a"}, ["a"])
    with pytest.raises(StoreError, match="no study with id 999"):
        hall_store.set_study_closed(999, True)
