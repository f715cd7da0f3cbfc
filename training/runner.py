"""Training runs: create, execute with per-epoch checkpoints, resume, cancel,
and register the result in the model registry.

A run is a row in ``training_runs``. After every finished epoch its log and
a checkpoint of the whole trainer state are written in one transaction, so a
run killed at any point resumes from its last finished epoch and, because
every random choice is derived from (seed, epoch, scenario, run), continues
exactly as if it had never stopped. The same code runs under
``ganrrt train`` and in the background process the researcher page starts.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import torch

from planner.limits import MAX_EPOCHS, MAX_NODES, MAX_RUNS, MIN_TRAIN_NODES
from storage.formats import DatasetInvalid
from storage.store import StoreError
from training.budget import FINAL_EVAL_RUNS, MAX_SEED, RUN_DEFAULTS
from training.data import NoTrainingData, TrainingData
from training.evaluate import evaluate
from training.gan_rtirl import GanRtirlTrainer, discriminator_learned
from training.nn_rtirl import NnRtirlTrainer
from training.registry import PLANNER_FOR_KIND
from training.rtirl import RtirlTrainer
from training.trainer import TrainConfig

TRAINERS = {"rtirl": RtirlTrainer, "nn-rtirl": NnRtirlTrainer, "gan-rtirl": GanRtirlTrainer}


class RunError(RuntimeError):
    pass


class RunCancelled(RuntimeError):
    pass


class DataChanged(RunError):
    """A resume found other data than the run's epochs so far learnt from; the run stays resumable.
    ``reason``: why, without the run's number or the command line's hint (the page words its own)."""

    def __init__(self, run_id: int, source: str, method: str):
        self.reason = (f"the data it trains on, {source}, changed since its epochs so far learnt from it "
                       "(demonstrations or scenarios added, removed, excluded or edited)")
        super().__init__(f"run {run_id} cannot resume: {self.reason}; put the data back, or start a new run "
                         f"(`ganrrt train --method {method} ...`)")


def create_run(store, method: str, *, epochs: int = RUN_DEFAULTS["epochs"], seed: int = RUN_DEFAULTS["seed"],
               runs: int = RUN_DEFAULTS["runs"], nodes: int = RUN_DEFAULTS["nodes"],
               source: str = RUN_DEFAULTS["source"], volunteer: str | None = None, data_dir: str | None = None,
               patience: int | None = TrainConfig.patience, activate: bool = False, workers: int | None = None,
               margin: float = TrainConfig.margin, pretrain_epochs: int | None = None, pid: int | None = None) -> int:
    """A queued run (validated, its data checked); ``pid``: the process that
    will train it when it is this one (``ganrrt train``), so that the run
    counts as starting, not as abandoned, until it is claimed."""
    if method not in TRAINERS:
        raise RunError(f"--method: unknown method {method!r}; choose one of {', '.join(TRAINERS)}")
    # the command line's bounds (planner/limits.py), checked again here for the page and the API
    for name, value, lowest, highest in (("epochs", epochs, 1, MAX_EPOCHS), ("runs", runs, 1, MAX_RUNS),
                                         ("nodes", nodes, MIN_TRAIN_NODES, MAX_NODES), ("seed", seed, 0, MAX_SEED)):
        if not isinstance(value, int) or isinstance(value, bool) or value < lowest:
            raise RunError(f"--{name}: must be an integer of at least {lowest}, got {value!r}")
        if value > highest:
            raise RunError(f"--{name}: must be at most {highest}, got {value}")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise RunError(f"--workers: must be at least 1 (or left out: all cores), got {workers!r}")
    if not 0.0 <= margin < 1.0:
        raise RunError(f"--margin: must be at least 0 and below 1, got {margin:g}")
    if pretrain_epochs is not None:
        if method != "gan-rtirl":
            raise RunError(f"--pretrain-epochs: G's pre-training is GAN-RTIRL's, not {method}'s")
        if not isinstance(pretrain_epochs, int) or isinstance(pretrain_epochs, bool) or pretrain_epochs < 0:
            raise RunError(f"--pretrain-epochs: must be an integer of at least 0, got {pretrain_epochs!r}")
        if pretrain_epochs > MAX_EPOCHS:
            raise RunError(f"--pretrain-epochs: must be at most {MAX_EPOCHS}, got {pretrain_epochs}")
    if data_dir is not None:
        # as an absolute path: a resume from another working directory reads the same folder
        data_dir = str(Path(data_dir).expanduser().resolve())
    params = {"method": method, "epochs": epochs, "seed": seed, "runs": runs, "nodes": nodes, "source": source,
              "volunteer": volunteer, "data_dir": data_dir, "patience": patience, "activate": activate,
              "workers": workers, "margin": margin}
    if pretrain_epochs is not None:  # (left out: the trainer's default, the method's)
        params["pretrain_epochs"] = pretrain_epochs
    # fail before a run exists if there is nothing to learn from
    _load_data(store, params)
    return store.create_run(method, params, epochs, pid=pid)


def _load_data(store, params) -> TrainingData:
    source, volunteer = params.get("source", "all"), params.get("volunteer")
    if params.get("data_dir"):
        return TrainingData.from_folder(params["data_dir"], source=source, volunteer=volunteer)
    return TrainingData.from_store(store, source=source, volunteer=volunteer)


def _config(params) -> TrainConfig:
    return TrainConfig(epochs=int(params["epochs"]), runs=int(params["runs"]), nodes=int(params["nodes"]),
                       seed=int(params["seed"]), patience=params.get("patience"), workers=params.get("workers"),
                       # runs stored before the option existed planned on the plain cost
                       margin=float(params.get("margin", 0.0)))


def build_trainer(store, params, executor=None, data: TrainingData | None = None):
    """The run's trainer on ``data`` (None: read as ``params`` say)."""
    data = _load_data(store, params) if data is None else data
    options = {} if params.get("pretrain_epochs") is None else {"pretrain_gen_epochs": int(params["pretrain_epochs"])}
    return TRAINERS[params["method"]](data, _config(params), executor, **options), data


