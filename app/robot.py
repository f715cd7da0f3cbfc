"""A differential-drive robot for teleoperation: kinematics, limits, collisions.

Pure Python and numpy, no viser, so the drive behaviour can be tested and
reused (replays, the study app) without a browser.

The robot is a unicycle ``(x, y, yaw)`` with a forward speed ``v`` and a
turn rate ``w``. Whoever drives it says what they want:

* :meth:`Robot.drive` asks for a velocity (as fractions of the limits) for
  a short while. A key repeat or a held button renews the request; when
  renewals stop the request lapses and the robot brakes. This is how ROS's
  teleop_twist_keyboard behaves with a velocity timeout on the base.
* :meth:`Robot.goto` asks it to drive to a point (a pointer drag). A
  go-to-point controller turns that into a velocity under the same limits,
  so a drag never teleports the robot.

:meth:`Robot.step` then moves it by one tick, with acceleration limits, and
refuses any motion that would put the robot disc into an obstacle or closer
than :data:`~planner.scenario.PEDESTRIAN_CLEARANCE` to a pedestrian: the
robot stops at the last free point of the segment and the step reports what
blocked it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.poses import wrap_angle
from planner.scenario import PEDESTRIAN_CLEARANCE, ROBOT_RADIUS, Scenario

TICK_HZ = 20.0
"""How often the server steps every robot."""

HOLD_TIMEOUT = 0.3
"""How long one hold-button callback keeps the robot driving (s). The
button repeats at 20 Hz; 0.3 s bridges a slow browser (7-10 Hz measured
headless) without the robot running on noticeably after release."""

KEY_FIRST_TIMEOUT = 0.6
"""How long a first key press keeps the robot driving (s): long enough to
bridge the operating system's delay before key auto-repeat starts
(typically 0.25-0.5 s), so holding a key drives smoothly from the start."""

KEY_REPEAT_TIMEOUT = 0.3
"""How long each auto-repeated key press keeps it driving (s); repeats
arrive every 30-100 ms, so the robot starts braking 0.3 s after release."""


@dataclass(frozen=True)
class DriveLimits:
    """Speed and acceleration limits of the robot."""

    max_speed: float = 0.8
    """m/s, forward and backward."""
    max_turn_rate: float = 1.5
    """rad/s."""
    max_accel: float = 1.0
    """m/s^2, speeding up."""
    max_turn_accel: float = 3.0
    """rad/s^2, starting to turn."""
    max_decel: float = 2.0
    """m/s^2, braking: harder than speeding up, as on a real base, so that
    letting go of a key stops the robot within about 0.2 m."""
    max_turn_decel: float = 6.0
    """rad/s^2, stopping a turn."""

    def __post_init__(self):
        for name in ("max_speed", "max_turn_rate", "max_accel", "max_turn_accel", "max_decel", "max_turn_decel"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")


class FreeSpace:
    """Where the robot centre may be in one scenario.

    The centre must lie on a map cell whose clearance (distance to the
    nearest obstacle pixel) is at least the robot radius (more on maps
    coarser than the bundled ones: ``GridMap.required_clearance``), i.e. the
    disc does not touch an obstacle pixel, and at least ``pedestrian_clearance``
    from every pedestrian centre. This is the planner's free space
    (``Scenario.planning_free``), evaluated at points instead of cells.
    """

    WALL = "wall"
    PERSON = "person"
    OUTSIDE = "outside"

    def __init__(self, scenario: Scenario, *, robot_radius: float = ROBOT_RADIUS,
                 pedestrian_clearance: float = PEDESTRIAN_CLEARANCE):
        self.map = scenario.map
        self.robot_radius = robot_radius
        self.pedestrian_clearance = pedestrian_clearance
        self._peds = scenario.pedestrian_array[:, :2].copy()
        # A third of a cell, as storage.checks samples demonstrations, and
        # never coarser than 1 cm: a one-pixel wall cannot fall between two
        # samples and a pedestrian disc edge is found to within 1 cm.
        self.step = min(self.map.resolution / 3.0, 0.01)

    def blockers(self, xy: np.ndarray) -> np.ndarray:
        """For points ``(N, 2)``: '' where free, else what blocks (wall, person, outside)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        m = self.map
        cells = np.floor(m.world_to_cell(xy) + 0.5).astype(np.int64)
        ix, iy = cells[:, 0], cells[:, 1]
        inside = (ix >= 0) & (ix < m.width) & (iy >= 0) & (iy < m.height)
        out = np.full(len(xy), "", dtype=object)
        out[~inside] = self.OUTSIDE
        clear = np.zeros(len(xy))
        clear[inside] = m.clearance[iy[inside], ix[inside]]
        out[inside & (clear < m.required_clearance(self.robot_radius))] = self.WALL
        if len(self._peds):
            d2 = ((xy[:, None, :] - self._peds[None, :, :]) ** 2).sum(-1).min(axis=1)
            out[(out == "") & (d2 < self.pedestrian_clearance**2)] = self.PERSON
        return out

    def blocker(self, xy) -> str | None:
        """What keeps the robot centre from standing at ``xy``, or None if it may."""
        b = self.blockers(np.asarray(xy, dtype=np.float64)[None, :])[0]
        return b or None

    def sweep(self, a, b) -> tuple[np.ndarray, str | None]:
        """How far the robot centre gets moving straight from ``a`` to ``b``.

        Returns the farthest free sample before the first blocked one (``b``
        itself when nothing blocks) and the blocker, or None.
        """
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / self.step)))
        pts = a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a)
        blocked = self.blockers(pts)
        hit = np.nonzero(blocked != "")[0]
        if not len(hit):
            return b, None
        k = int(hit[0])
        return (pts[k - 1] if k > 0 else a), str(blocked[k])


