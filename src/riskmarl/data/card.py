"""The dataset card: what a dataset holds and how good its behaviour policy was.

Definitions (the paper's, see ``docs/datasets.md``):

- **behaviour return**: over the complete episodes in the dataset, the episode sum of
  ``test_reward`` (the paper's test-return quantity ``-mean AoI - (lambda sum P + penalties) / I``)
  divided by 1000, as the paper's figures and Table III report it; the card gives its mean, its
  CVaR_0.15 (the mean of the worst ``ceil(0.15 n)`` of the ``n`` episode returns), min and max.
  The same statistics of the team reward (what the learners train on, not what the paper reports)
  are under ``team_return``. Both keep their JSON keys; each also carries a ``label`` (the text
  card's: :data:`TEST_RETURN_LABEL`, :data:`TEAM_RETURN_LABEL`) and a ``description``.
- **violation rate**: the share of steps at which at least one UAV is in the risk region.
- **risk events**: ``risk_events``, the penalties drawn (UAV-steps with ``risk_event``);
  ``risk_event_transitions``, the transitions with at least one; ``violation_transitions``, the
  transitions with a UAV in the region (the violation key ``in_risk_region``). A learner can tell the
  tail of entering only from the events its data hold.
- **action coverage**: the share of the ``n_actions ** I`` joint actions that occur at least once;
  ``per_agent`` gives each UAV's share of its ``n_actions`` actions.

A PettingZoo dataset (:mod:`riskmarl.envs.pz`) has its own card (:func:`pz_dataset_card`): the env
(import path, kwargs, package version, agents and sizes), and as **behaviour return** the episode
sum of the team reward (the sum of the agents' rewards; no scaling), with the same statistics;
``active_rate`` (the share of agent-steps at which the agent was still in its episode),
``allowed_action_rate`` (over those, the mean share of the agent's actions its mask allowed) and
the action coverage over the ``prod_i A_i`` joint actions.

:func:`format_card` quotes metadata through :func:`riskmarl.data.dataset.printable`: control
characters (terminal escape codes) are escaped and values longer than 200 characters are cut, with
a note of their full length.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from riskmarl.data.dataset import OfflineDataset
from riskmarl.text import printable

#: The CVaR level of the card (the paper's Table III).
CARD_CVAR_LEVEL = 0.15
#: The card's names of its two returns: the one the paper reports, and the training reward's.
TEST_RETURN_LABEL = "test return (the paper's)"
TEAM_RETURN_LABEL = "team return (training reward)"
#: The PettingZoo card's return: the episode sum of the team reward.
PZ_RETURN_LABEL = "team return (sum of rewards)"


def cvar(values: np.ndarray, level: float = CARD_CVAR_LEVEL) -> float:
    """Mean of the worst ``ceil(level * n)`` values (the lower tail); NaN when ``values`` is empty."""
    if values.size == 0:
        return math.nan
    k = max(1, math.ceil(level * values.size - 1e-9))
    return float(np.sort(values)[:k].mean())


def _stats(values: np.ndarray) -> dict[str, float | int]:
    if values.size == 0:
        return {"episodes": 0, "mean": math.nan, "cvar_0.15": math.nan, "min": math.nan, "max": math.nan}
    return {
        "episodes": int(values.size),
        "mean": float(values.mean()),
        "cvar_0.15": cvar(values),
        "min": float(values.min()),
        "max": float(values.max()),
    }


def complete_episode_returns(ds: OfflineDataset) -> np.ndarray:
    """The test return / 1000 (episode sum of ``test_reward``, the paper's) of every complete episode."""
    complete = [(a, b) for a, b, done in ds.episodes() if done]
    return np.array([ds.infos["test_reward"][a:b].astype(np.float64).sum() for a, b in complete]) / 1000.0


def worst_episode_return(ds: OfflineDataset) -> float | None:
    """The test return / 1000 of the worst complete episode (the card's ``behaviour_return.min``);
    None for a dataset without a complete episode. A PettingZoo dataset's is its worst complete
    episode's team return, in the env's own units."""
    if ds.env_spec is not None:
        team = [float(ds.rewards[a:b].astype(np.float64).sum()) for a, b, done in ds.episodes() if done]
        return min(team) if team else None
    returns = complete_episode_returns(ds)
    return float(returns.min()) if returns.size else None


def pz_dataset_card(ds: OfflineDataset) -> dict[str, Any]:
    """The card of a PettingZoo dataset as a JSON-ready dict (see the module docstring)."""
    spec = ds.env_spec
    assert spec is not None
    episodes = ds.episodes()
    complete = [(a, b) for a, b, done in episodes if done]
    team_returns = np.array([ds.rewards[a:b].astype(np.float64).sum() for a, b in complete])
    sizes = np.asarray(spec.action_sizes)
    joint = {tuple(row) for row in ds.actions.tolist()}
    n_joint = math.prod(spec.action_sizes)
    per_agent = [int(np.unique(ds.actions[:, i]).size) / int(sizes[i]) for i in range(spec.n_agents)]
    active = ds.infos["active"]
    masks = ds.action_masks if ds.action_masks is not None else np.ones((*ds.actions.shape, spec.n_actions), bool)
    allowed = masks.sum(axis=-1) / sizes  # [T, I]
    meta = ds.metadata
    behaviour = dict(meta.get("behaviour") or {})
    behaviour.pop("config", None)
    stats = _stats(team_returns)
    return {
        "transitions": ds.n_transitions,
        "episodes": {"complete": len(complete), "partial": len(episodes) - len(complete)},
        "env": {
            "import_path": spec.ref.import_path,
            "kwargs": spec.ref.kwargs,
            "package": spec.package,
            "package_version": spec.package_version,
            "agents": list(spec.agents),
            "obs_sizes": list(spec.obs_sizes),
            "state_dim": spec.state_dim,
            "state_source": spec.state_source,
            "action_sizes": list(spec.action_sizes),
            "action_masks": spec.mask_source,
        },
        "behaviour": behaviour,
        "behaviour_config": (meta.get("behaviour") or {}).get("config"),
        "slice": meta.get("slice"),
        "seed": meta.get("seed"),
        "package_version": meta.get("package_version"),
        "behaviour_return": {
            "label": PZ_RETURN_LABEL,
            "description": "the episode sum of the team reward (the sum of the agents' rewards), of the behaviour",
            "units": "episode sum of rewards",
            **stats,
        },
        "team_return": {
            "label": PZ_RETURN_LABEL,
            "description": "the return of the reward the learners train on (the behaviour return)",
            "units": "episode sum of rewards",
            **stats,
        },
        "active_rate": float(active.mean()),
        "allowed_action_rate": float(allowed[active].mean()) if active.any() else math.nan,
        "action_coverage": {
            "joint": len(joint) / n_joint,
            "distinct_joint_actions": len(joint),
            "joint_actions": n_joint,
            "per_agent": per_agent,
        },
        "sha256": meta.get("sha256"),
    }


def format_pz_card(card: dict[str, Any], title: str = "dataset") -> str:
    """The card of :func:`pz_dataset_card` as readable text (metadata values escaped and cut)."""
    env, ret, cov = card["env"], card["behaviour_return"], card["action_coverage"]
    sl = card.get("slice") or {}
    sl = sl if isinstance(sl, dict) else {}
    beh = card["behaviour"]
    sizes = env["obs_sizes"]
    obs_text = f"{sizes[0]}" if len(set(sizes)) == 1 else "/".join(map(str, sizes)) + " (zero-padded)"
    lines = [
        f"{printable(title, 4096)}",
        f"  env             {printable(env['import_path'])} {printable(json.dumps(env['kwargs'], sort_keys=True))} "
        f"({printable(env['package'])} {printable(env['package_version'])})",
        f"  agents          {len(env['agents'])} ({printable(', '.join(map(str, env['agents'])))}), "
        f"observations {obs_text}, state {env['state_dim']} ({env['state_source']}), "
        f"actions {'/'.join(map(str, env['action_sizes']))}, action masks: {env['action_masks']}",
        f"  behaviour       {printable(beh.get('name'))}"
        + (f" (policy file {printable(beh['policy_file'])})" if beh.get("policy_file") else "")
        + (f", epsilon {_num(beh['epsilon'], 'g')}" if "epsilon" in beh else "")
        + (f", {_num(beh['num_envs'], 'd')} env copies" if "num_envs" in beh else ""),
        f"  seed            {'unknown' if card.get('seed') is None else printable(card.get('seed'))}   "
        f"package {printable(card.get('package_version'))}",
    ]
    lines += _slice_lines(sl)
    lines += [
        f"  transitions     {card['transitions']}",
        f"  episodes        {card['episodes']['complete']} complete, {card['episodes']['partial']} partial",
        f"  {PZ_RETURN_LABEL}  over the complete episodes: mean {ret['mean']:.4f}   "
        f"CVaR_0.15 {ret['cvar_0.15']:.4f}   min {ret['min']:.4f}   max {ret['max']:.4f}",
        f"  agents active   {100 * card['active_rate']:.2f} % of agent-steps; "
        f"{100 * card['allowed_action_rate']:.2f} % of their actions allowed by the masks",
        f"  action coverage {100 * cov['joint']:.2f} % of joint actions ({cov['distinct_joint_actions']} of "
        f"{cov['joint_actions']}); per agent " + ", ".join(f"{100 * c:.1f} %" for c in cov["per_agent"]),
        f"  sha256          {printable(card.get('sha256'))}",
    ]
    return "\n".join(lines)


def dataset_card(ds: OfflineDataset) -> dict[str, Any]:
    """The card of a dataset as a JSON-ready dict (see the module docstring; a PettingZoo
    dataset's is :func:`pz_dataset_card`)."""
    if ds.is_pettingzoo:
        return pz_dataset_card(ds)
    env = ds.env_config
    episodes = ds.episodes()
    complete = [(a, b) for a, b, done in episodes if done]
    test_returns = complete_episode_returns(ds)
    team_returns = np.array([ds.rewards[a:b].astype(np.float64).sum() for a, b in complete]) / 1000.0
    n_actions = env.n_actions
    joint = {tuple(row) for row in ds.actions.tolist()}
    n_joint = n_actions**env.n_uavs
    per_agent = [int(np.unique(ds.actions[:, i]).size) for i in range(env.n_uavs)]
    meta = ds.metadata
    behaviour = dict(meta.get("behaviour") or {})
    behaviour.pop("config", None)
    return {
        "transitions": ds.n_transitions,
        "episodes": {"complete": len(complete), "partial": len(episodes) - len(complete)},
        "scenario": {
            "n_uavs": env.n_uavs,
            "n_devices": env.n_devices,
            "state_dim": env.state_dim,
            "n_actions": n_actions,
            "risk_penalty": env.risk_penalty,
            "power_weight": env.power_weight,
            "episode_length": env.episode_length,
        },
        "behaviour": behaviour,
        "behaviour_config": (meta.get("behaviour") or {}).get("config"),
        "slice": meta.get("slice"),
        "source": meta.get("source"),
        "seed": meta.get("seed"),
        "package_version": meta.get("package_version"),
        "behaviour_return": {
            "label": TEST_RETURN_LABEL,
            "description": "the return the paper's figures and Table III report, of the behaviour policy",
            "units": "episode sum of test_reward / 1000 (the paper's)",
            **_stats(test_returns),
        },
        "team_return": {
            "label": TEAM_RETURN_LABEL,
            "description": "the return of the reward the learners train on (not the paper's reported return)",
            "units": "episode sum of rewards / 1000",
            **_stats(team_returns),
        },
        "violation_rate": float(ds.infos["in_risk_region"].any(axis=1).mean()),
        "risk_event_rate": float(ds.infos["risk_event"].any(axis=1).mean()),
        "risk_events": int(ds.infos["risk_event"].sum()),
        "risk_event_transitions": int(ds.infos["risk_event"].any(axis=1).sum()),
        "violation_transitions": int(ds.infos["in_risk_region"].any(axis=1).sum()),
        "mean_aoi": float(ds.infos["mean_aoi"].mean()),
        "mean_sum_power": float(ds.infos["sum_power"].mean()),
        "action_coverage": {
            "joint": len(joint) / n_joint,
            "distinct_joint_actions": len(joint),
            "joint_actions": n_joint,
            "per_agent": [n / n_actions for n in per_agent],
        },
        "sha256": meta.get("sha256"),
    }


def _num(value: Any, spec: str) -> str:
    """A number from the metadata formatted with ``spec``; anything else as escaped, cut text."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return format(value, spec)
    return printable(repr(value) if isinstance(value, str) else value)


def _slice_lines(sl: dict[str, Any]) -> list[str]:
    """The card's ``slice`` line (none when the metadata lacks a field of it)."""
    if not {"first_row", "n_rows", "total_transitions", "fraction", "start", "episodes"} <= set(sl):
        return []
    first, n_rows = sl["first_row"], sl["n_rows"]
    integers = all(isinstance(v, int) and not isinstance(v, bool) for v in (first, n_rows))
    last = _num(first + n_rows - 1, "d") if integers else "?"
    return [
        f"  slice           rows {_num(first, 'd')} .. {last} of {_num(sl['total_transitions'], 'd')} "
        f"(fraction {_num(sl['fraction'], 'g')}, start {_num(sl['start'], 'g')}, "
        f"{_num(sl['episodes'], 'd')} episodes run)"
    ]


def format_card(card: dict[str, Any], title: str = "dataset") -> str:
    """The card as readable text; every value from the file's metadata is escaped and cut (:func:`printable`)."""
    if "env" in card and "scenario" not in card:
        return format_pz_card(card, title)
    sc, ret, team, cov = card["scenario"], card["behaviour_return"], card["team_return"], card["action_coverage"]
    sl = card.get("slice") or {}
    sl = sl if isinstance(sl, dict) else {}
    beh = card["behaviour"]
    width = max(len(TEST_RETURN_LABEL), len(TEAM_RETURN_LABEL))
    lines = [
        f"{printable(title, 4096)}",
        f"  scenario        {sc['n_uavs']} UAVs, {sc['n_devices']} devices, state_dim {sc['state_dim']}, "
        f"{sc['n_actions']} actions per UAV, P_risk {sc['risk_penalty']:g}, lambda {sc['power_weight']:g}",
        f"  behaviour       {printable(beh.get('name'))}"
        + (f" (policy file {printable(beh['policy_file'])})" if beh.get("policy_file") else "")
        + (f", epsilon {_num(beh['epsilon'], 'g')}" if "epsilon" in beh and "epsilon_draw" not in beh else "")
        + (f", epsilon per episode uniform in [0, {_num(beh['epsilon'], 'g')}]" if "epsilon_draw" in beh else ""),
        f"  seed            {'unknown' if card.get('seed') is None else printable(card.get('seed'))}   "
        f"package {printable(card.get('package_version'))}",
    ]
    lines += _source_lines(card.get("source"))
    lines += _slice_lines(sl)
    lines += [
        f"  transitions     {card['transitions']}",
        f"  episodes        {card['episodes']['complete']} complete, {card['episodes']['partial']} partial",
        f"  returns / 1000  over the {card['episodes']['complete']} complete episodes: episode sums of "
        "test_reward (the paper's) and of rewards (training)",
        *(
            f"    {label:<{width}}  mean {r['mean']:.4f}   CVaR_0.15 {r['cvar_0.15']:.4f}   "
            f"min {r['min']:.4f}   max {r['max']:.4f}"
            for label, r in ((TEST_RETURN_LABEL, ret), (TEAM_RETURN_LABEL, team))
        ),
        f"  violation rate  {100 * card['violation_rate']:.2f} % of steps with a UAV in the risk region "
        f"({100 * card['risk_event_rate']:.2f} % with a risk event)",
        *_event_lines(card),
        f"  mean AoI        {card['mean_aoi']:.3f}   mean lambda*sum P {card['mean_sum_power']:.4f}",
        f"  action coverage {100 * cov['joint']:.2f} % of joint actions ({cov['distinct_joint_actions']} of "
        f"{cov['joint_actions']}); per UAV " + ", ".join(f"{100 * c:.1f} %" for c in cov["per_agent"]),
        f"  sha256          {printable(card.get('sha256'))}",
    ]
    return "\n".join(lines)


def _event_lines(card: dict[str, Any]) -> list[str]:
    """The card's ``risk events`` line (none for a card written before it had the counts)."""
    if "risk_events" not in card:
        return []
    return [
        f"  risk events     {card['risk_events']} penalties drawn, in {card['risk_event_transitions']} transitions; "
        f"{card['violation_transitions']} transitions with a UAV in the risk region"
    ]


def _source_lines(source: Any) -> list[str]:
    """Provenance of an imported dataset (``metadata["source"]``, see :mod:`riskmarl.data.published`)."""
    if not isinstance(source, dict):
        return []
    sha = source.get("sha256")
    lines = [
        f"  source          {printable(source.get('format'))} file {printable(source.get('file'))}, "
        f"{_num(source.get('rows'), 'd')} rows, sha256 {printable(sha)}",
        f"                  from the {printable(source.get('code'))}",
    ]
    index = source.get("index")
    rows = (
        f"CSV rows {_num(index[0], 'd')} .. {_num(index[1], 'd')}"
        if isinstance(index, list) and len(index) == 2
        else "?"
    )
    overrides = source.get("overrides")
    flags = (
        " " + " ".join(f"{printable(k)}={printable(v)}" for k, v in list(overrides.items())[:20])
        if isinstance(overrides, dict) and overrides
        else ""
    )
    lines.append(
        f"                  {rows}, every row checked against scenario {printable(source.get('scenario'))}{flags}"
    )
    inferred = source.get("inferred")
    if isinstance(inferred, dict):
        lines.append(
            f"                  inferred {_num(inferred.get('risk_events'), 'd')} risk events in "
            f"{_num(inferred.get('rows_with_risk_events'), 'd')} rows (only their count per row is known)"
        )
    return lines


__all__ = [
    "CARD_CVAR_LEVEL",
    "PZ_RETURN_LABEL",
    "TEAM_RETURN_LABEL",
    "TEST_RETURN_LABEL",
    "complete_episode_returns",
    "cvar",
    "dataset_card",
    "format_card",
    "format_pz_card",
    "pz_dataset_card",
    "worst_episode_return",
]
