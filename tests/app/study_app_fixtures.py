"""A small study for the participant app's tests.

Four corridor scenarios (tests/app/teleop_fixtures.py, 5 x 2 m, start and
goal 3 m apart) with one synthetic demonstration each, two small untrained
CostNets as the active NN-RTIRL and GAN-RTIRL models, and two studies on
them, every path planned with 1500 nodes: stage 2 in corridor_a, the Turing
stage in corridor_b and corridor_c, the Likert stage in corridor_d; and a
shorter one for the browser (Turing in corridor_b only). The database is
built once per test session and copied per test.

Fixtures live here rather than in a conftest.py (see teleop_fixtures.py).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from support import copy_db, register_models  # noqa: F401  (the study app tests import copy_db from here)
from teleop_fixtures import CORRIDOR_GOAL, CORRIDOR_START, corridor_map, corridor_scenarios

from planner.scenario import Pedestrian, Pose, Scenario
from storage.store import Store

STUDY_NODES = 1500
VALIDITY = "corridor_a"
TURING = ["corridor_b", "corridor_c"]
LIKERT = ["corridor_d"]
FAST = 25.0
"""Playback speed of the server-side tests: a 6 s path takes a quarter second."""


def study_scenarios() -> list[Scenario]:
    scns = corridor_scenarios(3)
    scns.append(Scenario(id="corridor_d", map=corridor_map(), start=Pose(*CORRIDOR_START, 0.0),
                         goal=Pose(*CORRIDOR_GOAL),
                         pedestrians=(Pedestrian(2.0, 0.45, math.pi / 2), Pedestrian(3.1, 1.55, -math.pi / 2)),
                         split="test"))
    return scns


SHORT_TURING = ["corridor_b"]
SHORT_LIKERT = ["corridor_d"]


def build_study_db(path: Path) -> tuple[str, str]:
    """Write the scenarios, demos, models and two studies to ``path``.

    Returns the codes of the study above and of a shorter one for the
    browser (one Turing room, :data:`SHORT_TURING`, and one Likert room).
    """
    from app.studies import create_study
    from training.volunteer import demonstrations_for

    with Store(path) as store:
        for scn in study_scenarios():
            store.save_scenario(scn, origin="test")
            for demo in demonstrations_for(scn, seed=1, count=1):
                store.save_demo(demo)
        register_models(store, kinds=("nn-rtirl", "gan-rtirl"))
        study = create_study(store, name="corridor study", turing_scenarios=TURING, likert_scenarios=LIKERT,
                             validity_scenario=VALIDITY, nodes=STUDY_NODES, seed=0)
        short = create_study(store, name="short corridor study", turing_scenarios=SHORT_TURING,
                             likert_scenarios=SHORT_LIKERT, validity_scenario=VALIDITY, nodes=STUDY_NODES, seed=0)
        return study.code, short.code


@pytest.fixture(scope="session")
def study_db_template(tmp_path_factory) -> tuple[Path, tuple[str, str]]:
    path = tmp_path_factory.mktemp("study_app_template") / "study.db"
    return path, build_study_db(path)


@pytest.fixture
def study_template(study_db_template) -> tuple[Path, str]:
    """(template database, code of the study with two Turing rooms)."""
    path, (code, _short) = study_db_template
    return path, code


def make_server(db: Path, speed: float, join_limits=None):
    from app.server import GanrrtServer
    from app.study_app import StudyApp
    from app.teleop import TeleopApp

    return GanrrtServer(db, host="127.0.0.1", port=0, load_bundled=False, verbose=False,
                        roles=[TeleopApp, lambda store: StudyApp(store, speed=speed, join_limits=join_limits)])


@pytest.fixture
def study_server(study_template, tmp_path):
    """(server, study code): the web app on a copy of the study database, paths shown at :data:`FAST`."""
    path, code = study_template
    srv = make_server(copy_db(path, tmp_path / "app.db"), FAST)
    yield srv, code
    srv.close()