def _ramp(current: float, wanted: float, speed_up: float, slow_down: float) -> float:
    """Move ``current`` towards ``wanted`` by at most one step of the right limit."""
    if current * wanted < 0.0:
        # Reversing: brake to a standstill first, never past it in one step.
        return current - math.copysign(min(abs(current), slow_down), current)
    step = slow_down if abs(wanted) < abs(current) else speed_up
    return current + float(np.clip(wanted - current, -step, step))


@dataclass(frozen=True)
class StepResult:
    moved: bool
    """The pose changed (position or heading)."""
    blocked: str | None = None
    """What stopped a move this tick: FreeSpace.WALL, PERSON or OUTSIDE."""


class Robot:
    """A unicycle with speed and acceleration limits in one scenario's free space.

    Not thread-safe: the caller serialises commands and steps (the teleop
    app holds its per-client lock around both).
    """

    GOTO_REACHED = 0.03
    """A go-to-point target this close (m) counts as reached."""
    GOTO_TURN_GAIN = 3.0
    """Turn rate per radian of heading error (1/s) when driving to a point."""

    def __init__(self, free: FreeSpace, pose: tuple[float, float, float],
                 limits: DriveLimits = DriveLimits()):
        self.free = free
        self.limits = limits
        self.x, self.y, self.yaw = (float(v) for v in pose)
        self.v = 0.0
        self.w = 0.0
        self._want = (0.0, 0.0)
        self._want_until = -math.inf
        self._target: tuple[float, float] | None = None
        self._target_held = False

    # ---------------------------------------------------------------- commands

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)

    @property
    def target(self) -> tuple[float, float] | None:
        """The go-to-point target, while there is one."""
        return self._target

    def drive(self, speed: float, turn: float, now: float, hold_for: float) -> None:
        """Ask for ``speed`` x max speed and ``turn`` x max turn rate (each in
        [-1, 1], turn > 0 is to the left) until ``now + hold_for``.

        Cancels a go-to-point target: the last input wins.
        """
        lim = self.limits
        self._want = (float(np.clip(speed, -1, 1)) * lim.max_speed,
                      float(np.clip(turn, -1, 1)) * lim.max_turn_rate)
        self._want_until = now + hold_for
        self._target = None

    def goto(self, xy, now: float, held: bool = False) -> None:
        """Drive to the point ``xy`` (and stop there) under the same limits.

        ``held``: the pointer still pulls (a drag in progress): a bump does not
        drop the target, so the robot keeps pushing against what blocks it, as
        a held key does; a released one is dropped at a bump. A point that is not
        finite (only a forged message sends one) is ignored: it made the pose NaN
        for good and every step of the server's tick raise.
        """
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            return
        self._target = (x, y)
        self._target_held = bool(held)
        self._want_until = -math.inf

    def stop(self) -> None:
        """Drop every request; the robot brakes at its deceleration limit."""
        self._target = None
        self._want_until = -math.inf

    def halt(self) -> None:
        """Stop dead, now (arrived at the goal, placed elsewhere)."""
        self.stop()
        self.v = self.w = 0.0

    def place(self, pose: tuple[float, float, float]) -> None:
        """Put the robot at ``pose``, standing still."""
        self.halt()
        self.x, self.y, self.yaw = (float(v) for v in pose)

    # ---------------------------------------------------------------- motion

    def desired_velocity(self, now: float) -> tuple[float, float]:
        if self._target is not None:
            return self._goto_velocity()
        if now <= self._want_until:
            return self._want
        return (0.0, 0.0)

    def _goto_velocity(self) -> tuple[float, float]:
        lim = self.limits
        dx, dy = self._target[0] - self.x, self._target[1] - self.y
        d = math.hypot(dx, dy)
        if d < self.GOTO_REACHED:
            self._target = None
            return (0.0, 0.0)
        err = wrap_angle(math.atan2(dy, dx) - self.yaw)
        w = float(np.clip(self.GOTO_TURN_GAIN * err, -lim.max_turn_rate, lim.max_turn_rate))
        # Braking distance v^2 / 2a: never faster than can stop at the target.
        # Forward only, slowed by the heading error, so the robot turns
        # towards the pointer before it drives off (as a person would).
        v = min(lim.max_speed, math.sqrt(2.0 * lim.max_accel * d)) * max(0.0, math.cos(err))
        return (v, w)

    def step(self, dt: float, now: float) -> StepResult:
        """Advance by ``dt`` seconds at time ``now``."""
        if dt <= 0:
            return StepResult(False)
        lim = self.limits
        v_want, w_want = self.desired_velocity(now)
        self.v = _ramp(self.v, v_want, lim.max_accel * dt, lim.max_decel * dt)
        self.w = _ramp(self.w, w_want, lim.max_turn_accel * dt, lim.max_turn_decel * dt)
        if abs(self.v) < 1e-9 and abs(self.w) < 1e-9:
            self.v = self.w = 0.0
            return StepResult(False)

        # Midpoint heading: exact enough for 20 Hz steps of at most 4 cm.
        mid = self.yaw + 0.5 * self.w * dt
        a = np.array([self.x, self.y])
        b = a + self.v * dt * np.array([math.cos(mid), math.sin(mid)])
        reached, blocker = self.free.sweep(a, b) if self.v != 0.0 else (a, None)
        old = (self.x, self.y, self.yaw)
        self.x, self.y = float(reached[0]), float(reached[1])
        self.yaw = wrap_angle(self.yaw + self.w * dt)
        if blocker is not None:
            # A bump: the robot stops where it touched. A point target
            # behind the obstacle is dropped too, so a released drag does
            # not keep pushing; a drag still held keeps pulling.
            self.v = 0.0
            if not self._target_held:
                self._target = None
        moved = (self.x, self.y, self.yaw) != old
        return StepResult(moved, blocker)
