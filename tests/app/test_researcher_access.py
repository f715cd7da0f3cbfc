"""Who gets the researcher page: the passphrase, rate limits, the audit log,
session expiry, and that no researcher message is handled without a session.

Each test runs a real GanrrtServer (teleop + researcher roles) on a free port
with a temporary SQLite file and talks to it through viser's websocket
protocol, as a browser would.
"""

from __future__ import annotations

import io
import sqlite3
import time

import pytest
from researcher_fixtures import (
    ALICE,
    PASSPHRASE,
    RESEARCHER,
    ResearcherClient,
    make_server,
    open_researcher,
    sign_in,
    stop_server,
)

from app.researcher_auth import SignInLimits
from storage.store import Store

PAGE_LABELS = {"Start training", "Exclude this demo", "Show and plan", "Save as a new scenario", "Create the study",
               "Download the dataset (zip)", "Sign out"}
SIGN_IN_LABELS = {"Your name", "Passphrase", "Sign in", "Back to the start screen"}


def labels(c) -> set[str]:
    with c.cond:
        return {el.label for el in c.gui.values() if el.label}


def researcher_nodes(c) -> list[str]:
    return [n for n in c.scene_names() if n.startswith("/researcher")]


@pytest.fixture
def server_with(tmp_path, training_dataset):
    """make_server with researcher options; every server made is stopped at the end."""
    made = []

    def make(**kw):
        srv = make_server(tmp_path / f"app{len(made)}.db", training_dataset, **kw)
        made.append(srv)
        return srv

    yield make
    for srv in made:
        stop_server(srv)


# ---------------------------------------------------------------- the passphrase in the store


def test_the_passphrase_is_stored_as_a_salted_scrypt_hash(tmp_path):
    path = tmp_path / "s.db"
    with Store(path) as store:
        assert store.schema_version >= 3 and not store.researcher_passphrase_set()
        assert store.researcher_passphrase_version() is None
        assert not store.verify_researcher_passphrase("anything at all")
        with pytest.raises(ValueError, match="passphrase: use at least 8"):
            store.set_researcher_passphrase("short")
        store.set_researcher_passphrase("a long passphrase")
        assert store.verify_researcher_passphrase("a long passphrase")
        assert not store.verify_researcher_passphrase("a long passphrasE")
        first, version = store._setting(store.RESEARCHER_PASSPHRASE_KEY), store.researcher_passphrase_version()
        assert version == store.researcher_passphrase_version() and len(version) == 16
        store.set_researcher_passphrase("a long passphrase")  # same text, new salt
        assert store._setting(store.RESEARCHER_PASSPHRASE_KEY) != first
        assert store.researcher_passphrase_version() != version  # which ends resumable sessions
    raw = sqlite3.connect(path).execute("SELECT value FROM settings").fetchall()
    assert len(raw) == 1 and "a long passphrase" not in raw[0][0] and '"scheme": "scrypt"' in raw[0][0]
    assert b"a long passphrase" not in path.read_bytes()


def test_cli_sets_the_passphrase_from_stdin(tmp_path, monkeypatch, capsys):
    from app.cli import main

    db = str(tmp_path / "cli.db")
    monkeypatch.setattr("sys.stdin", io.StringIO("from a script\n"))
    assert main(["--db", db, "--bare", "researcher", "set-passphrase", "--passphrase-stdin"]) == 0
    assert "passphrase is set" in capsys.readouterr().out
    monkeypatch.setattr("sys.stdin", io.StringIO("tiny\n"))
    assert main(["--db", db, "researcher", "set-passphrase", "--passphrase-stdin"]) == 2
    assert "at least 8 characters" in capsys.readouterr().err
    with Store(db) as store:
        assert store.verify_researcher_passphrase("from a script")
        store.record_researcher_attempt("ip:10.0.0.7", "wrong", "Mallory")
        store.record_researcher_attempt("ip:10.0.0.8", "resumed", "Ada")
    assert main(["--db", db, "researcher", "attempts", "--failed"]) == 0
    out = capsys.readouterr().out
    assert "wrong" in out and "ip:10.0.0.7" in out and "Mallory" in out
    assert "Ada" not in out  # a resumed session got in: not a failure
    assert main(["--db", db, "researcher", "attempts"]) == 0
    out = capsys.readouterr().out
    assert "resumed  ip:10.0.0.8" in out and "Mallory" in out


