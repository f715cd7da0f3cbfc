"""Angle wrapping and the pose at a time along a recording (planner/poses.py)."""

import math

import numpy as np
import pytest

from planner.poses import pose_at, wrap_angle


def test_wrap_angle_maps_into_half_open_range_for_numbers_and_arrays():
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(math.pi) == -math.pi  # [-pi, pi): +pi becomes -pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    a = np.linspace(-20.0, 20.0, 4001)
    w = wrap_angle(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))


def test_wrap_angle_gives_the_same_bits_for_a_number_and_an_array():
    values = np.random.default_rng(3).uniform(-50.0, 50.0, 2000)
    as_array = wrap_angle(values)
    assert all(wrap_angle(float(v)) == float(w) for v, w in zip(values, as_array))


def test_pose_at_interpolates_position_and_clamps_to_the_recording():
    times = np.array([0.0, 1.0, 3.0])
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5], [3.0, 2.0, 1.0]])
    assert pose_at(times, poses, 0.5) == pytest.approx((0.5, 1.0, 0.25))
    assert pose_at(times, poses, 2.0) == pytest.approx((2.0, 2.0, 0.75))
    assert pose_at(times, poses, 1.0) == pytest.approx((1.0, 2.0, 0.5))  # on a sample
    assert pose_at(times, poses, -1.0) == (0.0, 0.0, 0.0)
    assert pose_at(times, poses, 9.0) == (3.0, 2.0, 1.0)
    assert pose_at(times[:1], poses[:1], 5.0) == (0.0, 0.0, 0.0)


def test_pose_at_turns_the_short_way_across_pi():
    # from 170 to -170 degrees: 20 degrees through pi, not 340 back through 0
    times = np.array([0.0, 1.0])
    poses = np.array([[0.0, 0.0, math.radians(170)], [1.0, 0.0, math.radians(-170)]])
    _, _, yaw = pose_at(times, poses, 0.25)
    assert yaw == pytest.approx(math.radians(175))
    _, _, yaw = pose_at(times, poses, 0.75)
    assert yaw == pytest.approx(math.radians(-175))
    assert -math.pi <= yaw < math.pi


def test_pose_at_refuses_mismatched_inputs():
    with pytest.raises(ValueError, match="2 times for 3 poses"):
        pose_at([0.0, 1.0], np.zeros((3, 3)), 0.5)
    with pytest.raises(ValueError, match="at least one"):
        pose_at([], np.zeros((0, 3)), 0.5)