def check_resume(store, run: dict, params: dict | None = None) -> tuple[TrainingData, str, dict | None]:
    """The data a resume of ``run`` (a row with its checkpoint, ``Store.run``) trains on, read and
    checked as ``execute_run`` does before it trains, and the page before it starts a process:
    (the data, its digest, the checkpoint's trainer state or None). Raises ``DataChanged`` when
    the checkpoint's epochs learnt from other data, ``NoTrainingData`` or ``DatasetInvalid``
    when it cannot be read (moved, emptied, invalid). ``params``: the run's, with the resume's
    choices (default: the run's own)."""
    params = run["params"] if params is None else params
    data = _load_data(store, params)
    digest = data.fingerprint()
    state = None
    if run.get("checkpoint") is not None:
        state = pickle.loads(run["checkpoint"])
        # the data its epochs so far learnt from (checkpoints of before 2026-12-20: not checked)
        trained_on = state.pop("data_fingerprint", None)
        if trained_on is not None and digest != trained_on:
            raise DataChanged(run["id"], data.source, params["method"])
    return data, digest, state


RESUME_CHOICES = ("activate", "workers")
"""What a resume may choose anew: neither changes what is learnt (runs are identical on any
number of workers). Everything else is the run's own, fixed when it was created."""


def execute_run(store, run_id: int, *, progress=None, executor=None, started=None, **resume_choices) -> int:
    """Train (or resume) run ``run_id`` to the end and register its model.

    ``progress(record, trainer)`` is called after every epoch, ``started(run, data)`` once the
    run is this process's and its data read. Returns the new model's id. A run whose status
    becomes 'cancelling' stops after the epoch in progress (status 'cancelled', resumable). The
    run is claimed for this process before anything else (``Store.claim_run``): a second process
    resuming the same run is refused and never trains beside the first. ``resume_choices``:
    ``RESUME_CHOICES`` given anew (None: as the run was created). A resume on data other than its
    epochs so far learnt from is refused (``DataChanged``), the run left resumable.
    """
    bad = set(resume_choices) - set(RESUME_CHOICES)
    if bad:
        raise TypeError(f"execute_run: a resume cannot change {sorted(bad)}")
    # put back as it was if the resume is refused (an id past SQLite's 64 bits: the claim refuses it)
    before = store.run_progress(run_id) if 0 < int(run_id) < 2**63 else None
    try:
        previous = store.claim_run(run_id, os.getpid())  # also refuses a run that does not exist
    except StoreError as e:
        raise RunError(str(e)) from None
    run = store.run(run_id)  # read once it is ours: the checkpoint is the last one its owners wrote
    if previous == "cancelling":  # cancelled while still queued: never starts
        store.update_run(run_id, status="cancelled", pid=None)
        raise RunCancelled()
    params = {**run["params"], **{k: v for k, v in resume_choices.items() if v is not None}}
    torch.set_num_threads(1)  # planning workers use the other cores; keeps updates deterministic
    trainer = None
    try:
        data, digest, state = check_resume(store, run, params)
        trainer, _ = build_trainer(store, params, executor, data=data)
        if state is not None:
            trainer.load_state_dict(state)
        if started:
            started(run, data)

        def on_epoch(rec, tr):
            store.update_run(run_id, epoch=tr.epoch, log=tr.log,
                             checkpoint=pickle.dumps({**tr.state_dict(), "data_fingerprint": digest}))
            if progress:
                progress(rec, tr)
            if store.run(run_id)["status"] == "cancelling":
                raise RunCancelled()

        try:
            trainer.train(callback=on_epoch)
        except RunCancelled:
            if trainer.epoch < trainer.config.epochs:
                store.update_run(run_id, status="cancelled", pid=None)
                raise
            # cancelled in its last epoch: every epoch is trained, so the run
            # finishes as train() would have (a cancelled run with no epoch left
            # had no model, and its resume registered one without training)
            trainer.reselect()
        return register(store, run_id, trainer, data, params)
    except (DataChanged, DatasetInvalid, NoTrainingData) as e:
        # the data cannot be read as the run started on it (changed, moved, emptied): nothing was
        # trained, so the run stays resumable, and resumes once its data is back. A stopped run is
        # left as it was, its status and error (a refused resume had made a cancelled run
        # 'interrupted'); a queued or killed one is 'interrupted', with the reason.
        if previous in ("interrupted", "cancelled", "failed"):
            store.update_run(run_id, status=previous, pid=None, error=before["error"] if before else None)
        else:
            store.update_run(run_id, status="interrupted", pid=None, error=str(e))
        raise
    except (RunCancelled, KeyboardInterrupt):
        if store.run(run_id)["status"] == "running":
            store.update_run(run_id, status="interrupted", pid=None)
        raise
    except Exception as e:
        if _interrupted(e):  # Ctrl-C inside a compiled planner, serial: it comes out as a SystemError
            store.update_run(run_id, status="interrupted", pid=None)
            raise KeyboardInterrupt from e
        store.update_run(run_id, status="failed", error=f"{type(e).__name__}: {e}", pid=None)
        raise
    finally:
        if trainer is not None:
            trainer.close()