def test_the_attempt_log_keeps_its_refusals_bounded_and_prints_names_as_text(tmp_path, monkeypatch, capsys):
    """Security QA pass: clicks refused by the lock were logged as fast as a script sent them (300
    rows in 5 s), and a name's terminal escapes cleared the operator's screen and retitled it."""
    import storage.store as store_module
    from app.cli import main

    monkeypatch.setattr(store_module, "KEPT_REFUSED_ATTEMPTS", 5)
    db = str(tmp_path / "log.db")
    with Store(db) as store:
        store.record_researcher_attempt("ip:10.0.0.7", "wrong", "Mallory\x1b[2J\x1b]0;owned\x07")
        for k in range(12):
            store.record_researcher_attempt("ip:10.0.0.7", "locked", f"try {k}")
        store.record_researcher_attempt("ip:10.0.0.8", "ok", "Ada")
        rows = store.researcher_attempts(limit=100, failed_only=False)
    assert [r["name"] for r in rows if r["outcome"] == "locked"] == [f"try {k}" for k in range(11, 6, -1)]
    assert sum(r["outcome"] == "wrong" for r in rows) == 1 and sum(r["outcome"] == "ok" for r in rows) == 1
    assert main(["--db", db, "researcher", "attempts"]) == 0
    out = capsys.readouterr().out
    assert "Mallory\\x1b[2J\\x1b]0;owned\\x07" in out and "\x1b" not in out and "\x07" not in out


# ---------------------------------------------------------------- signing in


def test_wrong_passphrase_is_refused_and_logged_right_one_opens_the_page(rserver):
    with open_researcher(rserver) as c:
        # Before signing in the browser has the form and nothing else.
        assert labels(c) & PAGE_LABELS == set()
        assert SIGN_IN_LABELS <= labels(c)
        assert ALICE not in c.markdown() and not researcher_nodes(c)

        sign_in(c, passphrase="not the passphrase", wait=False)
        c.wait_markdown("Wrong passphrase")
        assert labels(c) & PAGE_LABELS == set()
        # The field is cleared on the server after each attempt.
        app = rserver.apps["researcher"]
        assert app.sessions()[0].sign_in.passphrase.value == ""
        # No name: nothing is checked (nor logged), and what was typed stays to be used with a name.
        sign_in(c, name="", passphrase="typed once", wait=False)
        c.wait_markdown("Please give your name")
        assert app.sessions()[0].sign_in.passphrase.value == "typed once"

        sign_in(c, name="Ada")
        assert PAGE_LABELS <= labels(c)
        assert ALICE in c.markdown()  # the data overview, now that a researcher is signed in
        assert c.local_storage["ganrrt.role"] == "researcher"

    log = rserver.store.researcher_attempts()
    assert [r["outcome"] for r in log] == ["ok", "wrong"]
    assert log[1]["name"] == "Ada" and log[1]["client"] == "ip:127.0.0.1"  # the browser's address


def test_a_sign_in_the_store_refuses_says_why(rserver):
    """A newer ganrrt upgraded the database under this server: the sign-in could not be recorded,
    and the form came back emptied with no word (the traceback went to the server's log; a QA pass)."""
    from storage.schema import MIGRATIONS

    with open_researcher(rserver) as c:
        with sqlite3.connect(rserver.store.path) as newer:
            newer.execute(f"PRAGMA user_version = {len(MIGRATIONS) + 1}")
        sign_in(c, wait=False)
        c.wait_markdown("You cannot sign in now:")
        assert "by a newer ganrrt while this one" in c.markdown()
        assert labels(c) & PAGE_LABELS == set()


def test_behind_a_trusted_proxy_the_log_names_the_browser_not_the_proxy(server_with):
    from app.attempt_limits import ClientKeys

    srv = server_with(client_key=ClientKeys(["127.0.0.1"]))
    with open_researcher(srv, headers={"X-Forwarded-For": "203.0.113.9, 198.51.100.9"}) as c:
        sign_in(c, name="Mallory", passphrase="not the passphrase", wait=False)
        c.wait_markdown("Wrong passphrase")
    # the proxy's own entry (the rightmost) is the browser; what the browser sent before it is not believed
    assert [r["client"] for r in srv.store.researcher_attempts()] == ["ip:198.51.100.9"]


