"""The local process pool behind the executor seam (training/executor.py)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from training.executor import LocalPool


def test_workers_leave_ctrl_c_to_the_parent():
    # Ctrl-C in a terminal reaches every worker too; they ignore it (no tracebacks of
    # their own), the parent stops the run, and the parent's own handler is as before
    before = signal.getsignal(signal.SIGINT)
    with LocalPool([], workers=2) as pool:
        handlers = pool.map(signal.getsignal, [signal.SIGINT] * 4)
    assert handlers == [signal.SIG_IGN] * 4
    assert signal.getsignal(signal.SIGINT) is before



CHILD = """
import os, sys, time
sys.path.insert(0, {root!r})
from training.executor import LocalPool

def pid(_):
    time.sleep(0.2)
    return os.getpid()

if __name__ == "__main__":
    pool = LocalPool([], workers=2)
    print(" ".join(map(str, sorted(set(pool.map(pid, range(8)))))), flush=True)
    time.sleep(600)
"""


def running(pid: int) -> bool:
    """Alive and not a zombie (a container's init may never reap one)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def test_workers_exit_when_their_parent_is_killed(tmp_path):
    """kill -9 of a training leaves no planning workers behind (they had gone on
    planning its queued jobs, then idled for good, re-parented to init)."""
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(root=str(Path(__file__).resolve().parents[2])))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(w) for w in parent.stdout.readline().split()]
        assert len(workers) == 2 and all(running(w) for w in workers)
    finally:
        parent.kill()
        parent.wait(10)
    deadline = time.monotonic() + 10
    while any(running(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [w for w in workers if running(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, "workers outlived their killed parent"
