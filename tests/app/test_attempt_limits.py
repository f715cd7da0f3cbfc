"""The sliding-window lock shared by the researcher sign-in and the study join."""

from __future__ import annotations

import pytest

from app.attempt_limits import FailureWindow, JoinLimits, lockout_wait, wait_in_words


class FakeClock:
    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_lockout_wait_counts_from_the_oldest_failure_in_the_window():
    # 3 within 60 s: locked until the oldest of the last three is 60 s old
    assert lockout_wait([10.0, 20.0], 3, 60.0, now=25.0) == 0.0
    assert lockout_wait([10.0, 20.0, 24.0], 3, 60.0, now=25.0) == pytest.approx(45.0)
    assert lockout_wait([5.0, 10.0, 20.0, 24.0], 3, 60.0, now=25.0) == pytest.approx(45.0)
    assert lockout_wait([1.0, 2.0, 3.0, 4.0, 5.0], 5, 60.0, now=10.0) == pytest.approx(51.0)
    assert lockout_wait([1.0, 2.0, 3.0, 4.0, 5.0], 5, 60.0, now=70.0) == 0.0  # the lock has run out


def test_a_client_is_locked_after_its_failures_and_free_once_they_leave_the_window():
    clock = FakeClock()
    w = FailureWindow(JoinLimits(per_client=3, window_s=60.0), clock)
    assert w.fail("ip:a") == 0 and w.left("ip:a") == 2
    clock.t += 10
    assert w.fail("ip:a") == 0 and w.left("ip:a") == 1
    clock.t += 10
    assert w.fail("ip:a") == pytest.approx(40.0)  # the first failure leaves the window 40 s from now
    assert w.retry_after("ip:a") == pytest.approx(40.0) and w.left("ip:a") == 0
    assert w.retry_after("ip:b") == 0 and w.left("ip:b") == 3  # other clients are not affected
    clock.t += 39.5
    assert w.retry_after("ip:a") == pytest.approx(0.5)
    clock.t += 0.5
    assert w.retry_after("ip:a") == 0 and w.left("ip:a") == 1
    clock.t += 60
    assert w.left("ip:a") == 3 and not w._failures  # forgotten, not kept forever


def test_limits_are_checked():
    with pytest.raises(ValueError, match="per_client"):
        JoinLimits(per_client=0)
    with pytest.raises(ValueError, match="window_s"):
        JoinLimits(window_s=0)


def test_waits_are_said_in_seconds_then_minutes():
    assert wait_in_words(0.2) == "1 s"
    assert wait_in_words(45.1) == "46 s"
    assert wait_in_words(600) == "10 minutes"
