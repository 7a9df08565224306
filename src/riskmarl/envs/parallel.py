"""A PettingZoo ``ParallelEnv`` over one episode of the batched core.

Agents are ``uav_0 ... uav_{I-1}``. Every agent observes the full state (the paper's fully
observable setting), ``state()`` returns it too, and every agent's reward is the shared team
reward that datasets store and training uses. ``reset(seed=s)`` draws the same episode as slot
``b`` of a vector environment reset with ``seed=s - b`` (see :mod:`riskmarl.envs.uav`).

Rendering follows Gymnasium's conventions (``metadata["render_modes"]``, ``render_fps``):
``render_mode="rgb_array"`` makes :meth:`UAVParallelEnv.render` return an image (numpy only,
:mod:`riskmarl.envs.render`); ``render_mode="human"`` draws every state into a matplotlib window
as it happens, from ``reset`` and each ``step`` (``render()`` then returns ``None``): the frames of
:mod:`riskmarl.envs.frames`, with the devices' AoI, the device each UAV serves, the risk events,
the step and the return so far. pyplot (a GUI backend) is imported only when the window opens.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from riskmarl.envs.config import N_DIRECTIONS, EnvConfig
from riskmarl.envs.render import render_rgb
from riskmarl.envs.uav import VectorUAVEnv
from riskmarl.errors import ActionError, RiskmarlError

AgentID = str


class UAVParallelEnv(ParallelEnv):  # type: ignore[misc]
    """The grid world for I agents that act simultaneously.

    ``infos[agent]`` holds ``test_reward`` (the paper's test-return term), ``in_risk_region`` and
    ``risk_event`` (this UAV's), ``mean_aoi``, ``sum_power`` (lambda times the sum of powers,
    penalties excluded) and ``penalty`` (the risk penalties of this step, all UAVs).
    """

    metadata: dict[str, Any] = {
        "render_modes": ["rgb_array", "human"],
        "render_fps": 4,
        "name": "riskmarl_uav_v0",
        "is_parallelizable": True,
    }

    def __init__(self, config: EnvConfig, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise RiskmarlError(f"render_mode: {render_mode!r} is not supported; allowed: None, 'rgb_array' or 'human'")
        self.config = config
        self.render_mode = render_mode
        self._core = VectorUAVEnv(config, num_envs=1, autoreset=False)
        self.possible_agents: list[AgentID] = [f"uav_{i}" for i in range(config.n_uavs)]
        self.agents: list[AgentID] = []
        self._observation_space = self._core.single_observation_space
        self._action_space = spaces.Discrete(config.n_actions)
        self._obs = np.zeros(config.state_dim, dtype=np.float32)
        # What the human window shows besides the state: this step's served devices and risk
        # events, the step, the test return so far and the risk events so far.
        self._served = np.full(config.n_uavs, config.n_devices, dtype=np.int64)
        self._events = np.zeros(config.n_uavs, dtype=bool)
        self._t = 0
        self._return = 0.0
        self._n_events = 0
        self._viewer: Any = None

    def observation_space(self, agent: AgentID) -> spaces.Space[Any]:
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: AgentID) -> spaces.Space[Any]:
        self._check_agent(agent)
        return self._action_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[AgentID, np.ndarray], dict[AgentID, dict[str, Any]]]:
        obs, _ = self._core.reset(seed=seed, options=options)
        self._obs = obs[0]
        self.agents = self.possible_agents[:]
        self._served[:] = self.config.n_devices
        self._events[:] = False
        self._t, self._return, self._n_events = 0, 0.0, 0
        if self.render_mode == "human":
            self.render()
        return self._per_agent_obs(), {a: {} for a in self.agents}

    def step(self, actions: dict[AgentID, Any]) -> tuple[
        dict[AgentID, np.ndarray],
        dict[AgentID, float],
        dict[AgentID, bool],
        dict[AgentID, bool],
        dict[AgentID, dict[str, Any]],
    ]:
        if not self.agents:
            raise RiskmarlError("step() called before reset() or after the episode ended; call reset() first")
        for agent in actions:
            if agent not in self.possible_agents:
                raise ActionError(f"actions: unknown agent {agent!r}; agents: {', '.join(self.possible_agents)}")
        joint = np.empty((1, len(self.possible_agents)), dtype=np.int64)
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise ActionError(f"actions: no action for {agent}; every agent acts at every step")
            value = actions[agent]
            is_int = not isinstance(value, bool) and (
                isinstance(value, int | np.integer)
                or (np.ndim(value) == 0 and np.issubdtype(np.asarray(value).dtype, np.integer))
            )
            if not is_int:
                raise ActionError(f"action of {agent}: {value!r} is not an integer in [0, {self.config.n_actions})")
            if not 0 <= int(value) < self.config.n_actions:
                raise ActionError(
                    f"action of {agent}: {int(value)} is outside [0, {self.config.n_actions}) = [0, 5 (M + 1)) "
                    f"with M = {self.config.n_devices}"
                )
            joint[0, i] = int(value)
        obs, rewards, terms, truncs, info = self._core.step(joint)
        self._obs = obs[0]
        self._served = joint[0] // N_DIRECTIONS
        self._events = info["risk_event"][0].copy()
        self._t += 1
        self._return += float(info["test_reward"][0])
        self._n_events += int(self._events.sum())
        reward = float(rewards[0])
        common = {
            "test_reward": float(info["test_reward"][0]),
            "mean_aoi": float(info["mean_aoi"][0]),
            "sum_power": float(info["sum_power"][0]),
            "sum_power_w": float(info["sum_power_w"][0]),
            "penalty": float(info["penalty"][0]),
        }
        infos = {
            agent: {
                **common,
                "in_risk_region": bool(info["in_risk_region"][0, i]),
                "risk_event": bool(info["risk_event"][0, i]),
            }
            for i, agent in enumerate(self.agents)
        }
        observations = self._per_agent_obs()
        term, trunc = bool(terms[0]), bool(truncs[0])
        rewards_d = {a: reward for a in self.agents}
        terminations = {a: term for a in self.agents}
        truncations = {a: trunc for a in self.agents}
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards_d, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The full state ``[x_1, y_1, ..., x_I, y_I, A_1, ..., A_M]`` (float32, raw values)."""
        return self._obs.copy()

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the grid as an image ``[H, W, 3]`` uint8; ``human``: draw the current
        state into the window (opened on first use) and return ``None``; no render mode: ``None``."""
        if self.render_mode == "rgb_array":
            return render_rgb(self.config, self._core.positions[0])
        if self.render_mode == "human":
            from riskmarl.envs.frames import (  # lazy: matplotlib only for the window
                RETURN_SCALE,
                FrameState,
                HumanViewer,
            )

            if self._viewer is None or not self._viewer.is_open:
                self._viewer = HumanViewer(self.config, self.metadata["render_fps"])
            state = FrameState(
                positions=self._core.positions[0],
                aoi=self._obs[2 * self.config.n_uavs :],
                served=self._served,
                risk_event=self._events,
                step=self._t,
                episode_length=self.config.episode_length,
                return_so_far=self._return / RETURN_SCALE,
                risk_events=self._n_events,
            )
            self._viewer.show(state, f"{self.config.n_uavs} UAVs, {self.config.n_devices} devices")
        return None

    def close(self) -> None:
        """Close the human window, if one is open."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def _per_agent_obs(self) -> dict[AgentID, np.ndarray]:
        return {agent: self._obs.copy() for agent in self.agents}

    def _check_agent(self, agent: AgentID) -> None:
        if agent not in self.possible_agents:
            raise RiskmarlError(f"agent: unknown agent {agent!r}; agents: {', '.join(self.possible_agents)}")
