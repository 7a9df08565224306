"""Untrained policies of PettingZoo envs for the tests of the user-facing commands (ParallelPolicy,
render, frontier): a small random network on the env's per-agent observations, saved as a run's
policy file or kept in memory."""

from __future__ import annotations

from pathlib import Path

import torch

from riskmarl.envs.pz import PZEnvSpec, spec_from_cli
from riskmarl.nets import NetSpec, make_net
from riskmarl.policy import QPolicy

SPREAD = "mpe2.simple_spread_v4:parallel_env"
SPREAD_KWARGS = '{"N": 2, "continuous_actions": false, "max_cycles": 5}'
SPREAD_STEPS = 5


def spread_spec() -> PZEnvSpec:
    return spec_from_cli(SPREAD, SPREAD_KWARGS)


def random_policy(spec: PZEnvSpec, seed: int = 0, head: str = "fixed", algo: str = "ma-ccqr") -> QPolicy:
    """A QPolicy of an untrained per-agent network (4 quantiles, one hidden layer of 16) on ``spec``."""
    torch.manual_seed(seed)
    net_spec = NetSpec(spec.n_agents, spec.obs_dim, spec.n_actions, 4, (16,), head, embedding_dim=4,  # type: ignore[arg-type]
                       per_agent_obs=True)
    return QPolicy(make_net(net_spec), spec, 1.0, {"algo": algo, "seed": seed})


def saved_run(folder: Path, spec: PZEnvSpec, seed: int = 0, head: str = "fixed", algo: str = "ma-ccqr") -> Path:
    """A folder holding ``policy.pt`` of :func:`random_policy` (what `riskmarl render RUN` reads)."""
    folder.mkdir(parents=True, exist_ok=True)
    random_policy(spec, seed, head, algo).save(folder / "policy.pt")
    return folder
