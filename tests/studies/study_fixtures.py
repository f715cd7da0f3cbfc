"""Shared helpers of the study tests: a template database (bundled scenarios,
one NN-RTIRL and one GAN-RTIRL model, one study) built once per session and
copied per test, and a scripted participant."""

from __future__ import annotations

from support import copy_db, register_models  # noqa: F401  (the study tests import them from here)

from app.studies import DEMO, answer_step, participant_plan

TEST_NODES = 1500


def run_participant(store, study, pid, *, q2="2b", q4=DEMO, turing=None, ratings=None, complete=False,
                    seconds=2.0, until=None):
    """Answer every step as scripted; returns the steps.

    ``q4``: the role picked in stage 2; ``turing(scenario) -> role`` picked
    in stage 3 (default GAN-RRT*); ``ratings(scenario) -> {planner: rating}``
    (default 3 for all). Answers are given by position in the order shown,
    as a participant would, ``seconds`` after each step was shown. With
    ``until`` (a trial id) the participant stops after answering it.
    """
    import time

    from app.studies import complete as complete_study

    turing = turing or (lambda sid: "gan-rrt*")
    ratings = ratings or (lambda sid: {"rrt*": 3, "nn-rrt*": 3, "gan-rrt*": 3})
    steps = participant_plan(study, pid)
    for step in steps:
        if step.kind == "consent":
            ans = True
        elif step.trial == "q1":
            ans = "25-34"
        elif step.trial == "q2":
            ans = q2
        elif step.trial == "q3":
            ans = "seen"
        elif step.trial == "q4":
            ans = step.shown.index(q4) + 1
        elif step.stage == "stage3":
            ans = step.shown.index(turing(step.scenario)) + 1
        else:
            r = ratings(step.scenario)
            ans = [r[role] for role in step.shown]
        answer_step(store, study, pid, step.trial, ans, shown_at=time.time() - seconds)
        if step.trial == until:
            return steps
    if complete:
        return complete_study(store, study, pid)
    return steps
