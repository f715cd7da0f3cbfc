"""Benchmark: this project's RRT* against OMPL's RRT* on the static scenarios.

    python bench/planner.py [--scenarios N] [--budgets 1000,5000,20000] [--seeds K]

Everything runs in this one process and run, on the same scenarios, with the
same steer distance (0.25 m), goal bias (0.05) and goal tolerance:

* ours: ``planner.rrt.rrt_star`` on a cost grid (numba kernel, warmed up
  first so JIT compilation and cache loading are not timed);
* OMPL 2.0.1 ``og.RRTstar`` with fixed-radius neighbours (``setKNearest(False)``)
  and with its k-nearest default. Its validity checker is a Python callable
  reading the scenario's planning-free grid (robot-inflated free space minus
  pedestrian discs) at one-cell motion resolution.

Two objectives: (a) path length (OMPL's C++ PathLengthOptimizationObjective)
and (b) a learned-like cost: a LinearFeatureCost with fixed weights stands in
for a trained network; both planners read the same cost grid, OMPL through an
``ob.OptimizationObjective`` subclass whose ``motionCost``/``stateCost`` are
Python callbacks (what a user would write; they call the same compiled
trapezoid rule we use, so the callback itself is as fast as it can be).

Budgets: ours counts tree nodes. OMPL's loop can only be stopped by a
termination condition, which sees iterations, not nodes, so OMPL gets as many
iterations (samples) as ours needed to reach its node budget on the same
plan; both sample the same distribution, so the trees come out about the
same size (the table shows each planner's own node count).

Every final path, OMPL's included, is scored with ``planner.costs.path_cost``
(composite trapezoid at one-cell steps) on the same grid, against the
16-connected A* optimum on that grid. OMPL's path ends within the goal
tolerance; like ours it is joined to the exact goal when that segment is free,
so both are scored start-to-goal like the A* reference.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

# This file is called planner.py: drop its own folder from sys.path so that
# ``import planner`` finds the project package, not this script.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

import numpy as np  # noqa: E402
from ompl import base as ob  # noqa: E402
from ompl import geometric as og  # noqa: E402
from ompl import util as ou  # noqa: E402

from planner.astar import astar  # noqa: E402
from planner.collision import Workspace  # noqa: E402
from planner.costs import LinearFeatureCost, PathLength, bilinear, cost_grid, path_cost, segment_cost  # noqa: E402
from planner.features import compute_features  # noqa: E402
from planner.rrt import DEFAULT_RRT_PARAMS, RRTParams, rrt_star  # noqa: E402

LEARNED_LIKE_WEIGHTS = (0.15, 0.25, 0.3, 0.15, 0.15)
LEARNED_LIKE_FLOOR = 0.01
"""The benchmark's own objective, as the README's table measured it (the trained models' floor is 0.05)."""
"""goal, obstacle, front, back, right: a cost that keeps off walls and people
the way a trained model does, fixed so that runs are comparable."""
DEFAULT_DATASET = _HERE.parent / "static_scenarios"
TARGET_BUDGET = 5000


# ------------------------------------------------------------------------- OMPL


class GridCostObjective(ob.OptimizationObjective):
    """An OMPL objective reading a cost grid through Python callbacks."""

    def __init__(self, si, grid):
        super().__init__(si)
        self.grid = grid
        self._args = (grid.values, grid.origin[0], grid.origin[1], grid.resolution)

    def stateCost(self, s):
        return ob.Cost(bilinear(*self._args, s[0], s[1]))

    def motionCost(self, s1, s2):
        values, ox, oy, res = self._args
        return ob.Cost(segment_cost(values, ox, oy, res, s1[0], s1[1], s2[0], s2[1], res))


class OmplProblem:
    """One scenario as an OMPL space, validity checker and start/goal."""

    def __init__(self, scn, ws: Workspace):
        m = scn.map
        self.space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        xmin, ymin, xmax, ymax = ws.bounds
        bounds.setLow(0, xmin)
        bounds.setHigh(0, xmax)
        bounds.setLow(1, ymin)
        bounds.setHigh(1, ymax)
        self.space.setBounds(bounds)
        self.si = ob.SpaceInformation(self.space)
        free = bytes(np.ascontiguousarray(scn.planning_free, dtype=np.uint8).ravel())
        w, h = m.width, m.height
        ox, oy, inv = m.origin[0], m.origin[1], 1.0 / m.resolution

        def is_valid(s):
            ix = min(int((s[0] - ox) * inv), w - 1)
            iy = min(int((s[1] - oy) * inv), h - 1)
            return free[iy * w + ix] == 1

        self._is_valid = is_valid  # keep the callable alive as long as the problem
        self.si.setStateValidityChecker(is_valid)
        self.si.setStateValidityCheckingResolution(m.resolution / self.space.getMaximumExtent())
        self.si.setup()
        self.start = self.space.allocState()
        self.start[0], self.start[1] = scn.start.x, scn.start.y
        self.goal = self.space.allocState()
        self.goal[0], self.goal[1] = scn.goal.x, scn.goal.y
        self.tolerance = scn.goal_tolerance

    def solve(self, objective, iterations: int, k_nearest: bool):
        """Returns (time_s, nodes, path or None)."""
        pdef = ob.ProblemDefinition(self.si)
        pdef.setStartAndGoalStates(self.start, self.goal, self.tolerance)
        pdef.setOptimizationObjective(objective)
        planner = og.RRTstar(self.si)
        planner.setRange(DEFAULT_RRT_PARAMS.steer)
        planner.setGoalBias(DEFAULT_RRT_PARAMS.goal_bias)
        planner.setKNearest(k_nearest)
        planner.setProblemDefinition(pdef)
        planner.setup()
        ptc = ob.PlannerTerminationCondition(lambda: planner.numIterations() >= iterations)
        t0 = time.perf_counter()
        planner.solve(ptc)
        elapsed = time.perf_counter() - t0
        data = ob.PlannerData(self.si)
        planner.getPlannerData(data)
        nodes = data.numVertices()
        path = None
        if pdef.hasExactSolution():
            states = pdef.getSolutionPath().getStates()
            path = np.array([[s[0], s[1]] for s in states], dtype=np.float64)
        return elapsed, nodes, path


# ------------------------------------------------------------------------ bench


def load_scenarios(dataset: Path, count: int | None):
    from storage.formats import read_dataset

    scenarios = [s for _, s in sorted(read_dataset(dataset).scenarios.items())]
    if count is not None and count < len(scenarios):
        # Evenly spaced over the sorted ids, so a subset still spans every map family.
        picks = np.linspace(0, len(scenarios) - 1, count).round().astype(int)
        scenarios = [scenarios[i] for i in picks]
    return scenarios


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def join_goal(ws: Workspace, path: np.ndarray, goal) -> np.ndarray:
    if np.allclose(path[-1], goal) or not ws.segment_free(path[-1], goal):
        return path
    return np.vstack([path, np.asarray(goal)[None]])


def run(args) -> int:
    import ompl

    ou.setLogLevel(ou.LOG_ERROR)
    ou.RNG.setSeed(1)  # once per process (OMPL allows no more): the OMPL runs are reproducible as a whole
    scenarios = load_scenarios(args.dataset, args.scenarios)
    budgets = [int(b) for b in args.budgets.split(",")]
    knn_budgets = {int(b) for b in args.knearest_budgets.split(",")} if args.knearest_budgets else set()
    objectives = ("path length", "learned-like")
    variants = ("ours", "ompl-radius", "ompl-knearest")

    print(f"bench/planner.py: {len(scenarios)} scenarios from {args.dataset}, {args.seeds} seed(s) each, "
          f"budgets {budgets}")
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, python "
          f"{platform.python_version()}, numpy {np.__version__}, ompl {getattr(ompl, '__version__', '2.0.1')}")
    print(f"ours: {DEFAULT_RRT_PARAMS}")
    print(f"OMPL: og.RRTstar range {DEFAULT_RRT_PARAMS.steer}, goal bias {DEFAULT_RRT_PARAMS.goal_bias}, rewire "
          f"factor 1.1 (default); radius variant r = min(range, r_rrt (log n / n)^(1/2)) as OMPL caps it; "
          f"k-nearest at budgets {sorted(knn_budgets) or 'none'} on every {args.knearest_every}th scenario")
    print(f"learned-like cost: LinearFeatureCost{LEARNED_LIKE_WEIGHTS} + floor {LEARNED_LIKE_FLOOR:g}, same grid for everyone\n")

    # records[(objective, budget, variant)] = list of dicts
    records: dict[tuple, list] = {}
    prep_times = []
    warmed = False
    t_start = time.perf_counter()
    for si, scn in enumerate(scenarios):
        t0 = time.perf_counter()
        fg = compute_features(scn)
        grids = {"path length": cost_grid(PathLength(), fg),
                 "learned-like": cost_grid(LinearFeatureCost(LEARNED_LIKE_WEIGHTS, floor=LEARNED_LIKE_FLOOR), fg)}
        prep_times.append(time.perf_counter() - t0)
        ws = Workspace.of(scn)
        problem = OmplProblem(scn, ws)
        objs = {"path length": ob.PathLengthOptimizationObjective(problem.si),
                "learned-like": GridCostObjective(problem.si, grids["learned-like"])}
        for o in objs.values():
            o.setCostThreshold(ob.Cost(0.0))  # never "good enough": both run their whole budget
        optimum = {name: astar(scn, g, connectivity=16) for name, g in grids.items()}
        if not warmed:  # JIT cache load, first-call dispatch, OMPL's lazy setup: not timed
            for g in grids.values():
                rrt_star(scn, g, nodes=200, seed=0)
                path_cost(g, np.array([scn.start.xy, scn.goal.xy]))
            problem.solve(objs["learned-like"], 200, False)
            warmed = True
        for name, grid in grids.items():
            opt = optimum[name]
            if not opt.ok:
                print(f"  {scn.id}: no grid path for {name}; skipped")
                continue
            opt_cost = path_cost(grid, opt.path)
            for budget in budgets:
                for seed in range(args.seeds):
                    ours = rrt_star(scn, grid, nodes=budget, seed=seed)
                    rec = dict(time=ours.time_s, nodes=ours.nodes, iterations=ours.iterations,
                               ratio=path_cost(grid, ours.path) / opt_cost if ours.ok else math.nan)
                    records.setdefault((name, budget, "ours"), []).append(rec)
                    for variant, knn in (("ompl-radius", False), ("ompl-knearest", True)):
                        if knn and (budget not in knn_budgets or si % args.knearest_every):
                            continue
                        elapsed, nodes, path = problem.solve(objs[name], ours.iterations, knn)
                        ratio = (path_cost(grid, join_goal(ws, path, scn.goal.xy)) / opt_cost
                                 if path is not None else math.nan)
                        records.setdefault((name, budget, variant), []).append(
                            dict(time=elapsed, nodes=nodes, iterations=ours.iterations, ratio=ratio,
                                 ours_time=ours.time_s))
        del objs, problem
        if args.progress:
            done = si + 1
            eta = (time.perf_counter() - t_start) / done * (len(scenarios) - done)
            print(f"  [{done}/{len(scenarios)}] {scn.id}  (about {eta:.0f} s left)", file=sys.stderr, flush=True)

    print_table(records, objectives, budgets, variants)
    print(f"\nper scenario, not in the plan times: features {1000 * statistics.median(prep_times):.1f} ms "
          f"(median, incl. both cost grids)")
    print_feature_memory()
    print(f"benchmark wall time {time.perf_counter() - t_start:.0f} s")
    return print_targets(records)


