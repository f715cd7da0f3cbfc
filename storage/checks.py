"""Semantic checks on scenarios and demonstrations.

The same checks run on import, in the scenario editor and on a submitted
teleop demo, so a scenario is valid or not whatever way it arrives. Each
check returns a list of ``(field, message)`` problems; an empty list means
valid. Callers attach the file name.
"""

from __future__ import annotations

import math

import numpy as np

from planner.scenario import (
    GRID_SLACK_CELLS,
    PEDESTRIAN_CLEARANCE,
    ROBOT_RADIUS,
    Demonstration,
    GridMap,
    Pose,
    Scenario,
    polyline_hits_obstacle,
)

Problem = tuple[str, str]

START_TOLERANCE = 0.3
"""How far (m) a demonstration's first pose may be from the scenario's start."""
PERSON_MIN_SPACING = 0.3
"""m between two people's centres at the least: a body drawn 0.3 m deep (chest to back), so
closer than this two people would stand inside each other whichever way they face."""


def pose_problems(m: GridMap, name: str, pose: Pose) -> list[Problem]:
    """What is wrong with the start or the goal (``name``) on its own: off the map, in an
    obstacle, or too near one for the robot."""
    if not m.contains(pose.xy):
        x0, y0, x1, y1 = m.bounds
        return [(name, f"({pose.x:g}, {pose.y:g}) lies outside the map ({x0:g} to {x1:g}, {y0:g} to {y1:g})")]
    if m.is_occupied(pose.xy):
        return [(name, f"({pose.x:g}, {pose.y:g}) lies in an obstacle")]
    if m.clearance_at(pose.xy) < (need := m.required_clearance()):
        coarse = "" if need == ROBOT_RADIUS else (
            f" (on this map's {m.resolution:g} m cells a cell needs {need:.2f} m: the robot "
            "may stand anywhere in it)")
        # "radius": "the 0.2 m robot" read as the robot's size (a QA pass)
        return [(name, f"({pose.x:g}, {pose.y:g}) is {m.clearance_at(pose.xy):.2f} m from an obstacle; "
                       f"the robot, of radius {ROBOT_RADIUS} m, does not fit there{coarse}")]
    return []


def _unknown_note(scn: Scenario) -> str:
    """Where the start or goal stands in the map's unknown grey (free for planning, as for
    map_server's users, but usually outside the building), words saying so: without them an
    unreachable goal read as the goal's fault when the start was outside (a QA pass)."""
    ends = [name for name, pose in (("start", scn.start), ("goal", scn.goal)) if scn.map.is_unknown(pose.xy)]
    if not ends:
        return ""
    return (f"; the {' and the '.join(ends)} {'lie' if len(ends) > 1 else 'lies'} in the map's unknown (grey) "
            "area, outside what was mapped")


def check_scenario(scn: Scenario) -> list[Problem]:
    problems: list[Problem] = []
    m = scn.map
    for name, pose in (("start", scn.start), ("goal", scn.goal)):
        problems += pose_problems(m, name, pose)
    for i, p in enumerate(scn.pedestrians):
        f = f"pedestrians[{i}]"
        if not m.contains(p.xy):
            problems.append((f, f"({p.x:g}, {p.y:g}) lies outside the map"))
        elif m.is_occupied(p.xy):
            problems.append((f, f"({p.x:g}, {p.y:g}) stands inside an obstacle"))
        for name, pose in (("start", scn.start), ("goal", scn.goal)):
            d = math.hypot(p.x - pose.x, p.y - pose.y)
            if d < PEDESTRIAN_CLEARANCE:
                problems.append((f, f"stands {d:.2f} m from the {name}; the robot needs {PEDESTRIAN_CLEARANCE} m"))
        for j, q in enumerate(scn.pedestrians[:i]):
            d = math.hypot(p.x - q.x, p.y - q.y)
            if d < PERSON_MIN_SPACING - 1e-9:  # 0.3 apart as written in a file is allowed
                problems.append((f, f"stands {d:.2f} m from pedestrians[{j}]; two people need at least "
                                    f"{PERSON_MIN_SPACING:g} m between them (chest to back)"))
    problems += _group_problems(scn)
    d = math.hypot(scn.goal.x - scn.start.x, scn.goal.y - scn.start.y)
    if scn.goal_tolerance > 0 and d <= scn.goal_tolerance:
        problems.append(("goal", f"lies {d:.2f} m from the start, within its tolerance of {scn.goal_tolerance:g} m: "
                                 "a drive would arrive before it set off"))
    if not problems and not scn.connected():
        problems.append(
            ("goal", f"not reachable from the start for the robot (radius {ROBOT_RADIUS} m) keeping "
                     f"{PEDESTRIAN_CLEARANCE} m from every pedestrian{_unknown_note(scn)}")
        )
    if not problems and scn.goal_tolerance > 0:
        problems += _goal_region_problems(scn)
    if scn.split not in (None, "train", "test"):
        problems.append(("split", f"must be 'train' or 'test', got {scn.split!r}"))
    if not (scn.goal_tolerance > 0):
        problems.append(("goal_tolerance", f"must be positive, got {scn.goal_tolerance!r}"))
    return problems


