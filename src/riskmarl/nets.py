"""Batched per-agent networks: the agents are a tensor dimension, not a Python loop.

:class:`AgentMLP` holds I independent MLPs (one per agent) as stacked weight tensors, so one
forward and one backward pass serve every agent. Each agent sees the full state (the paper's
setting) and outputs ``n_actions x n_quantiles`` values (``n_quantiles = 1``: a Q-function): the
fixed-quantile head of the paper.

**Per-agent observations** (``NetSpec.per_agent_obs``): agent i's network reads its own
observation ``obs[:, i]`` of ``obs [B, I, O]`` instead of the shared state ``[B, S]`` (a PettingZoo
env's per-agent observations); the input is transposed to ``[I, B, O]``, never copied per agent.
**Agent index** (``NetSpec.agent_id``): a one-hot agent index ``e_i`` is appended to agent i's input,
``x_i = [o_i, e_i]`` (the first layer has ``in_dim + I`` inputs). Since agent i's one-hot has its
single 1 at column ``in_dim + i``, ``[o_i, e_i] W_i + b_i = o_i W_i[:in_dim] + (b_i + W_i[in_dim + i])``:
the product is computed in that folded form, and only row ``in_dim + i`` of agent i's weights is used.
(The agents' networks are separate, so the index adds an input the network could not otherwise
tell apart only where parameters are shared; here it is a per-agent input constant.)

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

from riskmarl.errors import ConfigError

#: The two heads: a fixed set of N quantiles (the paper's), or implicit quantiles (IQN).
QuantileHead = Literal["fixed", "implicit"]
QUANTILE_HEADS: tuple[QuantileHead, ...] = ("fixed", "implicit")

#: How per-agent values form the value the TD error is computed on.
#: ``independent``: each agent's own value (eqs. (15), (17)); ``vdn``: their sum (eqs. (20), (24));
#: ``qmix``: a monotonic mixing network of the global state (Rashid et al. 2018; :mod:`riskmarl.mixers`).
Mixing = Literal["independent", "vdn", "qmix"]
MIXINGS: tuple[Mixing, ...] = ("independent", "vdn", "qmix")


#: The most parameters the networks of one model may have (2^27, 512 MiB of float32 per copy;
#: training holds about six copies: weights, target, gradients, Adam's two moments, a best copy).
MAX_NET_PARAMETERS = 2**27


@dataclass(frozen=True)
class NetSpec:
    """Shape of the per-agent networks (saved with every policy and checkpoint)."""

    n_agents: int
    """I, the number of agents (independent networks)."""

    in_dim: int
    """Input size of each agent's observation: the UAV env's shared state (2 I + M), or the per-agent
    observation size O with ``per_agent_obs``."""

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

    per_agent_obs: bool = False
    """False: every agent reads the shared state ``[B, in_dim]`` (the UAV env); True: agent i reads
    ``obs[:, i]`` of per-agent observations ``[B, I, in_dim]``. (Files written before: False.)"""

    agent_id: bool = False
    """True: a one-hot agent index is appended to each agent's input (``in_dim + I`` inputs)."""

    def __post_init__(self) -> None:
        if self.agent_id and not self.hidden:
            raise ValueError("agent_id: needs at least one hidden layer")
        count = self.parameter_count()
        if count > MAX_NET_PARAMETERS:
            raise ConfigError(
                f"hidden / n_quantiles: networks of {count:,} parameters ({list(self.hidden)} hidden, "
                f"{self.n_actions} actions x {self.n_quantiles} values, {self.n_agents} agents; "
                f"{count * 4 / 2**30:.3g} GiB per copy); allowed: at most {MAX_NET_PARAMETERS:,} parameters"
            )

    def parameter_count(self) -> int:
        """Weights and biases of all I networks (computed before anything is allocated)."""
        outputs = self.n_actions * (self.n_quantiles if self.head == "fixed" else 1)
        torso = (self.in_dim + (self.n_agents if self.agent_id else 0), *self.hidden)
        count = sum(a * b + b for a, b in itertools.pairwise((*torso, outputs)))
        if self.head == "implicit":
            count += self.embedding_dim * torso[-1] + torso[-1]
        return int(self.n_agents) * count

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


