"""Benchmark: a process's memory as the number of scenarios grows, with the bound on the grids it
keeps per scenario (planner/scenario_cache.py) against the same work without it.

    python bench/scenario_memory.py [--copies 10] [--epochs 2] [--nodes 1000]

Makes ``copies`` copies of each bundled scenario (new objects, as a lab's own scenarios on the same
maps would be: 100 x copies scenarios) and plans each of them once an epoch with a linear cost whose
weights change every epoch, as an RTIRL training's planning worker does, in one process. Each
variant runs in a fresh process of its own: the bound as shipped (``SCENARIOS_KEPT``), then the
baseline with the caches unbounded (every scenario's features, workspace and cost grids kept, as
before 2026-12-22). Prints each one's peak RSS and seconds an epoch, and the ratios (bounded over
unbounded). At 10 copies (1000 scenarios) a training held 8.2 GB in three processes unbounded; the
bound keeps a process's grids to the 128 scenarios used last.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def run_variant(copies: int, epochs: int, nodes: int, bounded: bool) -> dict:
    """One variant, in this process (called in a fresh one by ``main``)."""
    import numpy as np
    import psutil

    import planner.collision as collision
    import planner.planners as planners
    from planner.costs import LinearFeatureCost
    from storage.formats import read_dataset
    from storage.store import BUNDLED_DIR

    if not bounded:
        for cache in (planners._FEATURES, planners._COST_GRIDS, collision._WORKSPACES):
            cache.size = 10**9
        planners._MAX_GRIDS_PER_SCENARIO = 4  # as before the bound
    ds = read_dataset(BUNDLED_DIR)
    base = list(ds.scenarios.values()) if isinstance(ds.scenarios, dict) else list(ds.scenarios)
    scenarios = [dataclasses.replace(s, id=f"{s.id}_c{k}") for k in range(copies) for s in base]
    me = psutil.Process()
    peak, per_epoch = me.memory_info().rss, []
    rng = np.random.default_rng(0)
    for _ in range(epochs):
        w = rng.dirichlet(np.ones(5))  # RTIRL's weights of this epoch
        t0 = time.perf_counter()
        for i, scn in enumerate(scenarios):
            planners.plan(scn, "rtirl", cost_model=LinearFeatureCost(w, floor=0.05), seed=i, nodes=nodes)
            if i % 25 == 0:
                peak = max(peak, me.memory_info().rss)
        per_epoch.append(time.perf_counter() - t0)
        peak = max(peak, me.memory_info().rss)
    return {"scenarios": len(scenarios), "peak_mb": peak / 2**20, "epoch_s": per_epoch}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--copies", type=int, default=10, help="copies of each bundled scenario (default 10: 1000)")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--nodes", type=int, default=1000, help="RRT* node budget per plan (default 1000)")
    ap.add_argument("--variant", choices=("bounded", "unbounded"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.variant:
        print(json.dumps(run_variant(args.copies, args.epochs, args.nodes, args.variant == "bounded")))
        return 0
    from planner.scenario_cache import SCENARIOS_KEPT

    out = {}
    for variant in ("bounded", "unbounded"):
        res = subprocess.run([sys.executable, __file__, "--variant", variant, "--copies", str(args.copies),
                              "--epochs", str(args.epochs), "--nodes", str(args.nodes)],
                             capture_output=True, text=True, cwd=ROOT)
        if res.returncode != 0:
            print(res.stdout, res.stderr, file=sys.stderr)
            return 1
        out[variant] = json.loads(res.stdout.strip().splitlines()[-1])
    b, u = out["bounded"], out["unbounded"]
    print(f"{b['scenarios']} scenarios, {args.epochs} epochs of one RTIRL plan each at {args.nodes} nodes, "
          f"one process; bound: {SCENARIOS_KEPT} scenarios")
    for name, r in (("bounded", b), ("unbounded (baseline)", u)):
        print(f"{name:22s} peak RSS {r['peak_mb']:8.0f} MB   epochs " + ", ".join(f"{s:.1f} s" for s in r["epoch_s"]))
    later = ""
    if args.epochs > 1:  # the first epoch computes every grid in both; later ones show what the bound costs
        later = f" (epochs after the first: {sum(b['epoch_s'][1:]) / sum(u['epoch_s'][1:]):.2f})"
    print(f"ratio bounded / unbounded: peak RSS {b['peak_mb'] / u['peak_mb']:.2f}, "
          f"time {sum(b['epoch_s']) / sum(u['epoch_s']):.2f}{later}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