def test_a_volunteer_never_gets_researcher_controls(rserver):
    with ResearcherClient(rserver.url).connect() as c:
        c.wait_element(RESEARCHER)
        assert not c.element(RESEARCHER).props["disabled"]  # the role is offered
        c.click("Volunteer: drive the robot")
        c.wait_markdown("Ready.")
        assert labels(c) & (PAGE_LABELS | {"Your name", "Passphrase", "Sign in"}) == set()
        assert not researcher_nodes(c)
        assert ALICE not in c.markdown()


def test_no_passphrase_set_means_no_sign_in(server_with):
    srv = server_with()
    with srv.store._write() as conn:
        conn.execute("DELETE FROM settings")
    with open_researcher(srv) as c:
        c.wait_markdown("No researcher passphrase is set yet")
        sign_in(c, wait=False)
        c.wait_markdown("ganrrt researcher set-passphrase")
        time.sleep(0.3)
        assert labels(c) & PAGE_LABELS == set()
    assert srv.store.researcher_attempts()[0]["outcome"] == "unset"


def test_failed_attempts_are_rate_limited_per_client_and_overall(server_with):
    srv = server_with(limits=SignInLimits(per_client=3, overall=5, window_s=600),
                      client_key=lambda client: f"client:{client.client_id}")
    app = srv.apps["researcher"]
    with open_researcher(srv) as a, open_researcher(srv) as b:
        for k in range(3):
            sign_in(a, name="Mallory", passphrase=f"guess number {k}", wait=False)
            a.wait_for(lambda k=k: len(srv.store.researcher_attempts()) == k + 1, what="the attempt logged")
        a.wait_markdown("sign-in is locked for")
        # Locked: even the right passphrase is not checked now.
        sign_in(a, passphrase=PASSPHRASE, wait=False)
        a.wait_markdown("Too many wrong passphrases. Sign-in is locked; try again in 10 minutes")
        assert labels(a) & PAGE_LABELS == set()

        # Another client may still try, until the overall limit (5) is reached.
        for k in range(2):
            sign_in(b, name="Mallory", passphrase=f"other guess {k}", wait=False)
            b.wait_for(lambda k=k: len(srv.store.researcher_failures(0)) == 4 + k, what="the attempt logged")
        sign_in(b, passphrase=PASSPHRASE, wait=False)
        b.wait_markdown("Sign-in is locked")
        with open_researcher(srv) as c:
            sign_in(c, passphrase=PASSPHRASE, wait=False)
            c.wait_markdown("Sign-in is locked")
            assert labels(c) & PAGE_LABELS == set()

        outcomes = [r["outcome"] for r in reversed(srv.store.researcher_attempts())]
        assert outcomes == ["wrong"] * 3 + ["locked"] + ["wrong"] * 2 + ["locked", "locked"]
        wrong = [r for r in srv.store.researcher_attempts(failed_only=True) if r["outcome"] == "wrong"]
        assert len(wrong) == 5 and {r["name"] for r in wrong} == {"Mallory"}
        assert len({r["client"] for r in wrong}) == 2

        # Once the window has passed, the right passphrase works again.
        app.gate.clock = lambda: time.time() + 601
        sign_in(a, name="Ada")
        assert PAGE_LABELS <= labels(a)


# ---------------------------------------------------------------- every action checked on the server


def test_no_researcher_message_is_handled_without_a_session(server_with):
    # No housekeeping sweep during the test: the page stays in the browser
    # after the session has expired, so its buttons can still be clicked.
    srv = server_with(idle_timeout=1.0, housekeeping_every=3600)
    app = srv.apps["researcher"]
    with open_researcher(srv) as c:
        sign_in(c)
        start = c.wait_element("Start training").uuid
        exclude = c.wait_element("Exclude this demo").uuid
        demo_count = len(srv.store.demos())

        # 1. Another browser sends this page's controls: viser routes them to
        # that browser's own (sign-in) GUI, where they do not exist.
        with open_researcher(srv) as other:
            other.click_uuid(start)
            other.click_uuid(exclude)
            time.sleep(0.5)
            assert labels(other) & PAGE_LABELS == set()

        # 2. The session expires; the stale page's buttons are refused by the
        # server's own check, and the page is taken down.
        time.sleep(1.3)
        before = app.refused
        c.click_uuid(start)
        c.wait_markdown("Your researcher session ended")
        assert app.refused == before + 1
        assert labels(c) & PAGE_LABELS == set()
        c.click_uuid(exclude)  # removed now: nothing happens either
        time.sleep(0.5)

    assert srv.store.runs() == []
    assert len(srv.store.demos()) == demo_count  # nothing excluded


