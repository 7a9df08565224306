"""Batched per-agent networks: the agents are a tensor dimension, not a Python loop.

:class:`AgentMLP` holds I independent MLPs (one per agent) as stacked weight tensors, so one
forward and one backward pass serve every agent. Each agent sees the full state (the paper's
setting) and outputs ``n_actions x n_quantiles`` values (``n_quantiles = 1``: a Q-function).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import torch
from torch import nn

#: How per-agent values form the value the TD error is computed on.
#: ``independent``: each agent's own value (eqs. (15), (17)); ``vdn``: their sum (eqs. (20), (24)).
Mixing = Literal["independent", "vdn"]
MIXINGS: tuple[Mixing, ...] = ("independent", "vdn")


@dataclass(frozen=True)
class NetSpec:
    """Shape of the per-agent networks (saved with every policy and checkpoint)."""

    n_agents: int
    """I, the number of agents (independent networks)."""

    in_dim: int
    """Input size: the state dimension 2 I + M."""

    n_actions: int
    """Actions per agent, 5 (M + 1)."""

    n_quantiles: int = 1
    """N, values per action (1: expected value; N > 1: quantiles)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths (ReLU), as published: two layers of 256."""

    def to_dict(self) -> dict[str, object]:
        out = asdict(self)
        out["hidden"] = list(self.hidden)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> NetSpec:
        d: dict[str, Any] = dict(data)
        d["hidden"] = tuple(d["hidden"])
        return cls(**d)


class BatchedLinear(nn.Module):
    """I independent linear layers: ``x [I, B, in] -> [I, B, out]`` with one batched matmul."""

    def __init__(self, n_agents: int, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n_agents, in_dim, out_dim))  # [I, in, out]
        self.bias = nn.Parameter(torch.empty(n_agents, 1, out_dim))  # [I, 1, out]
        # The default initialisation of nn.Linear (Kaiming-uniform weights, uniform bias), per agent.
        bound = 1.0 / math.sqrt(in_dim)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)  # [I, B, out]


class AgentMLP(nn.Module):
    """I MLPs in one module. ``forward(obs [B, in]) -> values [B, I, n_actions, n_quantiles]``."""

    def __init__(self, spec: NetSpec) -> None:
        super().__init__()
        self.spec = spec
        dims = (spec.in_dim, *spec.hidden)
        self.hidden = nn.ModuleList(BatchedLinear(spec.n_agents, a, b) for a, b in itertools.pairwise(dims))
        self.head = BatchedLinear(spec.n_agents, dims[-1], spec.n_actions * spec.n_quantiles)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        batch = obs.shape[0]
        x = obs.unsqueeze(0).expand(self.spec.n_agents, batch, obs.shape[-1])  # [I, B, in]
        for layer in self.hidden:
            x = torch.relu(layer(x))  # [I, B, hidden]
        out = self.head(x)  # [I, B, A * N]
        out = out.view(self.spec.n_agents, batch, self.spec.n_actions, self.spec.n_quantiles)
        return out.permute(1, 0, 2, 3)  # [B, I, A, N]

    def flops_per_sample(self) -> int:
        """Multiply-adds x 2 of one forward pass for one input, all agents."""
        dims = (self.spec.in_dim, *self.spec.hidden, self.spec.n_actions * self.spec.n_quantiles)
        return 2 * self.spec.n_agents * sum(a * b for a, b in itertools.pairwise(dims))
