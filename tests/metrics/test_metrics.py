"""Metrics on hand-made cases whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import hall_image

from planner.metrics import (
    densify,
    dissimilarity,
    feature_abs_difference,
    feature_counts,
    homotopy_signature,
    obstacle_representatives,
    path_length,
    resample,
    same_homotopy,
    social_metrics,
)
from planner.scenario import GridMap, Pedestrian, Pose, Scenario


def hall(peds=((3.0, 3.2, -1.57),), image=None):
    gm = GridMap("hall", image if image is not None else hall_image(), 0.05)
    return Scenario("h", gm, Pose(0.6, 2.0), Pose(5.4, 2.0),
                    tuple(Pedestrian(x, y, yaw) for x, y, yaw in peds))


ABOVE_PILLAR = [(0.6, 2.0), (2.5, 2.6), (3.5, 2.6), (5.4, 2.0)]       # between pillar (y<=2.25) and person (3.2)
BELOW_PILLAR = [(0.6, 2.0), (2.5, 1.4), (3.5, 1.4), (5.4, 2.0)]
ABOVE_PERSON = [(0.6, 2.0), (2.5, 3.7), (3.5, 3.7), (5.4, 2.0)]


def test_left_and_right_of_one_person_differ():
    scn = hall(peds=((3.0, 3.2, 0.0),))
    assert not same_homotopy(ABOVE_PILLAR, ABOVE_PERSON, scn)


def test_a_path_through_a_persons_centre_is_judged_the_same_whichever_path_comes_first():
    """An imported demonstration may run straight through a person; its side is undefined, and
    same_homotopy gave True one way round and False the other (the winding number on the loop)."""
    gm = GridMap("open", np.full((100, 200), 255, dtype=np.uint8), 0.05)  # 10 m x 5 m, no walls
    scn = Scenario("o", gm, Pose(1.0, 2.5), Pose(9.0, 2.5), (Pedestrian(3.0, 2.5, 0.0),))
    through = [(1.0, 2.5), (9.0, 2.5)]
    above = [(1.0, 2.5), (2.0, 3.5), (8.0, 3.5), (9.0, 2.5)]
    below = [(1.0, 2.5), (2.0, 1.5), (8.0, 1.5), (9.0, 2.5)]
    for other in (above, below):
        assert same_homotopy(through, other, scn) == same_homotopy(other, through, scn), other
    assert not same_homotopy(above, below, scn)
    # a person on the straight start-goal line is no path's: the two sides still sign differently
    # (the trainer's class-change count reads signatures)
    assert not np.array_equal(homotopy_signature(above, scn), homotopy_signature(below, scn))


def test_two_paths_on_the_same_side_agree():
    scn = hall()
    other = [(0.6, 2.0), (1.5, 2.4), (3.0, 2.5), (4.5, 2.5), (5.4, 2.0)]
    assert same_homotopy(ABOVE_PILLAR, other, scn)
    assert same_homotopy(BELOW_PILLAR, [(0.6, 2.0), (3.0, 1.2), (5.4, 2.0)], scn)


def test_around_a_pillar_one_way_or_the_other():
    scn = hall(peds=())
    assert not same_homotopy(ABOVE_PILLAR, BELOW_PILLAR, scn)
    sig = homotopy_signature(ABOVE_PILLAR, scn, reference=BELOW_PILLAR)
    assert sorted(np.abs(sig).tolist()) == [1]  # only the pillar is an anchor (walls touch the border)


def test_a_loop_that_winds_twice():
    scn = hall(peds=())
    loop = []
    for _turn in range(2):  # twice round the pillar at (3, 2), radius 0.6
        for a in np.linspace(math.pi, -math.pi, 40, endpoint=False):
            loop.append((3.0 + 0.6 * math.cos(a), 2.0 + 0.6 * math.sin(a)))
    twice = [(0.6, 2.0), (2.4, 2.0)] + loop + [(2.4, 2.0), (2.5, 2.6), (3.5, 2.6), (5.4, 2.0)]
    sig = homotopy_signature(twice, scn, reference=ABOVE_PILLAR)
    assert np.abs(sig).max() == 2
    assert not same_homotopy(twice, ABOVE_PILLAR, scn)


def u_shape_image():
    """A U open to the left: arms y 1.5-1.7 and 2.9-3.1 m from x 2.4 to 3.6, back at x 3.4-3.6."""
    img = np.full((80, 120), 254, np.uint8)
    img[:3, :] = img[-3:, :] = 0
    img[:, :3] = img[:, -3:] = 0

    def block(x0, x1, y0, y1):
        img[80 - int(round(y1 / 0.05)):80 - int(round(y0 / 0.05)), int(round(x0 / 0.05)):int(round(x1 / 0.05))] = 0

    block(2.4, 3.6, 1.5, 1.7)
    block(2.4, 3.6, 2.9, 3.1)
    block(3.4, 3.6, 1.5, 3.1)
    return img


def test_u_shaped_obstacle_is_anchored_inside_itself():
    scn = hall(peds=(), image=u_shape_image())
    reps = obstacle_representatives(scn.map)
    assert len(reps) == 1
    assert scn.map.is_occupied(reps[0]), "the anchor lies in the obstacle, not in its cavity"
    above = [(0.6, 2.0), (2.0, 3.5), (4.0, 3.5), (5.4, 2.0)]
    below = [(0.6, 2.0), (2.0, 1.0), (4.0, 1.0), (5.4, 2.0)]
    # into the cavity (where the centroid of the U lies) and out again, then above
    into_cavity = [(0.6, 2.0), (3.1, 2.3), (2.0, 2.3), (2.0, 3.5), (4.0, 3.5), (5.4, 2.0)]
    assert not same_homotopy(above, below, scn)
    assert same_homotopy(into_cavity, above, scn)


def test_components_touching_the_border_are_not_anchors():
    img = hall_image()
    img[3:30, 90:94] = 0  # a wall spur hanging from the top wall
    reps = obstacle_representatives(GridMap("spur", img, 0.05))
    assert len(reps) == 1 and abs(reps[0][0] - 3.0) < 0.3, "only the pillar remains"


def test_paths_ending_anywhere_in_the_goal_tolerance():
    scn = hall()
    a = ABOVE_PILLAR[:-1] + [(5.4, 2.25)]
    b = [(0.6, 2.0), (2.5, 2.5), (3.5, 2.5), (5.2, 1.85)]
    assert same_homotopy(a, b, scn)


def test_identical_paths_have_zero_dissimilarity():
    d = dissimilarity(ABOVE_PILLAR, ABOVE_PILLAR)
    assert d.dissimilarity == pytest.approx(0.0, abs=1e-12) and d.mean_separation == pytest.approx(0.0, abs=1e-12)


def test_a_path_of_one_point_has_no_dissimilarity_and_keeps_its_distance_to_people():
    scn = hall(peds=((3.0, 3.2, 0.0),))
    d = dissimilarity([(0.6, 2.0)], ABOVE_PILLAR)
    assert math.isnan(d.dissimilarity) and math.isnan(d.mean_separation)  # not 0, "identical"
    assert math.isnan(dissimilarity([(1.0, 1.0), (1.0, 1.0)], ABOVE_PILLAR).dissimilarity)
    s = social_metrics([(3.0, 1.2)], scn)
    assert s.length == 0.0 and s.min_pedestrian_distance == pytest.approx(2.0)


def test_parallel_line_at_known_offset():
    z1 = [(0.0, 0.0), (5.0, 0.0)]
    z2 = [(0.0, 0.5), (5.0, 0.5)]
    d = dissimilarity(z1, z2)
    # 50 segments of 0.1 m, each with distance 0.5 at both ends:
    # area = 50 * (0.5 + 0.5) * 0.1 / 2 = 2.5; / 50 segments = 0.05; / 5 m = 0.5 m
    assert d.dissimilarity == pytest.approx(0.05)
    assert d.mean_separation == pytest.approx(0.5)
    d2 = dissimilarity(z1, z2, step=0.05)
    assert d2.dissimilarity == pytest.approx(0.025), "the paper's value depends on the sampling"
    assert d2.mean_separation == pytest.approx(0.5)


def test_resample_is_uniform_and_keeps_ends():
    p = resample([(0, 0), (1, 0), (1, 0), (1, 1)], 0.1)
    assert np.allclose(p[0], (0, 0)) and np.allclose(p[-1], (1, 1))
    assert np.allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), 0.1)


class ConstantFeatures:
    def __init__(self, values):
        self.values = np.asarray(values, dtype=float)

    def at(self, pts):
        return np.tile(self.values, (len(pts), 1))


def test_feature_counts_integrate_along_the_path():
    f = feature_counts([(0, 0), (3, 4)], ConstantFeatures([1, 0.5, 0, 0, 0.2]))
    assert np.allclose(f, [5.0, 2.5, 0.0, 0.0, 1.0])


def test_feature_difference_formula():
    plan = np.array([0, 1, 1, 1, 3.0])
    demos = [np.array([1, 1, 1, 1, 1.0]), np.array([2, 0, 0, 0, 0.0])]
    # (1 + 2) and (2 + 1 + 1 + 1 + 3), the mean over the two demonstrations
    assert feature_abs_difference(plan, demos) == pytest.approx((3 + 8) / 2)
    assert feature_abs_difference(plan, demos[:1]) / 5 == pytest.approx(0.6)  # F_fd of that plan


def test_social_metrics_zones():
    scn = hall(peds=((2.5, 0.8, 0.0),))
    # along y = 1.2 from x 0.6 to 4.4: closest approach 0.4 m at x = 2.5 (intimate)
    path = [(0.6, 1.2), (4.4, 1.2)]
    m = social_metrics(path, scn)
    assert m.length == pytest.approx(3.8)
    assert m.min_pedestrian_distance == pytest.approx(0.4, abs=1e-6)
    # intimate where |x - 2.5| < sqrt(0.45^2 - 0.4^2) = 0.206 -> ~0.41 m of 3.8
    assert m.intimate_share == pytest.approx(2 * math.sqrt(0.45**2 - 0.4**2) / 3.8, abs=0.03)
    personal = 2 * math.sqrt(1.2**2 - 0.4**2) / 3.8 - m.intimate_share
    assert m.personal_share == pytest.approx(personal, abs=0.03)


def test_social_metrics_measure_the_path_itself_not_its_resampling():
    """A 0.1 m resampling cuts each corner it straddles (these lie at 1.05 and
    1.45 m of arc length, between samples): the path measured short, and the
    closest approach, at a corner, further out. Length and distance are the path's own."""
    scn = hall(peds=((2.5, 1.3, 0.0),))
    path = [(1.45, 0.6), (2.5, 0.6), (2.5, 1.0), (3.55, 1.0)]  # corners at x = 2.5, under the person
    m = social_metrics(path, scn)
    assert m.length == pytest.approx(1.05 + 0.4 + 1.05, abs=1e-12)
    assert m.min_pedestrian_distance == pytest.approx(0.3, abs=1e-9)
    assert path_length(resample(path)) < m.length - 0.01  # what it measured before
    dense = densify(path)
    assert np.allclose(dense[[0, -1]], [path[0], path[-1]])
    assert all(any(np.allclose(v, d) for d in dense) for v in path)  # every vertex kept
    assert np.linalg.norm(np.diff(dense, axis=0), axis=1).max() <= 0.1 + 1e-12

