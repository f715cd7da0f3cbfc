"""One entry point for every planner, selected by name.

==========  ===========================================================
rrt         RRT on path length, stops at the first path (paper's baseline)
astar       A* on the 8-connected grid, unit cost (paper's Fig. 1 baseline)
rrt*        RRT* on path length
rtirl       RRT* on a :class:`LinearFeatureCost` (RTIRL's learned weights)
nn-rrt*     RRT* on a network cost (NN-RRT*)
gan-rrt*    RRT* on the GAN generator's cost (GAN-RRT*)
==========  ===========================================================

Training plans the same scenarios thousands of times, so the feature grid
of a scenario is computed once and kept for as long as the scenario object
lives, and the cost grid of a fixed model (path length, a linear weight
vector) is kept too. A network's cost grid is evaluated on every call,
because the network object is trained in place between calls and a cache
keyed by it would hand out stale costs.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from planner.astar import astar
from planner.costs import CostGrid, CostModel, LinearFeatureCost, NetworkCost, PathLength, cost_grid
from planner.features import FeatureGrid, compute_features
from planner.limits import DEFAULT_NODES, MAX_NODES
from planner.result import PlanResult
from planner.rrt import DEFAULT_RRT_PARAMS, RRTParams, rrt, rrt_star
from planner.scenario import Scenario
from planner.scenario_cache import ScenarioCache

PLANNERS = ("rrt", "astar", "rrt*", "rtirl", "nn-rrt*", "gan-rrt*")
LEARNED_PLANNERS = ("rtirl", "nn-rrt*", "gan-rrt*")

_FEATURES: ScenarioCache[Scenario, FeatureGrid] = ScenarioCache()
_COST_GRIDS: ScenarioCache[Scenario, dict] = ScenarioCache()
_MAX_GRIDS_PER_SCENARIO = 2
"""Fixed-model cost grids kept per scenario: path length and the latest weight vector (RTIRL
changes its weights every epoch, and an evaluation or the Compare tab plans with one; the
four kept before held 2 MB a scenario of grids no plan would read again)."""


def features_for(scenario: Scenario) -> FeatureGrid:
    """The scenario's feature grid, computed on first use.

    The cache is keyed by the scenario object itself (Scenario compares by
    identity), so two different scenarios sharing an id never share grids
    and an entry disappears with its scenario, or when ``SCENARIOS_KEPT``
    others were used since (``planner.scenario_cache``).
    """
    return _FEATURES.get_or_make(scenario, lambda: compute_features(scenario))


def cost_grid_for(scenario: Scenario, model: CostModel, features: FeatureGrid | None = None) -> CostGrid:
    """``cost_grid(model, features)``, cached for models whose costs cannot change."""
    fg = features if features is not None else features_for(scenario)
    if isinstance(model, PathLength):
        key = ("path-length",)
    elif isinstance(model, LinearFeatureCost):
        key = ("linear", model.weights.tobytes(), model.floor)
    else:
        return cost_grid(model, fg)
    per_scenario = _COST_GRIDS.get_or_make(scenario, dict)
    entry = per_scenario.get(key)
    if entry is not None and entry[0] is fg:
        return entry[1]
    grid = cost_grid(model, fg)
    per_scenario[key] = (fg, grid)
    while len(per_scenario) > _MAX_GRIDS_PER_SCENARIO:
        oldest = next(k for k in per_scenario if k != ("path-length",))
        del per_scenario[oldest]
    return grid


def _learned_model(planner_name: str, cost_model) -> CostModel:
    if cost_model is None:
        raise ValueError(f"planner {planner_name!r} plans on a learned cost: pass cost_model= "
                         f"(a LinearFeatureCost for 'rtirl', a NetworkCost for 'nn-rrt*' / 'gan-rrt*')")
    if planner_name == "rtirl":
        if not isinstance(cost_model, LinearFeatureCost):
            raise TypeError(f"planner 'rtirl' needs a LinearFeatureCost, got {type(cost_model).__name__}")
        return cost_model
    return _as_cost_model(cost_model)


def _as_cost_model(cost_model) -> CostModel:
    if not isinstance(cost_model, CostModel) and callable(getattr(cost_model, "predict", None)):
        return NetworkCost(cost_model)  # a bare network: predict(features) -> costs
    if not isinstance(cost_model, CostModel):
        raise TypeError(f"cost_model: needs state_cost(features) or predict(features), got {type(cost_model).__name__}")
    return cost_model


def plan(scenario: Scenario, planner_name: str, *, cost_model=None, seed=0, nodes: int = DEFAULT_NODES,
         features: FeatureGrid | None = None, params: RRTParams = DEFAULT_RRT_PARAMS,
         grid_transform=None) -> PlanResult:
    """Plan ``scenario`` with the planner named ``planner_name`` (see :data:`PLANNERS`).

    ``seed`` (an int or a numpy Generator) makes the RRT family reproducible;
    ``nodes`` is their tree-node budget. A* ignores both; it plans on path
    length, or on ``cost_model`` when one is given. ``features``
    overrides the cached feature grid (it must belong to this scenario).
    ``grid_transform(grid) -> grid``, if given, changes the cost grid before
    the search (training's loss-augmented planning, ``training/margin.py``);
    the planner never knows why.
    Raises ``ValueError`` naming the field for a bad start or goal; "no path"
    comes back as ``result.status == "no_path"``.
    """
    name = planner_name.lower()
    if name not in PLANNERS:
        raise ValueError(f"planner_name: unknown planner {planner_name!r}; choose one of {', '.join(PLANNERS)}")
    if name != "astar" and not 2 <= int(nodes) <= MAX_NODES:
        raise ValueError(f"nodes: {nodes} is outside 2 to {MAX_NODES} (the tree's memory is allocated up front)")
    if name in LEARNED_PLANNERS:
        model = _learned_model(name, cost_model)
    elif name == "astar":
        model = PathLength() if cost_model is None else _as_cost_model(cost_model)  # a bare network as for the others
    else:
        if cost_model is not None and not isinstance(cost_model, PathLength):
            raise ValueError(f"planner {name!r} plans on path length; for a learned cost use "
                             f"{', '.join(LEARNED_PLANNERS)}")
        model = PathLength()

    grid = cost_grid_for(scenario, model, features)
    if grid_transform is not None:
        grid = grid_transform(grid)
    if name == "astar":
        result = astar(scenario, grid, connectivity=8)
    elif name == "rrt":
        result = rrt(scenario, grid, nodes=nodes, seed=seed, params=params)
    else:
        result = rrt_star(scenario, grid, nodes=nodes, seed=seed, params=params)
    return dataclasses.replace(result, planner=name)


def planned_path_obj(result: PlanResult, scenario: Scenario, planner: str, model_ref: str | None,
                     seed: int | None, nodes: int | None) -> dict:
    """The planned-path object of ``docs/formats.md`` (``seed`` and ``nodes`` are null for A*, which
    uses neither: a seed there read as one that mattered)."""
    obj = {
        "scenario": scenario.id,
        "planner": planner,
        "model": model_ref,
        "seed": None if planner == "astar" or seed is None else int(seed),
        "nodes": None if planner == "astar" or nodes is None else int(nodes),
        "time_s": round(float(result.time_s), 6),
        "cost": round(float(result.cost), 6) if math.isfinite(result.cost) else None,
        "path": [[round(float(x), 4), round(float(y), 4)] for x, y in np.asarray(result.path).reshape(-1, 2)]
        if result.ok else [],
    }
    if not result.ok:
        obj["error"] = result.error or "no path found"
    if result.warning:
        obj["warning"] = result.warning  # the tree stopped short of "nodes": say so in the file too
    return obj


def planned_path_json(result: PlanResult, scenario: Scenario, planner: str, model_ref: str | None,
                      seed: int | None, nodes: int | None) -> str:
    """The planned-path JSON text, one path point per line."""
    obj = planned_path_obj(result, scenario, planner, model_ref, seed, nodes)
    lines = []
    for key, value in obj.items():
        if key == "path" and value:
            rows = ",\n    ".join(json.dumps(p) for p in value)
            lines.append(f'  "path": [\n    {rows}\n  ]')
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value)}")
    return "{\n" + ",\n".join(lines) + "\n}\n"
