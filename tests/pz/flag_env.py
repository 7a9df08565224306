"""A tiny PettingZoo env with a cost flag in its infos, for the pipeline tests (importable as
``flag_env:FlagEnv`` with this folder on ``sys.path``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class FlagEnv(ParallelEnv):  # type: ignore[misc]
    """Two agents, observation ``[t, i]``, Discrete(3); reward ``-action`` each; episodes of 4 steps.

    ``infos[agent]["unsafe"]`` is true after a step in which that agent took action 2, so the
    violation rate of a policy is the share of steps at which some agent chose 2.
    """

    metadata: dict[str, Any] = {"name": "flag_v0", "render_modes": []}

    def __init__(self, length: int = 4) -> None:
        self.possible_agents = ["p", "q"]
        self.agents: list[str] = []
        self.length = length
        self.t = 0

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return spaces.Box(-10.0, 10.0, (2,), np.float32)

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return spaces.Discrete(3)

    def _obs(self) -> dict[str, np.ndarray]:
        return {a: np.array([self.t, i], np.float32) for i, a in enumerate(self.agents)}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> Any:
        self.t += 1
        rewards = {a: -float(actions[a]) for a in self.agents}
        infos = {a: {"unsafe": int(actions[a]) == 2} for a in self.agents}
        done = self.t >= self.length
        terms = {a: False for a in self.agents}
        truncs = {a: done for a in self.agents}
        obs = self._obs()
        if done:
            self.agents = []
        return obs, rewards, terms, truncs, infos


class RaggedFlagEnv(FlagEnv):
    """:class:`FlagEnv` whose episodes end at different steps: reset with seed ``s`` it runs
    ``1 + s % 3`` steps, and agent ``q`` leaves (terminated) after the first step."""

    metadata: dict[str, Any] = {"name": "ragged_flag_v0", "render_modes": []}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        self.length = 1 + (seed or 0) % 3
        return super().reset(seed, options)

    def step(self, actions: dict[str, Any]) -> Any:
        obs, rewards, terms, truncs, infos = super().step(actions)
        if self.agents and "q" in self.agents:
            terms["q"] = True
            self.agents.remove("q")
        return obs, rewards, terms, truncs, infos
