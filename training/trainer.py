"""The loop every RTIRL-family trainer shares.

One epoch, as explicit, logged steps:

1. ``plan_batch``: plan every training scenario R times with the current
   cost (and every test scenario once, for the log), in parallel through
   the executor seam. Planning seeds depend on (seed, scenario, run) only,
   not on the epoch, so a path changes between epochs only because the cost
   changed: that is what the convergence test measures.
2. ``collect_nodes``: the 0.1 m samples of planned paths with their
   features (demonstration nodes are collected once, at start).
3. ``update``: the method's own step (RTIRL weights, the NN signal, or
   the GAN's discriminator then generator).
4. log: losses, train/test homotopy rate and F_fd of the plans of this
   epoch, how many planned paths changed class since the last epoch, and
   where the time went (planning, feature collection, updates).

Subclasses define ``cost_model()`` (what the planner plans with),
``update(batch)``, ``state_dict()`` / ``load_state_dict()`` and ``kind``.
Everything is deterministic for a seed: planning seeds are derived, torch
is seeded per epoch, and the executor returns results in job order.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planner.features import feature_params_dict
from planner.metrics import feature_abs_difference, feature_counts, homotopy_signature, same_homotopy
from planner.planners import features_for, plan
from training.budget import EARLY_STOP_PATIENCE, TRAIN_NODES
from training.data import TrainingData, node_weights, path_nodes
from training.evaluate import seed_for
from training.executor import Executor, make_executor, worker_scenario
from training.margin import augment, demo_distance


class NoPlannedNodes(RuntimeError):
    """An epoch in which no plan reached its goal: the budget is too small for the maps."""


@dataclass
class TrainConfig:
    epochs: int = 30
    runs: int = 3
    """R: plans per training scenario per epoch."""
    nodes: int = TRAIN_NODES
    seed: int = 0
    min_epochs: int = 10
    patience: int | None = EARLY_STOP_PATIENCE
    """Stop after this many epochs in a row with at most ``stable_change`` of the
    planned paths changing class; None trains every epoch."""
    stable_change: float = 0.02
    workers: int | None = None
    margin: float = 0.0
    """Loss-augmented planning of the training scenarios (``training/margin.py``):
    cells away from the demonstrations cost up to this share less; 0 plans on the plain cost."""
    margin_reach: float = 0.5
    """Distance (m) from the demonstrations at which the discount is whole."""
    reselect: int = 0
    """At the end, re-plan the training split this many times more (fresh planning
    seeds, the same for every candidate) with each of the ``RESELECT_CANDIDATES``
    best epochs and register the best of them; 0 registers the best epoch as logged.
    The logged rate is the maximum over many noisy epochs, so it favours lucky ones."""


RESELECT_CANDIDATES = 3


@dataclass
class TrainPlanJob:
    """One scenario's plans of a training epoch (one seed a plan): a task of the executor."""

    scenario: str
    planner: str
    seeds: list
    nodes: int
    cost_model: object
    demos: tuple = ()
    """The scenario's demonstration paths, when its plans are loss-augmented."""
    margin: float = 0.0
    margin_reach: float = 0.5


def run_train_job(job: TrainPlanJob) -> dict:
    """Executed in a worker: plan one scenario for every seed, return paths,
    their nodes (features at 0.1 m samples) and feature counts."""
    scn = worker_scenario(job.scenario)
    fg = features_for(scn)
    transform = None
    if job.margin > 0:
        distance = demo_distance(scn, job.demos)
        transform = lambda grid: augment(grid, distance, job.margin, job.margin_reach)  # noqa: E731
    out = []
    for seed in job.seeds:
        t0 = time.perf_counter()
        res = plan(scn, job.planner, cost_model=job.cost_model, seed=seed, nodes=job.nodes, grid_transform=transform)
        t_plan = time.perf_counter() - t0
        t1 = time.perf_counter()
        if res.ok:
            nodes = path_nodes(res.path, scn)
            counts = feature_counts(res.path, fg)
        else:
            nodes, counts = np.zeros((0, 5), np.float32), None
        out.append({"path": res.path, "ok": res.ok, "nodes": nodes, "counts": counts,
                    "t_plan": t_plan, "t_collect": time.perf_counter() - t1})
    return {"scenario": job.scenario, "plans": out}


