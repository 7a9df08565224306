"""Batched per-agent networks: the agents are a tensor dimension, not a Python loop.

:class:`AgentMLP` holds I independent MLPs (one per agent) as stacked weight tensors, so one
forward and one backward pass serve every agent. Each agent sees the full state (the paper's
setting) and outputs ``n_actions x n_quantiles`` values (``n_quantiles = 1``: a Q-function): the
fixed-quantile head of the paper.

:class:`ImplicitQuantileMLP` is the implicit quantile head (IQN, Dabney et al. 2018): the value of
a fraction ``tau`` in [0, 1] is ``Z_tau(s, a) = f(psi(s) * phi(tau))_a`` with ``psi`` the MLP torso
and the cosine embedding (their eq. (4))

    phi_h(tau) = ReLU( sum_{k=0}^{E-1} cos(pi k tau) w_kh + b_h ),

and ``f`` the linear output layer. IQN puts further layers after the product; here ``f`` is the
output layer alone, so that the value is linear in ``phi``: the mean over any fixed fractions
folds into one output layer (``W'_ha = mean_k phi_h(tau_k) W_ha``), and acting costs what a
Q-network costs (``docs/algorithms.md``). :func:`make_net` builds either from a :class:`NetSpec`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import torch
from torch import nn

#: The two heads: a fixed set of N quantiles (the paper's), or implicit quantiles (IQN).
QuantileHead = Literal["fixed", "implicit"]
QUANTILE_HEADS: tuple[QuantileHead, ...] = ("fixed", "implicit")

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

    head: QuantileHead = "fixed"
    """fixed: ``n_actions x n_quantiles`` outputs; implicit: ``n_actions`` outputs per fraction (IQN)."""

    embedding_dim: int = 64
    """E, cosines of the implicit head's fraction embedding (IQN: 64); unused by a fixed head."""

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

    @torch.no_grad()
    def folded_head(self, weights: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The output layer with the quantiles averaged by ``weights [N]`` (``None``: uniformly):
        ``(W' [I, H, A], b' [I, 1, A])`` with ``W'_ha = sum_j w_j W_h(a, j)``, so that ``relu(...) W' + b'``
        is ``sum_j w_j theta_j(s, a)``, the value a greedy policy maximises."""
        i, h = self.head.weight.shape[:2]
        a, n = self.spec.n_actions, self.spec.n_quantiles
        w = self.head.weight.detach().view(i, h, a, n)
        b = self.head.bias.detach().view(i, 1, a, n)
        if weights is None:
            return w.mean(dim=-1).contiguous(), b.mean(dim=-1).contiguous()
        wt = weights.to(w.dtype)
        return (w * wt).sum(dim=-1).contiguous(), (b * wt).sum(dim=-1).contiguous()


def cosine_features(taus: torch.Tensor, embedding_dim: int) -> torch.Tensor:
    """``taus [...] -> [..., E]``: ``cos(pi k tau)`` for ``k = 0 .. E - 1`` (IQN, eq. (4))."""
    k = torch.arange(embedding_dim, dtype=taus.dtype, device=taus.device)
    return torch.cos(math.pi * taus.unsqueeze(-1) * k)


class ImplicitQuantileMLP(nn.Module):
    """I implicit quantile networks in one module (see the module docstring).

    ``forward(obs [B, S], taus [B, T]) -> values [B, I, A, T]``: every agent's value at the fractions
    ``taus[b]`` (the same fractions for every agent, so that value decomposition sums quantiles at
    shared fractions); ``taus [1, T]``: the same fractions for every transition of the batch.
    """

    def __init__(self, spec: NetSpec) -> None:
        super().__init__()
        self.spec = spec
        dims = (spec.in_dim, *spec.hidden)
        self.hidden = nn.ModuleList(BatchedLinear(spec.n_agents, a, b) for a, b in itertools.pairwise(dims))
        self.embed = BatchedLinear(spec.n_agents, spec.embedding_dim, dims[-1])
        self.head = BatchedLinear(spec.n_agents, dims[-1], spec.n_actions)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The torso ``psi(s)``: ``obs [B, S] -> [I, B, H]``."""
        x = obs.unsqueeze(0).expand(self.spec.n_agents, obs.shape[0], obs.shape[-1])  # [I, B, S]
        for layer in self.hidden:
            x = torch.relu(layer(x))
        return x

    def embedding(self, taus: torch.Tensor) -> torch.Tensor:
        """``phi(tau)``: ``taus [R] -> [I, R, H]``."""
        cos = cosine_features(taus.reshape(-1), self.spec.embedding_dim)  # [R, E]
        return torch.relu(self.embed(cos.unsqueeze(0).expand(self.spec.n_agents, *cos.shape)))

    def quantiles(self, psi: torch.Tensor, taus: torch.Tensor) -> torch.Tensor:
        """``psi [I, B, H], taus [B, T] -> [B, I, A, T]``; ``taus [1, T]``: the same T fractions for
        the whole batch, computed as a fixed head of T quantiles whose output weights
        ``phi_h(tau_t) W_ha`` the embedding generates (one ``[B, H] x [H, T A]`` product per agent)."""
        i, b, h = psi.shape
        t, a = taus.shape[-1], self.spec.n_actions
        if taus.shape[0] == 1 and b != 1:
            phi = self.embedding(taus)  # [I, T, H]
            w = (phi.unsqueeze(-1) * self.head.weight.unsqueeze(1)).permute(0, 2, 1, 3)  # [I, H, T, A]
            out = torch.baddbmm(self.head.bias.repeat(1, 1, t), psi, w.reshape(i, h, t * a))  # [I, B, T A]
            return out.view(i, b, t, a).permute(1, 0, 3, 2)  # [B, I, A, T]
        phi = self.embedding(taus).view(i, b, t, h)  # [I, B, T, H]
        z = (psi.unsqueeze(2) * phi).view(i, b * t, h)  # [I, B T, H]
        out = self.head(z).view(i, b, t, a)  # [I, B, T, A]
        return out.permute(1, 0, 3, 2)  # [B, I, A, T]

    def forward(self, obs: torch.Tensor, taus: torch.Tensor) -> torch.Tensor:
        assert taus.dim() == 2 and taus.shape[0] in (1, obs.shape[0]), f"taus: expected [B, T]: {tuple(taus.shape)}"
        return self.quantiles(self.features(obs), taus)

    @torch.no_grad()
    def folded_head(self, fractions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The output layer averaged over the fixed ``fractions [K]``: ``(W' [I, H, A], b' [I, 1, A])``
        with ``W'_ha = (1/K) sum_k phi_h(tau_k) W_ha``, so that ``psi(s) W' + b'`` is the mean of the K
        values ``Z_{tau_k}(s, a)`` (the value is linear in ``phi``)."""
        phi_bar = self.embedding(fractions.to(self.head.weight.dtype)).mean(dim=1)  # [I, H]
        w = self.head.weight.detach() * phi_bar.unsqueeze(-1)  # [I, H, A]
        return w.contiguous(), self.head.bias.detach().clone()

    @torch.no_grad()
    def mean_values(self, obs: torch.Tensor, fractions: torch.Tensor) -> torch.Tensor:
        """``obs [B, S] -> [B, I, A]``: the mean of the values at the fixed ``fractions [K]``."""
        w, b = self.folded_head(fractions)
        return torch.baddbmm(b, self.features(obs), w).permute(1, 0, 2)

    def flops_per_sample(self, n_fractions: int = 1) -> int:
        """Multiply-adds x 2 of one forward pass for one input at ``n_fractions`` fractions, all agents."""
        dims = (self.spec.in_dim, *self.spec.hidden)
        torso = sum(a * b for a, b in itertools.pairwise(dims))
        per_tau = self.spec.embedding_dim * dims[-1] + dims[-1] * (1 + self.spec.n_actions)
        return 2 * self.spec.n_agents * (torso + n_fractions * per_tau)


ValueNet = AgentMLP | ImplicitQuantileMLP


def make_net(spec: NetSpec) -> AgentMLP | ImplicitQuantileMLP:
    """The network of ``spec``: :class:`AgentMLP` (fixed head) or :class:`ImplicitQuantileMLP`."""
    return ImplicitQuantileMLP(spec) if spec.head == "implicit" else AgentMLP(spec)
