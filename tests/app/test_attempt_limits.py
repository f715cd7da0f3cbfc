"""The sliding-window lock shared by the researcher sign-in and the study join."""

from __future__ import annotations

import threading

import pytest

from app.attempt_limits import FailureWindow, JoinLimits, client_address, lockout_wait, trusted_networks, wait_in_words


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
    assert w.fail("ip:a") == (0, 2) and w.left("ip:a") == 2
    clock.t += 10
    assert w.fail("ip:a") == (0, 1) and w.left("ip:a") == 1
    clock.t += 10
    failed = w.fail("ip:a")
    assert failed.wait == pytest.approx(40.0) and failed.left == 0  # the first failure leaves the window 40 s from now
    assert w.retry_after("ip:a") == pytest.approx(40.0) and w.left("ip:a") == 0
    assert w.retry_after("ip:b") == 0 and w.left("ip:b") == 3  # other clients are not affected
    clock.t += 39.5
    assert w.retry_after("ip:a") == pytest.approx(0.5)
    clock.t += 0.5
    assert w.retry_after("ip:a") == 0 and w.left("ip:a") == 1
    clock.t += 60
    assert w.left("ip:a") == 3 and not w._failures  # forgotten, not kept forever


def test_concurrent_failures_each_see_their_own_count():
    # Many wrong codes from one address at once: each failure is told the tries left after *it*, so
    # no two hear the same number and the last hears 0 (with a separate read of the count, a failure
    # could hear the count after a later one).
    w = FailureWindow(JoinLimits(per_client=200, window_s=600.0), FakeClock())
    heard, start = [], threading.Barrier(8)

    def guess():
        start.wait()
        for _ in range(25):
            heard.append(w.fail("ip:a").left)

    threads = [threading.Thread(target=guess) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(heard) == list(range(200))


def test_limits_are_checked():
    with pytest.raises(ValueError, match="per_client"):
        JoinLimits(per_client=0)
    with pytest.raises(ValueError, match="window_s"):
        JoinLimits(window_s=0)


def test_waits_are_said_in_seconds_then_minutes():
    assert wait_in_words(0.2) == "1 s"
    assert wait_in_words(45.1) == "46 s"
    assert wait_in_words(600) == "10 minutes"


def test_the_forwarded_address_is_believed_only_from_a_trusted_proxy():
    trusted = trusted_networks(["127.0.0.1", "10.0.0.0/8", "::1"])
    # no proxy trusted, or the peer is not one: the header is the browser's own word, ignored
    assert client_address("203.0.113.7", "198.51.100.1", ()) == "203.0.113.7"
    assert client_address("203.0.113.7", "198.51.100.1", trusted) == "203.0.113.7"
    # a trusted proxy: the entry it added (the rightmost) names the browser
    assert client_address("127.0.0.1", "198.51.100.1", trusted) == "198.51.100.1"
    assert client_address("::1", "198.51.100.1", trusted) == "198.51.100.1"
    assert client_address("::ffff:127.0.0.1", "198.51.100.1", trusted) == "198.51.100.1"  # dual-stack socket
    # a browser that forges an entry cannot choose its key: proxies append, so the forged one is further left
    assert client_address("127.0.0.1", "1.2.3.4, 198.51.100.1", trusted) == "198.51.100.1"
    # a chain of trusted proxies is skipped from the right
    assert client_address("127.0.0.1", "198.51.100.1, 10.1.2.3", trusted) == "198.51.100.1"
    assert client_address("127.0.0.1", "10.1.2.3, 10.4.5.6", trusted) == "10.1.2.3"
    # a trusted proxy that sent no header is itself the client
    assert client_address("127.0.0.1", None, trusted) == "127.0.0.1"
    assert client_address("127.0.0.1", " , ", trusted) == "127.0.0.1"


def test_a_bad_trusted_proxy_is_named():
    assert [str(n) for n in trusted_networks(["127.0.0.1", "10.0.0.0/8", "10.1.2.3/8"])] == [
        "127.0.0.1/32", "10.0.0.0/8", "10.0.0.0/8"]
    with pytest.raises(ValueError, match=r"--trusted-proxy: 'proxy\.lan' is not an IP address or network"):
        trusted_networks(["127.0.0.1", "proxy.lan"])
