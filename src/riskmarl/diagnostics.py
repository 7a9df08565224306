"""Value diagnostics: are the learned values on the data's scale, and does their tail hold the data's?

A policy can match a published return while its values are a few percent of the truth; then no
risk measure can act on them. These checks change no result: they read a trained learner and a
dataset (``docs/diagnostics.md`` has the equations and how to read them).

**Joint value of an action.** The learner's per-agent values ``theta^i_j(s, a^i)`` (``N`` quantiles,
``N = 1`` a Q-value) estimate the team's return in different ways: an *independent* learner's agent
each estimates the whole team return (its TD target is ``r + gamma theta^i(s', a'^i)``, eq. (18)),
so the joint value is their mean ``(1/I) sum_i theta^i_j``; a *centralised* (VDN) learner's
agents sum to it (eq. (20), (24)): ``sum_i theta^i_j``; QMIX mixes them with its network of the
state. :func:`joint_values` gives ``Z_j(s, a) [T, N]`` so.

**Scale** (:func:`value_check`). With the dataset's discounted return-to-go

    G_t = r_t + gamma (1 - d_t) G_{t+1}        (d_t = 1 at an episode's last transition),

the ratio ``rho = mean_t Q(s_t, a_t) / mean_t G_t`` over the transitions whose episode is complete
in the dataset (``Q`` the mean over quantiles of the joint value of the data's action) is 1 for
values on the data's scale (a conservative learner sits a little above 1 on negative returns:
its values are lower), and the Pearson correlation of ``Q`` and ``G`` over those transitions says
whether the values follow the returns (a per-transition Monte-Carlo return is noisy: even exact
values correlate with it only partly).

**Tail** (:func:`tail_check`). At the transitions that carry the risk (a flag: the UAV world's
``in_risk_region`` after the step, or a PettingZoo env's violation key), the spread of the learned
distribution of the data's action below its median, ``Z_tau - Z_0.5`` at ``tau`` in
:data:`TAIL_FRACTIONS`, is set beside the spread of the one-step reward among those transitions,
``q_tau(r) - q_0.5(r)``. The return's lower tail contains the step's own random penalty, so a
distribution that has learned the penalty spreads at least as far as the reward does; one whose
spread is a small fraction of the reward's has not learned it.

**Bellman iterations** (:func:`bellman_iterations`). A soft target update ``theta' <- (1 - tau)
theta' + tau theta`` every gradient step moves the target by one time constant every ``1 / tau``
steps, so ``U`` steps give about ``U tau`` effective refreshes of the target, the number of Bellman
backups the values can have propagated (a return over ``H`` steps needs about ``H`` of them, fewer
with ``gamma < 1``: ``1 / (1 - gamma) = 100`` at ``gamma = 0.99``).

**Start states** (:func:`start_state_check`). At the first observation ``s_0`` of each of the
evaluation's test episodes (its seed, its episodes), the learned value of the greedy policy's own
action, ``V(s_0) = mean_j Z_j(s_0, pi(s_0))``, against that episode's measured discounted return
``sum_t gamma^t r_t`` (the training reward): the ratio of their means and their correlation, as
:func:`value_check`.

**Fitted-Q evaluation** (:mod:`riskmarl.fqe`; Le, Voloshin & Yue 2019). ``Q_{k+1} = argmin_Q
mean_t (Q(s_t, a_t) - r_t - gamma (1 - d_t) Q_k(s'_t, pi(s'_t)))^2`` from ``Q_0 = 0``, on a fresh
copy of the learner's network shape: what the data say the greedy policy's value is, beside its
measured test return and beside what the learner holds.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.io import strict_json_value
from riskmarl.value_checks import (
    IMPLICIT_FRACTIONS,
    TAIL_FRACTIONS,
    TailCheck,
    ValueCheck,
    bellman_iterations,
    episode_ends,
    final_checks,
    joint_values,
    quantile_at,
    returns_to_go,
    risk_flags,
    tail_check,
    value_check,
)

if TYPE_CHECKING:
    from riskmarl.data.dataset import OfflineDataset
    from riskmarl.evaluate import Env
    from riskmarl.learner import OfflineLearner, Transitions
    from riskmarl.training import TrainConfig


# ------------------------------------------------------------------------------------ a run
def learner_from_run(run_dir: str | os.PathLike[str], dataset: OfflineDataset) -> tuple[OfflineLearner, TrainConfig]:
    """The learner of a run folder at its last checkpoint (``checkpoints/last.pt``), built for the
    env of ``dataset``, and the run's training config; a missing or foreign file is one line."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.learner import OfflineLearner
    from riskmarl.runfolder import CHECKPOINTS_DIR, CONFIG_FILE, LAST_FILE, RUN_FORMAT, load_checkpoint
    from riskmarl.training import TrainConfig

    folder = Path(run_dir)
    try:
        info = json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{folder}: not a run folder ({type(exc).__name__}: no readable config.json)") from None
    if not isinstance(info, dict) or info.get("format") != RUN_FORMAT or not isinstance(info.get("train"), dict):
        raise CheckpointError(f"{folder}: config.json is not a riskmarl run config")
    config = TrainConfig.from_dict(info["train"])
    if info.get("dataset_sha256") != dataset.metadata.get("sha256"):
        raise ConfigError(
            f"dataset: checksum {str(dataset.metadata.get('sha256'))[:12]}..., the run was trained on "
            f"{str(info.get('dataset_sha256'))[:12]}...; allowed: the run's own dataset"
        )
    spec = dataset.env_spec
    if spec is None:
        learner = OfflineLearner.for_env(config.learner, dataset.env_config, seed=config.seed)
    else:
        learner = OfflineLearner.for_spec(config.learner, spec, seed=config.seed)
    blob = load_checkpoint(folder / CHECKPOINTS_DIR / LAST_FILE)
    try:
        learner.load_state_dict(blob["learner"])
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{folder}: its checkpoint does not fit its config ({type(exc).__name__})") from None
    return learner, config


