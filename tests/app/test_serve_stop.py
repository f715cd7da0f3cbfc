"""``ganrrt serve`` stops on SIGTERM (a service manager) as on Ctrl+C, and never hangs there."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_sigterm_stops_the_server_as_ctrl_c_does(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "--db", str(tmp_path / "s.db"), "serve", "--port", "0"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = None
        deadline = time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, "the server exited before it served"
            if "ganrrt: open " in line:
                url = line.split("ganrrt: open ", 1)[1].split()[0]
        assert url, "no address printed"
        assert urllib.request.urlopen(url, timeout=10).status == 200
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out
        assert "ganrrt: stopping (saving unfinished drives)" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_stop_that_hangs_ends_the_process_after_the_limit():
    """Seen once: a server that went on 'stopping' for good after SIGTERM (not reproduced)."""
    code = ("import sys, time\nfrom app.server import close_within\n"
            "sys.exit(close_within(lambda: time.sleep(60), 1.0))")
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and time.monotonic() - t0 < 30
    assert "stopping took more than 1 s: exiting without waiting" in proc.stderr
    clean = subprocess.run([sys.executable, "-c", "import sys\nfrom app.server import close_within\n"
                            "sys.exit(close_within(lambda: None, 1.0))"], cwd=ROOT, capture_output=True, timeout=60)
    assert clean.returncode == 0


def test_a_server_stopping_during_a_study_creation_does_not_wait_for_its_plan(tmp_path):
    """A creation stops between two paths; one plan at 1,000,000 nodes takes minutes, and the
    interpreter joined the pool's thread at exit: 'Server stopped', then the process stayed (a QA
    pass). Here the creation's thread is a sleep of 120 s."""
    code = ("import sys, threading, time\nfrom app.server import GanrrtServer, close_within\n"
            "srv = GanrrtServer(sys.argv[1], port=0, load_bundled=False, verbose=False)\n"
            "planning = threading.Event()\n"
            "srv.apps['researcher'].long_work.submit(lambda: (planning.set(), time.sleep(120)))\n"
            "assert planning.wait(30)\n"
            "status = close_within(srv.close, 60.0)\n"
            "print('closed', flush=True)\n"
            "sys.exit(status)\n")
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "s.db")], cwd=ROOT, capture_output=True,
                          text=True, timeout=200)
    took = time.monotonic() - t0
    assert proc.returncode == 0 and "closed" in proc.stdout, proc.stderr
    assert took < 60, f"the process ended {took:.0f} s after it started: it waited for the creation"


def test_the_server_loads_all_of_its_code_when_it_starts():
    """The researcher's tabs were imported at the first sign-in: a server whose code was updated
    while it ran joined new modules to old ones, and the page broke until a restart."""
    code = ("import sys\nimport app.server\n"
            "lazy = ['app.researcher_editor', 'app.study_report', 'training.runner', 'planner.cli']\n"
            "before = [m for m in lazy if m in sys.modules]\n"
            "app.server.preload_code()\n"
            "print(before, [m for m in lazy if m not in sys.modules])\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[] []"  # none loaded by importing the server alone; all loaded after


def test_a_page_callback_running_as_the_server_stops_finishes_with_the_store_open(tmp_path):
    """A click handled just before a stop: the store was closed under the callback, its next query
    raised StoreClosedError and viser printed the traceback (a QA pass). The server waits for it,
    a bounded while."""
    import threading

    from viser._threadpool_exceptions import print_threadpool_errors

    from app.server import GanrrtServer, drain_callbacks

    srv = GanrrtServer(str(tmp_path / "s.db"), port=0, load_bundled=False, verbose=False)
    started = threading.Event()

    def callback():
        started.set()
        time.sleep(0.5)
        return srv.store.scenario_ids()  # after viser.stop(): the store must still be open

    running = srv.viser._thread_executor.submit(callback)
    running.add_done_callback(print_threadpool_errors)
    assert started.wait(30)
    srv.close()
    assert running.result(timeout=1) == []

    # one that hangs does not hold the stop past the bound
    srv2 = GanrrtServer(str(tmp_path / "t.db"), port=0, load_bundled=False, verbose=False)
    release = threading.Event()
    srv2.viser._thread_executor.submit(release.wait, 60)
    t0 = time.monotonic()
    assert drain_callbacks(srv2.viser, 0.5) is False
    assert time.monotonic() - t0 < 5
    release.set()
    assert drain_callbacks(srv2.viser, 10) is True
    srv2.close()  # (its apps first: closing the store alone left their threads reading a closed store)
