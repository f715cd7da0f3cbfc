"""Reproduce docs/results.md: train every method, evaluate all six planners on
the test split, and write the comparison with its spread over seeds.

    .venv/bin/python tools/results.py [--seeds 0,1,2] [--runs 5] [--eval-nodes 5000,20000] [--out out/results]

It works in a fresh database with the bundled scenarios and synthetic
demonstrations only (no bundled models), so it measures the code as it is.
For each training seed it trains RTIRL, NN-RTIRL and GAN-RTIRL on the 75
training scenarios (30 epochs at most, early stop on stable paths), then
evaluates RRT, A*, RRT*, RTIRL, NN-RRT* and GAN-RRT* on the 25 test
scenarios with ``--runs`` planning seeds each. The table reports the mean
over training seeds of each planner's mean over planning runs, with the
spread (standard deviation) over training seeds and over planning runs.
``--eval-nodes`` plans the test split with the same models at several RRT
node budgets: the first (by default 5000, also the training budget) makes the main table, each
further one a second table (training plans with ``TRAIN_NODES``, training/budget.py).
With ``--bundle`` the seed-0 models are written to static_scenarios/models/.
``--reuse`` keeps the database of a seed that an earlier run of this command
finished with the same settings (its models and evaluations) instead of
training it again: a way to add seeds or to finish an interrupted run. It
trusts that the code has not changed since; without it every seed is
measured afresh.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))  # also when loaded by file (tests), not run as a script

from arguments import node_budgets  # noqa: E402  (tools/arguments.py)

from planner.planners import PLANNERS  # noqa: E402
from training.budget import TRAIN_NODES  # noqa: E402

ANALYSIS = "## Analysis"
METHODS = ("rtirl", "nn-rtirl", "gan-rtirl")
SHOWN = ("homotopy_rate", "search_miss", "dissimilarity", "mean_separation", "feature_difference", "length", "min_ped_distance",
         "intimate_share", "personal_share", "time_s")
NODES_SHOWN = ("homotopy_rate", "search_miss", "dissimilarity", "mean_separation", "feature_difference", "length",
               "time_s")


def ganrrt(db: Path, *args: str) -> None:
    cmd = [sys.executable, "-m", "app.cli", "--db", str(db), *args]
    print("$ ganrrt " + " ".join(args), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--out", default="out/results")
    ap.add_argument("--bundle", action="store_true", help="write the seed-0 models to static_scenarios/models/")
    ap.add_argument("--doc", default="docs/results.md")
    ap.add_argument("--reuse", action="store_true",
                    help="keep a seed's database when an earlier run finished it with the same settings")
    ap.add_argument("--eval-nodes", default="5000,20000", type=node_budgets,
                    help="RRT node budgets to evaluate at; the first makes the main table")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    out = ROOT / args.out
    out.mkdir(parents=True, exist_ok=True)

    from storage.store import Store

    per_seed = {}
    train_logs = {}
    seed_minutes = {}
    if args.reuse and (out / "results.json").exists():
        previous = json.loads((out / "results.json").read_text())
        seed_minutes = {int(k): v for k, v in previous.get("seed_minutes", {}).items()}
    for seed in seeds:
        db = out / f"seed{seed}.db"
        finished = finished_seed(db, seed, args) if args.reuse and db.exists() else None
        if finished is not None:
            print(f"seed {seed}: reusing {db} (models and evaluations of an earlier run)", flush=True)
            for nodes in args.eval_nodes:
                per_seed.setdefault(nodes, {})[seed] = finished["tables"][nodes]
            train_logs[seed] = finished["models"]
            if args.bundle and seed == seeds[0]:
                write_bundle(finished["models"])
            continue
        t_seed = time.time()
        if db.exists():
            db.unlink()
        store = Store(db)
        rep = store.import_folder(ROOT / "static_scenarios", origin="bundled")  # scenarios + demos, no models
        print(rep.summary(), flush=True)
        store.close()
        for method in METHODS:
            ganrrt(db, "train", "--method", method, "--epochs", str(args.epochs), "--seed", str(seed), "--activate")
        for k, nodes in enumerate(args.eval_nodes):
            ganrrt(db, "eval", "--split", "test", "--runs", str(args.runs), "--seed", str(seed),
                   "--nodes", str(nodes), "--out", str(out / (f"eval-seed{seed}" + (f"-n{nodes}" if k else ""))))
            with Store(db) as store:
                per_seed.setdefault(nodes, {})[seed] = store.eval_runs()[-1]["results"]["table"]
        with Store(db) as store:
            train_logs[seed] = {m["kind"]: m for m in store.models()}
        if args.bundle and seed == seeds[0]:
            write_bundle(train_logs[seed])
        seed_minutes[seed] = (time.time() - t_seed) / 60
    # what the whole command takes from scratch: the seeds measured now, plus what the reused ones took
    # (a reused seed from before this was recorded counts as the mean of the others)
    known = [seed_minutes[s] for s in seeds if s in seed_minutes]
    elapsed = 60 * sum(seed_minutes.get(s, float(np.mean(known)) if known else 0.0) for s in seeds)
    doc = render(per_seed, train_logs, seeds, args, elapsed)
    doc_path = ROOT / args.doc
    if doc_path.exists() and ANALYSIS in doc_path.read_text():
        # the hand-written reading of the numbers stays; it must be re-read when they change
        doc += "\n" + ANALYSIS + doc_path.read_text().split(ANALYSIS, 1)[1]
    doc_path.write_text(doc)
    (out / "results.json").write_text(json.dumps({"per_seed_by_nodes": per_seed, "seed_minutes": seed_minutes},
                                                 indent=1))
    print(doc)
    return 0


def write_bundle(models: dict) -> None:
    from storage.store import model_file_json

    (ROOT / "static_scenarios" / "models").mkdir(exist_ok=True)
    for kind, m in models.items():
        (ROOT / "static_scenarios" / "models" / f"{kind}.json").write_text(model_file_json(m))


def finished_seed(db: Path, seed: int, args) -> dict | None:
    """The models and evaluation tables of ``db`` if an earlier run finished ``seed`` with these settings."""
    from storage.store import Store

    with Store(db) as store:
        models = {m["kind"]: m for m in store.models() if m["active"]}
        if sorted(models) != sorted(METHODS):
            return None
        for m in models.values():
            train = m["params"].get("train", {})
            if train.get("seed") != seed or train.get("epochs") != args.epochs or train.get("nodes") != TRAIN_NODES:
                return None
        tables = {}
        for e in store.eval_runs():
            p = e["params"]
            if p.get("seed") == seed and p.get("runs") == args.runs and p.get("nodes") in args.eval_nodes \
                    and sorted(p.get("planners", [])) == sorted(PLANNERS):
                tables[p["nodes"]] = e["results"]["table"]  # the latest of each budget
    if sorted(tables) != sorted(args.eval_nodes):
        return None
    return {"models": models, "tables": tables}


def render(per_seed_by_nodes, train_logs, seeds, args, elapsed) -> str:
    budgets = list(per_seed_by_nodes)
    first = budgets[0]
    lines = [
        "# Results: the paper's comparison on the 25 test scenarios",
        "",
        f"Produced by one command (about {elapsed / 60:.0f} minutes on the 2-core development machine):",
        "",
        "```sh",
        f".venv/bin/python tools/results.py --seeds {args.seeds} --runs {args.runs} "
        f"--eval-nodes {','.join(map(str, budgets))}",
        "```",
        "",
        f"Data: the 100 bundled scenarios (75 train / 25 test) with their 206 synthetic demonstrations "
        f"(`training/volunteer.py`); 1-3 demonstrations per scenario, every metric of a planned path averaged "
        f"over its scenario's demonstrations. For each training seed ({', '.join(map(str, seeds))}) RTIRL, "
        f"NN-RTIRL and GAN-RTIRL were trained (at most {args.epochs} epochs, R = 3 plans per scenario, "
        # every model here was trained with TRAIN_NODES: by `ganrrt train`'s default, or checked by finished_seed
        f"{TRAIN_NODES} nodes), then every planner planned every test scenario with {args.runs} "
        f"planning seeds (A* once), with {first} RRT nodes"
        + (f" and again with {', '.join(map(str, budgets[1:]))}" if len(budgets) > 1 else "")
        + ". Cells: mean over training seeds of the mean over planning runs; ± the standard "
        "deviation over training seeds, then [the mean standard deviation over planning runs]. *Search misses*: "
        "plans in another homotopy class than a demonstration that is feasible for the planner and cheaper "
        "under the planner's own cost (the search stopped short; the other misses are the cost's).",
        "",
    ]
    lines += _table(per_seed_by_nodes[first], seeds, SHOWN)
    lines += ["", "Homotopy rate per training seed:", "",
              "| planner | " + " | ".join(f"seed {s}" for s in seeds) + " |", "|---|" + "---|" * len(seeds)]
    per_seed = per_seed_by_nodes[first]
    for p in PLANNERS:
        lines.append(f"| {p} | " + " | ".join(
            f"{100 * per_seed[s][p]['homotopy_rate'][0]:.1f}%" if p in per_seed[s] else "-" for s in seeds) + " |")
    for nodes in budgets[1:]:
        lines += ["", f"The same models; RRT, RRT* and the learned planners with {nodes} nodes (A* has no budget):", ""]
        lines += _table(per_seed_by_nodes[nodes], seeds, NODES_SHOWN)
        lines += ["", f"Homotopy rate per training seed ({nodes} nodes): " + "; ".join(
            f"{p} " + " / ".join(f"{100 * per_seed_by_nodes[nodes][s][p]['homotopy_rate'][0]:.1f}"
                                 for s in seeds if p in per_seed_by_nodes[nodes][s])
            for p in PLANNERS) + "."]
    lines += ["", "Training (per seed: epochs trained, the epoch whose model was registered, its training-split "
              "homotopy rate; GAN: whether D learned):", "",
              "| method | " + " | ".join(f"seed {s}" for s in seeds) + " |", "|---|" + "---|" * len(seeds)]
    for kind in METHODS:
        cells = []
        for s in seeds:
            m = train_logs[s].get(kind)
            if m is None:
                cells.append("-")
                continue
            mt = m["metrics"]
            extra = "" if kind != "gan-rtirl" else (", D learned" if mt.get("discriminator_learned") else ", D at chance")
            cells.append(f"{mt['epochs']} ep, best {mt['best_epoch']}, train {100 * mt['train_homotopy']:.1f}%{extra}")
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    lines += ["", f"Charts and overlays of each seed: `{args.out}/eval-seed*/` (not committed).", ""]
    return "\n".join(lines)


def _table(per_seed, seeds, shown) -> list[str]:
    from training.evaluate import PERCENT_METRICS

    lines = ["| planner | " + " | ".join(_label(m) for m in shown) + " |", "|---|" + "---|" * len(shown)]
    for p in PLANNERS:
        cells = []
        for m in shown:
            vals = np.array([per_seed[s][p][m][0] for s in seeds if p in per_seed[s]])
            runs_sd = np.array([per_seed[s][p][m][1] for s in seeds if p in per_seed[s]])
            if not len(vals):
                cells.append("-")
                continue
            scale, unit = (100, "%") if m in PERCENT_METRICS else ((1000, " ms") if m == "time_s" else (1, ""))
            fmt = ".1f" if scale != 1 else ".3f"
            cells.append(f"{format(vals.mean() * scale, fmt)}{unit} ± {format(vals.std() * scale, fmt)} "
                         f"[{format(runs_sd.mean() * scale, fmt)}]")
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    return lines


def _label(m: str) -> str:
    from training.evaluate import METRIC_LABELS

    return METRIC_LABELS[m]


if __name__ == "__main__":
    sys.exit(main())
