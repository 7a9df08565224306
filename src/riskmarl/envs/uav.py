"""The UAV / IoT grid world as a batched core: B independent episodes stepped at once in numpy.

One step (Sec. VI-A of the paper, eqs. (27)-(30), in the order of the published experiments) is
the pure function :func:`riskmarl.envs.dynamics.transition`: every AoI grows, every UAV moves
``move_cells`` cells (clipped to the grid), a UAV in the risk region draws the penalty ``P_risk``
with probability ``p_risk``, each served device's power (eq. (29)) is paid and its AoI reset to 1;
the team reward is ``r = -mean_m A^m - (lambda sum P + penalties)``, the paper's test-return term
``-mean_m A^m - (lambda sum P + penalties) / I``. This class keeps the state of B episodes, draws
the risk numbers and resets finished episodes.

Auto-reset (Gymnasium's "same-step" mode): when an episode ends, the observation returned by
:meth:`VectorUAVEnv.step` for it is already the first observation of its next episode, and the
observation that ended it is in ``info["final_obs"]`` (a dense ``[B, state_dim]`` array that, for
episodes that did not end, equals the returned observation); ``info["_final_obs"]`` marks the
episodes that ended. All episodes of the paper's scenarios have the same length, so a batch
started together also ends together.

Randomness (start cells and risk draws) comes only from the seeds given to :meth:`reset`, through
the counter-based generator of :mod:`riskmarl.envs.rng`: ``reset(seed=s)`` gives episode ``b`` the
seed ``s + b`` (the Gymnasium convention), and its ``k``-th episode since that reset draws the
same numbers as the ``k``-th episode of a single environment reset with ``seed=s + b``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from riskmarl.envs import rng
from riskmarl.envs.config import EnvConfig
from riskmarl.envs.dynamics import UAVTables, transition
from riskmarl.envs.dynamics import power_table as power_table
from riskmarl.errors import ActionError, RiskmarlError
from riskmarl.validation import check_int, check_seed


class VectorUAVEnv(gym.vector.VectorEnv):  # type: ignore[misc]
    """B independent episodes of the grid world, stepped as numpy arrays.

    ``reset(seed) -> (obs [B, state_dim] float32, info)``;
    ``step(actions [B, I] int) -> (obs, rewards [B], terminations [B], truncations [B], info)``,
    with ``info`` a dict of arrays: ``test_reward`` [B], ``mean_aoi`` [B], ``sum_power`` [B]
    (lambda times the sum of powers, penalties excluded), ``sum_power_w`` [B] (the sum of powers
    in watts), ``penalty`` [B],
    ``in_risk_region`` [B, I], ``risk_event`` [B, I], ``final_obs`` and ``_final_obs``
    (see the module docstring for auto-reset).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, config: EnvConfig, num_envs: int = 1, autoreset: bool = True) -> None:
        if isinstance(num_envs, np.integer):
            num_envs = int(num_envs)
        check_int("num_envs", num_envs, 1)
        self.config = config
        self.num_envs = int(num_envs)
        self.autoreset = autoreset
        self.n_uavs = config.n_uavs
        self.n_devices = config.n_devices
        self.n_actions = config.n_actions
        self.state_dim = config.state_dim

        high = np.concatenate(
            [np.full(2 * config.n_uavs, config.grid_size - 1), np.full(config.n_devices, config.aoi_max)]
        ).astype(np.float32)
        low = np.concatenate([np.zeros(2 * config.n_uavs), np.ones(config.n_devices)]).astype(np.float32)
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = gym.spaces.MultiDiscrete(np.full(config.n_uavs, config.n_actions))
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)

        # Precomputed tables: power per (cell, device), risk mask per cell, moves.
        self._tables = UAVTables.from_config(config)
        self._start_cells = np.argwhere(~self._tables.risk_mask).astype(np.int64)  # [S, 2] cells outside

        b, i, m = self.num_envs, config.n_uavs, config.n_devices
        self._pos = np.zeros((b, i, 2), dtype=np.int64)  # [B, I, (x, y)]
        self._aoi = np.ones((b, m + 1), dtype=np.int64)  # [B, M + 1]; column M is a dummy
        self._t = np.zeros(b, dtype=np.int64)  # step within the episode
        self._seeds = np.zeros(b, dtype=np.int64)  # per-episode-slot seed
        self._episodes = np.zeros(b, dtype=np.int64)  # episodes since the last seeded reset
        self._seeded = False
        self._needs_reset = True

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | list[int] | np.ndarray | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start new episodes in every slot.

        ``seed`` may be an integer ``s`` (slot ``b`` gets ``s + b``), a sequence of ``B`` seeds, or
        ``None``: continue with the next episode of each slot's seed (or, on a first reset, draw a
        seed from the operating system). ``options={"positions": cells}`` with cells of shape
        ``[B, I, 2]`` (or ``[I, 2]`` for every slot) places the UAVs there instead of drawing
        start cells (any cell of the grid, the risk region included); later auto-resets draw again.
        """
        if seed is not None:
            self._seeds = self._check_seeds(seed)
            self._episodes[:] = 0
            self._seeded = True
        elif not self._seeded:
            self._seeds = entropy_seeds(self.num_envs)
            self._episodes[:] = 0
            self._seeded = True
        else:
            self._episodes += 1
        self._reset_slots(np.ones(self.num_envs, dtype=bool))
        if options and options.get("positions") is not None:  # other option keys are ignored
            self._pos[:] = self._check_positions(options["positions"])
        self._needs_reset = False
        return self._observe(), {}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._needs_reset:
            raise RiskmarlError("step() called before reset() or after the episode ended; call reset() first")
        acts = self._check_actions(actions)  # [B, I]
        cfg = self.config
        draws = rng.uniform(self._seeds, self._episodes, self._t, self.n_uavs, rng.PURPOSE_RISK)
        step = transition(self._tables, self._pos, self._aoi, acts, risk_draws=draws)
        self._pos, self._aoi = step.pos, step.aoi

        self._t += 1
        done = self._t >= cfg.episode_length  # [B]
        if cfg.time_limit_is_terminal:
            terminations, truncations = done, np.zeros_like(done)
        else:
            terminations, truncations = np.zeros_like(done), done
        obs = self._observe()
        info: dict[str, Any] = {
            "test_reward": step.test_reward,
            "mean_aoi": step.mean_aoi,
            "sum_power": step.sum_power,
            "sum_power_w": step.sum_power_w,
            "penalty": step.penalty,
            "in_risk_region": step.in_risk,
            "risk_event": step.risk_event,
            "final_obs": obs,
            "_final_obs": done,
        }
        if done.any():
            if self.autoreset:
                obs = obs.copy()
                self._episodes[done] += 1
                self._reset_slots(done)
                obs[done] = self._observe()[done]
            else:
                self._needs_reset = True
        return obs, step.reward, terminations, truncations, info

    def state(self) -> np.ndarray:
        """The current states, ``[B, state_dim]`` float32 (the same as the observations)."""
        return self._observe()

    @property
    def positions(self) -> np.ndarray:
        """The UAVs' cells, ``[B, I, 2]`` int64 (a copy)."""
        return self._pos.copy()

    # ------------------------------------------------------------------ internals
    def _observe(self) -> np.ndarray:
        obs = np.empty((self.num_envs, self.state_dim), dtype=np.float32)
        obs[:, : 2 * self.n_uavs] = self._pos.reshape(self.num_envs, -1)
        obs[:, 2 * self.n_uavs :] = self._aoi[:, : self.n_devices]
        return obs

    def _reset_slots(self, mask: np.ndarray) -> None:
        draws = rng.uniform(self._seeds[mask], self._episodes[mask], 0, self.n_uavs, rng.PURPOSE_START)
        idx = np.minimum((draws * len(self._start_cells)).astype(np.int64), len(self._start_cells) - 1)
        self._pos[mask] = self._start_cells[idx]  # [b, I, 2]
        self._aoi[mask] = 1
        self._t[mask] = 0

    def _check_seeds(self, seed: Any) -> np.ndarray:
        arr = np.asarray(seed)
        if arr.ndim == 0:
            arr = int(_check_seed_value(seed)) + np.arange(self.num_envs, dtype=np.int64)
        elif arr.shape != (self.num_envs,):
            raise RiskmarlError(
                f"seed: expected an integer or {self.num_envs} integers (one per episode), found shape {arr.shape}"
            )
        else:
            for s in arr.tolist():
                _check_seed_value(s)
            arr = arr.astype(np.int64)
        return arr

    def _check_positions(self, positions: Any) -> np.ndarray:
        arr = np.asarray(positions)
        shape = (self.num_envs, self.n_uavs, 2)
        if arr.shape == shape[1:]:
            arr = np.broadcast_to(arr, shape)
        if arr.shape != shape or not np.issubdtype(arr.dtype, np.integer):
            raise RiskmarlError(
                f"reset options: positions: expected integer cells of shape {shape} or {shape[1:]}, "
                f"found shape {arr.shape} of dtype {arr.dtype}"
            )
        g = self.config.grid_size
        if arr.min() < 0 or arr.max() >= g:
            bad = arr[np.any((arr < 0) | (arr >= g), axis=-1)][0]
            raise RiskmarlError(
                f"reset options: positions: cell ({bad[0]}, {bad[1]}) is outside the {g}x{g} grid; "
                f"allowed: 0 <= x, y <= {g - 1}"
            )
        return arr.astype(np.int64)

    def _check_actions(self, actions: Any) -> np.ndarray:
        try:
            acts = np.asarray(actions)
        except (TypeError, ValueError) as exc:  # ragged lists
            raise ActionError(f"actions: cannot be read as an array ({exc})") from None
        expected = (self.num_envs, self.n_uavs)
        if acts.shape != expected:
            raise ActionError(
                f"actions: expected shape {expected} (episodes, UAVs), found shape {acts.shape}"
            )
        if not np.issubdtype(acts.dtype, np.integer):
            if np.issubdtype(acts.dtype, np.floating) and np.all(np.isfinite(acts)) and np.all(acts == np.round(acts)):
                acts = acts.astype(np.int64)
            else:
                raise ActionError(f"actions: expected integers, found dtype {acts.dtype}")
        if acts.min() < 0 or acts.max() >= self.n_actions:
            env_i, uav = np.argwhere((acts < 0) | (acts >= self.n_actions))[0]
            raise ActionError(
                f"action of uav_{uav} (episode {env_i}): {acts[env_i, uav]} is outside "
                f"[0, {self.n_actions}) = [0, 5 (M + 1)) with M = {self.n_devices}"
            )
        return acts.astype(np.int64, copy=False)


def _check_seed_value(seed: Any) -> int:
    return check_seed("seed", seed)


def entropy_seeds(n: int) -> np.ndarray:
    """``n`` consecutive seeds starting from one drawn from the operating system."""
    return rng.entropy_seed() + np.arange(n, dtype=np.int64)