def print_feature_memory(size: int = 600, people: int = 60) -> None:
    """Peak memory of the feature grids for a crowd, against the same map without people.

    The features are a max over people; taking it one person at a time keeps the peak near the
    five output grids whatever the crowd (all people at once took about 47 bytes per cell per
    person: 1.1 GB here).
    """
    import tracemalloc

    from planner.scenario import GridMap, Pedestrian, Pose, Scenario

    occ = np.zeros((size, size), dtype=np.uint8)
    gm = GridMap(name="crowd", image=np.where(np.flipud(occ), 0, 255).astype(np.uint8), resolution=0.05)
    side = size * 0.05
    rng = np.random.default_rng(0)
    crowd = tuple(Pedestrian(float(x), float(y), float(a))
                  for x, y, a in zip(rng.uniform(1, side - 1, people), rng.uniform(1, side - 1, people),
                                     rng.uniform(-math.pi, math.pi, people)))
    peaks = {}
    for n in (0, people):
        scn = Scenario(id="crowd", map=gm, start=Pose(0.5, 0.5), goal=Pose(side - 0.5, side - 0.5),
                       pedestrians=crowd[:n])
        gm.clearance  # noqa: B018  (the map's own grids are cached once, not the features')
        tracemalloc.start()
        compute_features(scn)
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    print(f"feature grids of a {size} x {size} cell map: peak {peaks[people] / 2**20:.0f} MB with {people} people, "
          f"{peaks[0] / 2**20:.0f} MB without: {peaks[people] / peaks[0]:.2f}x")


