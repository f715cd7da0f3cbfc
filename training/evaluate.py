"""The paper's comparison: plan every scenario of a split with each planner,
several runs, and compare against every demonstration of the scenario.

Aggregation (the paper has one demonstration per scenario; we may have
several): for a planned path, each metric is averaged over the scenario's
demonstrations; a run's value is the mean over scenarios (F_fd as the
paper's 1/(5S) sum); the table gives the mean and the standard deviation
over runs. Planning is spread over all cores through the executor seam.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field

import numpy as np

from planner.collision import Workspace
from planner.costs import PathLength, path_cost
from planner.limits import DEFAULT_NODES
from planner.metrics import (
    dissimilarity,
    feature_abs_difference,
    feature_counts,
    resample,
    same_homotopy,
    social_metrics,
)
from planner.planners import PLANNERS, cost_grid_for, features_for, plan
from planner.scenario import Demonstration, Scenario
from training.executor import make_executor, worker_scenario

ALL_PLANNERS = PLANNERS  # the six, in the paper's order (planner.planners)
METRICS = ("homotopy_rate", "search_miss", "dissimilarity", "mean_separation", "feature_difference", "length",
           "min_ped_distance", "intimate_share", "personal_share", "time_s", "failures")
METRIC_LABELS = {
    "homotopy_rate": "homotopy rate",
    "search_miss": "search misses",
    "dissimilarity": "dissimilarity",
    "mean_separation": "mean separation (m)",
    "feature_difference": "F_fd",
    "length": "length (m)",
    "min_ped_distance": "min ped. dist (m)",
    "intimate_share": "intimate share",
    "personal_share": "personal share",
    "time_s": "plan time",
    "failures": "failed plans per run",
}
PERCENT_METRICS = ("homotopy_rate", "search_miss")
"""Shares of plans, shown in percent."""


@dataclass
class EvalPlanJob:
    """One plan of the comparison (a planner, a scenario, a run): a task of the executor."""

    scenario: str
    planner: str
    run: int
    seed: int
    nodes: int
    cost_model: object = None


def run_plan_job(job: EvalPlanJob) -> dict:
    """Executed in a worker: plan one scenario once."""
    scn = worker_scenario(job.scenario)
    res = plan(scn, job.planner, cost_model=job.cost_model, seed=job.seed, nodes=job.nodes)
    return {"path": res.path, "ok": res.ok, "time_s": res.time_s, "cost": res.cost, "error": res.error}


@dataclass
class EvalResult:
    params: dict
    table: dict[str, dict[str, tuple[float, float]]]
    """planner -> metric -> (mean over runs, std over runs)."""
    per_scenario: list[dict] = field(default_factory=list)
    """One row per (planner, scenario, run)."""
    paths: dict[tuple[str, str, int], np.ndarray] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"params": self.params,
                "table": {p: {m: list(v) for m, v in row.items()} for p, row in self.table.items()},
                "per_scenario": self.per_scenario}

    @classmethod
    def from_json(cls, data: dict) -> EvalResult:
        """What :meth:`to_json` stored (``Store.eval_runs``), without the paths: enough for the
        table and the bar charts."""
        return cls(params=dict(data["params"]),
                   table={p: {m: tuple(v) for m, v in row.items()} for p, row in data["table"].items()},
                   per_scenario=list(data.get("per_scenario", [])))


def seed_for(base: int, scenario: str, run: int) -> int:
    """A planning seed per (scenario, run), stable across processes (no hash())."""
    h = 2166136261
    for ch in f"{base}/{scenario}/{run}".encode():
        h = ((h ^ ch) * 16777619) & 0xFFFFFFFF
    return h


def evaluate(scenarios: list[Scenario], demos: dict[str, list[Demonstration]], planners=ALL_PLANNERS, *,
             runs: int = 5, nodes: int = DEFAULT_NODES, seed: int = 0, models: dict | None = None,
             workers: int | None = None, progress=None, executor=None) -> EvalResult:
    """Plan and score. ``models`` maps a learned planner to its cost model;
    ``progress(n)`` is called as plans finish. ``executor``: an open executor
    that holds these scenarios (a trainer's, say) to plan on instead of
    starting a pool of ``workers`` processes for this call."""
    models = models or {}
    scenarios = [s for s in scenarios if demos.get(s.id)]
    if not scenarios:
        raise ValueError("no scenario of the selection has a demonstration to compare against")
    for p in planners:
        if p not in ALL_PLANNERS:
            raise ValueError(f"--planners: unknown planner {p!r}; choose from {', '.join(ALL_PLANNERS)}")
        if p in ("rtirl", "nn-rrt*", "gan-rrt*") and p not in models:
            raise ValueError(f"planner {p!r} needs a trained model")
    jobs = [EvalPlanJob(s.id, p, r, seed_for(seed, s.id, r), nodes, models.get(p))
            for p in planners for s in scenarios for r in range(runs if p != "astar" else 1)]
    t0 = time.perf_counter()
    with contextlib.nullcontext(executor) if executor is not None else make_executor(scenarios, workers) as ex:
        results = ex.map(run_plan_job, jobs, progress=progress)
    wall = time.perf_counter() - t0

    # Scored a scenario at a time (the plans were made planner by planner): one scenario's feature
    # and cost grids are in memory at once, and each is made once (with every (planner, scenario)
    # grid kept to the end, and every feature grid, 1000 scenarios held 3.4 GB here; a QA pass).
    rows: list[dict] = [{} for _ in jobs]
    of_scenario: dict[str, list[int]] = {}
    for i, job in enumerate(jobs):
        of_scenario.setdefault(job.scenario, []).append(i)
    for scn in scenarios:
        ds = demos[scn.id]
        features = features_for(scn)
        demo_counts = [feature_counts(d.xy, features) for d in ds]
        feasible = [demo_feasible(scn, d.xy) for d in ds]
        grids = {}  # a network's grid is not cached by cost_grid_for
        for i in of_scenario.get(scn.id, ()):
            job, res = jobs[i], results[i]
            row = {"planner": job.planner, "scenario": job.scenario, "run": job.run, "ok": res["ok"],
                   "time_s": res["time_s"]}
            if not res["ok"]:
                row["error"] = res.get("error") or "no path"
            if res["ok"]:
                path = res["path"]
                fplan = feature_counts(path, features)
                dis = [dissimilarity(path, d.xy) for d in ds]
                soc = social_metrics(path, scn)
                same = [same_homotopy(path, d.xy, scn) for d in ds]
                if job.planner not in grids:
                    grids[job.planner] = cost_grid_for(scn, models.get(job.planner) or PathLength())
                row.update(
                    homotopy=float(np.mean(same)),
                    search_miss=search_misses(path, [d.xy for d in ds], same, feasible, grids[job.planner]),
                    dissimilarity=float(np.mean([x.dissimilarity for x in dis])),
                    mean_separation=float(np.mean([x.mean_separation for x in dis])),
                    feature_abs_diff=feature_abs_difference(fplan, demo_counts),
                    length=soc.length, min_ped_distance=soc.min_pedestrian_distance,
                    intimate_share=soc.intimate_share, personal_share=soc.personal_share,
                )
            rows[i] = row
    paths = {(job.planner, job.scenario, job.run): res["path"] for job, res in zip(jobs, results) if res["ok"]}

    table = {}
    for p in planners:
        per_run = []
        for r in range(runs if p != "astar" else 1):
            rr = [x for x in rows if x["planner"] == p and x["run"] == r]
            ok = [x for x in rr if x["ok"]]
            # a failed plan counts as a miss for the homotopy rate, and is left out of the distances
            vals = {
                "homotopy_rate": float(np.sum([x["homotopy"] for x in ok]) / len(rr)),
                "search_miss": float(np.sum([x["search_miss"] for x in ok]) / len(rr)),
                "dissimilarity": _mean(ok, "dissimilarity"),
                "mean_separation": _mean(ok, "mean_separation"),
                "feature_difference": float(np.sum([x["feature_abs_diff"] for x in ok]) / (5 * len(ok))) if ok else math.nan,
                "length": _mean(ok, "length"),
                "min_ped_distance": _mean([x for x in ok if math.isfinite(x["min_ped_distance"])], "min_ped_distance"),
                "intimate_share": _mean(ok, "intimate_share"),
                "personal_share": _mean(ok, "personal_share"),
                "time_s": float(np.median([x["time_s"] for x in rr])),
                "failures": float(len(rr) - len(ok)),
            }
            per_run.append(vals)
        table[p] = {m: _over_runs([v[m] for v in per_run]) for m in METRICS}
    params = {"planners": list(planners), "runs": runs, "nodes": nodes, "seed": seed,
              "scenarios": [s.id for s in scenarios], "wall_s": wall,
              "demos": sum(len(demos[s.id]) for s in scenarios)}
    return EvalResult(params, table, rows, paths)


def demo_feasible(scn: Scenario, demo_xy) -> bool:
    """Whether the planner could have planned the demonstration itself: every
    0.1 m step of it in the planner's free space (volunteers may drive closer
    to people and walls than the planner may plan)."""
    ws = Workspace.of(scn)
    pts = resample(demo_xy)
    return all(ws.segment_free(a, b) for a, b in zip(pts[:-1], pts[1:]))


def search_misses(path, demo_paths, same, feasible, grid) -> float:
    """Which misses are the search's fault rather than the cost's.

    A plan that is not in a demonstration's homotopy class misses it either
    because its cost prefers the other class (the demonstration costs more
    under the planner's own cost: a *cost miss*, better search would not
    help) or because the search stopped short (the demonstration, feasible
    for the planner, costs less than what it returned: a *search miss*, more
    nodes would help). Returns the share of the scenario's demonstrations
    missed for the second reason; the homotopy rate plus the search misses
    plus the cost misses is one.
    """
    c_plan = path_cost(grid, path)
    missed = [path_cost(grid, d) < c_plan for d, hit, ok in zip(demo_paths, same, feasible) if not hit and ok]
    return float(sum(missed)) / len(demo_paths)


def _mean(rows, key) -> float:
    return float(np.mean([x[key] for x in rows])) if rows else math.nan


def _over_runs(values) -> tuple[float, float]:
    """Mean and spread over planning runs. A run whose every plan failed has no distances (NaN):
    it counts as misses in the homotopy rate and is left out here, as failed plans are within
    a run; with one scenario, a single failure made the whole column NaN."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std()) if len(v) > 1 else 0.0
