"""NN-RTIRL: the RTIRL loop training the 5-10-1 sigmoid cost network.

The RTIRL signal on a network: lower the cost on demonstration nodes, raise
it on planned nodes. With c the network's node cost and the trapezoid
weights of the 0.1 m samples, the loss per epoch is

    L = (1/S) sum_s [ mean_demos C_s(z_demo) - mean_plans C_s(z_plan) ] / c_ref

where C(z) = sum over the path's nodes of c(f) * ds is a path's cost, S the
number of training scenarios and c_ref the mean cost over a fixed sample of
map cells (the planner only sees cost ratios, so L is made scale-free; the
sample is what keeps the network from winning by inflating every cost).
A few Adam steps per epoch, with the step size shrinking as RTIRL's
(lr / stab). The generator of GAN-RTIRL has the same network and the same
start; only the per-node weights of this signal differ (gan_rtirl.py).
"""

from __future__ import annotations

import hashlib

import numpy as np
import torch

from planner.planners import features_for
from training.data import with_past_plans
from training.networks import COST_FLOOR, CostNet, load_state_dict_bytes, state_dict_bytes
from training.rtirl import STAB_START, STAB_STEP
from training.trainer import IrlTrainer, PlanBatch

REFERENCE_CELLS = 20000
PRETRAIN_STEPS = 300
FLAT_STARTS_KEPT = 16
_FLAT_STARTS: dict[bytes, dict[str, torch.Tensor]] = {}
"""Flat starts computed in this process, by what they depend on (``NnRtirlTrainer._pretrain``)."""