def test_signing_out_ends_the_session(rserver):
    with open_researcher(rserver) as c:
        sign_in(c)
        exclude = c.wait_element("Exclude this demo").uuid
        c.click("Sign out")
        c.wait_markdown("Signed out.")
        assert labels(c) & PAGE_LABELS == set() and SIGN_IN_LABELS <= labels(c)
        c.click_uuid(exclude)
        time.sleep(0.5)
    assert all(d["excluded_at"] is None for d in rserver.store.demo_info())


def test_an_idle_session_ends_by_itself(server_with):
    # 3 s idle, actions 0.4 s apart: a loaded machine's server may take a while to see each one
    srv = server_with(idle_timeout=3.0, housekeeping_every=0.2)
    with open_researcher(srv) as c:
        sign_in(c)
        # Activity keeps it alive: 4.8 s of it, longer than the idle time.
        for k in range(12):
            time.sleep(0.4)
            c.set_value("RRT (grey)", k % 2 == 0)  # any researcher action counts
        assert "Start training" in labels(c)
        t0 = time.monotonic()
        c.wait_markdown("Your researcher session ended", timeout=10)
        assert time.monotonic() - t0 < 3.0 + 2.5
        assert labels(c) & PAGE_LABELS == set() and not researcher_nodes(c)
        sign_in(c)  # and one can sign in again


def test_a_demo_excluded_meanwhile_elsewhere_keeps_that_exclusion(rserver):
    """Another server on the database (or a terminal) excluded the demo this page still showed in
    use: the page's exclusion overwrote that one's name, time and reason (a QA pass). Now the first
    stands, the page says so and shows it."""
    app = rserver.apps["researcher"]
    with open_researcher(rserver) as c:
        sign_in(c, name="Ada")
        c.wait_element("Exclude this demo")
        data = app.sessions()[0].tab("data")
        did = data._current()["id"]
        rserver.store.exclude_demo(did, by="Zed", reason="theirs")  # this server is not told
        c.tab_click("Data", "Exclude this demo")
        note = c.wait_for(lambda: next((r.message for r in c.log if r.message["type"] == "NotificationShowMessage"
                                        and r.message["props"]["title"] == "Not excluded"), None),
                          what="the notice")
        assert f"demonstration {did} was excluded already, by Zed on" in note["props"]["body"], note
        c.wait_tab_markdown("Data", "**Excluded** by Zed on")  # the page shows the exclusion that stands
    info = next(d for d in rserver.store.demo_info() if d["id"] == did)
    assert (info["excluded_by"], info["exclude_reason"]) == ("Zed", "theirs")


# ---------------------------------------------------------------- a reload continues the session


def test_a_reload_continues_the_session_until_sign_out(rserver):
    app = rserver.apps["researcher"]
    with open_researcher(rserver) as c:
        sign_in(c, name="Ada")
        storage = dict(c.local_storage)
    token = storage["ganrrt.researcher"]
    assert len(token) >= 40 and token not in repr(app.tokens._tokens)  # the server keeps only its digest

    # The same browser reloads: the page, without the passphrase, as the same researcher.
    with ResearcherClient(rserver.url, local_storage=storage).connect() as c:
        c.wait_markdown("Signed in as **Ada**", timeout=15)
        c.wait_element("Open the report")
        assert not SIGN_IN_LABELS & labels(c) - {"Back to the start screen"}
        refused = app.refused
        c.tab_click("Data", "Exclude this demo")  # and it acts, as Ada: the gate lets it through
        c.wait_tab_markdown("Data", "**Excluded** by Ada on")
        assert sum(d["excluded_at"] is not None for d in rserver.store.demo_info()) == 1
        c.click("Sign out")
        c.wait_markdown("Signed out.")
        assert "ganrrt.researcher" not in c.local_storage and len(app.tokens) == 0
        assert app.refused == refused

    # After signing out, the old token (kept by someone, say) opens nothing.
    with ResearcherClient(rserver.url, local_storage=storage).connect() as c:
        c.wait_markdown("Your researcher session has ended")
        assert labels(c) & PAGE_LABELS == set() and SIGN_IN_LABELS <= labels(c)
        assert "ganrrt.researcher" not in c.local_storage
    # the sign-in log has the one sign-in and the one resume (the ended token got nothing: not logged),
    # and a resume is no failure
    log = rserver.store.researcher_attempts()
    assert [(r["outcome"], r["name"]) for r in reversed(log)] == [("ok", "Ada"), ("resumed", "Ada")]
    assert log[0]["client"] == log[1]["client"] and rserver.store.researcher_attempts(failed_only=True) == []