def agent_inputs(obs: torch.Tensor, spec: NetSpec) -> torch.Tensor:
    """The networks' input ``[I, B, in_dim]``: the shared state ``[B, in_dim]`` seen by every agent
    (a broadcast view), or per-agent observations ``[B, I, in_dim]`` transposed (``per_agent_obs``)."""
    if spec.per_agent_obs:
        assert obs.dim() == 3 and obs.shape[1] == spec.n_agents, (
            f"obs: expected [B, {spec.n_agents}, {spec.in_dim}] (per-agent observations), found {tuple(obs.shape)}"
        )
        return obs.transpose(0, 1)  # [I, B, O]
    assert obs.dim() == 2, f"obs: expected [B, {spec.in_dim}] (the shared state), found {tuple(obs.shape)}"
    return obs.unsqueeze(0).expand(spec.n_agents, obs.shape[0], obs.shape[-1])  # [I, B, S]


def input_layer(layer: BatchedLinear, spec: NetSpec) -> tuple[torch.Tensor, torch.Tensor]:
    """The first layer's ``(W [I, in_dim, out], b [I, 1, out])`` as applied to the observation:
    with ``agent_id`` agent i's one-hot column is folded into its bias, ``b_i + W_i[in_dim + i]``
    (the same function as appending the one-hot; see the module docstring)."""
    if not spec.agent_id:
        return layer.weight, layer.bias
    index = torch.arange(spec.n_agents, device=layer.weight.device)
    id_rows = layer.weight[index, spec.in_dim + index]  # [I, out]: W_i[in_dim + i]
    return layer.weight[:, : spec.in_dim], layer.bias + id_rows.unsqueeze(1)


def first_in_dim(spec: NetSpec) -> int:
    """Inputs of the first layer: ``in_dim``, plus I with ``agent_id``."""
    return spec.in_dim + (spec.n_agents if spec.agent_id else 0)


def _torso(hidden: nn.ModuleList, x: torch.Tensor, spec: NetSpec) -> torch.Tensor:
    """The hidden layers (ReLU) on ``x [I, B, in_dim]`` -> ``[I, B, H]``."""
    for k, layer in enumerate(hidden):
        assert isinstance(layer, BatchedLinear)
        if k == 0 and spec.agent_id:
            w, b = input_layer(layer, spec)
            x = torch.relu(torch.baddbmm(b, x, w))
        else:
            x = torch.relu(layer(x))  # [I, B, hidden]
    return x


class AgentMLP(nn.Module):
    """I MLPs in one module. ``forward(obs [B, in]) -> values [B, I, n_actions, n_quantiles]``;
    ``obs [B, I, in]`` with ``spec.per_agent_obs``."""

    def __init__(self, spec: NetSpec) -> None:
        super().__init__()
        self.spec = spec
        dims = (first_in_dim(spec), *spec.hidden)
        self.hidden = nn.ModuleList(BatchedLinear(spec.n_agents, a, b) for a, b in itertools.pairwise(dims))
        self.head = BatchedLinear(spec.n_agents, dims[-1], spec.n_actions * spec.n_quantiles)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        batch = obs.shape[0]
        spec = self.spec
        x = agent_inputs(obs, spec)  # [I, B, in]
        if spec.agent_id:
            x = _torso(self.hidden, x, spec)
        else:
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
        wt = weights.to(device=w.device, dtype=w.dtype)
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
    ``obs [B, I, O]`` with ``spec.per_agent_obs``.
    """

    def __init__(self, spec: NetSpec) -> None:
        super().__init__()
        self.spec = spec
        dims = (first_in_dim(spec), *spec.hidden)
        self.hidden = nn.ModuleList(BatchedLinear(spec.n_agents, a, b) for a, b in itertools.pairwise(dims))
        self.embed = BatchedLinear(spec.n_agents, spec.embedding_dim, dims[-1])
        self.head = BatchedLinear(spec.n_agents, dims[-1], spec.n_actions)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The torso ``psi(s)``: ``obs [B, S] -> [I, B, H]`` (``[B, I, O]`` with ``per_agent_obs``)."""
        x = agent_inputs(obs, self.spec)  # [I, B, S]
        if self.spec.agent_id:
            return _torso(self.hidden, x, self.spec)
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
        phi_bar = self.embedding(fractions.to(self.head.weight)).mean(dim=1)  # [I, H] (its dtype and device)
        w = self.head.weight.detach() * phi_bar.unsqueeze(-1)  # [I, H, A]
        return w.contiguous(), self.head.bias.detach().clone()

    @torch.no_grad()
    def mean_values(self, obs: torch.Tensor, fractions: torch.Tensor) -> torch.Tensor:
        """``obs [B, S] (or [B, I, O]) -> [B, I, A]``: the mean of the values at the fixed ``fractions [K]``."""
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