def radius_sweep(args) -> int:
    """Ours only, at the target budget: time and cost against the Near radius cap."""
    scenarios = load_scenarios(args.dataset, args.scenarios)
    caps = [float(c) for c in args.radius_sweep.split(",")]
    print(f"radius sweep: {len(scenarios)} scenarios x {args.seeds} seed(s), {TARGET_BUDGET} nodes, "
          f"rewire factor {DEFAULT_RRT_PARAMS.rewire_factor}")
    print(f"{'max_radius':>10}  {'objective':<13}{'ms/plan':>9}{'cost/opt':>10}{'p90':>7}")
    prepared = []
    for scn in scenarios:
        fg = compute_features(scn)
        for name, model in (("path length", PathLength()), ("learned-like", LinearFeatureCost(LEARNED_LIKE_WEIGHTS, floor=LEARNED_LIKE_FLOOR))):
            grid = cost_grid(model, fg)
            opt = astar(scn, grid, connectivity=16)
            if opt.ok:
                prepared.append((scn, name, grid, path_cost(grid, opt.path)))
    rrt_star(prepared[0][0], prepared[0][2], nodes=200)  # warm-up
    for cap in caps:
        params = RRTParams(max_radius=cap)
        for name in ("path length", "learned-like"):
            times, ratios = [], []
            for scn, n, grid, opt_cost in prepared:
                if n != name:
                    continue
                for seed in range(args.seeds):
                    r = rrt_star(scn, grid, nodes=TARGET_BUDGET, seed=seed, params=params)
                    times.append(r.time_s)
                    ratios.append(path_cost(grid, r.path) / opt_cost if r.ok else math.nan)
            print(f"{cap:>10.2f}  {name:<13}{1000 * med(times):>9.1f}{med(ratios):>10.4f}"
                  f"{np.nanpercentile(ratios, 90):>7.3f}")
    return 0


