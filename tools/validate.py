"""Method development without touching the test split.

    .venv/bin/python tools/validate.py --methods nn-rtirl,gan-rtirl --seeds 0,1 [--opt KEY=VALUE ...]

Every choice about the learning method (features, trainer options) is
judged here, on a *validation* split held out of the 75 training scenarios:
every 5th training scenario in id order (15 scenarios, three per map
family), trained on the other 60. The 25 test scenarios are not read. Each
method is trained as ``ganrrt train`` trains it (30 epochs at most, the
early stop, the model that planned the best *fitting*-split homotopy), then
its model plans every validation scenario ``--runs`` times. Prints one line
per (method, seed) and the mean per method, and appends them as JSON lines
to ``--log``.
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

VALIDATION_EVERY = 5


def split(data):
    """(fitting scenarios, validation scenarios) of the training split."""
    train = sorted(data.train, key=lambda s: s.id)
    val = [s for k, s in enumerate(train) if k % VALIDATION_EVERY == 0]
    fit = [s for k, s in enumerate(train) if k % VALIDATION_EVERY != 0]
    return fit, val


def parse_opt(text: str):
    key, _, value = text.partition("=")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", default="nn-rtirl,gan-rtirl")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--opt", action="append", default=[], help="trainer option KEY=VALUE (JSON value)")
    ap.add_argument("--tag", default="", help="a name for this variant in the log")
    ap.add_argument("--log", default="out/validate.jsonl")
    args = ap.parse_args()

    from planner.features import DEFAULT_FEATURE_PARAMS
    from training.data import TrainingData
    from training.evaluate import evaluate
    from training.executor import make_executor
    from training.registry import cost_model_from_record
    from training.runner import TRAINERS
    from training.trainer import TrainConfig

    full = TrainingData.from_folder(ROOT / "static_scenarios")
    fit, val = split(full)
    data = TrainingData(fit, val, {s.id: full.demos[s.id] for s in fit + val}, source="validation split")
    opts = dict(parse_opt(o) for o in args.opt)
    print(f"fit {len(fit)} / validation {len(val)} scenarios; features {DEFAULT_FEATURE_PARAMS}; options {opts}",
          flush=True)
    log = ROOT / args.log
    log.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    with make_executor(data.scenarios) as ex:
        for method in args.methods.split(","):
            for seed in (int(s) for s in args.seeds.split(",")):
                t0 = time.time()
                trainer = TRAINERS[method](data, TrainConfig(epochs=args.epochs, seed=seed), ex,
                                           **(opts if method != "rtirl" else {}))
                def show(r, _trainer, name=f"{method} s{seed}"):
                    print(f"  {name} ep {r['epoch']:2d} fit {r['train_homotopy']:.3f} "
                          f"val {r['test_homotopy']:.3f} change {r['class_change']:.2f}"
                          + (f" D {r['disc/acc']:.2f}" if "disc/acc" in r else ""), flush=True)

                trainer.train(callback=show)
                rec = {"kind": trainer.kind, "weights": trainer.best["weights"], "params": trainer.model_params()}
                model = cost_model_from_record(rec)
                res = evaluate(val, data.demos, planners=[trainer.planner], runs=args.runs, seed=seed,
                               models={trainer.planner: model}, workers=ex.workers)
                hom = float(np.mean([r.get("homotopy", 0.0) for r in res.per_scenario]))
                per_scn = {}
                for r in res.per_scenario:
                    per_scn.setdefault(r["scenario"], []).append(r.get("homotopy", 0.0))
                row = {"tag": args.tag, "opts": opts,
                       "method": method, "seed": seed, "epochs": trainer.epoch, "best_epoch": trainer.best["epoch"],
                       "fit_homotopy": trainer.best["train_homotopy"], "val_homotopy": hom,
                       "minutes": (time.time() - t0) / 60,
                       "per_scenario": {k: round(float(np.mean(v)), 3) for k, v in sorted(per_scn.items())}}
                rows.append(row)
                print(json.dumps(row), flush=True)
                with log.open("a") as fh:
                    fh.write(json.dumps(row) + "\n")
                trainer.close()
    for method in args.methods.split(","):
        v = [r["val_homotopy"] for r in rows if r["method"] == method]
        print(f"{method}: validation homotopy {np.mean(v):.3f} +- {np.std(v):.3f} over {len(v)} seeds "
              f"({', '.join(f'{x:.3f}' for x in v)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
