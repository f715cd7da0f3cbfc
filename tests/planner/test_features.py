"""The five feature grids against values worked out by hand from design.md."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planner_maps import RES, grid_map, scenario

from planner.features import DEFAULT_FEATURE_PARAMS, FeatureGrid, FeatureParams, compute_features
from planner.scenario import ROBOT_RADIUS

# Cell centres sit at (i + 0.5) * RES, so these points are exact cell centres
# and the bilinear lookup returns the grid value itself.
PX, PY = 60.5 * RES, 40.5 * RES  # 3.025, 2.025


def empty_map(w=120, h=80):
    """No obstacle at all: clearance is infinite and f2 is 0 everywhere."""
    return grid_map(np.zeros((h, w), dtype=bool), name="empty")


def person_scenario(yaw, goal=(0.5 * RES, 0.5 * RES), people=None):
    people = people if people is not None else [(PX, PY, yaw)]
    return scenario(empty_map(), (5.0, 3.5), goal, people)


def test_front_back_right_of_a_person_facing_x():
    fg = compute_features(person_scenario(0.0))
    pts = np.array([
        [PX + 0.6, PY],        # 0.6 m straight ahead
        [PX + 0.6, PY + 0.4],  # ahead and 0.4 m to the left
        [PX - 0.5, PY],        # 0.5 m behind
        [PX, PY - 0.3],        # 0.3 m to the right
        [PX + 0.1, PY - 0.3],  # right and a little ahead
        [PX - 0.2, PY + 0.3],  # behind-left: only the back feature
    ])
    f = fg.at(pts)
    e = math.exp
    expected = np.array([
        # front: sx 1.2, sy 0.8 | back: 0.8, 0.8 | right: sx 0.8 (rightwards), sy 0.32 (forwards)
        [e(-0.36 / 2.88), 0.0, 0.0],
        [e(-(0.36 / 2.88 + 0.16 / 1.28)), 0.0, 0.0],
        [0.0, e(-0.25 / 1.28), 0.0],
        [e(-0.09 / 1.28), 0.0, e(-0.09 / 1.28)],  # x' = 0 counts as front (x' >= 0), not as back (x' > 0)
        [e(-(0.01 / 2.88 + 0.09 / 1.28)), 0.0, e(-(0.09 / 1.28 + 0.01 / (2 * 0.32**2)))],
        [0.0, e(-(0.04 + 0.09) / 1.28), 0.0],
    ])
    np.testing.assert_allclose(f[:, 2:], expected, atol=2e-6)
    np.testing.assert_allclose(f[:, 1], 0.0)  # no obstacles anywhere


def test_person_facing_y_turns_the_frame():
    fg = compute_features(person_scenario(math.pi / 2))
    # Points off the person's own axis: on it, cos(pi/2) ~ 6e-17 decides
    # which side a point falls on, and the half-Gaussians jump there.
    f = fg.at([[PX, PY + 0.6], [PX - 0.05, PY - 0.5], [PX + 0.3, PY], [PX - 0.3, PY]])
    e = math.exp
    np.testing.assert_allclose(f[0, 2:], [e(-0.36 / 2.88), 0, 0], atol=2e-6)       # ahead is +y
    np.testing.assert_allclose(f[1, 2:], [0, e(-0.2525 / 1.28), 0], atol=2e-6)     # behind is -y
    np.testing.assert_allclose(f[2, 4], e(-0.09 / 1.28), atol=2e-6)                # right is +x
    assert f[3, 4] == 0.0                                                          # left is not right


def test_the_person_feature_is_the_max_over_people():
    one = compute_features(person_scenario(0.0))
    other = compute_features(person_scenario(0.0, people=[(PX + 1.0, PY, math.pi)]))
    both = compute_features(person_scenario(0.0, people=[(PX, PY, 0.0), (PX + 1.0, PY, math.pi)]))
    np.testing.assert_array_equal(both.data[2:], np.maximum(one.data[2:], other.data[2:]))


def test_vectorised_grids_match_a_per_point_reference():
    """Every cell against the definitions evaluated one point at a time."""
    rng = np.random.default_rng(3)
    people = [(float(x), float(y), float(t)) for x, y, t in
              zip(rng.uniform(0.5, 5.5, 4), rng.uniform(0.5, 3.5, 4), rng.uniform(-math.pi, math.pi, 4))]
    fg = compute_features(person_scenario(0.0, people=people))
    p = DEFAULT_FEATURE_PARAMS
    h, w = fg.shape
    for iy, ix in zip(rng.integers(0, h, 300), rng.integers(0, w, 300)):
        x, y = (ix + 0.5) * RES, (iy + 0.5) * RES
        front = back = right = 0.0
        for px, py, yaw in people:
            xf = (x - px) * math.cos(yaw) + (y - py) * math.sin(yaw)
            yf = -(x - px) * math.sin(yaw) + (y - py) * math.cos(yaw)
            if xf >= 0:
                front = max(front, math.exp(-(xf**2 / (2 * p.front_sx**2) + yf**2 / (2 * p.front_sy**2))))
            if -xf > 0:
                back = max(back, math.exp(-(xf**2 / (2 * p.back_sx**2) + yf**2 / (2 * p.back_sy**2))))
            if -yf > 0:
                right = max(right, math.exp(-(yf**2 / (2 * p.right_sx**2) + xf**2 / (2 * p.right_sy**2))))
        np.testing.assert_allclose(fg.data[2:, iy, ix], [front, back, right], atol=1e-6)


def test_obstacle_feature_at_known_distances():
    occ = np.zeros((80, 120), dtype=bool)
    occ[:, :10] = True  # a wall filling x < 0.5 m
    scn = scenario(grid_map(occ), (4.0, 2.0), (5.0, 2.0))
    fg = compute_features(scn)
    y = 40.5 * RES
    for ix in (10, 12, 13, 14, 20, 40, 119):
        x = (ix + 0.5) * RES
        d = max(x - 0.5 - ROBOT_RADIUS, 0.0)  # distance to the wall's face, minus the robot radius
        expected = min(0.2 / (d + 0.2), 1.0)
        assert fg.at([[x, y]])[0, 1] == pytest.approx(expected, abs=1e-5), ix
    assert fg.at([[1.025, y]])[0, 1] == pytest.approx(0.2 / 0.525, abs=1e-5)  # 0.525 m from the face
    assert fg.data[1, 40, 5] == 1.0  # inside the wall


def test_goal_feature_at_the_goal_and_at_the_far_corner():
    goal = (0.5 * RES, 0.5 * RES)  # the lower-left cell centre
    fg = compute_features(person_scenario(0.0, goal=goal))
    diag = math.hypot(120 * RES, 80 * RES)
    far = (119.5 * RES, 79.5 * RES)
    f = fg.at([goal, far, (3.0 + 0.5 * RES, 0.5 * RES)])
    assert f[0, 0] == 0.0
    assert f[1, 0] == pytest.approx(math.hypot(119 * RES, 79 * RES) / diag, abs=1e-6)  # 0.99039
    assert f[2, 0] == pytest.approx(3.0 / diag, abs=1e-6)
    assert 0.99 < f[1, 0] < 1.0


def test_goal_feature_is_capped_at_one_beyond_the_diagonal():
    # A goal outside the map's own extent is impossible for a scenario, but
    # the cap is part of the definition: feed one in and check it holds.
    fg = compute_features(person_scenario(0.0, goal=(-20.0, -20.0)))
    assert fg.data[0].max() == 1.0


def test_bilinear_lookup_is_exact_for_a_linear_field_and_clamps_outside():
    h, w = 6, 9
    iy, ix = np.mgrid[0:h, 0:w].astype(np.float32)
    data = np.stack([ix, iy, ix + 2 * iy, 3 * ix - iy, np.ones_like(ix)])
    fg = FeatureGrid(data, origin=(1.0, -2.0), resolution=0.5)
    # world (x, y) -> cell coords u = (x - 1) / 0.5 - 0.5, v = (y + 2) / 0.5 - 0.5
    pts = np.array([[1.25, -1.75], [2.0, -1.0], [3.1, 0.3], [5.24, 0.74]])
    u = (pts[:, 0] - 1.0) / 0.5 - 0.5
    v = (pts[:, 1] + 2.0) / 0.5 - 0.5
    np.testing.assert_allclose(fg.at(pts), np.stack([u, v, u + 2 * v, 3 * u - v, np.ones_like(u)], 1), atol=1e-5)
    # Far outside: the edge cell values.
    np.testing.assert_allclose(fg.at([[-100.0, -100.0], [100.0, 100.0]])[:, :2], [[0, 0], [w - 1, h - 1]])


def test_feature_grid_shape_and_range():
    fg = compute_features(person_scenario(1.0))
    assert fg.data.shape == (5, 80, 120) and fg.data.dtype == np.float32
    assert fg.data.min() >= 0.0 and fg.data.max() <= 1.0
    assert fg.at(np.zeros((0, 2))).shape == (0, 5)


def test_sigmas_are_parameters():
    wide = compute_features(person_scenario(0.0), FeatureParams(front_sx=2.4))
    f = wide.at([[PX + 0.6, PY]])
    assert f[0, 2] == pytest.approx(math.exp(-0.36 / (2 * 2.4**2)), abs=2e-6)
    with pytest.raises(ValueError, match="front_sx"):
        FeatureParams(front_sx=0.0)


def group_scenario(group=(7, 7)):
    """Two people 1.2 m apart facing each other (a conversation group when
    ``group`` gives them the same number) and a lone person far away."""
    from planner.scenario import Pedestrian

    base = person_scenario(0.0)
    people = (Pedestrian(PX - 0.6, PY, 0.0, group[0]), Pedestrian(PX + 0.6, PY, math.pi, group[1]),
              Pedestrian(PX + 2.0, PY + 1.5, math.pi / 2, None))
    return type(base)(id="group", map=base.map, start=base.start, goal=base.goal, pedestrians=people)


def test_a_groups_space_is_front_inside_its_circle_and_fades_outside():
    on = FeatureParams(group_space=True)
    fg = compute_features(group_scenario(), on)
    plain = compute_features(group_scenario(), FeatureParams(group_space=False))
    # behind a member, 0.3 m beyond the circle through both (radius 0.6 m round the middle)
    behind = [[PX - 0.9, PY]]
    # the member's own zones alone: nothing in front there (the other member is 1.5 m away, in front of it)
    assert plain.at(behind)[0, 2] == pytest.approx(math.exp(-1.5**2 / 2.88), abs=2e-6)
    assert fg.at(behind)[0, 2] == pytest.approx(math.exp(-0.3**2 / (2 * on.group_s**2)), abs=2e-6)
    # inside the circle (the o-space, and 0.5 m off the members' line): 1
    assert fg.at([[PX, PY + 0.5]])[0, 2] == pytest.approx(1.0, abs=1e-6)
    # the other four features do not see groups; nor does f3 around the lone person
    np.testing.assert_array_equal(fg.data[[0, 1, 3, 4]], plain.data[[0, 1, 3, 4]])
    lone = [[PX + 2.3, PY + 2.4]]
    np.testing.assert_allclose(fg.at(lone)[0, 2], plain.at(lone)[0, 2], atol=1e-7)
    # everywhere at least the members' own value
    assert (fg.data[2] >= plain.data[2]).all()


def test_people_in_different_groups_or_alone_have_no_group_space():
    on = FeatureParams(group_space=True)
    apart = compute_features(group_scenario(group=(1, 2)), on)
    plain = compute_features(group_scenario(group=(1, 2)), FeatureParams(group_space=False))
    np.testing.assert_array_equal(apart.data, plain.data)
    with pytest.raises(ValueError, match="group_s"):
        FeatureParams(group_s=0.0)


def test_group_circles_centre_radius_and_lone_members():
    from planner.scenario import Pedestrian

    base = group_scenario()
    scn = type(base)(id="g", map=base.map, start=base.start, goal=base.goal,
                     pedestrians=base.pedestrians + (Pedestrian(PX, PY + 3.0, 0.0, 9),))
    (pair,) = scn.group_circles()
    assert (pair.group, pair.members) == (7, 2)
    assert (pair.x, pair.y, pair.radius) == pytest.approx((PX, PY, 0.6))
    assert [(g.group, g.members, g.radius) for g in scn.group_circles(min_members=1)] == [(7, 2, pair.radius), (9, 1, 0.0)]
