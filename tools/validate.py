"""Method development without touching the test split.

    .venv/bin/python tools/validate.py --methods nn-rtirl,gan-rtirl --seeds 0,1 [--opt KEY=VALUE ...] [--folds 0]

Every choice about the learning method (features, trainer options) is
judged here, on a *validation* split held out of the 75 training scenarios:
every 5th training scenario in id order (15 scenarios, three per map
family), trained on the other 60. ``--folds 0,1,2,3,4`` moves the held-out
fifth round (fold k holds out the scenarios at positions k, k + 5, ...), so
that over the five folds every training scenario is judged once, by a model
that never saw it (cross-validation). The 25 test scenarios are not read. Each
method is trained as ``ganrrt train`` trains it (30 epochs at most, the
early stop, the model that planned the best *fitting*-split homotopy), then
its model plans every validation scenario ``--runs`` times. Prints one line
per (method, seed) and the mean per method, and appends them as JSON lines
to ``--log``.
"""

from __future__ import annotations

import argparse
import base64
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))  # also when loaded by file (tests), not run as a script

from arguments import node_budgets  # noqa: E402  (tools/arguments.py)

VALIDATION_EVERY = 5


def split(data, fold: int = 0):
    """(fitting scenarios, validation scenarios) of the training split: fold
    ``fold`` holds out every 5th scenario in id order, starting at ``fold``."""
    if not 0 <= fold < VALIDATION_EVERY:
        raise ValueError(f"--folds: a fold is 0 to {VALIDATION_EVERY - 1}, got {fold}")
    train = sorted(data.train, key=lambda s: s.id)
    val = [s for k, s in enumerate(train) if k % VALIDATION_EVERY == fold]
    fit = [s for k, s in enumerate(train) if k % VALIDATION_EVERY != fold]
    return fit, val


def parse_opt(text: str):
    key, _, value = text.partition("=")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def run_one(method: str, seed: int, fold: int, data, ex, args, opts) -> dict:
    """Train ``method`` on the fold's fitting scenarios, then plan its
    validation scenarios ``args.runs`` times with the registered model."""
    from training.evaluate import evaluate
    from training.registry import cost_model_from_record
    from training.runner import TRAINERS
    from training.trainer import TrainConfig

    t0 = time.time()
    # an option named like a TrainConfig field configures the shared loop (every method), the rest the method
    loop = {k: v for k, v in opts.items() if k in TrainConfig.__dataclass_fields__}
    own = {k: v for k, v in opts.items() if k not in loop}
    trainer = TRAINERS[method](data, TrainConfig(epochs=args.epochs, seed=seed, **loop), ex,
                               **(own if method != "rtirl" else {}))

    def show(r, _trainer, name=f"{method} f{fold} s{seed}"):
        print(f"  {name} ep {r['epoch']:2d} fit {r['train_homotopy']:.3f} "
              f"val {r['test_homotopy']:.3f} change {r['class_change']:.2f}"
              + (f" D {r['disc/acc']:.2f}" if "disc/acc" in r else ""), flush=True)

    try:
        trainer.train(callback=show)
    finally:
        trainer.close()
    rec = {"kind": trainer.kind, "weights": trainer.best["weights"], "params": trainer.model_params()}
    model = cost_model_from_record(rec)
    row = {"tag": args.tag, "opts": opts, "fold": fold,
           "method": method, "seed": seed, "epochs": trainer.epoch, "best_epoch": trainer.best["epoch"],
           "fit_homotopy": trainer.best["train_homotopy"],
           # the registered model itself, so that it can be planned with again without retraining
           "model": {"kind": rec["kind"], "params": rec["params"],
                     "weights_b64": base64.b64encode(bytes(rec["weights"])).decode()}}
    for k, nodes in enumerate(args.eval_nodes):
        res = evaluate(data.test, data.demos, planners=[trainer.planner], runs=args.runs, seed=seed, nodes=nodes,
                       models={trainer.planner: model}, executor=ex)
        per_scn = {}
        for r in res.per_scenario:
            per_scn.setdefault(r["scenario"], []).append(r.get("homotopy", 0.0))
        hom = float(np.mean([r.get("homotopy", 0.0) for r in res.per_scenario]))
        scn = {k2: round(float(np.mean(v)), 3) for k2, v in sorted(per_scn.items())}
        if k == 0:  # the first budget is the row's headline (the training budget by default)
            row.update(val_homotopy=hom, per_scenario=scn)
        else:
            row.setdefault("at_nodes", {})[str(nodes)] = {"val_homotopy": hom, "per_scenario": scn}
    row["minutes"] = (time.time() - t0) / 60
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", default="nn-rtirl,gan-rtirl")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--opt", action="append", default=[], help="trainer option KEY=VALUE (JSON value)")
    ap.add_argument("--tag", default="", help="a name for this variant in the log")
    ap.add_argument("--log", default="out/validate.jsonl")
    ap.add_argument("--eval-nodes", default="5000", type=node_budgets,
                    help="RRT* node budgets to evaluate the registered model at, e.g. 5000,20000 (the first is "
                         "the headline; training plans with training/budget.py's TRAIN_NODES unless --opt nodes=N)")
    ap.add_argument("--folds", default="0", help="held-out fifths to run, e.g. 0,1,2,3,4 (cross-validation)")
    args = ap.parse_args()

    from planner.features import DEFAULT_FEATURE_PARAMS
    from training.data import TrainingData
    from training.executor import make_executor

    full = TrainingData.from_folder(ROOT / "static_scenarios")
    methods = args.methods.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    try:
        splits = {f: split(full, f) for f in (int(x) for x in args.folds.split(","))}
    except ValueError as e:
        ap.error(str(e))
    opts = dict(parse_opt(o) for o in args.opt)
    log = ROOT / args.log
    log.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    with make_executor(full.train) as ex:  # every fold's scenarios are the 75 training ones
        for fold, (fit, val) in splits.items():
            data = TrainingData(fit, val, {s.id: full.demos[s.id] for s in fit + val},
                                source=f"validation fold {fold}")
            print(f"fold {fold}: fit {len(fit)} / validation {len(val)} scenarios; "
                  f"features {DEFAULT_FEATURE_PARAMS}; options {opts}", flush=True)
            for method in methods:
                for seed in seeds:
                    row = run_one(method, seed, fold, data, ex, args, opts)
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    with log.open("a") as fh:
                        fh.write(json.dumps(row) + "\n")
    for method in methods:
        v = [r["val_homotopy"] for r in rows if r["method"] == method]
        per_fold = {f: np.mean([r["val_homotopy"] for r in rows if r["method"] == method and r["fold"] == f])
                    for f in splits}
        print(f"{method}: validation homotopy {np.mean(v):.3f} +- {np.std(v):.3f} over {len(v)} runs "
              f"(fold x seed); per fold " + ", ".join(f"{f}: {x:.3f}" for f, x in per_fold.items()))
        for nodes in args.eval_nodes[1:]:
            v = [r["at_nodes"][str(nodes)]["val_homotopy"] for r in rows if r["method"] == method]
            print(f"{method}: at {nodes} nodes {np.mean(v):.3f} +- {np.std(v):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
