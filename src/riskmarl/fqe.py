"""Fitted-Q evaluation (FQE) of a learner's greedy policy on its offline data.

Le, Voloshin & Yue (2019), "Batch Policy Learning under Constraints" (ICML), fitted Q
evaluation: with ``pi`` the learner's greedy joint policy (its actor: the argmax of the acting
measure over the allowed actions), start from ``Q_0 = 0`` and iterate, ``k = 0 .. K - 1``,

    y_t     = r_t + gamma (1 - d_t) Q_k(s'_t, pi(s'_t))                  (d_t: terminal)
    Q_{k+1} = argmin_Q  mean_t (Q(s_t, a_t) - y_t)^2                        (over the data)

so ``Q_K`` estimates the policy's value ``Q^pi`` from the data alone, with no step in the env:
how much the learned values should be, as opposed to what the learner holds (``docs/diagnostics.md``).

Here ``Q`` is a fresh copy of the learner's own network shape (its per-agent MLPs, hidden widths
and inputs; one value per action) joined into the joint value as the learner joins its own: the
agents' mean for independent learners, their sum for VDN (eq. (20)), a fresh QMIX mixer of the
state (:func:`riskmarl.losses.mix`). Each argmin is approximate: ``steps`` Adam steps on
mini-batches of ``batch_size`` from ``Q_k``'s weights (a warm start), ``Q_k`` frozen for the
targets. The regression is solved in units of ``scale`` (rewards divided by it, values multiplied
back: the equations are linear in the reward, so this only conditions the fit). Everything is
seeded: the initial weights under a forked torch RNG seeded with ``seed``, the mini-batches from
a generator of their own; no global random state changes.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from riskmarl.errors import ConfigError
from riskmarl.losses import action_values, mix
from riskmarl.mixers import QMixer
from riskmarl.nets import make_net

if TYPE_CHECKING:
    from riskmarl.learner import OfflineLearner, Transitions

#: Defaults: K iterations (about the UAV world's 100-step horizon), Adam steps per iteration,
#: mini-batch, learning rate, seed.
FQE_ITERATIONS = 100
FQE_STEPS = 10
FQE_BATCH = 256
FQE_LR = 1e-3
FQE_SEED = 0
#: Rows per forward pass when the greedy actions and the final values are read.
CHUNK = 4096


@dataclass(frozen=True)
class FQEResult:
    """What FQE estimates of the greedy policy's value, in the data's reward units."""

    iterations: int
    steps: int  # Adam steps per iteration
    batch_size: int
    lr: float
    seed: int
    scale: float
    data_value: float  # mean over the data of Q_K(s_t, pi(s_t))
    start_value: float  # mean over the given start states (the data's episode starts) of Q_K(s_0, pi(s_0))
    start_states: int
    final_td: float  # the last iteration's mean squared TD error, in units of scale^2

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class JointQ(torch.nn.Module):
    """``Q(s, a)``: the learner's per-agent network shape with one value per action, joined as the
    learner joins its own (module docstring)."""

    def __init__(self, learner: OfflineLearner) -> None:
        super().__init__()
        self.mixing = learner.config.mixing
        self.net = make_net(dataclasses.replace(learner.spec, n_quantiles=1, head="fixed"))
        own = learner.mixer
        self.mixer = None if own is None else QMixer(own.n_agents, own.state_dim, own.embed_dim)

    def per_action(self, obs: torch.Tensor) -> torch.Tensor:
        """``[B, I, A, 1]``: every agent's value of every action."""
        return self.net(obs)  # type: ignore[no-any-return]

    def joint(self, values: torch.Tensor, actions: torch.Tensor, states: torch.Tensor | None) -> torch.Tensor:
        """``[B]``: the joint value of ``actions [B, I]`` from :meth:`per_action`'s ``values``."""
        per_agent = action_values(values, actions)  # [B, I, 1]
        if self.mixing == "independent":
            return per_agent.mean(dim=1).squeeze(-1)
        bound = None if self.mixer is None else (lambda q, m=self.mixer, x=states: m(q, x))
        return mix(per_agent, self.mixing, bound).reshape(-1)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, states: torch.Tensor | None) -> torch.Tensor:
        return self.joint(self.per_action(obs), actions, states)


def greedy_actions(learner: OfflineLearner, obs: torch.Tensor, masks: torch.Tensor | None) -> torch.Tensor:
    """``[T, I]`` int64: the learner's greedy joint actions (its actor) at ``obs``, on obs' device."""
    actor = learner.actor()
    out = []
    for start in range(0, obs.shape[0], CHUNK):
        chunk = obs[start : start + CHUNK].cpu().numpy()
        mask = None if masks is None else masks[start : start + CHUNK].cpu().numpy()
        out.append(torch.from_numpy(np.asarray(actor(chunk, mask), dtype=np.int64)))
    return (torch.cat(out) if out else torch.zeros((0, learner.spec.n_agents), dtype=torch.int64)).to(obs.device)


def _states(data: Transitions, mixer: QMixer | None) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    if mixer is None:
        return None, None
    return data.global_states()


