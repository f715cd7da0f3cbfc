"""Benchmark: a full GAN-RTIRL training on the bundled training scenarios.

    python bench/training.py [--epochs 30] [--runs 3] [--nodes 5000] [--no-baseline]

Trains GAN-RTIRL for a fixed number of epochs (no early stop) on the 75
training scenarios with the shipped synthetic demonstrations, planning
every scenario R times per epoch on all cores, and prints where the time
went: planning, feature (node) collection, network updates, and the rest
(metrics, checkpoints). It prints ratios against the 10-minute target and
against RTIRL as published (a fixed 2 s per planning query). As its
baseline it also trains NN-RTIRL, the same loop without the
discriminator, in the same run, and prints the GAN/NN time ratio
(--no-baseline: GAN-RTIRL alone, half the time).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from training.budget import TRAIN_NODES  # noqa: E402  (after the path)

TARGET_S = 600.0
RTIRL_PUBLISHED_S_PER_PLAN = 2.0


def train(method: str, data, epochs: int, runs: int, nodes: int, workers: int | None) -> dict:
    import torch

    from training.runner import TRAINERS
    from training.trainer import TrainConfig

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    tr = TRAINERS[method](data, TrainConfig(epochs=epochs, runs=runs, nodes=nodes, seed=0, patience=None,
                                            workers=workers))
    t_init = time.perf_counter() - t0

    def show(rec, _tr):
        print(f"  {method} epoch {rec['epoch']:>2}: {rec['t_epoch']:5.1f} s, train homotopy {rec['train_homotopy']:.2f}, "
              f"test {rec.get('test_homotopy', float('nan')):.2f}", flush=True)

    try:
        log = tr.train(callback=show)
    finally:
        tr.close()
    total = time.perf_counter() - t0
    plans = epochs * (runs * len(data.train) + len(data.test))
    return {
        "method": method, "total": total, "init": t_init, "epochs": len(log), "plans": plans,
        "plan_wall": sum(r["t_plan_wall"] for r in log),
        "plan_cpu": sum(r["t_plan_cpu"] for r in log),
        "collect_cpu": sum(r["t_collect_cpu"] for r in log) + tr.t_demo_collect,
        "update": sum(r["t_update"] for r in log),
        "epoch_median": statistics.median(r["t_epoch"] for r in log),
        "final_train_homotopy": log[-1]["train_homotopy"], "final_test_homotopy": log[-1].get("test_homotopy"),
    }


def report(r: dict, workers: int) -> None:
    other = r["total"] - r["plan_wall"] - r["update"]
    share = r["plan_wall"] / max(r["plan_cpu"] + r["collect_cpu"], 1e-9)
    print(f"\n{r['method']}: {r['epochs']} epochs, {r['plans']} plans, {r['total']:.1f} s in all "
          f"(median epoch {r['epoch_median']:.1f} s)")
    print(f"  planning + node collection in {workers} worker process(es): {r['plan_wall']:.1f} s wall "
          f"({r['plan_cpu']:.1f} s planning CPU, {r['collect_cpu']:.1f} s feature collection CPU; "
          f"wall/CPU {share:.2f})")
    print(f"  network updates: {r['update']:.1f} s; set-up (demo nodes, pre-training): {r['init']:.1f} s; "
          f"metrics, logging and the rest: {other - r['init']:.1f} s")
    print(f"  per plan: {1000 * r['plan_cpu'] / r['plans']:.1f} ms CPU")
    print(f"  ratio to the {TARGET_S:.0f} s target: {r['total'] / TARGET_S:.2f} "
          f"({'PASS' if r['total'] <= TARGET_S else 'FAIL'})")
    published = r["plans"] * RTIRL_PUBLISHED_S_PER_PLAN
    print(f"  RTIRL as published (2 s per plan) would spend {published / 3600:.1f} h planning the same "
          f"{r['plans']} queries: {published / r['total']:.0f}x this run's whole training")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--nodes", type=int, default=TRAIN_NODES)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=True,
                    help="also train NN-RTIRL, the same loop without D, for the GAN/NN time ratio (default on)")
    args = ap.parse_args()

    from storage.store import Store
    from training.data import TrainingData

    with tempfile.TemporaryDirectory() as tmp:
        store = Store(Path(tmp) / "bench.db")
        store.load_bundled()
        data = TrainingData.from_store(store, source="synthetic")
        store.close()
    workers = args.workers or os.cpu_count() or 1
    print(f"{data.summary()}; {args.epochs} epochs x {args.runs} plans per training scenario, "
          f"{args.nodes} nodes, {workers} worker(s), {os.cpu_count()} cores")
    results = [train("gan-rtirl", data, args.epochs, args.runs, args.nodes, args.workers)]
    if args.baseline:
        results.append(train("nn-rtirl", data, args.epochs, args.runs, args.nodes, args.workers))
    for r in results:
        report(r, workers)
    if args.baseline:
        g, n = results
        print(f"\nGAN-RTIRL / NN-RTIRL time: {g['total'] / n['total']:.2f} "
              f"(updates {g['update'] / max(n['update'], 1e-9):.2f})")
    return 0 if results[0]["total"] <= TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