def med(xs):
    xs = [x for x in xs if not math.isnan(x)]
    return statistics.median(xs) if xs else math.nan


def print_table(records, objectives, budgets, variants):
    head = (f"{'objective':<13}{'budget':>7}  {'planner':<14}{'ms/plan':>9}{'nodes/s':>10}{'nodes':>7}{'samples':>8}"
            f"{'cost/opt':>10}{'p90':>7}{'solved':>8}{'OMPL/ours time':>16}")
    print(head)
    print("-" * len(head))
    for name in objectives:
        for budget in budgets:
            for variant in variants:
                recs = records.get((name, budget, variant))
                if not recs:
                    continue
                t = med([r["time"] for r in recs])
                nps = med([r["nodes"] / r["time"] for r in recs])
                ratios = [r["ratio"] for r in recs if not math.isnan(r["ratio"])]
                p90 = float(np.percentile(ratios, 90)) if ratios else math.nan
                solved = f"{len(ratios)}/{len(recs)}"
                speed = ""
                if variant != "ours":
                    speed = f"{med([r['time'] / r['ours_time'] for r in recs]):.2f}x"
                print(f"{name:<13}{budget:>7}  {variant:<14}{1000 * t:>9.1f}{nps:>10.0f}"
                      f"{med([r['nodes'] for r in recs]):>7.0f}{med([r['iterations'] for r in recs]):>8.0f}"
                      f"{med(ratios):>10.4f}{p90:>7.3f}{solved:>8}{speed:>16}")
        print()


