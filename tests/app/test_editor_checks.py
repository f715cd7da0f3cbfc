"""The Editor's checks of a draft, server side (the browser tests in test_researcher_pages.py
drive the same panel): what is said at once about a start or goal placed alone, an unchanged
copy, a start in the map's unknown grey, a group of one."""

import numpy as np
import pytest
from support import write_small_dataset

from app.researcher_editor import Draft, lone_group_notes, problems_of
from planner.scenario import GridMap, Pedestrian, Pose, Scenario
from storage.checks import check_scenario


@pytest.fixture
def store(fresh_store, tmp_path):
    fresh_store.import_folder(write_small_dataset(tmp_path / "ds"))
    return fresh_store


def test_a_start_or_goal_in_a_wall_is_named_before_the_other_is_set(store):
    """A start clicked into a wall was accepted as "Start (5.16, 4.99)" until a goal was set (a QA pass)."""
    hall = store.map("hall")
    problems = dict(problems_of(Draft(map=hall, start=Pose(3.0, 2.0)), "new_a", store))  # the pillar
    assert problems["start"] == "(3, 2) lies in an obstacle"
    assert problems["goal"].startswith("not set")
    problems = dict(problems_of(Draft(map=hall, goal=Pose(0.2, 2.0)), "new_a", store))  # 0.05 m from the wall
    assert problems["goal"].startswith("(0.2, 2) is 0.") and "the robot, of radius 0.2 m, does not fit" in problems["goal"]
    assert problems["start"].startswith("not set")
    # a free start alone: nothing but the goal to set, and nothing about the goal's stand-in off the map
    assert problems_of(Draft(map=hall, start=Pose(1.0, 2.0)), "new_a", store) == [
        ("goal", "not set: choose 'sets the goal' and click the map")]


def test_a_person_near_the_one_end_set_is_named(store):
    hall = store.map("hall")
    draft = Draft(map=hall, start=Pose(1.0, 2.0), pedestrians=[Pedestrian(1.3, 2.0, 0.0)])
    assert ("pedestrians[0]", "stands 0.30 m from the start; the robot needs 0.45 m") in problems_of(draft, "new_a", store)


def test_an_unchanged_copy_is_not_saved_as_a_new_scenario(store):
    """A copy saved with no change stored the same scene again, in its original's split (a test
    scene twice in the comparison; a QA pass)."""
    scn = store.scenario("hall_a")
    draft = Draft(map=scn.map, start=scn.start, goal=scn.goal, pedestrians=list(scn.pedestrians), split="test",
                  goal_tolerance=scn.goal_tolerance, base_id="hall_a")
    assert ("scene", "the same as the stored hall_a (map, start, goal and people): change something, or use "
                     "hall_a itself") in problems_of(draft, "hall_a_e1", store)
    draft.pedestrians[1] = Pedestrian(3.1, 0.8, 1.57)
    assert problems_of(draft, "hall_a_e1", store) == []


def test_an_id_with_a_letter_outside_ascii_says_ascii(store):
    draft = Draft(map=store.map("hall"), start=Pose(1.0, 2.0), goal=Pose(5.0, 2.0))
    assert ("id", "'ümlaut' must be 1-64 ASCII letters (a-z, A-Z), digits, '_' or '-'") in \
        problems_of(draft, "ümlaut", store)


def test_an_unreachable_goal_says_when_the_start_stands_in_the_unknown_grey():
    """A start outside the building, in map_server's unknown grey (free for planning), made the
    goal 'not reachable' with nothing said about the start (a QA pass)."""
    img = np.full((40, 80), 205, np.uint8)  # map_server's unknown grey all round
    img[5:35, 40:75] = 0
    img[8:32, 43:72] = 254  # a walled room on the right
    gm = GridMap("room", img, 0.05, (0.0, 0.0, 0.0))
    assert gm.is_unknown((0.5, 1.0)) and not gm.is_unknown((2.9, 1.0)) and not gm.is_unknown((2.1, 1.0))
    outside = Scenario(id="s", map=gm, start=Pose(0.5, 1.0), goal=Pose(2.9, 1.0))
    assert dict(check_scenario(outside))["goal"] == (
        "not reachable from the start for the robot (radius 0.2 m) keeping 0.45 m from every pedestrian; the start "
        "lies in the map's unknown (grey) area, outside what was mapped")
    inside = Scenario(id="s", map=gm, start=Pose(2.5, 1.0), goal=Pose(3.3, 1.0))
    assert check_scenario(inside) == []


def test_a_group_of_one_gets_a_note():
    people = [Pedestrian(1.0, 1.0, 0.0, 2), Pedestrian(2.0, 1.0, 0.0, 1), Pedestrian(2.5, 1.0, 3.1, 1),
              Pedestrian(4.0, 1.0, 0.0)]
    assert lone_group_notes(people) == [
        "Note: person 1 is alone in group 2; a group is two or more people talking to each other (its patch is "
        "drawn, and kept clear, from two members on)"]
