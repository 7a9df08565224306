"""``riskmarl evaluate``: score a saved greedy policy on test episodes."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.envs import EnvConfig
from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.evaluate import METRIC_KEYS, TEST_SEED, rollout
from riskmarl.policy import QPolicy, load_policy


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "evaluate",
        help="score a saved policy (run folder, policy file or checkpoint) on test episodes",
        description=(
            "Run a saved greedy policy on test episodes of its scenario, all as one batch, and print the "
            "paper's metrics: average return and CVaR_0.15 of the return (divided by 1000), violation "
            "percentage, mean AoI and mean sum power. PATH is a run folder (its policy.pt), a policy file "
            "(e.g. the behaviour policy DATASET.policy.pt saved by `riskmarl collect`) or a checkpoint "
            "(RUN/checkpoints/best.pt). Test episode b uses the environment seed SEED + b."
        ),
    )
    p.add_argument("path", metavar="PATH", help="run folder, policy file or checkpoint")
    p.add_argument(
        "--episodes", type=int, default=1000, help="test episodes (default 1000; the per-epoch evaluation uses 100)"
    )
    p.add_argument("--seed", type=int, default=TEST_SEED, help=f"seed of test episode 0 (default {TEST_SEED})")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.add_argument(
        "--save-rollout",
        metavar="FILE.npz",
        help="also save per-episode returns and every step's UAV cells (for trajectory plots) to FILE.npz",
    )
    add_config_arguments(p, EnvConfig, "environment overrides (fields of EnvConfig; default: the policy's scenario)")
    p.set_defaults(func=run)


def resolve_policy(path: str | Path) -> tuple[QPolicy, Path]:
    """The policy stored at ``path``: a run folder's policy.pt, a policy file or a checkpoint."""
    p = Path(path)
    if p.is_dir():
        if not (p / "policy.pt").is_file():
            raise CheckpointError(
                f"{p}: a folder without policy.pt; allowed: a run folder, a policy file or a checkpoint"
            )
        p = p / "policy.pt"
    if not p.exists():
        raise CheckpointError(f"{p}: no such file or folder")
    try:
        return load_policy(p), p
    except CheckpointError as policy_error:
        from riskmarl.learner import CHECKPOINT_FORMAT, policy_from_checkpoint

        if CHECKPOINT_FORMAT not in str(policy_error):
            raise
        return policy_from_checkpoint(p), p


def run(args: argparse.Namespace) -> int:
    policy, source = resolve_policy(args.path)
    overrides: dict[str, Any] = overrides_from_args(args, EnvConfig)
    env = policy.env_config.replace(**overrides) if overrides else policy.env_config
    if env.n_uavs != policy.net.spec.n_agents or env.state_dim != policy.net.spec.in_dim or (
        env.n_actions != policy.net.spec.n_actions
    ):
        raise ConfigError(
            f"environment overrides: the scenario has {env.n_uavs} UAVs, state dim {env.state_dim}, "
            f"{env.n_actions} actions; the policy needs {policy.net.spec.n_agents}, {policy.net.spec.in_dim}, "
            f"{policy.net.spec.n_actions}"
        )
    result = rollout(policy, env, episodes=args.episodes, seed=args.seed, record_positions=bool(args.save_rollout))
    metrics = result.metrics()
    if args.save_rollout:
        assert result.positions is not None
        np.savez_compressed(
            args.save_rollout,
            episode_returns=result.episode_returns(),
            positions=result.positions,
            actions=result.actions,
            in_risk_region=result.in_risk_region,
            seed=np.int64(args.seed),
        )
    info = {"policy": str(source), "episodes": args.episodes, "seed": args.seed, **policy.meta}
    if args.json:
        print(json.dumps({**info, **metrics}, indent=2, default=str))
        return 0
    shown = {k: v for k, v in policy.meta.items() if isinstance(v, str | int | float) and len(str(v)) <= 80}
    print(f"policy: {source} ({', '.join(f'{k} {v}' for k, v in shown.items()) or 'no metadata'})")
    print(f"{args.episodes} test episodes, seeds {args.seed} .. {args.seed + args.episodes - 1}")
    labels = {
        "return_avg": "average return / 1000",
        "return_cvar": "CVaR_0.15 of the return / 1000",
        "violations_pct": "violations (% of steps)",
        "mean_aoi": "mean AoI (steps)",
        "sum_aoi": "sum AoI (steps)",
        "sum_power_w": "sum power (W)",
        "sum_power": "lambda x sum power",
    }
    for key in METRIC_KEYS:
        print(f"  {labels[key]:<32} {metrics[key]:.6g}")
    return 0
