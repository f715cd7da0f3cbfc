"""How the participant app drives a shown path: a demonstration in its
recorded timing, a planned path at a walking pace with gentle acceleration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.study_timing import ACCELERATION, CRUISE_SPEED, TURN_RATE, Trajectory, path_trajectory


def sampled(traj: Trajectory, dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, traj.duration + dt / 2, dt)
    return t, np.array([traj.pose_at(x) for x in t])


def speeds(t, poses):
    return np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) / np.diff(t)


def test_a_planned_path_turns_on_the_spot_then_drives_at_a_walking_pace():
    xy = np.array([[1.0, 1.0], [2.0, 1.0], [4.0, 1.0]])
    traj = path_trajectory(xy, start_yaw=-math.pi / 2)
    t, poses = sampled(traj)
    np.testing.assert_allclose(poses[0], [1.0, 1.0, -math.pi / 2], atol=1e-9)
    np.testing.assert_allclose(traj.pose_at(traj.duration), [4.0, 1.0, 0.0], atol=1e-9)

    # First a turn on the spot toward the path, no faster than a person turns.
    t_turn = (math.pi / 2) / TURN_RATE
    turning = t < t_turn - 0.01
    np.testing.assert_allclose(poses[turning, :2], [[1.0, 1.0]] * int(turning.sum()), atol=1e-12)
    yaw_rate = np.abs(np.diff(np.unwrap(poses[:, 2]))) / np.diff(t)
    assert yaw_rate.max() <= TURN_RATE * math.pi / 2 + 1e-6  # eased in and out: peak pi/2 x the mean
    assert yaw_rate[t[1:] > t_turn + 0.01].max() < 1e-9        # then straight on

    # Then gently up to the cruise speed, along it, and braking to a stop.
    speed = speeds(t, poses)
    assert speed.max() <= CRUISE_SPEED * (1 + 1e-9)
    # (on the trajectory's own samples: between them the robot moves at a constant speed)
    v, mid = speeds(traj.t, traj.poses), (traj.t[1:] + traj.t[:-1]) / 2
    assert np.abs(np.diff(v) / np.diff(mid)).max() <= ACCELERATION * (1 + 1e-6)
    assert np.mean(speed[t[1:] > t_turn] > 0.999 * CRUISE_SPEED) > 0.6
    assert traj.duration - t_turn == pytest.approx(3.0 / CRUISE_SPEED + CRUISE_SPEED / ACCELERATION, rel=1e-6)
    assert speed[-1] < 0.02 and speed[int(t_turn / 0.01) + 1] < 0.02


def test_a_planned_path_with_corners_is_followed_facing_ahead():
    xy = np.array([[1.0, 1.0], [2.0, 1.6], [3.5, 1.6], [4.0, 1.0]])
    traj = path_trajectory(xy, start_yaw=0.0)
    t, poses = sampled(traj)
    np.testing.assert_allclose(traj.pose_at(traj.duration)[:2], [4.0, 1.0], atol=1e-9)
    # Every pose lies on the path.
    seg_a, seg_b = xy[:-1], xy[1:]
    for p in poses[::10, :2]:
        d = seg_b - seg_a
        f = np.clip(np.einsum("ij,ij->i", p - seg_a, d) / np.einsum("ij,ij->i", d, d), 0, 1)
        assert np.min(np.linalg.norm(seg_a + f[:, None] * d - p, axis=1)) < 1e-6
    assert speeds(t, poses).max() <= CRUISE_SPEED * (1 + 1e-9)
    # It faces where it goes (the corners rounded off), never sideways.
    speed = speeds(t, poses)
    moving = speed > 0.1
    heading = np.arctan2(np.diff(poses[:, 1]), np.diff(poses[:, 0]))
    off = np.abs((poses[1:, 2] - heading + math.pi) % (2 * math.pi) - math.pi)
    assert np.median(off[moving]) < 0.3 and off[moving].max() < math.pi / 2
    yaw_rate = np.abs(np.diff(np.unwrap(poses[:, 2]))) / np.diff(t)
    assert yaw_rate.max() < 4.0  # no snap at a corner


def test_a_short_path_never_reaches_cruise_speed():
    traj = path_trajectory(np.array([[0.0, 0.0], [0.2, 0.0]]), start_yaw=0.0)
    t, poses = sampled(traj)
    speed = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) / np.diff(t)
    assert speed.max() == pytest.approx(math.sqrt(ACCELERATION * 0.2), rel=0.05)
    assert traj.duration == pytest.approx(2 * math.sqrt(0.2 / ACCELERATION), rel=1e-6)
    assert path_trajectory(np.array([[1.0, 2.0], [1.0, 2.0]]), start_yaw=0.5).duration == 0.0


def test_a_trajectory_passes_its_samples_and_interpolates_between_them():
    rec = np.array([[12.0, 1.0, 1.0, 3.0], [12.5, 1.0, 1.0, -3.0], [13.5, 1.5, 1.2, -2.9], [16.0, 3.0, 1.0, 0.0]])
    traj = Trajectory(t=rec[:, 0] - 12.0, poses=rec[:, 1:4])
    assert traj.duration == pytest.approx(4.0)
    for row in rec:
        x, y, yaw = traj.pose_at(row[0] - 12.0)
        assert (x, y) == pytest.approx(tuple(row[1:3]))
        assert math.cos(yaw - row[3]) == pytest.approx(1.0)
    # Between samples: linear in time, and the short way round through +-pi.
    x, y, yaw = traj.pose_at(0.25)
    assert (x, y) == pytest.approx((1.0, 1.0)) and abs(yaw) == pytest.approx(math.pi, abs=1e-6)
    assert traj.pose_at(2.75)[:2] == pytest.approx((2.25, 1.1))  # halfway from 1.5 s to 4 s
    assert traj.pose_at(-1.0) == traj.pose_at(0.0) and traj.pose_at(99.0) == traj.pose_at(4.0)
    assert traj.samples_until(1.5) == 3
