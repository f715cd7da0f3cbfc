"""Creating a study: default scenario choice, every path planned once and
frozen, and bad input refused with the culprit named and nothing stored."""

from __future__ import annotations

import numpy as np
import pytest
from study_fixtures import TEST_NODES

from app.studies import (
    DEMO,
    LIKERT_PLANNERS,
    PLAN_ATTEMPTS,
    StudyError,
    create_study,
    demo_source_note,
    frozen_path,
    participant_plan,
    step_paths,
)


def test_only_a_study_of_synthetic_demonstrations_carries_the_note():
    assert "synthetic volunteer's" in demo_source_note("synthetic")
    assert demo_source_note("teleop") is None  # driven by people in this app: what stage 3 says


def test_default_study_uses_the_test_split(study_store):
    store, study = study_store
    test_ids = set(store.scenario_ids("test"))
    turing, likert = study.turing_scenarios, study.likert_scenarios
    assert len(turing) == 10 and len(likert) == 5
    assert set(turing) <= test_ids and set(likert) <= test_ids
    assert not set(turing) & set(likert)
    assert study.validity_scenario not in turing and study.validity_scenario not in likert
    for sid in [study.validity_scenario, *turing]:
        demo = store.demo(study.demo_id(sid))
        assert demo.scenario == sid and demo.source == "synthetic"
    models = study.config["models"]
    assert models["nn-rrt*"]["ref"] == "nn-rtirl:1" and models["gan-rrt*"]["ref"] == "gan-rtirl:1"



def test_the_consent_says_how_long_this_study_takes(study_store):
    """Not a fixed "15 minutes": the default study's paths alone take over 20 to
    watch. The estimate covers watching every path a participant is shown once,
    rounded up to 5 minutes, and is frozen with the study's questions."""
    import math
    import re

    from app.study_timing import PAUSE, path_trajectory

    store, study = study_store
    text = study.questions["consent"]["text"]
    minutes = int(re.search(r"It takes about (\d+) minutes\.", text).group(1))
    plan = participant_plan(study, "p-0123456789ab")
    watching = sum(PAUSE + path_trajectory(sp.xy, store.scenario(step.scenario).start.yaw).duration
                   for step in plan if step.scenario for sp in step_paths(store, study, step))
    assert minutes % 5 == 0 and minutes >= math.ceil(watching / 60)
    assert minutes <= watching / 60 + 20 * len(plan) / 60 + 5  # plus a little time per step, no more
    assert "{minutes}" not in text

def test_every_shown_path_is_frozen_in_planned_paths(study_store):
    store, study = study_store
    ids = study.config["path_ids"]
    for sid in study.turing_scenarios:
        assert set(ids[sid]) >= {"rrt", "gan-rrt*"}
    for sid in study.likert_scenarios:
        assert set(ids[sid]) >= set(LIKERT_PLANNERS)
    assert "rrt" in ids[study.validity_scenario]
    for sid, per in ids.items():
        for planner, pid in per.items():
            rec = store.planned_path(pid)
            assert rec["purpose"] == "study" and rec["scenario"] == sid and rec["planner"] == planner
            assert rec["nodes"] == TEST_NODES and len(rec["path"]) >= 2
            assert study.seed <= rec["seed"] < study.seed + PLAN_ATTEMPTS
            if planner in ("nn-rrt*", "gan-rrt*"):
                assert rec["model_id"] == study.config["models"][planner]["id"]
            scn = store.scenario(sid)
            assert np.linalg.norm(rec["path"][0] - np.array(scn.start.xy)) < 1e-6


def test_participants_never_replan_and_see_the_same_paths(study_store, monkeypatch):
    store, study = study_store
    import planner.planners

    def no_planning(*a, **k):
        raise AssertionError("a participant's session must not plan")

    monkeypatch.setattr(planner.planners, "plan", no_planning)
    before = store.counts()["planned_paths"]
    seen = {}
    for pid in ("alice", "bob", "carol"):
        for step in participant_plan(study, pid):
            for shown in step_paths(store, study, step):
                key = (step.scenario, shown.role)
                if key in seen:
                    np.testing.assert_array_equal(shown.xy, seen[key])
                else:
                    seen[key] = shown.xy
                if shown.role == DEMO:
                    assert shown.poses.shape[1] == 4
    assert store.counts()["planned_paths"] == before
    xy, _ = frozen_path(store, study, study.turing_scenarios[0], "gan-rrt*")
    np.testing.assert_array_equal(xy, seen[(study.turing_scenarios[0], "gan-rrt*")])


