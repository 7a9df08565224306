"""A tiny PettingZoo env with dict observations that carry action masks and an agent that leaves
early, for the ParallelPolicy tests (importable as ``masked_env:MaskedEnv`` with this folder on
``sys.path``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class MaskedEnv(ParallelEnv):  # type: ignore[misc]
    """Agents ``a`` (observation of 2 values, Discrete(3)) and ``b`` (3 values, Discrete(4)); each
    observation is ``{"observation": ..., "action_mask": ...}``. Agent ``a`` may take only action
    ``t % 3`` and leaves after 2 steps; ``b`` may take actions 1 and 3 and stays for 4 steps.
    ``received`` records the action dicts the env was stepped with."""

    metadata: dict[str, Any] = {"name": "masked_v0", "render_modes": []}

    def __init__(self) -> None:
        self.possible_agents = ["a", "b"]
        self.agents: list[str] = []
        self.t = 0
        self.received: list[dict[str, int]] = []
        self._sizes = {"a": (2, 3), "b": (3, 4)}

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        o, n = self._sizes[agent]
        return spaces.Dict(
            {"observation": spaces.Box(-100.0, 100.0, (o,), np.float32), "action_mask": spaces.MultiBinary(n)}
        )

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return spaces.Discrete(self._sizes[agent][1])

    def mask(self, agent: str) -> np.ndarray:
        n = self._sizes[agent][1]
        allowed = [self.t % 3] if agent == "a" else [1, 3]
        return np.isin(np.arange(n), allowed).astype(np.int8)

    def _obs(self, agents: list[str]) -> dict[str, Any]:
        return {
            a: {"observation": np.full(self._sizes[a][0], self.t + i, np.float32), "action_mask": self.mask(a)}
            for i, a in enumerate(agents)
        }

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        self.t = 0
        self.agents = list(self.possible_agents)
        self.received = []
        return self._obs(self.agents), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> Any:
        for agent in self.agents:
            if not self.mask(agent)[int(actions[agent])]:
                raise ValueError(f"{agent}: action {actions[agent]} is masked at t = {self.t}")
        self.received.append({k: int(v) for k, v in actions.items()})
        acting = list(self.agents)
        self.t += 1
        rewards = {a: -1.0 for a in acting}
        terms = {a: a == "a" and self.t >= 2 for a in acting}
        truncs = {a: a == "b" and self.t >= 4 for a in acting}
        obs = self._obs(acting)
        self.agents = [a for a in acting if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, {a: {} for a in acting}
