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
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.io import strict_json_value

if TYPE_CHECKING:
    from riskmarl.data.dataset import OfflineDataset
    from riskmarl.learner import OfflineLearner, Transitions
    from riskmarl.training import TrainConfig

#: The lower fractions at which :func:`tail_check` compares the learned and the data's spreads.
TAIL_FRACTIONS = (0.05, 0.1, 0.25)
#: Fractions at which an implicit head is read for diagnostics (the midpoints of 32 bins): fixed,
#: so that the diagnostics draw nothing from the learner's own fraction generator.
IMPLICIT_FRACTIONS = 32
#: Rows per forward pass.
CHUNK = 4096


def returns_to_go(rewards: np.ndarray, ends: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """``(G [T] float64, complete [T] bool)``: the discounted return-to-go of every transition of a
    dataset stored in episode order, ``G_t = r_t + gamma (1 - d_t) G_{t+1}`` with ``d_t = ends[t]``
    (an episode's last transition: terminal or truncated), and whether the transition's episode
    ends inside the dataset (the rows after the last end belong to an episode the dataset cuts: their
    ``G`` lacks the rest of the episode, and they are left out of the comparisons)."""
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    d = np.asarray(ends, dtype=bool).reshape(-1)
    if r.shape != d.shape:
        raise ConfigError(f"returns_to_go: {r.shape[0]} rewards and {d.shape[0]} episode ends")
    if not 0.0 <= float(gamma) <= 1.0:
        raise ConfigError(f"gamma: {gamma!r}; allowed: a number in [0, 1]")
    g = np.zeros_like(r)
    running = 0.0
    for t in range(r.shape[0] - 1, -1, -1):
        running = r[t] + (0.0 if d[t] else float(gamma) * running)
        g[t] = running
    complete = np.zeros_like(d)
    ends_at = np.flatnonzero(d)
    if ends_at.size:
        complete[: ends_at[-1] + 1] = True
    return g, complete


def _diagnostic_taus(learner: OfflineLearner) -> torch.Tensor:
    if learner.implicit:
        n = IMPLICIT_FRACTIONS
        return (torch.arange(n, dtype=torch.float32) + 0.5) / n
    return learner.taus.detach().cpu().float()


@torch.no_grad()
def joint_values(learner: OfflineLearner, data: Transitions, actions: torch.Tensor | None = None) -> np.ndarray:
    """``Z [T, N]``: the joint value (module docstring) of ``actions [T, I]`` (default: the data's own)
    at the data's observations, per quantile (fixed head: its N quantiles at :attr:`learner.taus`;
    implicit head: :data:`IMPLICIT_FRACTIONS` midpoints), float64, sorted along N."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.losses import action_values, mix

    acts = data.actions if actions is None else actions
    taus = _diagnostic_taus(learner).to(learner.device)
    states = data.global_states()[0] if learner.mixer is not None else None
    out: list[np.ndarray] = []
    for start in range(0, len(data), CHUNK):
        obs = data.observations[start : start + CHUNK].to(learner.device)
        values = learner.net(obs, taus.unsqueeze(0)) if learner.implicit else learner.net(obs)  # [B, I, A, N]
        per_agent = action_values(values, acts[start : start + CHUNK].to(learner.device))  # [B, I, N]
        mixing = learner.config.mixing
        if mixing == "independent":  # each agent estimates the whole team return: their mean
            joint = per_agent.mean(dim=1)
        else:  # the learner's own mixing (eqs. (20), (24); QMIX's mixer of the state)
            online, chunk_states = learner.mixer, None if states is None else states[start : start + CHUNK]
            bound = None if online is None else (lambda q, m=online, x=chunk_states: m(q, x.to(q.device)))
            joint = mix(per_agent, mixing, bound).squeeze(1)
        out.append(joint.double().cpu().numpy())
    z = np.concatenate(out, axis=0) if out else np.zeros((0, int(taus.numel())))
    return np.sort(z, axis=1) / float(learner.config.reward_scale)  # in the reward's own units


@dataclass(frozen=True)
class ValueCheck:
    """The learned values of the data's actions against the data's discounted returns-to-go."""

    transitions: int  # the transitions compared (those of complete episodes)
    value_mean: float  # mean_t Q(s_t, a_t)
    return_mean: float  # mean_t G_t
    ratio: float  # value_mean / return_mean (NaN if return_mean is 0)
    correlation: float  # Pearson correlation of Q and G (NaN if either is constant)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def value_check(values: np.ndarray, returns: np.ndarray, complete: np.ndarray) -> ValueCheck:
    """:class:`ValueCheck` of ``values [T]`` (means over quantiles) against ``returns [T]`` on the
    ``complete [T]`` transitions."""
    q = np.asarray(values, dtype=np.float64)[complete]
    g = np.asarray(returns, dtype=np.float64)[complete]
    n = int(q.size)
    if n == 0:
        nan = float("nan")
        return ValueCheck(0, nan, nan, nan, nan)
    qm, gm = float(q.mean()), float(g.mean())
    ratio = qm / gm if gm != 0.0 else float("nan")
    corr = float("nan")
    if n > 1 and float(q.std()) > 0.0 and float(g.std()) > 0.0:
        corr = float(np.corrcoef(q, g)[0, 1])
    return ValueCheck(n, qm, gm, ratio, corr)


@dataclass(frozen=True)
class TailCheck:
    """The learned lower tail at the flagged transitions against the spread of their rewards."""

    transitions: int  # flagged transitions
    fractions: tuple[float, ...]  # TAIL_FRACTIONS
    learned_spread: tuple[float, ...]  # mean over flagged transitions of Z_tau - Z_0.5
    reward_spread: tuple[float, ...]  # q_tau(r) - q_0.5(r) over the flagged transitions' rewards

    @property
    def held(self) -> tuple[float, ...]:
        """``learned / reward`` spread per fraction: 1 = the learned tail holds the step's own spread;
        near 0 = it holds none of it (NaN where the rewards do not spread)."""
        return tuple(
            (lr / rr) if rr != 0.0 and math.isfinite(rr) else float("nan")
            for lr, rr in zip(self.learned_spread, self.reward_spread, strict=True)
        )

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["held"] = list(self.held)
        return out


def quantile_at(z: np.ndarray, taus: np.ndarray, level: float) -> np.ndarray:
    """``Z_level [T]``: the learned quantile function of each row of ``z [T, N]`` (sorted, at the
    fractions ``taus [N]``) read at ``level``, linear between the fractions, flat beyond the ends."""
    t = np.asarray(taus, dtype=np.float64)
    return np.array([np.interp(level, t, row) for row in z]) if z.shape[0] else np.zeros(0)


def tail_check(z: np.ndarray, taus: np.ndarray, rewards: np.ndarray, flags: np.ndarray) -> TailCheck:
    """:class:`TailCheck` of the learned joint values ``z [T, N]`` at fractions ``taus [N]`` and the
    rewards ``[T]``, on the transitions where ``flags [T]`` is true."""
    f = np.asarray(flags, dtype=bool).reshape(-1)
    zf, rf = np.asarray(z, dtype=np.float64)[f], np.asarray(rewards, dtype=np.float64).reshape(-1)[f]
    nan = float("nan")
    if zf.shape[0] == 0:
        return TailCheck(0, TAIL_FRACTIONS, (nan,) * len(TAIL_FRACTIONS), (nan,) * len(TAIL_FRACTIONS))
    median = quantile_at(zf, taus, 0.5)
    learned = tuple(float((quantile_at(zf, taus, lv) - median).mean()) for lv in TAIL_FRACTIONS)
    r_med = float(np.quantile(rf, 0.5))
    reward = tuple(float(np.quantile(rf, lv)) - r_med for lv in TAIL_FRACTIONS)
    return TailCheck(int(zf.shape[0]), TAIL_FRACTIONS, learned, reward)


def bellman_iterations(updates: int, target_tau: float, target_update_every: int = 0) -> float:
    """Effective target refreshes of ``updates`` gradient steps: ``updates * target_tau`` with a soft
    update of rate ``target_tau`` every step, ``floor(updates / K)`` with a hard copy every
    ``K = target_update_every`` steps (module docstring)."""
    if target_update_every > 0:
        return float(int(updates) // int(target_update_every))
    return float(updates) * float(target_tau)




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


def risk_flags(dataset: OfflineDataset) -> np.ndarray | None:
    """``[T]`` bool: the transitions at which some agent is in the risk region after the step (the
    UAV world's ``in_risk_region``); None for a dataset without such a flag (PettingZoo datasets
    store no violation key)."""
    flags = dataset.infos.get("in_risk_region")
    if flags is None:
        return None
    return np.asarray(np.asarray(flags, dtype=bool).reshape(len(dataset.rewards), -1).any(axis=1))


def diagnose(learner: OfflineLearner, dataset: OfflineDataset, gamma: float | None = None) -> dict[str, Any]:
    """Every check of the module docstring for ``learner`` on ``dataset``, as plain values (strict
    JSON: NaN becomes None, :func:`riskmarl.io.strict_json_value`)."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.learner import transitions_from

    cfg = learner.config
    g_value = cfg.gamma if gamma is None else float(gamma)
    data = transitions_from(dataset)
    z = joint_values(learner, data)
    ends = np.asarray(dataset.terminals, dtype=bool) | np.asarray(dataset.truncations, dtype=bool)
    returns, complete = returns_to_go(dataset.rewards, ends, g_value)
    out: dict[str, Any] = {
        "gamma": g_value,
        "value": value_check(z.mean(axis=1), returns, complete).to_dict(),
        "updates": int(learner.updates),
        "bellman_iterations": bellman_iterations(learner.updates, cfg.target_tau, cfg.target_update_every),
    }
    flags = risk_flags(dataset)
    if flags is not None and z.shape[1] > 1:
        out["tail"] = tail_check(z, _diagnostic_taus(learner).double().numpy(), dataset.rewards, flags).to_dict()
    return strict_json_value(out)  # type: ignore[no-any-return]



__all__ = [
    "IMPLICIT_FRACTIONS",
    "TAIL_FRACTIONS",
    "TailCheck",
    "ValueCheck",
    "bellman_iterations",
    "diagnose",
    "joint_values",
    "learner_from_run",
    "quantile_at",
    "returns_to_go",
    "risk_flags",
    "tail_check",
    "value_check",
]
