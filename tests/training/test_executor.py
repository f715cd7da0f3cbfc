"""The local process pool behind the executor seam (training/executor.py)."""

import signal

from training.executor import LocalPool


def test_workers_leave_ctrl_c_to_the_parent():
    # Ctrl-C in a terminal reaches every worker too; they ignore it (no tracebacks of
    # their own), the parent stops the run, and the parent's own handler is as before
    before = signal.getsignal(signal.SIGINT)
    with LocalPool([], workers=2) as pool:
        handlers = pool.map(signal.getsignal, [signal.SIGINT] * 4)
    assert handlers == [signal.SIG_IGN] * 4
    assert signal.getsignal(signal.SIGINT) is before