def _goal_region_problems(scn: Scenario) -> list[Problem]:
    """A goal whose tolerance reaches through a wall: a plan or a drive ending on the wall's other
    side within the tolerance would count as arrived (RRT and RRT* said "ok" 0.95 m from the goal
    behind a wall while A*, which goes to the goal itself, found no path: a QA pass).

    Where the robot may stand it keeps ``required_clearance`` less ``GRID_SLACK_CELLS`` cells from
    a wall, so a line from there to the goal, which keeps as much, crosses no wall when the
    tolerance is under twice that (0.309 m at 0.05 m cells; the bundled scenarios have 0.3 m)."""
    m, goal, tol = scn.map, np.array(scn.goal.xy), scn.goal_tolerance
    keep = m.required_clearance() - GRID_SLACK_CELLS * m.resolution
    if tol < 2.0 * keep:
        return []
    # every cell the robot may stand in with a point of it within the tolerance, nearest first
    # (looked for in the square round the goal only: a 3000 x 3000 map has 9 million cells)
    half_diagonal = m.resolution * math.sqrt(0.5)
    gx, gy = m.world_to_cell(goal)
    reach = int(math.ceil((tol + half_diagonal) / m.resolution)) + 1
    x0, y0 = max(0, int(round(gx)) - reach), max(0, int(round(gy)) - reach)
    iy, ix = np.nonzero(m.robot_free[y0:int(round(gy)) + reach + 1, x0:int(round(gx)) + reach + 1])
    centres = m.cell_to_world(np.stack([ix + x0, iy + y0], axis=-1).astype(np.float64))
    d = np.linalg.norm(centres - goal, axis=1)
    near = np.flatnonzero(d <= tol + half_diagonal)
    near = near[np.argsort(d[near], kind="stable")]
    if not len(near):
        return []
    # one polyline goal -> c1 -> goal -> c2 -> ...: its first segment on a wall names the nearest such cell
    star = np.empty((2 * len(near) + 1, 2))
    star[0::2] = goal
    star[1::2] = centres[near]
    k = polyline_hits_obstacle(m, star)
    if k is None:
        return []
    c, dc = centres[near[k // 2]], float(d[near[k // 2]])
    return [("goal_tolerance", f"{tol:g} m reaches through a wall: the robot may stand at ({c[0]:.2f}, {c[1]:.2f}), "
                               f"{dc:.2f} m from the goal on the wall's other side, and would count as arrived "
                               f"there; make it under {max(dc - half_diagonal, 0.0):.2f} m")]


def _group_problems(scn: Scenario) -> list[Problem]:
    """People in one group talk to each other, so no wall stands between them: the group's patch
    drawn across a wall, and the synthetic volunteer walking round it, would make no sense. Each
    member is named once, after the first member it is walled off from."""
    out: list[Problem] = []
    index = {id(p): i for i, p in enumerate(scn.pedestrians)}
    for gid, members in sorted(scn.groups().items()):
        for k, p in enumerate(members):
            if not scn.map.contains(p.xy) or scn.map.is_occupied(p.xy):
                continue  # named already
            for q in members[:k]:
                if scn.map.contains(q.xy) and not scn.map.is_occupied(q.xy) \
                        and polyline_hits_obstacle(scn.map, np.array([p.xy, q.xy])) is not None:
                    out.append((f"pedestrians[{index[id(p)]}]",
                                f"is in group {gid} with pedestrians[{index[id(q)]}], but a wall stands between "
                                "them: people in a group talk to each other"))
                    break
    return out


def check_demo(demo: Demonstration, scn: Scenario) -> list[Problem]:
    problems: list[Problem] = []
    poses = np.asarray(demo.poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 4 or len(poses) < 2:
        return [("poses", f"needs at least 2 poses of [t, x, y, yaw], got shape {poses.shape}")]
    t = poses[:, 0]
    bad = np.nonzero(np.diff(t) <= 0)[0] + 1
    if len(bad):
        # every such pose at once, times in full: rosbag stamps (1.7e9 s) all read 1.7e+09 in short
        k = int(bad[0])
        more = ("" if len(bad) == 1 else f"; {len(bad)} poses in all are not after the one before: "
                + ", ".join(f"poses[{int(i)}]" for i in bad[:8]) + (", ..." if len(bad) > 8 else ""))
        problems.append((f"poses[{k}]", f"timestamps not ascending: t={_time(t[k])} s after t={_time(t[k - 1])} s{more}"))
    xy = poses[:, 1:3]
    d0 = float(np.hypot(*(xy[0] - np.array(scn.start.xy))))
    if d0 > START_TOLERANCE:
        problems.append(("poses[0]", f"first pose is {d0:.2f} m from the scenario's start (at most {START_TOLERANCE} m)"))
    d1 = float(np.hypot(*(xy[-1] - np.array(scn.goal.xy))))
    if d1 > scn.goal_tolerance:
        problems.append(
            (f"poses[{len(poses) - 1}]", f"last pose is {d1:.2f} m from the goal (tolerance {scn.goal_tolerance:g} m)")
        )
    k = polyline_hits_obstacle(scn.map, xy)
    if k is not None:
        (x0, y0), (x1, y1) = xy[k], xy[k + 1]
        problems.append((f"poses[{k}]", f"the path from pose {k} ({x0:.2f}, {y0:.2f}) to {k + 1} ({x1:.2f}, "
                                        f"{y1:.2f}) passes through an obstacle"))
    return problems


def _time(t: float) -> str:
    """A pose's time to the microsecond, without trailing zeros (1700000000.123, 0.3)."""
    return f"{t:.6f}".rstrip("0").rstrip(".")