def test_explicit_scenarios_and_models(bundled_store):
    store = bundled_store
    test_ids = store.scenario_ids("test")
    study = create_study(store, name="explicit", turing_scenarios=test_ids[:2], likert_scenarios=test_ids[1:3],
                         validity_scenario=test_ids[5], models={"nn-rrt*": "nn-rtirl:1", "gan-rrt*": "2"},
                         nodes=TEST_NODES, seed=5)
    assert study.turing_scenarios == test_ids[:2] and study.likert_scenarios == test_ids[1:3]
    assert study.config["models"]["gan-rrt*"] == {"id": 2, "ref": "gan-rtirl:1"}
    # a scenario in both stages shares its GAN-RRT* path
    assert set(study.config["path_ids"][test_ids[1]]) == {"rrt", "gan-rrt*", "rrt*", "nn-rrt*"}
    assert store.study(study.code)["name"] == "explicit"


def _refused(store, match, **kw):
    before = store.counts()
    args = dict(name="bad", nodes=TEST_NODES)
    args.update(kw)
    with pytest.raises(StudyError, match=match):
        create_study(store, **args)
    assert store.counts() == before


def test_a_stage_list_as_typed_empty_draws_the_default_and_none_leaves_the_stage_out(bundled_store, capsys):
    """``study create --turing ','`` made a study without a Turing stage, where its help and the
    Studies tab said that empty draws 10; its participants then went from Part 2 of 4 to Part 4."""
    from types import SimpleNamespace

    from app.cli import main
    from app.studies import scenario_list
    from app.study_app import StudyApp

    assert scenario_list(None) is None and scenario_list("") is None and scenario_list(" , ;") is None
    assert scenario_list(" None ") == [] and scenario_list("a; b ,c") == ["a", "b", "c"]
    test_ids = bundled_store.scenario_ids("test")
    assert main(["--db", str(bundled_store.path), "study", "create", "--name", "Likert only", "--turing", "none",
                 "--likert", test_ids[0], "--nodes", str(TEST_NODES)]) == 0
    assert "turing: -" in capsys.readouterr().out
    study = bundled_store.studies()[-1]
    assert study["config"]["turing_scenarios"] == [] and study["config"]["likert_scenarios"] == [test_ids[0]]
    from app.studies import load_study

    plan = participant_plan(load_study(bundled_store, study["code"]), "p-000000000001")
    titles = [StudyApp._title(None, SimpleNamespace(plan=plan), step) for step in plan]
    assert titles == ["Before you start", "Part 1 of 3: about you", "Part 1 of 3: about you",
                      "Part 1 of 3: about you", "Part 2 of 3", "Part 3 of 3: room 1 of 1"], titles
    from app.study_report import study_report

    report = study_report(bundled_store, study["code"]).text
    assert "This study has no Turing-like stage." in report and "No Turing trials" not in report


def test_a_study_showing_training_scenarios_says_so(bundled_store, capsys):
    """A typed list may take training scenarios, where the learned planners' paths show what they
    fitted: the study was created without a word."""
    from app.cli import main
    from app.studies import load_study, training_split_note

    train, test = bundled_store.scenario_ids("train"), bundled_store.scenario_ids("test")
    assert main(["--db", str(bundled_store.path), "study", "create", "--name", "mixed", "--turing", train[0],
                 "--likert", f"{test[0]},{train[1]}", "--nodes", str(TEST_NODES)]) == 0
    err = capsys.readouterr().err
    assert f"note: {train[0]}, {train[1]} are in the training split: the learned planners were trained" in err
    study = load_study(bundled_store, bundled_store.studies()[-1]["code"])
    assert training_split_note(bundled_store, study).startswith(f"{train[0]}, {train[1]} are")
    default = load_study(bundled_store, bundled_store.studies()[0]["code"])  # the template: the test split
    assert training_split_note(bundled_store, default) is None


