"""The cost network (NN-RRT* and the GAN generator) and the discriminator.

Shapes as the paper: G is 5 -> 10 sigmoid -> 1, made positive with a
softplus plus a small floor so that no edge is free; D is 6 -> hidden -> 1
probability, reading the five features and the cost G gave the node.

``forward`` keeps gradients for training; ``predict`` runs without them and
returns numpy. :class:`NumpyCostNet` is the same function in plain numpy:
it is what planning workers receive (a few hundred bytes, no torch needed).
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from planner.costs import DEFAULT_FLOOR

COST_FLOOR = DEFAULT_FLOOR
"""Smallest node cost a network can give (keeps every edge cost positive)."""
N_FEATURES = 5


class CostNet(nn.Module):
    """c(f) = softplus(W2 sigmoid(W1 f + b1) + b2) + floor."""

    def __init__(self, hidden: int = 10, floor: float = COST_FLOOR):
        super().__init__()
        self.hidden_layer = nn.Linear(N_FEATURES, hidden)
        self.out_layer = nn.Linear(hidden, 1)
        self.floor = float(floor)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        h = torch.sigmoid(self.hidden_layer(f))
        return nn.functional.softplus(self.out_layer(h)).squeeze(-1) + self.floor

    @torch.no_grad()
    def predict(self, features) -> np.ndarray:
        was = self.training
        self.eval()
        out = self.forward(torch.as_tensor(np.asarray(features, dtype=np.float32))).numpy().astype(np.float64)
        self.train(was)
        return out

    def to_numpy(self) -> NumpyCostNet:
        return NumpyCostNet(
            w1=self.hidden_layer.weight.detach().numpy().astype(np.float64).copy(),
            b1=self.hidden_layer.bias.detach().numpy().astype(np.float64).copy(),
            w2=self.out_layer.weight.detach().numpy().astype(np.float64).reshape(-1).copy(),
            b2=float(self.out_layer.bias.detach().numpy().reshape(())),
            floor=self.floor,
        )


@dataclass(frozen=True)
class NumpyCostNet:
    """CostNet's function in numpy (for planning workers and the app)."""

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: float
    floor: float

    def predict(self, features) -> np.ndarray:
        f = np.asarray(features, dtype=np.float64)
        h = 1.0 / (1.0 + np.exp(-(f @ self.w1.T + self.b1)))
        z = h @ self.w2 + self.b2
        return np.logaddexp(0.0, z) + self.floor


class Discriminator(nn.Module):
    """D(f, c): the probability that a node (features, cost) comes from a demonstration.

    ``logits_demo_is_high``: the raw output is a logit, large for demo nodes.
    """

    def __init__(self, hidden: int = 16):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(N_FEATURES + 1, hidden), nn.Tanh(), nn.Linear(hidden, 1))

    def logits(self, f: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([f, c.reshape(-1, 1)], dim=1)).squeeze(-1)

    def forward(self, f: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(f, c))


def state_dict_bytes(module: nn.Module) -> bytes:
    buf = io.BytesIO()
    torch.save(module.state_dict(), buf)
    return buf.getvalue()


def load_state_dict_bytes(module: nn.Module, data: bytes) -> nn.Module:
    module.load_state_dict(torch.load(io.BytesIO(data), weights_only=True))
    return module