def _interrupted(e: BaseException) -> bool:
    """Whether ``e`` stands for a Ctrl-C: numba's compiled functions turn a KeyboardInterrupt
    raised on their return into ``SystemError: ... returned a result with an exception set``,
    with the interrupt as its cause."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def register(store, run_id: int, trainer, data: TrainingData, params: dict) -> int:
    """Store the model of the best training epoch, evaluated on the test split,
    and finish the run with it, in one transaction: killed before it commits,
    the run resumes from its last checkpoint and registers once; after, the run
    is finished (it had registered its model while still 'running', and a resume
    registered a second one)."""
    kind = trainer.kind
    best = trainer.best
    weights = best["weights"] if best and best.get("weights") else trainer.weights_bytes()
    rec = {"kind": kind, "params": trainer.model_params(), "weights": weights}
    from training.registry import cost_model_from_record

    model = cost_model_from_record(rec)
    metrics = {"best_epoch": best["epoch"] if best else trainer.epoch, "epochs": trainer.epoch,
               "train_homotopy": best["train_homotopy"] if best else None,
               "converged": bool(trainer.log and trainer.log[-1].get("converged"))}
    if kind == "gan-rtirl":
        metrics["discriminator_learned"] = discriminator_learned(trainer.log)
    if data.test:
        planner = PLANNER_FOR_KIND[kind]
        res = evaluate(data.test, data.demos, [planner], runs=FINAL_EVAL_RUNS, nodes=int(params["nodes"]),
                       seed=int(params["seed"]), models={planner: model}, executor=trainer.executor)
        row = res.table[planner]
        metrics.update({f"test_{k}": row[k][0] for k in ("homotopy_rate", "dissimilarity", "mean_separation",
                                                          "feature_difference")})
        metrics["test_homotopy_rate_std"] = row["homotopy_rate"][1]
        metrics["test_runs"] = FINAL_EVAL_RUNS
    if not params.get("data_dir"):
        # read once at the start, the data stays what the run learnt from: a demonstration a
        # researcher excluded meanwhile was learnt from unsaid (a QA pass); the model says so
        excluded = {d["id"] for d in store.demo_info() if d["excluded_at"] is not None}
        gone = sorted(int(r) for r in data.demo_refs if isinstance(r, int) and r in excluded)
        if gone:
            metrics["excluded_while_training"] = gone
    log = [{k: (v if not isinstance(v, (np.floating, np.integer)) else v.item()) for k, v in r.items()}
           for r in trainer.log]
    with store.atomic():  # the model, its activation and the run's end: a kill leaves all or none
        model_id, _version = store.save_model(kind, {**rec["params"], "train": params}, weights,
                                              list(data.demo_refs), log, metrics, run_id=run_id)
        if params.get("activate") or store.active_model(kind) is None:
            store.set_active_model(model_id)
        store.update_run(run_id, status="finished", model_id=model_id, pid=None)
    return model_id
