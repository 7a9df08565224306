"""The value checks of a learner on transitions, below the training loop (it calls them every epoch).

The equations are :mod:`riskmarl.diagnostics`' (``docs/diagnostics.md``): the joint value of an
action (:func:`joint_values`), the scale and correlation against the discounted return-to-go
(:func:`returns_to_go`, :func:`value_check`), the tail (:func:`tail_check`), the effective Bellman
iterations (:func:`bellman_iterations`). :class:`EpochProbe` gives the cheap ones as ``metrics.csv``
columns (:data:`~riskmarl.runfolder.DIAGNOSTIC_KEYS`) after every epoch, on a fixed subset of the
data: it draws no random number and changes nothing of the learner (evaluation under
``torch.no_grad``, fixed fractions), so a run's other columns are the same with it as without.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from riskmarl.errors import ConfigError
from riskmarl.io import atomic_write_json, strict_json_value
from riskmarl.runfolder import DIAGNOSTIC_KEYS

if TYPE_CHECKING:
    from pathlib import Path

    from riskmarl.data.dataset import OfflineDataset
    from riskmarl.learner import OfflineLearner, Transitions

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


def diagnostic_taus(learner: OfflineLearner) -> torch.Tensor:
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
    taus = diagnostic_taus(learner).to(learner.device)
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





#: At most this many transitions are read by :class:`EpochProbe` after every epoch.
PROBE_TRANSITIONS = 512


def episode_ends(dataset: OfflineDataset) -> np.ndarray:
    """``[T]`` bool: an episode's last transition (terminal or truncated)."""
    return np.asarray(dataset.terminals, dtype=bool) | np.asarray(dataset.truncations, dtype=bool)


def probe_rows(complete: np.ndarray, limit: int = PROBE_TRANSITIONS) -> np.ndarray:
    """The rows :class:`EpochProbe` reads: at most ``limit`` of the ``complete`` transitions,
    evenly spaced over the dataset (a fixed choice: no random number is drawn)."""
    rows = np.flatnonzero(np.asarray(complete, dtype=bool))
    if rows.size <= limit:
        return rows
    return np.asarray(rows[np.linspace(0, rows.size - 1, limit).round().astype(np.int64)])


class EpochProbe:
    """The per-epoch columns of ``metrics.csv`` (:data:`~riskmarl.runfolder.DIAGNOSTIC_KEYS`):

    * ``value_ratio``, ``value_corr``: :func:`value_check` of the joint value of the data's actions
      against the discounted return-to-go ``G_t = r_t + gamma (1 - d_t) G_{t+1}`` (the learner's
      gamma) on :func:`probe_rows` (at most :data:`PROBE_TRANSITIONS` (512) transitions of complete
      episodes), the returns computed once;
    * ``bellman_iters``: :func:`bellman_iterations` of the gradient steps so far, ``U tau``.

    ``data`` are the run's transitions (on the learner's device), ``dataset`` the file they came
    from (for the episode ends: terminal or truncated). A behaviour cloner's outputs are logits:
    its ratio and correlation are NaN."""

    def __init__(self, dataset: OfflineDataset, data: Transitions, gamma: float) -> None:
        returns, complete = returns_to_go(dataset.rewards, episode_ends(dataset), gamma)
        rows = probe_rows(complete)
        self.returns = returns[rows]
        self.subset = data.batch(torch.from_numpy(rows).to(data.rewards.device)) if rows.size else None

    def columns(self, learner: OfflineLearner) -> dict[str, float]:
        """The columns after the learner's latest update (it is only read)."""
        nan = float("nan")
        ratio = corr = nan
        if self.subset is not None and learner.config.objective != "bc":  # a cloner's outputs are logits
            z = joint_values(learner, self.subset)
            check = value_check(z.mean(axis=1), self.returns, np.ones(self.returns.shape[0], dtype=bool))
            ratio, corr = check.ratio, check.correlation
        cfg = learner.config
        values = (ratio, corr, bellman_iterations(learner.updates, cfg.target_tau, cfg.target_update_every))
        return dict(zip(DIAGNOSTIC_KEYS, values, strict=True))


def risk_flags(dataset: OfflineDataset) -> np.ndarray | None:
    """``[T]`` bool: the transitions at which some agent is in the risk region after the step (the
    UAV world's ``in_risk_region``); None for a dataset without such a flag (PettingZoo datasets
    store no violation key)."""
    flags = dataset.infos.get("in_risk_region")
    if flags is None:
        return None
    return np.asarray(np.asarray(flags, dtype=bool).reshape(len(dataset.rewards), -1).any(axis=1))


def final_checks(
    learner: OfflineLearner, dataset: OfflineDataset, data: Transitions, gamma: float | None = None
) -> dict[str, Any]:
    """The checks of a learner on all of its data, as plain values (strict JSON: NaN is None):
    ``value`` (:func:`value_check` on every transition of a complete episode), ``updates``,
    ``bellman_iterations`` and, for a distributional learner on a dataset with a risk flag, ``tail``
    (:func:`tail_check`). ``data``: the transitions of ``dataset`` (on the learner's device). A
    behaviour cloner (``objective="bc"``) has no values: its value and tail entries are NaN (None)."""
    g_value = learner.config.gamma if gamma is None else float(gamma)
    z = joint_values(learner, data)
    if learner.config.objective == "bc":  # a cloner's outputs are logits, not values: nothing to compare
        z = np.full_like(z, np.nan)
    returns, complete = returns_to_go(dataset.rewards, episode_ends(dataset), g_value)
    out: dict[str, Any] = {
        "gamma": g_value,
        "value": value_check(z.mean(axis=1), returns, complete).to_dict(),
        "updates": int(learner.updates),
        "bellman_iterations": bellman_iterations(
            learner.updates, learner.config.target_tau, learner.config.target_update_every
        ),
    }
    flags = risk_flags(dataset)
    if flags is not None and z.shape[1] > 1:
        out["tail"] = tail_check(z, diagnostic_taus(learner).double().numpy(), dataset.rewards, flags).to_dict()
    return strict_json_value(out)  # type: ignore[no-any-return]


def write_final_checks(path: Path, learner: OfflineLearner, dataset: OfflineDataset, data: Transitions) -> None:
    """``path`` (a run's ``diagnostics.json``): :func:`final_checks` at the learner's gamma."""
    atomic_write_json(path, final_checks(learner, dataset, data), sort_keys=False)


__all__ = [
    "CHUNK",
    "IMPLICIT_FRACTIONS",
    "PROBE_TRANSITIONS",
    "TAIL_FRACTIONS",
    "EpochProbe",
    "TailCheck",
    "ValueCheck",
    "bellman_iterations",
    "diagnostic_taus",
    "episode_ends",
    "final_checks",
    "joint_values",
    "probe_rows",
    "quantile_at",
    "returns_to_go",
    "risk_flags",
    "tail_check",
    "value_check",
    "write_final_checks",
]
