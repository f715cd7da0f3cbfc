"""How a study shows a path: the timing model every path is driven with.

One model for every shown path, planned or driven by a person, so that only
a path's shape tells them apart (paper Section IV-B). Used by the
participants' page (:mod:`app.study_app`) to animate the robot and by
:func:`app.studies.create_study` to tell participants how long the study takes.
No viser here: the command line creates studies too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.poses import pose_at, wrap_angle

CRUISE_SPEED = 0.6
"""m/s: a planned path is driven at about the speed of the volunteers'
drives (the simulated volunteers cruise at 0.55-0.78 m/s, the teleop robot
at up to 0.8 m/s), so speed alone does not tell the paths apart."""
ACCELERATION = 0.5
"""m/s^2, speeding up from the start and braking to the goal."""
TURN_RATE = 1.2
"""rad/s: the turn on the spot toward the path before driving off."""
LOOKAHEAD = 0.3
"""m: the robot faces the point this far ahead on a planned path, which
rounds off the planner's sharp corners."""
SAMPLE_DT = 0.05
"""s between the stored samples of a planned path's trajectory."""
PAUSE = 1.0
"""s with the robot waiting at the start before each path."""


@dataclass(frozen=True)
class Trajectory:
    """Timed poses ``(x, y, yaw)`` at times ``t`` (ascending, from 0) along a shown path."""

    t: np.ndarray
    poses: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def pose_at(self, t: float) -> tuple[float, float, float]:
        """The pose at time ``t`` (clamped to the trajectory), interpolated."""
        return pose_at(self.t, self.poses, t)

    def samples_until(self, t: float) -> int:
        """How many samples lie at or before time ``t``."""
        return int(np.searchsorted(self.t, t, side="right"))


def path_trajectory(xy: np.ndarray, start_yaw: float, *, speed: float = CRUISE_SPEED,
                    accel: float = ACCELERATION, turn_rate: float = TURN_RATE) -> Trajectory:
    """A planned path driven as a person at the controls would: turn on the spot
    toward the path, speed up gently to ``speed``, keep it, brake to a stop at
    the end; facing :data:`LOOKAHEAD` ahead along the path."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9])
    xy = xy[keep]
    if len(xy) < 2:
        return Trajectory(t=np.zeros(1), poses=np.array([[xy[0, 0], xy[0, 1], start_yaw]]))
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    length = float(arc[-1])

    def at(s):
        return np.column_stack([np.interp(s, arc, xy[:, 0]), np.interp(s, arc, xy[:, 1])])

    # Heading along the path, from a look-ahead point (the last segment's
    # direction where the path ends within the look-ahead).
    sg = np.linspace(0.0, length, max(2, int(math.ceil(length / 0.02)) + 1))
    d = at(np.minimum(sg + LOOKAHEAD, length)) - at(sg)
    last = xy[-1] - xy[-2]
    short = np.linalg.norm(d, axis=1) < 1e-3
    d[short] = last
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))

    # Trapezoidal speed profile (triangular on a short path).
    t_acc = speed / accel
    if accel * t_acc * t_acc > length:
        t_acc = math.sqrt(length / accel)
        peak, t_cruise = accel * t_acc, 0.0
    else:
        peak, t_cruise = speed, (length - accel * t_acc * t_acc) / speed
    t_move = 2.0 * t_acc + t_cruise

    turn = wrap_angle(float(heading[0]) - start_yaw)
    t_turn = abs(turn) / turn_rate
    total = t_turn + t_move
    t = np.unique(np.concatenate([np.arange(0.0, total, SAMPLE_DT), [t_turn, total]]))
    tau = np.clip(t - t_turn, 0.0, t_move)
    s = np.where(tau < t_acc, 0.5 * accel * tau ** 2,
                 np.where(tau < t_acc + t_cruise, 0.5 * accel * t_acc ** 2 + peak * (tau - t_acc),
                          length - 0.5 * accel * np.maximum(t_move - tau, 0.0) ** 2))
    s = np.clip(s, 0.0, length)
    p = at(s)
    f = np.clip(t / t_turn, 0.0, 1.0) if t_turn > 0 else np.ones_like(t)
    turning = start_yaw + turn * (1.0 - np.cos(math.pi * f)) / 2.0   # eased in and out
    driving = np.interp(s, sg, heading) - heading[0] + start_yaw + turn
    yaw = np.where(t < t_turn, turning, driving)
    yaw = (yaw + math.pi) % (2.0 * math.pi) - math.pi
    return Trajectory(t=t, poses=np.column_stack([p, yaw]))


ANSWER_SECONDS = 20.0
"""s to read a step and answer it, beside watching its paths (a generous guess)."""


def study_minutes(shown: list[tuple[np.ndarray, float]], steps: int) -> int:
    """About how many minutes a study takes, rounded up to 5: each shown path
    ``(xy, start yaw)`` watched once (its pause, then its drive), and
    :data:`ANSWER_SECONDS` for each of its ``steps``."""
    watching = sum(PAUSE + path_trajectory(xy, yaw).duration for xy, yaw in shown)
    return max(5, 5 * math.ceil((watching + ANSWER_SECONDS * steps) / 300.0))
