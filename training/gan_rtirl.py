"""GAN-RTIRL, the paper's Algorithm 1 (the reading is in docs/gan-rtirl.md).

Per epoch: ``plan_batch`` (plan every training scenario R times with the
generator G's cost), ``collect_nodes`` (0.1 m samples of planned paths),
``train_disc`` (D learns to tell demonstration nodes from planned nodes by
(features, cost); the planned side also holds the last epochs' nodes, D's
memory), ``train_gen`` (G moves its cost on every node by D's
judgement: down where D takes the node for a demonstration node, up where
it recognises a planned one, weighted by 2 D - 1 and scaled to the NN
signal's total magnitude, so D sets the direction and the schedule the size).
In the first ``pretrain_gen_epochs`` (10) epochs G learns by NN-RTIRL's own
signal while D trains beside it: Algorithm 1's pre-training of G and D.

Conventions in names: ``logits_demo_is_high`` (D's logit is large for
demonstration nodes) and ``labels_demo_is_one``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from training.budget import PRETRAIN_GEN_EPOCHS
from training.data import with_past_plans
from training.networks import Discriminator, load_state_dict_bytes, state_dict_bytes
from training.nn_rtirl import NnRtirlTrainer, _load_opt, _opt_bytes
from training.trainer import PlanBatch

CHANCE_ACC = 0.55
"""Below this accuracy on fresh nodes, D is at chance for the log."""


class GanRtirlTrainer(NnRtirlTrainer):
    kind = "gan-rtirl"
    planner = "gan-rrt*"

    def __init__(self, data, config=None, executor=None, disc_hidden: int = 16, disc_lr: float = 0.01,
                 disc_steps: int = 60, pretrain_disc_steps: int = 240, match_step: bool = True,
                 disc_weighting: str = "scenario", disc_history: int = 5, hold_at_chance: bool = False,
                 pretrain_gen_epochs: int = PRETRAIN_GEN_EPOCHS, **kw):
        if kw.get("plan_history"):
            raise ValueError("plan_history is NN-RTIRL's; GAN-RTIRL's memory of past plans is D's (disc_history)")
        super().__init__(data, config, executor, **kw)
        self.disc_hidden, self.disc_lr = disc_hidden, disc_lr
        self.disc_steps, self.pretrain_disc_steps = disc_steps, pretrain_disc_steps
        torch.manual_seed(self.config.seed + 1)
        self.disc = Discriminator(hidden=disc_hidden)
        self.disc_opt = torch.optim.Adam(self.disc.parameters(), lr=disc_lr)
        self._plan_nodes = None
        self.match_step = bool(match_step)
        """Rescale G's signal to the NN signal's total magnitude (D sets only the direction)."""
        self.hold_at_chance = bool(hold_at_chance)
        """Leave G as it is in an epoch whose D is at chance (``disc/at_chance``): there the
        rescaled signal is D's noise at full size (off: by cross-validation +0.3 points, not adopted;
        docs/results.md, "Holding G when D is at chance")."""
        if int(pretrain_gen_epochs) < 0:
            raise ValueError(f"pretrain_gen_epochs: a number of epochs >= 0, got {pretrain_gen_epochs!r}")
        self.pretrain_gen_epochs = int(pretrain_gen_epochs)
        """G learns by the NN-RTIRL signal (D's judgement unused) in this many first epochs, while D
        trains on their plans as always: Algorithm 1's "pre-train G" read as G pre-trained by NN-RTIRL
        (by cross-validation +2.9 points, adopted 2026-12-21; 0: G starts from the flat cost and D's
        judgement moves it from the first epoch, as until then; docs/results.md, "Pre-training G by
        NN-RTIRL"). A run's checkpoint keeps it, so a resume goes on as the run began."""
        if disc_weighting not in ("node", "scenario"):
            raise ValueError(f"disc_weighting: 'node' or 'scenario', got {disc_weighting!r}")
        self.disc_weighting = disc_weighting
        """"scenario": D weighs nodes as G's signal does (each scenario once, by
        path length), so that 2 D - 1 estimates the density ratio of those very
        weights (docs/gan-rtirl.md); "node": every node the same (until 2026-12)."""
        if int(disc_history) < 0:
            raise ValueError(f"disc_history: a number of past epochs >= 0, got {disc_history!r}")
        self.disc_history = int(disc_history)
        """D also sees the planned nodes of this many past epochs (half the planned
        side's weight, the current epoch the other half), so that a node the
        planner used to visit stays recognisable as planned (a history buffer
        against the two-state cycle, docs/gan-rtirl.md; 0 = none, as until
        2026-12-13)."""
        self._history: list[tuple[np.ndarray, np.ndarray]] = []
        """(nodes, the weights D gave them) of the last ``disc_history`` epochs."""

    # ----------------------------------------------------------------- the two steps

    def _costs(self, f: torch.Tensor) -> torch.Tensor:
        """G's cost relative to its mean over the reference cells (D's 6th input)."""
        with torch.no_grad():
            return self.net(f) / self.net(self.ref).mean()

    def train_disc(self, demo_nodes=None, plan_nodes=None, steps: int | None = None,
                   demo_weights=None, plan_weights=None, fresh: int | None = None) -> dict:
        """Update D on demo nodes (label 1) vs planned nodes (label 0), each set
        weighing one half, spread over its nodes by ``*_weights`` (uniformly
        when not given). Accuracy is measured on these nodes *before* the
        update, i.e. on planned nodes D has not seen yet: the first ``fresh``
        planned nodes (this epoch's; the rest is D's memory of past epochs)."""
        if plan_nodes is None:
            if self._plan_nodes is None:
                raise RuntimeError("no planned nodes: call plan_batch() and collect_nodes() first")
            plan_nodes = self._plan_nodes
        demo_f = torch.as_tensor(self.demo_nodes if demo_nodes is None else demo_nodes)
        plan_f = torch.as_tensor(plan_nodes)
        x_f = torch.cat([demo_f, plan_f])
        x_c = self._costs(x_f)
        labels_demo_is_one = torch.cat([torch.ones(len(demo_f)), torch.zeros(len(plan_f))])

        def half(weights, n):
            w = torch.full((n,), 1.0) if weights is None else torch.as_tensor(weights, dtype=torch.float32)
            return 0.5 * w / w.sum()

        w = torch.cat([half(demo_weights, len(demo_f)), half(plan_weights, len(plan_f))])
        bce = nn.BCEWithLogitsLoss(reduction="none")

        n_fresh = len(plan_f) if fresh is None else int(fresh)

        def acc_of(logits_demo_is_high):
            pred = (logits_demo_is_high > 0).float()
            hit = (pred == labels_demo_is_one).float()
            return (float(hit[: len(demo_f)].mean()), float(hit[len(demo_f):len(demo_f) + n_fresh].mean()))

        with torch.no_grad():
            logits = self.disc.logits(x_f, x_c)
            loss_before = float((w * bce(logits, labels_demo_is_one)).sum())
            acc_demo, acc_plan = acc_of(logits)
        for _ in range(steps if steps is not None else self.disc_steps):
            self.disc_opt.zero_grad()
            loss = (w * bce(self.disc.logits(x_f, x_c), labels_demo_is_one)).sum()
            loss.backward()
            self.disc_opt.step()
        with torch.no_grad():
            logits = self.disc.logits(x_f, x_c)
            loss_after = float((w * bce(logits, labels_demo_is_one)).sum())
            acc_demo_after, acc_plan_after = acc_of(logits)
        acc = (acc_demo + acc_plan) / 2
        return {"disc/loss_before": loss_before, "disc/loss": loss_after, "disc/acc": acc,
                "disc/acc_demo": acc_demo, "disc/acc_plan": acc_plan,
                "disc/acc_after": (acc_demo_after + acc_plan_after) / 2,
                "disc/at_chance": bool(max(acc, (acc_demo_after + acc_plan_after) / 2) < CHANCE_ACC
                                       and abs(loss_after - math.log(2)) < 0.02)}

    def node_weights(self, demo_f, plan_f, plan_w):
        """G's signal, node by node: 2 D(f, c) - 1, on both node sets.

        The NN-RTIRL gradient E_demo[grad c] - E_plan[grad c] equals
        E_mix[(2 D* - 1) grad c] over the mixture of both node sets, with D*
        the optimal discriminator p_demo / (p_demo + p_plan) (balanced
        classes). Using the trained D in place of D* turns the +-1 labels of
        the NN signal into D's smoothed judgement: a node where D cannot tell
        the sets apart pushes nothing, a node D recognises as typically planned
        pushes its cost up, one it takes for a demonstration node pulls it
        down (docs/gan-rtirl.md). With ``match_step`` the whole signal is
        rescaled to the NN signal's size, so "nothing" holds node against node
        only: in an epoch where D is at chance everywhere, what is left of
        2 D - 1 is its noise, rescaled to a full step (``hold_at_chance``).
        """
        with torch.no_grad():
            wd = 2.0 * self.disc(demo_f, self._costs(demo_f)) - 1.0
            wp = 2.0 * self.disc(plan_f, self._costs(plan_f)) - 1.0
        # the planned nodes carry the same total mass as the demonstration nodes,
        # as in the mixture the identity above is taken over
        plan_mass = plan_w * (self._demo_w.sum() / plan_w.sum())
        w_demo, w_plan = self._demo_w * wd, plan_mass * wp
        if self.match_step:
            total = self._demo_w.sum() + plan_mass.sum()
            scale = total / (w_demo.abs().sum() + w_plan.abs().sum()).clamp_min(1e-9)
            w_demo, w_plan = w_demo * scale, w_plan * scale
        return w_demo, w_plan

    def update(self, batch: PlanBatch) -> dict:
        plan_nodes, plan_weights, _ = self.collect_nodes(batch)
        self._plan_nodes = plan_nodes
        torch.manual_seed(self.config.seed * 1000 + self.epoch)
        steps = self.pretrain_disc_steps if self.epoch == 0 else self.disc_steps
        if self.disc_weighting == "scenario":
            demo_w, plan_w = self.demo_weights, np.asarray(plan_weights, dtype=np.float64)
        else:  # every node the same
            demo_w, plan_w = None, np.ones(len(plan_nodes))
        d_plan_nodes, d_plan_weights = self._with_history(plan_nodes, plan_w)
        d_stats = self.train_disc(plan_nodes=d_plan_nodes, steps=steps, demo_weights=demo_w,
                                  plan_weights=d_plan_weights, fresh=len(plan_nodes))
        if self.disc_history:
            self._history = (self._history + [(plan_nodes, plan_w)])[-self.disc_history:]
        for g in self.opt.param_groups:
            g["lr"] = self._lr_now()
        plan_f, plan_w = torch.as_tensor(plan_nodes), torch.as_tensor(plan_weights, dtype=torch.float32)
        if self.epoch < self.pretrain_gen_epochs:  # G's pre-training: the NN signal; D trained above, unheard
            signal = NnRtirlTrainer.node_weights(self, self._demo_f, plan_f, plan_w)
            return {**d_stats, **self.train_gen(self._demo_f, plan_f, plan_w, signal=signal), "gen/pretrain": True}
        if self.hold_at_chance and d_stats["disc/at_chance"]:
            return {**d_stats, "gen/held": True}
        return {**d_stats, **self.train_gen(self._demo_f, plan_f, plan_w)}

    def converged(self) -> bool:
        """As every trainer, counting only the epochs whose class change D's signal made (planned
        paths that stopped changing under the NN signal say nothing of what D's signal does). The
        first epoch after the pre-training plans with the last pre-trained G, so its class change
        is the NN signal's too: with 10 pre-training epochs and a patience of 3 the earliest stop
        reads epochs 12-14."""
        patience = self.config.patience
        if patience is not None and self.epoch <= self.pretrain_gen_epochs + patience:
            return False
        return super().converged()

    def _with_history(self, plan_nodes, plan_weights):
        """The planned side of D's data: this epoch's nodes, plus the stored
        past epochs' (each past epoch weighing the same, together one half)."""
        return with_past_plans(plan_nodes, plan_weights, self._history, per_epoch=True)

    # ----------------------------------------------------------------- state

    def state_dict(self) -> dict:
        return {**super().state_dict(), "disc": state_dict_bytes(self.disc), "disc_opt": _opt_bytes(self.disc_opt),
                "disc_history": list(self._history), "pretrain_gen_epochs": self.pretrain_gen_epochs}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        load_state_dict_bytes(self.disc, state["disc"])
        _load_opt(self.disc_opt, state["disc_opt"])
        self._history = list(state.get("disc_history", []))
        # a checkpoint from before the option was trained without G's pre-training
        self.pretrain_gen_epochs = int(state.get("pretrain_gen_epochs", 0))

    def model_params(self) -> dict:
        return {**super().model_params(), "disc_hidden": self.disc_hidden, "disc_lr": self.disc_lr,
                "disc_steps": self.disc_steps, "match_step": self.match_step,
                "disc_weighting": self.disc_weighting, "disc_history": self.disc_history,
                **({"hold_at_chance": True} if self.hold_at_chance else {}),
                "pretrain_gen_epochs": self.pretrain_gen_epochs}


def discriminator_learned(log: list[dict]) -> bool:
    """False when D sat at chance throughout (acc < 55% and loss ~ ln 2 every epoch)."""
    flags = [r.get("disc/at_chance") for r in log if "disc/at_chance" in r]
    return bool(flags) and not all(flags)