@dataclass(frozen=True)
class StartStates:
    """The greedy policy's test episodes (the evaluation's, at its seed): their first observations
    (clipped to the learner's observation box, as the actor sees them), the policy's first joint
    actions there, the global start states (for a QMIX mixer; else None) and each episode's measured
    discounted return of the training reward, ``sum_t gamma^t r_t``."""

    observations: torch.Tensor  # [E, S] (shared) or [E, I, O]
    actions: torch.Tensor  # [E, I] int64
    states: torch.Tensor | None  # [E, S]
    returns: np.ndarray  # [E] float64
    gamma: float
    seed: int

    def transitions(self) -> Transitions:
        """The start states as transitions (for :func:`joint_values`; rewards and next states unused)."""
        # lazy: import cost: torch and h5py only where this runs, not at start-up
        from riskmarl.learner import Transitions

        zeros = torch.zeros(self.actions.shape[0])
        obs, st = self.observations, self.states
        return Transitions(obs, self.actions, zeros, obs, zeros, st, st)


def greedy_start_states(
    learner: OfflineLearner, env: Env, episodes: int, seed: int, violation_key: str | None, gamma: float
) -> StartStates:
    """:class:`StartStates` of ``learner``'s greedy actor on the test episodes ``seed .. seed +
    episodes - 1`` (:func:`riskmarl.evaluate.rollout`'s: the same episodes the training evaluated)."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.envs.batch import make_batch_env
    from riskmarl.envs.record import record_episodes
    from riskmarl.evaluate import check_episodes

    check_episodes(episodes, env)
    actor = learner.actor()
    first: dict[str, np.ndarray] = {}

    def act(seen: np.ndarray, *mask: np.ndarray) -> np.ndarray:
        if not first:
            first["obs"] = np.array(seen, dtype=np.float32, copy=True)
        return np.asarray(actor(seen, *mask))

    batch_env = make_batch_env(env, episodes, violation_key)
    try:
        rec = record_episodes(batch_env, act, int(seed), int(seed), record_states=learner.mixer is not None)
    finally:
        batch_env.close()
    obs = first["obs"]
    if learner.obs_box is not None:
        obs = np.clip(obs, learner.obs_box[0], learner.obs_box[1]).astype(np.float32)
    states = None if rec.states is None else torch.from_numpy(np.ascontiguousarray(rec.states[0]))
    return StartStates(
        torch.from_numpy(obs),
        torch.from_numpy(np.ascontiguousarray(rec.actions[0])),
        states,
        rec.discounted_returns(gamma),
        float(gamma),
        int(seed),
    )


def start_state_check(learner: OfflineLearner, start: StartStates) -> ValueCheck:
    """:func:`value_check` of the learned joint value at the test start states, of the greedy
    policy's own first actions, ``V(s_0) = mean_j Z_j(s_0, pi(s_0))``, against the measured
    discounted returns of those episodes."""
    v = joint_values(learner, start.transitions(), start.actions).mean(axis=1)
    return value_check(v, start.returns, np.ones(v.shape[0], dtype=bool))


def diagnose(
    learner: OfflineLearner,
    dataset: OfflineDataset,
    gamma: float | None = None,
    *,
    start: StartStates | None = None,
    fqe: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Every check of the module docstring for ``learner`` on ``dataset``, as plain values (strict
    JSON: NaN becomes None, :func:`riskmarl.io.strict_json_value`). ``start``: also the start-state
    check (:func:`start_state_check`); ``fqe``: also fitted-Q evaluation
    (:func:`riskmarl.fqe.fitted_q_evaluation`, these keywords), set beside the measured test return
    when ``start`` is given."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.learner import transitions_from

    g_value = learner.config.gamma if gamma is None else float(gamma)
    data = transitions_from(dataset).to(learner.device)
    out = final_checks(learner, dataset, data, g_value)
    if start is not None:
        out["start"] = {
            **start_state_check(learner, start).to_dict(),
            "episodes": int(start.returns.shape[0]),
            "seed": start.seed,
        }
    if fqe is not None:
        ends = episode_ends(dataset)
        returns, complete = returns_to_go(dataset.rewards, ends, g_value)
        out["fqe"] = _fqe(learner, data, ends, returns[complete], start, fqe)
    return strict_json_value(out)  # type: ignore[no-any-return]


def fqe_scale(returns: np.ndarray, rewards: np.ndarray) -> float:
    """The unit FQE regresses in: the mean absolute return-to-go, else the mean absolute reward, else 1."""
    for values in (returns, rewards):
        a = float(np.abs(np.asarray(values, dtype=np.float64)).mean()) if np.size(values) else 0.0
        if a > 0.0 and math.isfinite(a):
            return a
    return 1.0


def _fqe(
    learner: OfflineLearner,
    data: Transitions,
    ends: np.ndarray,
    returns: np.ndarray,
    start: StartStates | None,
    options: dict[str, Any],
) -> dict[str, Any]:
    """FQE's estimates, and with the test start states its value there against the measured return."""
    # lazy: import cost: torch only where this runs, not at start-up
    from riskmarl.fqe import episode_starts, fitted_q_evaluation, fqe_values

    scale = fqe_scale(returns, data.rewards.cpu().numpy())
    result, q = fitted_q_evaluation(learner, data, episode_starts(ends), scale, **options)
    out = result.to_dict()
    if start is not None:
        test_value = float(fqe_values(q, start.observations, start.actions, start.states, scale).mean())
        measured = float(start.returns.mean())
        out |= {
            "test_start_value": test_value,
            "test_return": measured,
            "test_ratio": test_value / measured if measured != 0.0 else float("nan"),
        }
    return out


__all__ = [
    "IMPLICIT_FRACTIONS",
    "TAIL_FRACTIONS",
    "StartStates",
    "TailCheck",
    "ValueCheck",
    "bellman_iterations",
    "diagnose",
    "fqe_scale",
    "greedy_start_states",
    "joint_values",
    "learner_from_run",
    "quantile_at",
    "returns_to_go",
    "risk_flags",
    "start_state_check",
    "tail_check",
    "value_check",
]
