"""How far can a planner get on these demonstrations, given the volunteers' own costs?

Upper references for the learned planners of docs/results.md, measured with
the same planner (RRT*, same seeds) and the same homotopy metric (a plan
scored against every demonstration of its scenario, scenes weighted alike):

* *each volunteer's own field*: RRT* on the exact cost field (jitter
  included) a simulated volunteer routed on (``training/volunteer.py``), one
  per demonstration. What a learner that recovered each volunteer's cost
  exactly could reach with this planner and budget.
* *one field per scene*: RRT* on the mean of a scene's volunteers' fields (a
  learner learns one cost for all volunteers).
* *the 5-10-1 network regressed onto them*: the paper's cost network fitted
  (least squares in log cost) to the one-field-per-scene costs of the free
  cells of the 75 training scenarios: how well the five features represent
  the costs' values (supervision no IRL method has; fitting values is not
  fitting decisions, so it is no bound on IRL).
* the 16-connected A* the volunteer itself routes with, on its own field
  (a check: it must reproduce every demonstration's class), and the
  demonstrations' agreement (the most any single planner can score).

    .venv/bin/python tools/ceiling.py [--runs 3] [--nodes 5000,20000] [--seed 0] [--out out/ceiling.json]

With ``--fit-alone hall_03_b,office_04_b`` it instead trains NN-RTIRL on each
named scene alone (40 epochs, 3 plans, 5000 nodes) and prints the homotopy
rate of every epoch: whether the 5-10-1 network can express what that one
scene asks (a diagnostic; on test scenes it must not feed any choice).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))  # also when loaded by file (tests), not run as a script

from arguments import node_budgets  # noqa: E402  (tools/arguments.py)


def volunteer_fields(scn, demos) -> dict[str, np.ndarray]:
    """The exact field each demonstration of ``scn`` was routed on, by volunteer name ("sim-careful")."""
    from training.volunteer import demo_styles, social_field

    fields = {f"sim-{name}": social_field(scn, style) for name, style in demo_styles(scn)}
    names = sorted(d.volunteer for d in demos)
    if sorted(fields) != names:
        raise ValueError(f"scenario {scn.id}: demonstrations {names} are not the synthetic volunteer's "
                         f"{sorted(fields)} (tools/ceiling.py needs the bundled synthetic demonstrations)")
    return fields


def fit_network(train, scene_field, seed: int, cells_per_scene: int = 3000, steps: int = 3000):
    import torch

    from planner.planners import features_for
    from training.networks import CostNet

    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for s in train:
        free = np.flatnonzero(s.planning_free.ravel())
        pick = rng.choice(free, size=min(cells_per_scene, len(free)), replace=False)
        xs.append(features_for(s).data.reshape(5, -1)[:, pick].T)
        ys.append(scene_field[s.id].ravel()[pick])
    x = torch.as_tensor(np.concatenate(xs), dtype=torch.float32)
    y = torch.as_tensor(np.log(np.concatenate(ys)), dtype=torch.float32)
    torch.manual_seed(seed)
    net = CostNet()
    opt = torch.optim.Adam(net.parameters(), lr=0.02)
    for step in range(steps):
        opt.zero_grad()
        loss = ((torch.log(net(x)) - y) ** 2).mean()
        loss.backward()
        opt.step()
        if step % 1000 == 0 or step == steps - 1:
            print(f"  regression step {step:4d}: mean squared log error {loss.item():.4f}", flush=True)
    return net, 1.0 - float(loss.item()) / float(y.var().item())


def fit_alone(scenario_ids, seed: int) -> None:
    import torch

    from training.data import TrainingData
    from training.executor import SerialExecutor
    from training.nn_rtirl import NnRtirlTrainer
    from training.trainer import TrainConfig

    torch.set_num_threads(1)
    full = TrainingData.from_folder(ROOT / "static_scenarios")
    by_id = {s.id: s for s in full.scenarios}
    for sid in scenario_ids:
        if sid not in by_id:
            raise SystemExit(f"--fit-alone: no scenario {sid!r} in static_scenarios/")
        s = by_id[sid]
        data = TrainingData([s], [], {sid: full.demos[sid]}, [d.id for d in full.demos[sid]], source=f"{sid} alone")
        trainer = NnRtirlTrainer(data, TrainConfig(epochs=40, runs=3, nodes=5000, seed=seed, patience=None, workers=1),
                                 SerialExecutor([s]))
        rates = [r["train_homotopy"] for r in trainer.train()]
        print(f"{sid}: best {100 * max(rates):.0f}%; per epoch " + " ".join(f"{100 * h:.0f}" for h in rates), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--nodes", default="5000,20000", type=node_budgets)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/ceiling.json")
    ap.add_argument("--fit-alone", default=None, metavar="SCENARIOS",
                    help="comma-separated scenario ids: train NN-RTIRL on each alone instead")
    args = ap.parse_args()
    if args.fit_alone:
        fit_alone(args.fit_alone.split(","), args.seed)
        return 0

    from planner.astar import astar
    from planner.costs import NetworkCost
    from planner.metrics import same_homotopy
    from planner.planners import cost_grid_for
    from planner.rrt import rrt_star
    from training.data import TrainingData
    from training.evaluate import seed_for
    from training.volunteer import field_grid

    data = TrainingData.from_folder(ROOT / "static_scenarios")
    splits = (("train", data.train), ("test", data.test))
    fields = {s.id: volunteer_fields(s, data.demos[s.id]) for s in data.scenarios}
    scene_field = {sid: np.mean(list(f.values()), axis=0) for sid, f in fields.items()}
    net, r2 = fit_network(data.train, scene_field, args.seed)
    net_cost = NetworkCost(net.to_numpy())
    out = {"regression_r2_log_cost": r2, "rates": {}, "per_scenario": {}}

    def score(path, s) -> float:
        return float(np.mean([same_homotopy(path, d.xy, s) for d in data.demos[s.id]]))

    def record(name, split, per_scene):
        out["rates"][f"{name} | {split}"] = float(np.mean(list(per_scene.values())))
        out["per_scenario"][f"{name} | {split}"] = per_scene
        print(f"{name:58s} {split:5s} {100 * out['rates'][f'{name} | {split}']:5.1f}%", flush=True)

    t0 = time.time()
    for split, scns in splits:
        per_a, per_cap = {}, {}
        for s in scns:
            demos = {d.volunteer: d for d in data.demos[s.id]}
            per_a[s.id] = float(np.mean([same_homotopy(astar(s, field_grid(s, f), connectivity=16).path, demos[v].xy, s)
                                         for v, f in fields[s.id].items()]))
            per_cap[s.id] = max(score(d.xy, s) for d in demos.values())
        record("A* 16-connected on each volunteer's field, vs that demo", split, per_a)
        record("the demonstrations' agreement (the cap)", split, per_cap)
    for nodes in args.nodes:
        costs = (("each volunteer's own field", lambda s: [field_grid(s, f) for f in fields[s.id].values()]),
                 ("one field per scene", lambda s: [field_grid(s, scene_field[s.id])]),
                 ("5-10-1 regressed onto the fields", lambda s: [cost_grid_for(s, net_cost)]))
        for name, grids_of in costs:
            for split, scns in splits:
                per = {}
                for s in scns:
                    per[s.id] = float(np.mean([score(res.path, s) if res.ok else 0.0
                                               for g in grids_of(s) for r in range(args.runs)
                                               for res in [rrt_star(s, g, nodes=nodes,
                                                                    seed=seed_for(args.seed, s.id, r))]]))
                record(f"RRT* {nodes} nodes, {name}", split, per)
        print(f"  ({time.time() - t0:.0f} s)", flush=True)
    print(f"regression R^2 in log cost: {r2:.3f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