def test_a_forged_token_opens_nothing(rserver):
    storage = {"ganrrt.role": "researcher", "ganrrt.researcher": "A" * 43}
    with ResearcherClient(rserver.url, local_storage=storage).connect() as c:
        c.wait_markdown("Your researcher session has ended")
        assert labels(c) & PAGE_LABELS == set() and ALICE not in c.markdown()


def test_an_idle_or_superseded_token_no_longer_resumes(server_with):
    srv = server_with(idle_timeout=1.0, housekeeping_every=0.2)
    app = srv.apps["researcher"]
    with open_researcher(srv) as c:
        sign_in(c)
        storage = dict(c.local_storage)
    time.sleep(1.3)  # longer than the idle timeout, with the browser gone
    with ResearcherClient(srv.url, local_storage=storage).connect() as c:
        c.wait_markdown("Your researcher session has ended")
        # and why it may have (after a restart it read like an idle timeout, a QA pass)
        assert "after 1 idle second, when the server restarts or when the passphrase is set again" in c.markdown()
        assert labels(c) & PAGE_LABELS == set()
        sign_in(c)
        storage = dict(c.local_storage)
    # Setting the passphrase again (e.g. because it leaked) ends every session's token.
    srv.store.set_researcher_passphrase(PASSPHRASE)
    with ResearcherClient(srv.url, local_storage=storage).connect() as c:
        c.wait_markdown("Your researcher session has ended")
        assert labels(c) & PAGE_LABELS == set()
    assert len(app.tokens) == 0


def test_setting_the_passphrase_again_ends_the_pages_open_now(server_with):
    """After a leak the passphrase is set again: the pages already open end too (within
    the housekeeping period), and no action of theirs goes through meanwhile."""
    srv = server_with(housekeeping_every=60.0)  # the check at the next action, not the housekeeping
    app = srv.apps["researcher"]
    with open_researcher(srv) as c:
        sign_in(c)
        srv.store.set_researcher_passphrase(PASSPHRASE)
        refused = app.refused
        c.tab_click("Data", "Exclude this demo")
        c.wait_markdown("**The researcher passphrase was set again**, which ends every session.")
        assert labels(c) & PAGE_LABELS == set() and app.refused == refused + 1
        assert len(srv.store.demos()) == len(srv.store.demos(include_excluded=True))  # nothing was excluded
        sign_in(c)  # the new one (the same text, set again) opens it
    srv2 = server_with(housekeeping_every=0.2)
    with open_researcher(srv2) as c:
        sign_in(c)
        srv2.store.set_researcher_passphrase(PASSPHRASE)
        c.wait_markdown("**The researcher passphrase was set again**", timeout=5)  # no click needed


# ---------------------------------------------------------------- the overall lock spares known clients; unlock


