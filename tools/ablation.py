"""How sure is GAN-RRT* against NN-RRT*? Per-scene differences with bootstrap intervals.

Reads what the other tools wrote: the test split's per-scenario results of
``tools/results.py`` (``out/results/eval-seed*/per_scenario.csv``) and the
held-out rows of ``tools/validate.py`` (JSON lines; each row names its
method, seed, tag and per-scenario homotopy). Per scene the homotopy rate is
averaged over training seeds and planning runs, then GAN-RRT* minus NN-RRT*
is resampled over scenes.

    .venv/bin/python tools/ablation.py [--results out/results] [--seeds 0,1,2,3,4]
        [--cv-nn out/validate_budget.jsonl:cv-budget] [--cv-gan out/validate_hist.jsonl:cv-hist5] [--cv-seeds 0,1,2]
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def test_split_differences(results: Path, seeds) -> dict[str, float]:
    per = defaultdict(list)
    for seed in seeds:
        path = results / f"eval-seed{seed}" / "per_scenario.csv"
        if not path.exists():
            raise SystemExit(f"--results: {path} is missing (run tools/results.py with --seeds including {seed})")
        with path.open() as f:
            for r in csv.DictReader(f):
                if r["planner"] in ("nn-rrt*", "gan-rrt*"):
                    per[(r["planner"], r["scenario"])].append(float(r["homotopy"]))
    scenes = sorted({s for _, s in per})
    return {s: float(np.mean(per[("gan-rrt*", s)]) - np.mean(per[("nn-rrt*", s)])) for s in scenes}


def held_out(spec: str, method: str, seeds) -> dict[str, float]:
    """Per-scene homotopy of ``method`` from a validate.py log given as FILE:TAG, mean over ``seeds``."""
    file, _, tag = spec.partition(":")
    by_seed = defaultdict(dict)
    with open(file) as f:
        for line in f:
            r = json.loads(line)
            if r["method"] == method and r["tag"] == tag and r["seed"] in seeds:
                by_seed[r["seed"]].update(r["per_scenario"])
    missing = [s for s in seeds if len(by_seed[s]) == 0]
    if missing:
        raise SystemExit(f"{file}: no rows of {method} with tag {tag!r} for seeds {missing}")
    scenes = set.intersection(*(set(v) for v in by_seed.values()))
    return {s: float(np.mean([by_seed[k][s] for k in seeds])) for s in scenes}


def interval(d: np.ndarray, rng, n: int = 20000) -> tuple[float, float]:
    boots = rng.choice(d, size=(n, len(d))).mean(axis=1)
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return float(lo), float(hi)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", default="out/results")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--cv-nn", default="out/validate_budget.jsonl:cv-budget")
    ap.add_argument("--cv-gan", default="out/validate_hist.jsonl:cv-hist5")
    ap.add_argument("--cv-seeds", default="0,1,2")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    test = test_split_differences(Path(args.results), [int(s) for s in args.seeds.split(",")])
    cv_seeds = [int(s) for s in args.cv_seeds.split(",")]
    nn, gan = held_out(args.cv_nn, "nn-rtirl", cv_seeds), held_out(args.cv_gan, "gan-rtirl", cv_seeds)
    cv = {s: gan[s] - nn[s] for s in sorted(set(nn) & set(gan))}
    print("| scenes | GAN-RRT* - NN-RRT* | 95% interval | scenes better / worse |")
    print("|---|---|---|---|")
    for name, diffs in ((f"test split ({len(test)})", test), (f"held out ({len(cv)})", cv),
                        (f"both ({len(test) + len(cv)})", {**{f"t:{k}": v for k, v in test.items()}, **cv})):
        d = np.array(list(diffs.values()))
        lo, hi = interval(d, rng)
        print(f"| {name} | {100 * d.mean():+.1f} points | [{100 * lo:+.1f}, {100 * hi:+.1f}] | "
              f"{int((d > 0).sum())} / {int((d < 0).sum())} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
