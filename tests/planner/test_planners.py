"""plan() by name, its caches, and the planned-path JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from planner_maps import first_collision, scenario

from planner.costs import LinearFeatureCost, NetworkCost
from planner.planners import PLANNERS, cost_grid_for, features_for, plan, planned_path_json


class TinyNet:
    """Any object with predict(features) -> positive costs stands for the torch module."""

    def predict(self, f):
        return 0.02 + 0.5 * f[:, 1] + f[:, 2] + f[:, 3] + f[:, 4]


MODELS = {"rtirl": LinearFeatureCost([0.1, 0.3, 0.3, 0.2, 0.1]), "nn-rrt*": NetworkCost(TinyNet()),
          "gan-rrt*": TinyNet()}


@pytest.mark.parametrize("name", PLANNERS)
def test_every_planner_by_name(office, name):
    r = plan(office, name, cost_model=MODELS.get(name), seed=1, nodes=2000)
    assert r.ok and r.planner == name
    assert first_collision(office, r.path) is None


def test_learned_planners_need_a_model_and_path_length_planners_refuse_one(office):
    for name in ("rtirl", "nn-rrt*", "gan-rrt*"):
        with pytest.raises(ValueError, match="cost_model"):
            plan(office, name)
    with pytest.raises(TypeError, match="LinearFeatureCost"):
        plan(office, "rtirl", cost_model=TinyNet())
    with pytest.raises(ValueError, match="path length"):
        plan(office, "rrt*", cost_model=MODELS["rtirl"])
    with pytest.raises(ValueError, match="unknown planner"):
        plan(office, "prm")


def test_astar_plans_on_a_bare_network_as_the_learned_planners_take_one(office):
    """plan(..., "astar", cost_model=net) raised AttributeError for a network with predict() alone."""
    bare = plan(office, "astar", cost_model=TinyNet())
    wrapped = plan(office, "astar", cost_model=NetworkCost(TinyNet()))
    assert bare.ok and bare.cost == wrapped.cost and np.array_equal(bare.path, wrapped.path)
    assert bare.cost != plan(office, "astar").cost


@pytest.mark.parametrize("name", ["rrt", "rrt*", "astar"])
@pytest.mark.parametrize("bad", [np.nan, -1.0, 0.0, np.inf])
def test_a_cost_grid_that_is_not_positive_and_finite_is_refused_by_every_planner(open_room, name, bad):
    """A grid made or transformed outside cost_grid() reached the search unchecked: with NaN or
    negative costs RRT*'s rewiring made a node its own ancestor and never returned (no Ctrl-C
    reaches compiled code), A* returned a 200 m path of cost -199.8 in a 6 m room, or no path."""
    from planner.costs import CostGrid

    def spoil(grid):
        v = grid.values.copy()
        v[30:40, 50:60] = bad
        return CostGrid.from_values(v, grid.origin, grid.resolution)

    with pytest.raises(ValueError, match=r"cost grid: 100 cell costs are not positive and finite \(e\.g\. "):
        plan(open_room, name, seed=0, nodes=500, grid_transform=spoil)


def test_a_learned_cost_changes_the_path(office):
    plain = plan(office, "rrt*", seed=4, nodes=3000)
    social = plan(office, "gan-rrt*", cost_model=TinyNet(), seed=4, nodes=3000)
    # The network charges for the people's personal space: the social path
    # keeps more distance from them than the shortest one.
    peds = office.pedestrian_array[:, :2]

    def closest(path):
        pts = np.concatenate([np.linspace(a, b, 20) for a, b in zip(path[:-1], path[1:])])
        return np.hypot(pts[:, None, 0] - peds[None, :, 0], pts[:, None, 1] - peds[None, :, 1]).min()

    assert closest(social.path) > closest(plain.path)
    assert social.length > plain.length


def test_feature_and_fixed_cost_grids_are_cached_per_scenario_object(office):
    assert features_for(office) is features_for(office)
    model = MODELS["rtirl"]
    assert cost_grid_for(office, model) is cost_grid_for(office, LinearFeatureCost(model.weights))
    twin = scenario(office.map, office.start.xy, (10.0, 3.0), sid=office.id)  # same id, other scenario
    assert features_for(twin) is not features_for(office)
    assert not np.array_equal(features_for(twin).data[0], features_for(office).data[0])
    # A network is evaluated on every call: it is trained in place between calls.
    net = TinyNet()
    assert cost_grid_for(office, NetworkCost(net)) is not cost_grid_for(office, NetworkCost(net))


def test_a_process_keeps_the_grids_of_the_scenarios_used_last_only(office, monkeypatch):
    """Every scenario's grids were kept for good: a training on 1000 scenarios held 8 GB in its
    three processes (a QA pass). Past SCENARIOS_KEPT the least recently used go, and come back
    the same when asked for again."""
    import gc

    import planner.collision as collision
    import planner.planners as planners
    from planner.scenario_cache import ScenarioCache

    for name in ("_FEATURES", "_COST_GRIDS"):
        monkeypatch.setattr(planners, name, ScenarioCache(3))
    monkeypatch.setattr(collision, "_WORKSPACES", ScenarioCache(3))
    rooms = [scenario(office.map, office.start.xy, (14.5, 1.0 + 0.5 * k), sid=f"room{k}") for k in range(5)]
    first = plan(rooms[0], "rtirl", cost_model=MODELS["rtirl"], seed=0, nodes=500)
    kept = features_for(rooms[0])
    for room in rooms[1:3]:
        plan(room, "rtirl", cost_model=MODELS["rtirl"], seed=0, nodes=500)
    assert np.array_equal(first.path, plan(rooms[0], "rtirl", cost_model=MODELS["rtirl"], seed=0, nodes=500).path)
    # (planned again: now the last one used)
    for room in rooms[3:]:
        plan(room, "rtirl", cost_model=MODELS["rtirl"], seed=0, nodes=500)
    for cache in (planners._FEATURES, planners._COST_GRIDS, collision._WORKSPACES):
        assert len(cache) == 3 and rooms[0] in cache and rooms[1] not in cache and rooms[2] not in cache
    assert features_for(rooms[0]) is kept
    again = plan(rooms[1], "rtirl", cost_model=MODELS["rtirl"], seed=0, nodes=500)  # computed anew
    assert np.array_equal(again.path, plan(rooms[1], "rtirl", cost_model=MODELS["rtirl"], seed=0, nodes=500).path)
    del rooms[4], room
    gc.collect()
    assert len(planners._FEATURES) == 2  # and an entry goes with its scenario


def test_the_number_of_scenarios_kept_may_be_set_from_the_environment_and_a_bad_one_is_named():
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    code = "import planner.scenario_cache as c, planner.planners as p; print(c.SCENARIOS_KEPT, p._FEATURES.size)"
    for value, says in (("300", "300 300"), ("", "128 128")):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root,
                             env={**os.environ, "GANRRT_SCENARIOS_KEPT": value})
        assert out.returncode == 0 and out.stdout.split() == says.split(), out.stderr
    bad = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root,
                         env={**os.environ, "GANRRT_SCENARIOS_KEPT": "lots"})
    assert bad.returncode != 0 and "GANRRT_SCENARIOS_KEPT: a whole number of at least 1, not 'lots'" in bad.stderr


def test_planned_path_json_follows_the_format(office):
    r = plan(office, "rrt*", seed=3, nodes=1000)
    obj = json.loads(planned_path_json(r, office, "rrt*", None, 3, 1000))
    assert list(obj) == ["scenario", "planner", "model", "seed", "nodes", "time_s", "cost", "path"]
    assert obj["scenario"] == office.id and obj["nodes"] == 1000 and obj["model"] is None
    assert obj["path"][0] == [1.0, 1.0] and len(obj["path"]) == len(r.path)
    assert obj["cost"] == pytest.approx(r.cost, abs=1e-6)

    a = plan(office, "astar")
    astar_obj = json.loads(planned_path_json(a, office, "astar", None, 0, 5000))
    assert astar_obj["nodes"] is None and astar_obj["seed"] is None  # A* uses neither


def test_planned_path_json_without_a_path_carries_the_error(open_room):
    from planner_maps import grid_map

    occ = open_room.map.occupied.copy()
    occ[:, 60:63] = True
    closed = scenario(grid_map(occ), open_room.start.xy, open_room.goal.xy, sid="closed")
    r = plan(closed, "gan-rrt*", cost_model=TinyNet(), seed=0, nodes=500)
    obj = json.loads(planned_path_json(r, closed, "gan-rrt*", "gan-rtirl:3", 0, 500))
    assert obj["path"] == [] and obj["cost"] is None and "goal" in obj["error"]
    assert obj["model"] == "gan-rtirl:3"


CLOCK_PROBE = """
import sys
import time
import planner.astar as astar_mod
import planner.rrt as rrt_mod
from planner.planners import plan
from storage.formats import read_dataset
from storage.store import BUNDLED_DIR

seen = {}
real = time.perf_counter
kernels = {rrt_mod.__file__: rrt_mod._grow_tree, astar_mod.__file__: astar_mod._search}


def probe():
    # whether the calling planner's kernel was compiled when it first read the clock
    caller = sys._getframe(1).f_code.co_filename
    if caller in kernels:
        seen.setdefault(caller, bool(kernels[caller].signatures))
    return real()


time.perf_counter = probe  # the planners call time.perf_counter() at run time
scn = read_dataset(BUNDLED_DIR).scenarios["corridor_01_a"]
plan(scn, "rrt*", nodes=300, seed=1)
plan(scn, "astar")
print(seen[rrt_mod.__file__], seen[astar_mod.__file__])
"""


def test_the_first_plan_of_a_process_does_not_time_the_kernels_compilation():
    # time_s is planning time, excluding start-up (docs/formats.md): numba compiles the
    # kernels (or loads them from its cache, seconds) on their first call in a process,
    # so that call happens before the clock starts. A fresh process, so nothing is loaded yet.
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", CLOCK_PROBE], cwd=root, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True"]  # both kernels ready when their clocks started