def test_a_validity_scenario_that_is_also_a_turing_one_is_said(bundled_store):
    """Stage 3 then shows again the demonstration and RRT path stage 2 asked about; the default
    draw keeps the validity scenario out of the lists, a typed one was accepted without a word."""
    from app.studies import validity_in_turing_note

    test = bundled_store.scenario_ids("test")
    both = create_study(bundled_store, name="twice", turing_scenarios=[test[0]], likert_scenarios=[],
                        validity_scenario=test[0], nodes=TEST_NODES)
    assert validity_in_turing_note(both) == (
        f"{test[0]} is the validity scenario and a Turing scenario: stage 3 shows there again the demonstration "
        "and the RRT path stage 2 asked about, which a participant may recognise")
    apart = create_study(bundled_store, name="apart", turing_scenarios=[test[0]], likert_scenarios=[],
                         validity_scenario=test[1], nodes=TEST_NODES)
    assert validity_in_turing_note(apart) is None


def test_a_seed_or_node_budget_out_of_range_is_refused_before_planning(bundled_store, monkeypatch):
    import planner.planners

    monkeypatch.setattr(planner.planners, "plan", lambda *a, **k: pytest.fail("planned before the check"))
    # a seed past SQLite's 64 bits failed only when the study was stored, after every path was planned
    _refused(bundled_store, "seed: 100000000000000000000000 is outside 0 to 4294967295", seed=10**23)
    _refused(bundled_store, "seed: -1 is outside", seed=-1)
    _refused(bundled_store, "nodes: 99999999999 is more than the 1000000 a plan may take", nodes=99999999999)
    # an unbroken 300-character name ran past the Studies tab's panel
    _refused(bundled_store, "name: 300 characters; a study's name has at most 200", name="n" * 300)


def test_unknown_scenario_is_named_and_nothing_is_stored(bundled_store):
    test_ids = bundled_store.scenario_ids("test")
    _refused(bundled_store, "turing_scenarios: unknown scenario 'no_such_room'",
             turing_scenarios=[test_ids[0], "no_such_room"])
    _refused(bundled_store, "likert_scenarios: unknown scenario 'nope'", likert_scenarios=["nope"])
    _refused(bundled_store, "validity_scenario: unknown scenario 'nope'", validity_scenario="nope")
    _refused(bundled_store, "listed twice", turing_scenarios=[test_ids[0], test_ids[0]])


def test_scenario_without_a_demo_of_the_source_is_named(bundled_store):
    sid = bundled_store.scenario_ids("test")[0]
    _refused(bundled_store, f"scenario '{sid}' has no teleop demonstration", demo_source="teleop",
             turing_scenarios=[sid], likert_scenarios=[])
    _refused(bundled_store, "only 0 test-split scenario\\(s\\) have a teleop demonstration", demo_source="teleop")
    _refused(bundled_store, "demo_source", demo_source="import")


def test_unknown_or_wrong_model_is_named(bundled_store):
    _refused(bundled_store, "models\\['gan-rrt\\*'\\]: no stored model 'gan-rtirl:7'",
             models={"gan-rrt*": "gan-rtirl:7"})
    _refused(bundled_store, "models\\['nn-rrt\\*'\\]: model gan-rtirl:1 is a gan-rtirl model",
             models={"nn-rrt*": "gan-rtirl:1"})
    _refused(bundled_store, "models: unknown planner 'rtirl'", models={"rtirl": "1"})


def test_missing_active_model_is_named(no_model_store):
    _refused(no_model_store, "models\\['nn-rrt\\*'\\]: no nn-rtirl model is stored")


def test_a_seed_without_a_path_is_retried_and_recorded(bundled_store, monkeypatch):
    import dataclasses

    import planner.planners

    real = planner.planners.plan
    sid = bundled_store.scenario_ids("test")[0]

    def unlucky(scn, name, *, seed, **kw):
        res = real(scn, name, seed=seed, **kw)
        if name == "gan-rrt*" and seed < 12:
            return dataclasses.replace(res, status="no_path", path=np.zeros((0, 2)), error="unlucky tree")
        return res

    monkeypatch.setattr(planner.planners, "plan", unlucky)
    study = create_study(bundled_store, name="retry", turing_scenarios=[sid], likert_scenarios=[], seed=10,
                         nodes=TEST_NODES)
    ids = study.config["path_ids"][sid]
    assert bundled_store.planned_path(ids["gan-rrt*"])["seed"] == 12
    assert bundled_store.planned_path(ids["rrt"])["seed"] == 10