@dataclass
class PlanBatch:
    epoch: int
    train: dict[str, list[dict]]
    test: dict[str, list[dict]]
    t_plan: float = 0.0
    t_collect: float = 0.0
    wall: float = 0.0


class IrlTrainer:
    """Base class: planning, node collection, metrics, the epoch loop."""

    kind = "base"
    planner = "rrt*"

    def __init__(self, data: TrainingData, config: TrainConfig | None = None, executor: Executor | None = None):
        self.data = data
        self.config = config or TrainConfig()
        self._executor = executor
        self._own_executor = executor is None
        self.epoch = 0
        self.log: list[dict] = []
        self._signatures: dict[tuple[str, int], np.ndarray] = {}
        self.best: dict | None = None
        self.candidates: list[dict] = []
        """The best epochs by logged training homotopy (at most RESELECT_CANDIDATES), for ``reselect``."""
        t0 = time.perf_counter()
        self.demo_nodes, self.demo_weights = self._collect_demo_nodes()
        self.demo_counts = {s.id: [feature_counts(d.xy, features_for(s)) for d in data.demos[s.id]]
                            for s in data.scenarios}
        self.t_demo_collect = time.perf_counter() - t0

    # ----------------------------------------------------------------- seam

    @property
    def executor(self) -> Executor:
        if self._executor is None:
            self._executor = make_executor(self.data.scenarios, self.config.workers)
        return self._executor

    def close(self) -> None:
        if self._own_executor and self._executor is not None:
            self._executor.close()
            self._executor = None

    # ----------------------------------------------------------------- what subclasses provide

    def cost_model(self):
        raise NotImplementedError

    def update(self, batch: PlanBatch) -> dict:
        raise NotImplementedError

    def state_dict(self) -> dict:
        return {"epoch": self.epoch, "log": self.log, "signatures": {f"{k[0]}|{k[1]}": v.tolist()
                                                                    for k, v in self._signatures.items()},
                "best": self.best, "candidates": self.candidates}

    def load_state_dict(self, state: dict) -> None:
        self.epoch = int(state["epoch"])
        self.log = list(state["log"])
        self._signatures = {(k.split("|")[0], int(k.split("|")[1])): np.array(v)
                            for k, v in state["signatures"].items()}
        self.best = state.get("best")
        self.candidates = list(state.get("candidates", []))

    def model_params(self) -> dict:
        """What the registry stores besides the weights: at least the feature
        definitions the model was trained on (checked when it is loaded)."""
        return {"feature_params": feature_params_dict()}

    def weights_bytes(self) -> bytes:
        raise NotImplementedError

    # ----------------------------------------------------------------- steps

    def _collect_demo_nodes(self):
        nodes, weights = [], []
        for s in self.data.train:
            ds = self.data.demos[s.id]
            per = [path_nodes(d.xy, s) for d in ds]
            nodes.extend(per)
            # each scenario weighs the same, however many demos it has
            weights.append(node_weights(per, 1.0 / len(ds)))
        return np.concatenate(nodes).astype(np.float32), np.concatenate(weights)

    def plan_batch(self) -> PlanBatch:
        """Plan every training scenario R times and every test scenario once."""
        model = self.cost_model()
        cfg = self.config
        jobs = [TrainPlanJob(s.id, self.planner, [seed_for(cfg.seed, s.id, r) for r in range(cfg.runs)], cfg.nodes, model,
                        demos=tuple(d.xy for d in self.data.demos[s.id]) if cfg.margin > 0 else (),
                        margin=cfg.margin, margin_reach=cfg.margin_reach)
                for s in self.data.train]
        jobs += [TrainPlanJob(s.id, self.planner, [seed_for(cfg.seed, s.id, 0)], cfg.nodes, model) for s in self.data.test]
        t0 = time.perf_counter()
        results = self.executor.map(run_train_job, jobs)
        wall = time.perf_counter() - t0
        n_train = len(self.data.train)
        batch = PlanBatch(self.epoch, {r["scenario"]: r["plans"] for r in results[:n_train]},
                          {r["scenario"]: r["plans"] for r in results[n_train:]}, wall=wall)
        batch.t_plan = sum(p["t_plan"] for r in results for p in r["plans"])
        batch.t_collect = sum(p["t_collect"] for r in results for p in r["plans"])
        return batch

    def collect_nodes(self, batch: PlanBatch):
        """Planned nodes ``(K, 5)``, their weights and scenario index (training split)."""
        nodes, weights, index = [], [], []
        for k, s in enumerate(self.data.train):
            plans = [p for p in batch.train[s.id] if p["ok"] and len(p["nodes"])]
            if not plans:
                continue
            per = [p["nodes"] for p in plans]
            nodes.extend(per)
            weights.append(node_weights(per, 1.0 / len(plans)))
            index.append(np.full(sum(len(n) for n in per), k))
        if not nodes:
            raise self.no_planned_nodes()
        return np.concatenate(nodes).astype(np.float32), np.concatenate(weights), np.concatenate(index)

    def no_planned_nodes(self) -> NoPlannedNodes:
        return NoPlannedNodes(f"every plan of epoch {self.epoch + 1} failed to reach its goal with "
                              f"{self.config.nodes} RRT* nodes, so there is nothing to learn from; "
                              "give more --nodes (in a new run: a run keeps its budget)")

    def mean_counts(self, batch: PlanBatch) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per training scenario with a plan that reached its goal: (mean demo feature counts,
        mean planned feature counts). Raises ``NoPlannedNodes`` when no plan did."""
        out = {}
        for s in self.data.train:
            ok = [p["counts"] for p in batch.train[s.id] if p["ok"]]
            if ok:
                out[s.id] = (np.mean(self.demo_counts[s.id], axis=0), np.mean(ok, axis=0))
        if not out:  # RTIRL's step would be the mean of nothing: NaN weights, registered as a model
            raise self.no_planned_nodes()
        return out

    # ----------------------------------------------------------------- metrics

    def plan_homotopy(self, plan: dict, scn) -> float:
        """Share of ``scn``'s demonstrations whose homotopy class the planned path is in (0 if planning failed)."""
        if not plan["ok"]:
            return 0.0
        return float(np.mean([same_homotopy(plan["path"], d.xy, scn) for d in self.data.demos[scn.id]]))

    def batch_metrics(self, batch: PlanBatch) -> dict:
        out = {}
        for split, scenarios, plans in (("train", self.data.train, batch.train), ("test", self.data.test, batch.test)):
            if not scenarios:
                continue
            hom, fd, fails = [], [], 0
            for s in scenarios:
                for p in plans[s.id]:
                    if not p["ok"]:
                        fails += 1
                        hom.append(0.0)
                        continue
                    hom.append(self.plan_homotopy(p, s))
                    fd.append(feature_abs_difference(p["counts"], self.demo_counts[s.id]) / 5)
            out[f"{split}_homotopy"] = float(np.mean(hom))
            out[f"{split}_fd"] = float(np.mean(fd)) if fd else math.nan
            out[f"{split}_failures"] = fails
        # how many training plans changed homotopy class since the last epoch
        changed, total = 0, 0
        for s in self.data.train:
            for r, p in enumerate(batch.train[s.id]):
                if not p["ok"]:
                    continue
                sig = homotopy_signature(p["path"], s)
                prev = self._signatures.get((s.id, r))
                if prev is not None:
                    total += 1
                    changed += int(not np.array_equal(prev, sig))
                self._signatures[(s.id, r)] = sig
        out["class_change"] = changed / total if total else math.nan
        return out

    # ----------------------------------------------------------------- loop

    def train_epoch(self) -> dict:
        """One epoch: plan, collect, update; returns (and logs) its record."""
        t0 = time.perf_counter()
        batch = self.plan_batch()
        metrics = self.batch_metrics(batch)
        planned_with = self.weights_bytes()
        t1 = time.perf_counter()
        stats = self.update(batch)
        t_update = time.perf_counter() - t1
        rec = {"epoch": self.epoch + 1, **metrics, **stats,
               "t_plan_cpu": batch.t_plan, "t_collect_cpu": batch.t_collect, "t_plan_wall": batch.wall,
               "t_update": t_update, "t_epoch": time.perf_counter() - t0, "at": time.time()}
        self.epoch += 1
        self.log.append(rec)
        # the model that planned this epoch's paths is the one before the update;
        # keep the weights of the best one on the TRAINING split (never the test split)
        if self.best is None or metrics["train_homotopy"] > self.best["train_homotopy"]:
            self.best = {"epoch": rec["epoch"], "train_homotopy": metrics["train_homotopy"],
                         "weights": planned_with}
        if self.config.reselect > 0:
            # the earlier epoch first among equals, as for ``best``
            self.candidates.append({"epoch": rec["epoch"], "train_homotopy": metrics["train_homotopy"],
                                    "weights": planned_with})
            self.candidates.sort(key=lambda c: (-c["train_homotopy"], c["epoch"]))
            del self.candidates[RESELECT_CANDIDATES:]
        return rec

    def reselect(self) -> dict | None:
        """Re-plan the training split with every candidate on the same fresh seeds; make the best ``best``.

        Returns what was measured (also added to the last log record), or None
        when there is nothing to choose between.
        """
        cfg = self.config
        if cfg.reselect <= 0 or len(self.candidates) < 2:
            return None
        from training.registry import cost_model_from_record

        t0 = time.perf_counter()
        seeds = {s.id: [seed_for(cfg.seed, s.id, cfg.runs + r) for r in range(cfg.reselect)] for s in self.data.train}
        scores = []
        for cand in self.candidates:
            model = cost_model_from_record({"kind": self.kind, "weights": cand["weights"],
                                            "params": self.model_params()})
            jobs = [TrainPlanJob(s.id, self.planner, seeds[s.id], cfg.nodes, model) for s in self.data.train]
            results = {r["scenario"]: r["plans"] for r in self.executor.map(run_train_job, jobs)}
            scores.append(float(np.mean([self.plan_homotopy(p, s) for s in self.data.train for p in results[s.id]])))
        k = max(range(len(scores)), key=lambda i: (scores[i], self.candidates[i]["train_homotopy"], -i))
        chosen = self.candidates[k]
        self.best = {**chosen, "reselect_homotopy": scores[k]}
        out = {"reselect/epochs": [c["epoch"] for c in self.candidates], "reselect/homotopy": scores,
               "reselect/chosen": chosen["epoch"], "t_reselect": time.perf_counter() - t0}
        if self.log:
            self.log[-1].update(out)
        return out

    def converged(self) -> bool:
        cfg = self.config
        if cfg.patience is None or self.epoch < cfg.min_epochs:
            return False
        recent = [r["class_change"] for r in self.log[-cfg.patience:]]
        return len(recent) == cfg.patience and all(c <= cfg.stable_change for c in recent)

    def train(self, epochs: int | None = None, callback=None) -> list[dict]:
        """Train until ``epochs`` (default config.epochs) or convergence.

        ``callback(record, trainer)`` runs after every epoch (checkpoints,
        progress bars).
        """
        total = epochs if epochs is not None else self.config.epochs
        while self.epoch < total:
            rec = self.train_epoch()
            if callback:
                callback(rec, self)
            if self.converged():
                self.log[-1]["converged"] = True
                break
        self.reselect()
        return self.log
