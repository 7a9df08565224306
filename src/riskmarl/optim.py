"""Optimisation helpers shared by every learner of riskmarl (the offline learner and the online
behaviour DQN): Adam over agent-stacked parameters, and the per-agent gradient clip.

Every parameter of :class:`~riskmarl.nets.AgentMLP` is stacked over agents in dimension 0, and Adam
is element-wise, so one optimiser over the stacked parameters is I independent optimisers; the
per-agent clip makes the gradient clipping per agent too.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch


def make_adam(params: Iterable[torch.nn.Parameter], lr: float, eps: float = 1e-8) -> torch.optim.Adam:
    """``torch.optim.Adam`` with PyTorch's defaults; the fused kernel where this PyTorch has it for CPU."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, eps=eps, fused=True)
    except (RuntimeError, TypeError, ValueError):  # older PyTorch: no fused CPU Adam
        return torch.optim.Adam(params, lr=lr, eps=eps, foreach=True)


def clip_grad_norm_per_agent_(params: Iterable[torch.nn.Parameter], max_norm: float) -> torch.Tensor:
    """Scale each agent's gradients so that their norm is at most ``max_norm``; returns the norms ``[I]``.

    Every parameter is stacked over agents in dimension 0 (:class:`~riskmarl.nets.BatchedLinear`),
    so agent i's gradient norm is over ``p.grad[i]`` of all parameters: the same as clipping each
    agent's own network (``torch.nn.utils.clip_grad_norm_``, including its ``1e-6``).
    """
    grads = [p.grad for p in params if p.grad is not None]
    sq = torch.stack([g.pow(2).flatten(1).sum(dim=1) for g in grads]).sum(dim=0)  # [I]
    norms = sq.sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)  # [I]
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return norms


__all__ = ["clip_grad_norm_per_agent_", "make_adam"]
