"""Wording shared by the pages and the command line (no viser here)."""

from __future__ import annotations

import time


def when(t: float | None) -> str:
    """The server's local time with its zone, as the command line and the store's messages write it
    (``2026-12-21 08:57 UTC``; the page wrote no zone, the terminal did). The sign-in log
    (``ganrrt researcher attempts``) keeps UTC to the second, its column says so."""
    return time.strftime("%Y-%m-%d %H:%M %Z", time.localtime(float(t))) if t else "-"


def tally(counts) -> str:
    """A Counter in words, its keys in order: ``3 synthetic, 1 teleop``."""
    return ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))


def count_of(n: int, noun: str, plural: str | None = None) -> str:
    """``1 demo``, ``2 demos``; ``plural`` where it is not noun + s (``people``)."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"


def number_hint(lowest: float, highest: float, hint: str | None = None, whole: bool = False) -> str:
    """A number field's hint with its bounds: the browser sets a value outside them to the nearer
    one as the field is left, and the pages said nowhere what they were (a QA pass typed 0, -5 and
    huge values and saw them change). ``whole``: a field of whole numbers (step 1), whose input
    drops a typed decimal point (viser's NumberInput, precision 0: "2.5" became 25)."""
    def shown(v):
        return f"{int(v):,}" if float(v).is_integer() else f"{v:g}"
    bounds = (f"{'A whole number from' if whole else 'From'} {shown(lowest)} to {shown(highest)}; "
              "a value outside becomes the nearer of the two.")
    return f"{hint.rstrip('.')}. {bounds}" if hint else bounds


def run_status(status: str, trained_now: bool) -> str:
    """The word for a training run's status, the same in the page's run list, its run details and
    ``ganrrt runs``: the stored status, except 'interrupted' for a run stored as training (queued,
    running, cancelling) that no live process trains (``trained_now`` False): killed (SIGTERM,
    kill -9, a crash), nothing set its status, and it resumes as an interrupted run does. The list
    said 'running' of such a run where the details said 'interrupted'."""
    from storage.store import ACTIVE_RUN_STATUSES

    return "interrupted" if status in ACTIVE_RUN_STATUSES and not trained_now else status


def stopped_early(run: dict) -> str | None:
    """Why a finished run trained fewer epochs than it was given, for the page's run details, ``ganrrt
    runs`` and ``ganrrt train``'s last line (None for any other run). Only the early stop ends a run
    before its last epoch (``Trainer.train``: the planned paths changed class in at most 2% of the
    plans for 3 epochs in a row, after 10; a cancel in the last epoch finishes every epoch), and its
    stored row says so: finished at an epoch below its epochs. A run that ended "finished: epoch 10
    of 25" said nothing of why."""
    if run.get("status") != "finished" or not run["epoch"] < run["epochs"]:
        return None
    return (f"stopped early at epoch {run['epoch']} of {run['epochs']}: the planned paths had stopped changing "
            "homotopy class (train every epoch with --no-early-stop, or Stop early unticked)")


def excluded_while_training(metrics: dict) -> str | None:
    """What a model's record says when demonstrations it learnt from were excluded while its run
    trained (``training.runner.register``; None: none were): for ``ganrrt train``, ``ganrrt
    models`` and the Retraining tab's result."""
    gone = metrics.get("excluded_while_training") or []
    if not gone:
        return None
    ids = ", ".join(str(i) for i in gone[:10]) + (f" and {len(gone) - 10} more" if len(gone) > 10 else "")
    return (f"{count_of(len(gone), 'demonstration')} it learnt from {'was' if len(gone) == 1 else 'were'} excluded "
            f"while it trained (id {ids}): train again to leave {'it' if len(gone) == 1 else 'them'} out")


def demos_learnt_from(m: dict) -> str:
    """A model's training demonstrations in a table cell: how many, and whose where not all of them
    (``36 (volunteer v07's)``, ``12 (teleop)``, ``40 (folder)``): a model learnt from one volunteer is
    also tested on that volunteer's test demos only, so its test columns beside the others' were
    not alike, and the tables did not say so (a QA pass)."""
    train = (m.get("params") or {}).get("train") or {}
    n = len(m.get("training_demos") or [])
    if train.get("data_dir"):
        whose = "folder"
    elif train.get("volunteer"):
        whose = f"volunteer {train['volunteer']}'s"
    elif train.get("source") not in (None, "all"):
        whose = str(train["source"])
    else:
        return str(n)
    return f"{n} ({whose})"