def reference_features(data, n: int = REFERENCE_CELLS, seed: int = 0) -> np.ndarray:
    """Features of ``n`` random robot-free cells over the training scenarios."""
    rng = np.random.default_rng(seed)
    per = max(1, n // max(1, len(data.train)))
    out = []
    for s in data.train:
        fg = features_for(s)
        free = np.flatnonzero(s.map.robot_free.ravel())
        pick = rng.choice(free, size=min(per, len(free)), replace=False)
        out.append(fg.data.reshape(5, -1)[:, pick].T)
    return np.concatenate(out).astype(np.float32)


class NnRtirlTrainer(IrlTrainer):
    kind = "nn-rtirl"
    planner = "nn-rrt*"

    def __init__(self, data, config=None, executor=None, hidden: int = 10, lr: float = 0.02, steps: int = 40,
                 weight_decay: float = 1e-4, floor: float = COST_FLOOR, plan_history: int = 0):
        super().__init__(data, config, executor)
        self.hidden, self.lr, self.steps, self.weight_decay, self.floor = hidden, lr, steps, weight_decay, floor
        if int(plan_history) < 0:
            raise ValueError(f"plan_history: a number of past epochs >= 0, got {plan_history!r}")
        self.plan_history = int(plan_history)
        """The planned side of the signal also holds the planned nodes of this many
        past epochs (this epoch one half, the stored ones the other), as GAN-RTIRL's
        D remembers them (``disc_history``); 0 = none, the paper's NN-RTIRL. A
        diagnostic of the ablation (docs/results.md), off by default."""
        self._plan_history: list[tuple[np.ndarray, np.ndarray]] = []
        torch.manual_seed(self.config.seed)
        self.net = CostNet(hidden=hidden, floor=floor)
        self.ref = torch.as_tensor(reference_features(data, seed=self.config.seed))
        self._pretrain()
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr, weight_decay=weight_decay)
        self._demo_f = torch.as_tensor(self.demo_nodes)
        self._demo_w = torch.as_tensor(self.demo_weights, dtype=torch.float32)

    def _pretrain(self) -> None:
        """Start from a flat cost (c = 1 everywhere): the first plans are shortest paths.

        The flat start is a function of the network's initial weights (its seed), its floor
        and the reference cells alone, and takes a few seconds (300 Adam steps on 20000
        cells): a process that builds several trainers on the same data and seed (NN-RTIRL
        and GAN-RTIRL side by side in tools/results.py, the tests) computes it once."""
        key = hashlib.sha256(repr((self.floor, PRETRAIN_STEPS)).encode()
                             + b"".join(v.detach().numpy().tobytes() for v in self.net.state_dict().values())
                             + self.ref.numpy().tobytes()).digest()
        if key in _FLAT_STARTS:
            self.net.load_state_dict(_FLAT_STARTS[key])
            return
        opt = torch.optim.Adam(self.net.parameters(), lr=0.05)
        for _ in range(PRETRAIN_STEPS):
            opt.zero_grad()
            loss = ((self.net(self.ref) - 1.0) ** 2).mean()
            loss.backward()
            opt.step()
        if len(_FLAT_STARTS) >= FLAT_STARTS_KEPT:
            del _FLAT_STARTS[next(iter(_FLAT_STARTS))]  # the oldest
        _FLAT_STARTS[key] = {k: v.detach().clone() for k, v in self.net.state_dict().items()}

    def cost_model(self):
        from planner.costs import NetworkCost

        return NetworkCost(self.net.to_numpy())

    def _lr_now(self) -> float:
        stab = STAB_START + STAB_STEP * self.epoch
        return self.lr / stab

    def node_weights(self, demo_f, plan_f, plan_w) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-node weights of the signal: + on demo nodes (lower), - on planned (raise)."""
        return self._demo_w, -plan_w

    def update(self, batch: PlanBatch) -> dict:
        plan_nodes, plan_weights, _ = self.collect_nodes(batch)
        if self.plan_history:
            plan_nodes, plan_weights = self._with_plan_history(plan_nodes, np.asarray(plan_weights, dtype=np.float64))
        plan_f = torch.as_tensor(plan_nodes)
        plan_w = torch.as_tensor(plan_weights, dtype=torch.float32)
        torch.manual_seed(self.config.seed * 1000 + self.epoch)
        for g in self.opt.param_groups:
            g["lr"] = self._lr_now()
        return self.train_gen(self._demo_f, plan_f, plan_w)

    def _with_plan_history(self, nodes: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """This epoch's planned nodes at half their weight, plus each of the stored
        epochs' at 1/(2K) of theirs (the planner's recent paths, in path-length units)."""
        past = self._plan_history
        self._plan_history = (past + [(nodes, weights)])[-self.plan_history:]
        return with_past_plans(nodes, weights, past, per_epoch=False)

    def train_gen(self, demo_f, plan_f, plan_w, signal=None) -> dict:
        """``self.steps`` Adam steps on the signal's loss; ``signal`` = (demo, planned) node
        weights, ``node_weights``' when not given."""
        s = float(len(self.data.train))
        w_demo, w_plan = self.node_weights(demo_f, plan_f, plan_w) if signal is None else signal
        first = last = None
        for _ in range(self.steps):
            self.opt.zero_grad()
            scale = self.net(self.ref).mean()
            loss = ((w_demo * self.net(demo_f)).sum() + (w_plan * self.net(plan_f)).sum()) / (s * scale)
            loss.backward()
            self.opt.step()
            last = loss.item()
            first = last if first is None else first
        return {"gen/loss_first": first, "gen/loss": last}

    def state_dict(self) -> dict:
        return {**super().state_dict(), "net": state_dict_bytes(self.net), "opt": _opt_bytes(self.opt),
                "plan_history": list(self._plan_history)}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        load_state_dict_bytes(self.net, state["net"])
        _load_opt(self.opt, state["opt"])
        self._plan_history = list(state.get("plan_history", []))

    def weights_bytes(self) -> bytes:
        return state_dict_bytes(self.net)

    def model_params(self) -> dict:
        return {**super().model_params(), "hidden": self.hidden, "floor": self.floor, "lr": self.lr, "steps": self.steps,
                "weight_decay": self.weight_decay, **({"plan_history": self.plan_history} if self.plan_history else {})}


def _opt_bytes(opt) -> bytes:
    import io

    buf = io.BytesIO()
    torch.save(opt.state_dict(), buf)
    return buf.getvalue()


def _load_opt(opt, data: bytes) -> None:
    import io

    opt.load_state_dict(torch.load(io.BytesIO(data), weights_only=True))