def test_no_path_at_all_names_scenario_and_planner(bundled_store, monkeypatch):
    import dataclasses

    import planner.planners

    real = planner.planners.plan
    sid = bundled_store.scenario_ids("test")[3]

    def hopeless(scn, name, **kw):
        res = real(scn, name, **kw)
        if scn.id == sid and name == "rrt*":
            return dataclasses.replace(res, status="no_path", path=np.zeros((0, 2)), error="walled in")
        return res

    monkeypatch.setattr(planner.planners, "plan", hopeless)
    _refused(bundled_store, f"scenario '{sid}': rrt\\* found no path with {TEST_NODES} nodes \\(seeds 0-4\\): "
             "walled in", turing_scenarios=[], likert_scenarios=[sid])


def test_alike_paths_are_those_nowhere_further_apart_than_10_cm():
    """The farthest either path lies from the other decides: a path that runs beside another
    for most of the room but bends away once is not the same path."""
    from app.studies import ALIKE_M, alike_pairs

    line = np.column_stack([np.linspace(0, 8, 81), np.zeros(81)])
    beside = line + [0, 0.06]
    bend = line.copy()
    bend[38:43, 1] = 0.5  # half a metre off for 0.4 m of 8
    pairs = alike_pairs({"rrt*": line, "nn-rrt*": beside, "gan-rrt*": bend})
    assert [(a, b) for a, b, _ in pairs] == [("rrt*", "nn-rrt*")] and pairs[0][2] == pytest.approx(0.06)
    assert alike_pairs({"a": line, "b": line + [0, ALIKE_M + 0.01]}) == []
    assert alike_pairs({"a": line, "b": line[::-1]})[0][2] == pytest.approx(0)  # drawn the other way: the same


def test_a_likert_room_whose_planners_plan_the_same_path_is_named_at_creation_and_in_the_report(
        bundled_store, monkeypatch, capsys):
    """Participants rated one path twice where NN-RRT* and GAN-RRT* planned paths millimetres apart
    (a QA pass; the default study has such a room): the researcher is told which room and planners
    as the study is created, and the report says it beside the ratings."""
    import dataclasses

    from study_fixtures import run_participant

    import planner.planners
    from app.cli import main
    from app.studies import alike_paths_note, load_study
    from app.study_report import study_report

    real = planner.planners.plan
    same, other = bundled_store.scenario_ids("test")[:2]

    def agreeing(scn, asked, **kw):
        name = asked
        # the planners' paths 0.3 m apart (straight corridors give alike paths anyway: set here),
        # except GAN-RRT*'s in one room: NN-RRT*'s, 2 cm aside
        if name in LIKERT_PLANNERS:
            name, kw = "rrt*", {k: v for k, v in kw.items() if k != "cost_model"}
        res = real(scn, name, **kw)
        aside = {"rrt*": 0.0, "nn-rrt*": 0.3, "gan-rrt*": 0.32 if scn.id == same else 0.6}.get(asked, 0.0)
        return dataclasses.replace(res, path=res.path + [0.0, aside])

    monkeypatch.setattr(planner.planners, "plan", agreeing)
    assert main(["--db", str(bundled_store.path), "study", "create", "--name", "alike", "--turing", "none",
                 "--likert", f"{same},{other}", "--nodes", str(TEST_NODES)]) == 0
    err = capsys.readouterr().err
    assert (f"note: the Likert stage shows two planners' paths that look the same: NN-RRT* and GAN-RRT* in {same} "
            "(at most 2 cm apart); participants rate one path twice there") in err, err
    assert "(at most 2 cm apart); participants rate" in err  # that pair only
    study = load_study(bundled_store, bundled_store.studies()[-1]["code"])
    run_participant(bundled_store, study, "v01", q2="2a", q4="rrt", complete=True, turing=lambda sid: "gan-rrt*",
                    ratings=lambda sid: {"rrt*": 3, "nn-rrt*": 4, "gan-rrt*": 4})
    assert (f"Paths that look the same: NN-RRT* and GAN-RRT* in {same} (at most 2 cm apart). Their ratings there "
            "compare one path with itself.") in study_report(bundled_store, study).text
    # the template study's rooms, planned as they are: named exactly where the paths are that close
    template = load_study(bundled_store, bundled_store.studies()[0]["code"])
    from app.studies import alike_pairs, frozen_path

    expected = [sid for sid in template.likert_scenarios
                if alike_pairs({p: frozen_path(bundled_store, template, sid, p)[0] for p in LIKERT_PLANNERS})]
    note = alike_paths_note(bundled_store, template)
    assert (note is None) == (not expected) and all(sid in note for sid in expected)
