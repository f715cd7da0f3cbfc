"""The teleop robot model: limits, command timeouts, go-to-point, collisions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from teleop_fixtures import corridor_scenarios

from app.robot import DriveLimits, FreeSpace, Robot
from planner.scenario import PEDESTRIAN_CLEARANCE, ROBOT_RADIUS, GridMap, Pedestrian, Pose, Scenario

DT = 0.05


def run(robot: Robot, seconds: float, t0: float = 0.0, command=None):
    """Step at 20 Hz; ``command(robot, t)`` is called before each step. Returns the poses."""
    poses, t = [robot.pose], t0
    for _ in range(int(round(seconds / DT))):
        if command:
            command(robot, t)
        t += DT
        robot.step(DT, t)
        poses.append(robot.pose)
    return np.array(poses)


@pytest.fixture
def corridor():
    return corridor_scenarios(1)[0]  # 5 x 2 m, walls 0.1 m, a person at (2.5, 1.6)


def test_speed_and_acceleration_stay_within_limits(corridor):
    lim = DriveLimits()
    robot = Robot(FreeSpace(corridor), (1.0, 1.0, 0.0), lim)
    poses = run(robot, 2.0, command=lambda r, t: r.drive(1.0, 0.0, t, 0.3))
    speed = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) / DT
    assert speed.max() <= lim.max_speed + 1e-9
    assert np.all(np.diff(speed) <= lim.max_accel * DT + 1e-9)
    assert speed[-1] == pytest.approx(lim.max_speed)  # reaches full speed within 2 s


def test_turn_rate_is_limited(corridor):
    lim = DriveLimits()
    robot = Robot(FreeSpace(corridor), (1.0, 1.0, 0.0), lim)
    poses = run(robot, 1.0, command=lambda r, t: r.drive(0.0, 1.0, t, 0.3))
    rate = np.abs(np.diff(np.unwrap(poses[:, 2]))) / DT
    assert rate.max() <= lim.max_turn_rate + 1e-9
    assert np.allclose(poses[:, :2], [1.0, 1.0])  # turning on the spot


def test_a_command_lapses_when_repeats_stop(corridor):
    robot = Robot(FreeSpace(corridor), (1.0, 1.0, 0.0))
    # One command lasting 0.3 s, then nothing: the robot brakes to a stop.
    robot.drive(1.0, 0.0, 0.0, 0.3)
    poses = run(robot, 2.0)
    assert robot.v == 0.0
    travelled = poses[-1, 0] - 1.0
    # 0.3 s accelerating to 0.3 m/s, then braking: about 0.07 m, never more.
    assert 0.04 < travelled < 0.12
    assert np.allclose(poses[-5:, 0], poses[-1, 0])  # standing still at the end


def test_stop_brakes_instead_of_teleporting(corridor):
    robot = Robot(FreeSpace(corridor), (0.5, 1.0, 0.0))
    run(robot, 1.0, command=lambda r, t: r.drive(1.0, 0.0, t, 0.3))
    x_before = robot.x
    robot.stop()
    poses = run(robot, 1.5, t0=1.0)
    assert robot.v == 0.0
    assert poses[-1, 0] > x_before  # it rolled on while braking
    lim = DriveLimits()
    assert poses[-1, 0] - x_before <= lim.max_speed**2 / (2 * lim.max_decel) + lim.max_speed * DT
    speed = np.diff(poses[:, 0]) / DT
    assert np.all(np.diff(speed) >= -lim.max_decel * DT - 1e-9)


def test_goto_reaches_the_point_under_the_same_limits(corridor):
    lim = DriveLimits()
    robot = Robot(FreeSpace(corridor), (1.0, 1.0, math.pi))  # facing away from the target
    robot.goto((4.0, 0.9), 0.0)
    poses = run(robot, 8.0)
    step = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    assert step.max() <= lim.max_speed * DT + 1e-9  # follows, never jumps
    assert math.dist(robot.pose[:2], (4.0, 0.9)) < Robot.GOTO_REACHED + 0.02
    assert robot.target is None and robot.v == 0.0
    # It turned round first rather than reversing into the target.
    assert poses[np.argmax(step > 0.01), 0] < 1.05


@pytest.mark.parametrize("bad", [(math.nan, 1.0), (4.0, math.inf), (-math.inf, math.nan)])
def test_a_point_that_is_not_finite_is_ignored(corridor, bad):
    """Only a forged drag sends one: the pose became NaN for good and the server's tick raised."""
    robot = Robot(FreeSpace(corridor), (1.0, 1.0, 0.0))
    robot.goto((4.0, 1.0), 0.0)
    robot.goto(bad, 0.0)
    poses = run(robot, 6.0)
    assert np.isfinite(poses).all()
    assert math.dist(robot.pose[:2], (4.0, 1.0)) < Robot.GOTO_REACHED + 0.02  # the good target stood