@torch.no_grad()
def _values(q: JointQ, obs: torch.Tensor, actions: torch.Tensor, states: torch.Tensor | None) -> torch.Tensor:
    out = [
        q(obs[s : s + CHUNK], actions[s : s + CHUNK], None if states is None else states[s : s + CHUNK])
        for s in range(0, obs.shape[0], CHUNK)
    ]
    return torch.cat(out) if out else torch.zeros(0, device=obs.device)


def fitted_q_evaluation(
    learner: OfflineLearner,
    data: Transitions,
    start_rows: np.ndarray,
    scale: float,
    *,
    iterations: int = FQE_ITERATIONS,
    steps: int = FQE_STEPS,
    batch_size: int = FQE_BATCH,
    lr: float = FQE_LR,
    seed: int = FQE_SEED,
) -> tuple[FQEResult, JointQ]:
    """FQE (module docstring) of ``learner``'s greedy policy on ``data``; the result at the data's
    rows ``start_rows`` (its episode starts) and over all of it, and the fitted ``Q_K`` (to read it
    elsewhere: :func:`fqe_values`). The learner is only read."""
    for name, value in (("iterations", iterations), ("steps", steps), ("batch_size", batch_size)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ConfigError(f"fqe {name}: {value!r}; allowed: an integer >= 1")
    if not scale > 0.0 or not np.isfinite(scale):
        raise ConfigError(f"fqe scale: {scale!r}; allowed: a positive number")
    if len(data) == 0:
        raise ConfigError("fqe: the data hold no transition")
    device = data.rewards.device
    gamma = float(learner.config.gamma)
    with torch.random.fork_rng(devices=[device.index or 0] if device.type == "cuda" else []):
        torch.manual_seed(seed)
        q = JointQ(learner).to(device)
    frozen = copy.deepcopy(q).requires_grad_(False)
    states, next_states = _states(data, q.mixer)
    next_actions = greedy_actions(learner, data.next_observations, data.next_action_masks)
    rewards, not_done = data.rewards.double() / scale, 1.0 - data.dones.double()
    opt = torch.optim.Adam(q.parameters(), lr=lr)
    draws = torch.Generator().manual_seed(seed)
    n, td = len(data), float("nan")
    for k in range(iterations):
        frozen.load_state_dict(q.state_dict())  # Q_k, fixed during the k-th regression
        for _ in range(steps):
            idx = torch.randint(n, (min(batch_size, n),), generator=draws).to(device)
            sub_s = None if next_states is None else next_states.index_select(0, idx)
            with torch.no_grad():
                nxt = frozen(data.next_observations.index_select(0, idx), next_actions.index_select(0, idx), sub_s)
                y = rewards.index_select(0, idx) + gamma * not_done.index_select(0, idx) * (0.0 if k == 0 else nxt)
            now_s = None if states is None else states.index_select(0, idx)
            pred = q(data.observations.index_select(0, idx), data.actions.index_select(0, idx), now_s)
            loss = torch.mean((pred.double() - y) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()  # type: ignore[no-untyped-call]
            opt.step()
            td = float(loss.detach())
    own_actions = greedy_actions(learner, data.observations, data.action_masks)
    on_data = _values(q, data.observations, own_actions, states).double().cpu().numpy() * scale
    rows = torch.from_numpy(np.asarray(start_rows, dtype=np.int64)).to(device)
    at_start = on_data[np.asarray(start_rows, dtype=np.int64)]
    nan = float("nan")
    result = FQEResult(
        iterations=iterations,
        steps=steps,
        batch_size=batch_size,
        lr=float(lr),
        seed=int(seed),
        scale=float(scale),
        data_value=float(on_data.mean()),
        start_value=float(at_start.mean()) if rows.numel() else nan,
        start_states=int(rows.numel()),
        final_td=td,
    )
    return result, q


def fqe_values(
    q: JointQ, obs: torch.Tensor, actions: torch.Tensor, states: torch.Tensor | None, scale: float
) -> np.ndarray:
    """``[B]`` float64: the fitted ``Q_K(s, a)`` in the data's reward units (``states``: the global
    states for a QMIX mixer; None: the shared observations are the state)."""
    dev = next(q.parameters()).device
    if states is None and q.mixer is not None and obs.dim() == 2:
        states = obs
    st = None if states is None else states.to(dev)
    return np.asarray(_values(q, obs.to(dev), actions.to(dev), st).double().cpu().numpy() * scale)


def episode_starts(ends: np.ndarray) -> np.ndarray:
    """``[K]`` int64: the rows that begin an episode in a dataset stored in episode order (row 0
    and every row after an episode's last transition)."""
    d = np.asarray(ends, dtype=bool).reshape(-1)
    if d.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.concatenate([[True], d[:-1]])).astype(np.int64)


__all__ = [
    "FQE_BATCH",
    "FQE_ITERATIONS",
    "FQE_LR",
    "FQE_SEED",
    "FQE_STEPS",
    "FQEResult",
    "JointQ",
    "episode_starts",
    "fitted_q_evaluation",
    "fqe_values",
    "greedy_actions",
]
