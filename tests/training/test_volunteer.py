"""The synthetic volunteer behaves like people around standing people, and
drives like a person at the keys."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import hall_image

from planner.metrics import same_homotopy
from planner.planners import plan
from planner.scenario import GridMap, Pedestrian, Pose, Scenario
from storage.checks import check_demo
from training.volunteer import STYLES, demonstrate, demonstrations_for, jittered


def open_hall(peds, start=(0.6, 2.0), goal=(5.4, 2.0)):
    img = hall_image()
    img[35:45, 55:65] = 254  # no pillar: the people are the only reason to deviate
    return Scenario("open", GridMap("open", img, 0.05), Pose(*start, 0.0), Pose(*goal), tuple(peds))


def test_passes_behind_a_person_rather_than_in_front():
    # a person in the middle of the route facing north (+y): in front is above the line
    scn = open_hall([Pedestrian(3.0, 2.0, math.pi / 2)])
    for demo in demonstrations_for(scn, seed=1, count=3):
        y_at_person = np.interp(3.0, demo.xy[:, 0], demo.xy[:, 1])
        assert y_at_person < 2.0 - 0.45, f"{demo.volunteer} passed in front (y={y_at_person:.2f})"


def test_gives_a_wide_berth_in_front():
    # the person stands with their back to the bottom wall, facing the route: the
    # volunteer has to cross in front of them, and does so well clear
    scn = open_hall([Pedestrian(3.0, 0.7, math.pi / 2)])
    for demo in demonstrations_for(scn, seed=2, count=3):
        dx, dy = demo.xy[:, 0] - 3.0, demo.xy[:, 1] - 0.7
        d = np.hypot(dx, dy)
        in_front = (dy > 0) & (np.abs(np.arctan2(dx, dy)) < math.radians(30))  # a 60 degree cone ahead
        assert in_front.any()
        assert d[in_front].min() > 1.5, f"{demo.volunteer} came {d[in_front].min():.2f} m in front of the person"


def test_never_cuts_through_a_conversation_group():
    # two people 1.6 m apart facing each other across the straight line: a gap a planner can use
    group = [Pedestrian(3.0, 2.8, -math.pi / 2, group=1), Pedestrian(3.0, 1.2, math.pi / 2, group=1)]
    scn = open_hall(group)
    shortest = plan(scn, "astar").path
    assert np.interp(3.0, shortest[:, 0], shortest[:, 1]) == pytest.approx(2.0, abs=0.3), "A* takes the gap"
    for demo in demonstrations_for(scn, seed=3, count=3):
        d_centre = np.hypot(demo.xy[:, 0] - 3.0, demo.xy[:, 1] - 2.0)
        assert d_centre.min() > 0.8 + 0.3, f"{demo.volunteer} entered the group's o-space"
        assert not same_homotopy(demo.xy, shortest, scn)


def test_takes_the_short_way_when_nothing_social_is_at_stake():
    scn = open_hall([Pedestrian(3.0, 3.5, 0.0)])  # far off the route, facing along it
    shortest = plan(scn, "astar").path
    for demo in demonstrations_for(scn, seed=4, count=2):
        length = np.linalg.norm(np.diff(demo.xy, axis=0), axis=1).sum()
        assert length < 1.08 * np.linalg.norm(np.diff(shortest, axis=0), axis=1).sum()


def test_trajectories_look_driven():
    scn = open_hall([Pedestrian(3.0, 2.0, math.pi / 2)])
    demo = demonstrations_for(scn, seed=5, count=1)[0]
    assert check_demo(demo, scn) == []
    assert demo.source == "synthetic"
    t = demo.poses[:, 0]
    assert np.allclose(np.diff(t), 0.1, atol=1e-6), "10 Hz timestamps"
    v = np.linalg.norm(np.diff(demo.xy, axis=0), axis=1) / np.diff(t)
    assert v[:3].max() < 0.1, "starts from standstill"
    assert v[-2:].max() < 0.15, "stops at the goal"
    assert 0.4 < v.max() < 0.9, "cruises at a walking robot's speed"
    acc = np.diff(v) / 0.1
    assert np.abs(acc).max() < 2.0, "no jumps in speed"
    yaw_rate = np.abs((np.diff(demo.poses[:, 3]) + np.pi) % (2 * np.pi) - np.pi) / 0.1
    assert yaw_rate.max() < 2.0, "turns smoothly"


def test_styles_mostly_agree_but_differ_in_detail():
    scn = open_hall([Pedestrian(3.0, 2.0, math.pi / 2), Pedestrian(4.4, 3.0, math.pi)])
    demos = [demonstrate(scn, jittered(s, np.random.default_rng(k)), np.random.default_rng(k), s.name)
             for k, s in enumerate(STYLES)]
    assert sum(same_homotopy(demos[0].xy, d.xy, scn) for d in demos) >= 3
    durations = {round(d.duration, 1) for d in demos}
    assert len(durations) >= 3, "styles drive at different speeds"


def test_deterministic_for_a_seed():
    scn = open_hall([Pedestrian(3.0, 2.0, math.pi / 2)])
    a = demonstrations_for(scn, seed=7)
    b = demonstrations_for(scn, seed=7)
    c = demonstrations_for(scn, seed=8)
    assert [d.volunteer for d in a] == [d.volunteer for d in b]
    assert all(np.array_equal(x.poses, y.poses) for x, y in zip(a, b))
    assert not all(len(x.poses) == len(y.poses) and np.array_equal(x.poses, y.poses) for x, y in zip(a, c))


def test_the_bundled_demonstrations_are_what_the_volunteer_makes_now():
    """The bundled synthetic demonstrations, and the styles ``demo_styles``
    reports for them (what tools/ceiling.py plans on), come from this code."""
    from storage.formats import read_dataset
    from storage.store import BUNDLED_DIR
    from training.volunteer import demo_styles

    ds = read_dataset(BUNDLED_DIR)
    for sid in ("hall_03_b", "office_04_b", "corridor_01_a"):
        scn = ds.scenarios[sid]
        bundled = sorted((d for d in ds.demos if d.scenario == sid), key=lambda d: d.volunteer)
        made = sorted(demonstrations_for(scn), key=lambda d: d.volunteer)
        assert [d.volunteer for d in made] == [d.volunteer for d in bundled]
        assert sorted(f"sim-{name}" for name, _ in demo_styles(scn)) == [d.volunteer for d in bundled]
        for m, b in zip(made, bundled):
            # a heading of exactly pi is wrapped to -pi or +pi by a last-bit difference between machines'
            # builds, then written to the mrad: -3.142 and 3.142 are the same heading; every other value exact
            made_yaw, bundled_yaw = m.poses[:, 3].copy(), b.poses[:, 3].copy()
            at_wrap = np.isclose(np.abs(made_yaw), 3.142, atol=1e-9) & np.isclose(np.abs(bundled_yaw), 3.142, atol=1e-9)
            made_yaw[at_wrap], bundled_yaw[at_wrap] = 3.142, 3.142
            np.testing.assert_allclose(np.column_stack([m.poses[:, :3], made_yaw]),
                                       np.column_stack([b.poses[:, :3], bundled_yaw]), atol=1e-9)