class _Clock:
    def __init__(self, t: float = 1_000_000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _gate(tmp_path, **limits):
    from app.researcher_auth import SignInGate

    store = Store(tmp_path / "gate.db")
    store.set_researcher_passphrase(PASSPHRASE)
    clock = _Clock()
    return store, clock, SignInGate(store, SignInLimits(**{"per_client": 2, "overall": 3, "window_s": 600,
                                                           "known_client_days": 1, **limits}), clock=clock)


def _lock_everyone(gate, clock, clients=("ip:10.0.0.1", "ip:10.0.0.2")):
    """Security review: wrong guesses from a few addresses held the overall lock on everyone."""
    for who in clients:
        for k in range(2):
            clock.t += 1
            assert not gate.attempt(who, "Mallory", f"guess {who} {k}").ok
    assert gate.retry_after("ip:never.seen") > 0


def test_a_client_that_signed_in_before_is_not_held_by_the_overall_lock(tmp_path):
    store, clock, gate = _gate(tmp_path)
    with store:
        clock.t -= 2 * 86400  # a sign-in older than known_client_days: that client counts as new
        assert gate.attempt("ip:10.0.0.50", "Bob", PASSPHRASE).ok
        clock.t += 2 * 86400 - 3600
        assert gate.attempt("ip:10.0.0.9", "Ada", PASSPHRASE).ok  # the researcher's own machine, an hour ago
        clock.t += 3600
        _lock_everyone(gate, clock)

        clock.t += 1
        assert gate.retry_after("ip:10.0.0.9") == 0
        assert gate.attempt("ip:10.0.0.9", "Ada", PASSPHRASE).ok
        # a client that never signed in (or not lately) stays under the overall lock, told who can lift it
        for who in ("ip:never.seen", "ip:10.0.0.50"):
            refused = gate.attempt(who, "Eve", PASSPHRASE)
            assert not refused.ok and refused.retry_after > 0
            assert "Sign-in is locked" in refused.message and "`ganrrt researcher unlock`" in refused.message
        assert [r["outcome"] for r in store.researcher_attempts(limit=3)] == ["locked", "locked", "ok"]
    with pytest.raises(ValueError, match="known_client_days"):
        SignInLimits(known_client_days=0)


def test_a_known_client_is_still_held_by_its_own_limit(tmp_path):
    store, clock, gate = _gate(tmp_path)
    with store:
        assert gate.attempt("ip:10.0.0.9", "Ada", PASSPHRASE).ok
        _lock_everyone(gate, clock)
        clock.t += 1
        first = gate.attempt("ip:10.0.0.9", "Ada", "a typo in it")  # checked, despite the overall lock
        assert not first.ok and "Wrong passphrase (1 more attempt before" in first.message
        second = gate.attempt("ip:10.0.0.9", "Ada", "another typo")
        assert not second.ok and "sign-in is locked for 10 minutes." in second.message
        assert "researcher unlock" not in second.message  # its own lock: only the operator's words for the overall
        refused = gate.attempt("ip:10.0.0.9", "Ada", PASSPHRASE)
        assert not refused.ok and refused.retry_after == pytest.approx(600)
        assert [r["outcome"] for r in store.researcher_attempts(limit=3)] == ["locked", "wrong", "wrong"]
        clock.t += 600
        assert gate.attempt("ip:10.0.0.9", "Ada", PASSPHRASE).ok


def test_cli_unlock_ends_the_lock_and_keeps_the_log(tmp_path, monkeypatch, capsys):
    from app.cli import main
    from app.researcher_auth import SignInGate

    db = str(tmp_path / "unlock.db")
    monkeypatch.setattr("sys.stdin", io.StringIO(PASSPHRASE + "\n"))
    assert main(["--db", db, "--bare", "researcher", "set-passphrase", "--passphrase-stdin"]) == 0
    capsys.readouterr()
    with Store(db) as store:
        gate = SignInGate(store)  # the default limits and the real clock, as `ganrrt serve`'s
        for k in range(20):
            assert not gate.attempt(f"ip:10.0.1.{k // 5}", "Mallory", f"guess {k}").ok
        locked = gate.attempt("ip:10.0.0.9", "Ada", PASSPHRASE)
        assert not locked.ok and "`ganrrt researcher unlock`" in locked.message

        assert main(["--db", db, "researcher", "unlock"]) == 0
        assert capsys.readouterr().out.strip() == ("sign-in unlocked: 20 wrong passphrases in the last 15 minutes "
                                                   "no longer count; they stay in the log")
        assert gate.retry_after("ip:10.0.0.9") == 0 and gate.retry_after("ip:10.0.1.0") == 0
        assert gate.attempt("ip:10.0.0.9", "Ada", PASSPHRASE).ok  # checked at once
        # the guesser starts counting again from nothing: its own limit, then the lock, hold again
        for k in range(5):
            assert "Wrong passphrase" in gate.attempt("ip:10.0.1.0", "Mallory", f"again {k}").message
        assert gate.retry_after("ip:10.0.1.0") > 0

        rows = list(reversed(store.researcher_attempts(limit=100)))
        assert [r["outcome"] for r in rows] == ["wrong"] * 20 + ["locked", "unlock", "ok"] + ["wrong"] * 5
        assert rows[21]["client"] == "cli"
    assert main(["--db", db, "researcher", "attempts", "--failed"]) == 0
    out = capsys.readouterr().out
    assert "unlock   cli" in out and out.count("wrong ") == 25
    assert main(["--db", db, "researcher", "unlock"]) == 0
    assert "sign-in unlocked: 5 wrong passphrases" in capsys.readouterr().out

