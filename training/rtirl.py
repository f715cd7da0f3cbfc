"""RTIRL: linear feature weights learned with the upo_nav_irl update.

After planning every training scenario R times with the weights w:

    w <- max(0, w - (alpha / stab) * (F_demo - F_plan)),   then w <- w / sum(w)

with F the feature counts (design.md), F_demo the mean over a scenario's
demonstrations, F_plan the mean over its R plans, both averaged over the
training scenarios (the batch form of upo_nav_irl's per-demonstration
step: one planning pass per epoch serves every demonstration); alpha = 0.2
and stab = 1 + 0.1 * (epoch - 1), so the step shrinks as training goes on.
"""

from __future__ import annotations

import numpy as np

from planner.costs import DEFAULT_FLOOR, LinearFeatureCost
from planner.features import FEATURE_NAMES
from training.registry import linear_weights_bytes
from training.trainer import IrlTrainer, PlanBatch

ALPHA = 0.2
STAB_START = 1.0
STAB_STEP = 0.1
FLOOR = DEFAULT_FLOOR


def rtirl_step(w: np.ndarray, f_demo: np.ndarray, f_plan: np.ndarray, epoch: int, alpha: float = ALPHA) -> np.ndarray:
    """One RTIRL update of the weights (``epoch`` counts from 1)."""
    stab = STAB_START + STAB_STEP * (epoch - 1)
    w = np.maximum(0.0, np.asarray(w, dtype=np.float64) - (alpha / stab) * (np.asarray(f_demo) - np.asarray(f_plan)))
    total = w.sum()
    return w / total if total > 0 else np.full_like(w, 1.0 / len(w))


class RtirlTrainer(IrlTrainer):
    kind = "rtirl"
    planner = "rtirl"

    def __init__(self, data, config=None, executor=None, floor: float = FLOOR):
        super().__init__(data, config, executor)
        self.floor = float(floor)
        self.w = np.full(len(FEATURE_NAMES), 1.0 / len(FEATURE_NAMES))

    def cost_model(self):
        return LinearFeatureCost(self.w, floor=self.floor)

    def update(self, batch: PlanBatch) -> dict:
        pairs = self.mean_counts(batch)
        f_demo = np.mean([p[0] for p in pairs.values()], axis=0)
        f_plan = np.mean([p[1] for p in pairs.values()], axis=0)
        self.w = rtirl_step(self.w, f_demo, f_plan, self.epoch + 1)
        return {"loss": float(np.abs(f_demo - f_plan).sum() / 5),
                **{f"w_{n}": float(v) for n, v in zip(FEATURE_NAMES, self.w)}}

    def state_dict(self) -> dict:
        return {**super().state_dict(), "w": self.w.tolist()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.w = np.array(state["w"], dtype=np.float64)

    def weights_bytes(self) -> bytes:
        return linear_weights_bytes(self.w)

    def model_params(self) -> dict:
        return {**super().model_params(), "floor": self.floor, "features": list(FEATURE_NAMES), "alpha": ALPHA}