def test_wall_blocks_the_robot_at_the_last_free_pose(corridor):
    free = FreeSpace(corridor)
    robot = Robot(free, (1.0, 1.0, -math.pi / 2))  # facing the lower wall (its edge at y = 0.1)
    results = []
    t = 0.0
    for _ in range(60):
        robot.drive(1.0, 0.0, t, 0.3)
        t += DT
        results.append(robot.step(DT, t))
    assert any(r.blocked == FreeSpace.WALL for r in results)
    # The disc touches the wall: centre at the robot radius from it, within one sample.
    assert 0.1 + ROBOT_RADIUS <= robot.y <= 0.1 + ROBOT_RADIUS + free.step + 0.05
    assert corridor.map.clearance_at(robot.pose[:2]) >= ROBOT_RADIUS
    assert robot.v == 0.0


def test_a_thin_wall_is_not_tunnelled_through_at_full_speed():
    img = np.full((40, 100), 254, np.uint8)
    img[:, 50] = 0  # a one-pixel wall at x = 2.5 m, no way round
    gm = GridMap(name="thin", image=img, resolution=0.05)
    scn = Scenario(id="thin", map=gm, start=Pose(1.0, 1.0), goal=Pose(1.5, 1.0))
    robot = Robot(FreeSpace(scn), (1.0, 1.0, 0.0), DriveLimits(max_speed=5.0, max_accel=50.0))
    poses = run(robot, 2.0, command=lambda r, t: r.drive(1.0, 0.0, t, 0.3))
    assert poses[:, 0].max() < 2.5 - ROBOT_RADIUS


def test_a_person_keeps_their_clearance(corridor):
    person = corridor.pedestrians[0]
    robot = Robot(FreeSpace(corridor), (1.0, 1.0, 0.0))
    robot.goto(person.xy, 0.0)
    poses = run(robot, 6.0)
    d = np.hypot(poses[:, 0] - person.x, poses[:, 1] - person.y)
    assert d.min() >= PEDESTRIAN_CLEARANCE
    assert d.min() < PEDESTRIAN_CLEARANCE + 0.05  # it got right up to the edge, then stopped
    assert robot.target is None  # a blocked target is dropped



def test_a_held_target_keeps_pushing_against_what_blocks_it(corridor):
    """A drag still held beyond a wall: blocked on every step, the target kept,
    the robot still against the wall; released, the next bump drops it."""
    robot = Robot(FreeSpace(corridor), (1.0, 1.0, math.pi / 2))
    robot.goto((1.0, 2.5), 0.0, held=True)  # beyond the upper wall
    t, blocked = 0.0, []
    for _ in range(80):
        t += DT
        blocked.append(robot.step(DT, t).blocked)
    assert all(b == FreeSpace.WALL for b in blocked[-20:])  # still pushing at the end, not given up
    assert robot.target == (1.0, 2.5) and robot.y <= 1.9 - ROBOT_RADIUS + 1e-9
    robot.goto((1.0, 2.5), t)  # the pointer released there
    for _ in range(20):
        t += DT
        robot.step(DT, t)
    assert robot.target is None

def test_free_space_matches_the_planner(corridor):
    free = FreeSpace(corridor)
    gm = corridor.map
    ij = np.stack(np.meshgrid(np.arange(gm.width), np.arange(gm.height)), axis=-1).reshape(-1, 2)
    centres = gm.cell_to_world(ij)
    ours = free.blockers(centres) == ""
    planner = corridor.planning_free[ij[:, 1], ij[:, 0]]
    assert np.array_equal(ours, planner)


def test_bad_limits_name_the_field():
    with pytest.raises(ValueError, match="max_accel"):
        DriveLimits(max_accel=0.0)


def test_pedestrian_free_scenario_has_no_person_blocks():
    gm = GridMap(name="open", image=np.full((20, 20), 254, np.uint8), resolution=0.1)
    scn = Scenario(id="open", map=gm, start=Pose(1.0, 1.0), goal=Pose(1.5, 1.0),
                   pedestrians=(Pedestrian(1.5, 1.5, 0.0),))
    free = FreeSpace(scn)
    assert free.blocker((1.5, 1.5 - PEDESTRIAN_CLEARANCE + 0.01)) == FreeSpace.PERSON
    assert free.blocker((1.5, 1.5 - PEDESTRIAN_CLEARANCE - 0.01)) is None
    assert free.blocker((-1.0, 1.0)) == FreeSpace.OUTSIDE
