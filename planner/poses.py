"""Headings and timed poses: wrapping an angle, and the pose at a time along a recording.

One home for both, because the volunteer's robot, the demonstrations'
generator, the homotopy metric and every replay in the app (the volunteer's
own replay, the researcher's, the study's animations) wrap angles and
interpolate recorded poses, and they must agree on how.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a):
    """The same angle in [-pi, pi); ``a`` a number or an array (elementwise).

    ``(a + pi) mod 2 pi - pi`` with a floored modulo: Python's ``%`` for a
    float and numpy's for an array give the same bits, so a value wrapped
    here is the same wherever it is wrapped.
    """
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def pose_at(times, poses, t: float) -> tuple[float, float, float]:
    """The pose ``(x, y, yaw)`` at time ``t`` along a recording, and clamped to it.

    ``times`` ascending (n,), ``poses`` (n, 3) as ``(x, y, yaw)``. Position is
    interpolated linearly between the two samples around ``t``; the heading
    turns the short way between them (a recording that crosses +-pi does not
    spin the robot round), and the result is wrapped.
    """
    times = np.asarray(times, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if len(times) != len(poses) or len(times) == 0:
        raise ValueError(f"pose_at: {len(times)} times for {len(poses)} poses; need the same number, at least one")
    if t <= times[0] or len(times) == 1:
        return float(poses[0, 0]), float(poses[0, 1]), float(wrap_angle(poses[0, 2]))
    if t >= times[-1]:
        return float(poses[-1, 0]), float(poses[-1, 1]), float(wrap_angle(poses[-1, 2]))
    k = int(np.searchsorted(times, t, side="right")) - 1
    a, b = poses[k], poses[k + 1]
    f = (t - times[k]) / max(times[k + 1] - times[k], 1e-12)
    yaw = a[2] + f * wrap_angle(b[2] - a[2])
    return float(a[0] + f * (b[0] - a[0])), float(a[1] + f * (b[1] - a[1])), float(wrap_angle(yaw))