def print_targets(records) -> int:
    """The issue's targets at 5000 nodes; the exit status says whether all hold.

    A run without that budget (a quick look at other budgets) checks nothing and says so.
    """
    b = TARGET_BUDGET
    if not any(budget == b for _, budget, _ in records):
        print(f"targets at {b} nodes: not checked ({b} is not among --budgets)")
        return 0

    def speedup(name):
        recs = records.get((name, b, "ompl-radius"))
        return med([r["time"] / r["ours_time"] for r in recs]) if recs else math.nan

    def ours_ratio(name):
        return med([r["ratio"] for r in records.get((name, b, "ours"), [])])

    checks = [
        ("learned cost: ours >= 3x faster than OMPL radius RRT* + Python cost callback", speedup("learned-like"),
         lambda v: v >= 3.0, "{:.2f}x"),
        ("path length: ours at least as fast as OMPL radius RRT*", speedup("path length"),
         lambda v: v >= 1.0, "{:.2f}x"),
        ("path length: ours median final cost / grid optimum <= 1.05", ours_ratio("path length"),
         lambda v: v <= 1.05, "{:.4f}"),
        ("learned cost: ours median final cost / grid optimum <= 1.05", ours_ratio("learned-like"),
         lambda v: v <= 1.05, "{:.4f}"),
    ]
    print(f"targets at {b} nodes (medians over plans; speed-up = median over plans of OMPL time / ours):")
    ok = True
    for text, value, test, fmt in checks:
        good = not math.isnan(value) and test(value)
        ok &= good
        print(f"  [{'PASS' if good else 'FAIL'}] {text}: {fmt.format(value)}")
    return 0 if ok else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", type=Path, default=DEFAULT_DATASET, help="dataset folder (default static_scenarios/)")
    ap.add_argument("--scenarios", type=int, default=None, help="use N scenarios, evenly spread (default all)")
    ap.add_argument("--budgets", default="1000,5000,20000", help="node budgets, comma separated")
    ap.add_argument("--knearest-budgets", default="1000,5000",
                    help="budgets at which OMPL's k-nearest variant also runs (default 1000,5000; '' for none)")
    ap.add_argument("--knearest-every", type=int, default=4,
                    help="run the k-nearest variant on every K-th scenario only (default 4: with the Python "
                         "cost it takes seconds per plan)")
    ap.add_argument("--seeds", type=int, default=1, help="seeds per scenario (default 1)")
    ap.add_argument("--progress", action="store_true", help="print progress to stderr")
    ap.add_argument("--radius-sweep", default=None, metavar="CAPS",
                    help="instead: ours only at 5000 nodes for each Near radius cap, e.g. 0.4,0.5,0.6,0.75,1.0")
    args = ap.parse_args(argv)
    if args.dataset == DEFAULT_DATASET and not any((args.dataset / "scenarios").glob("*.json")):
        print(f"no scenarios in {args.dataset}: generate them with tools/generate_scenarios.py", file=sys.stderr)
        return 2
    status = radius_sweep(args) if args.radius_sweep else run(args)
    sys.stdout.flush()
    sys.stderr.flush()
    gc.collect()
    # OMPL's nanobind bindings report the Python subclasses of its objects as
    # "leaked" at interpreter shutdown; leave without the noise.
    os._exit(status)


if __name__ == "__main__":
    main()
