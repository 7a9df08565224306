"""``riskmarl evaluate``: score a saved greedy policy on test episodes."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from riskmarl.cli.common import override_report, print_overrides
from riskmarl.cli.trust import add_trust_arguments, trust_stored_env
from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.envs import EnvConfig, get_preset
from riskmarl.envs.batch import episode_size
from riskmarl.envs.meta import env_meta
from riskmarl.errors import CheckpointError, ConfigError, DatasetError
from riskmarl.evaluate import (
    MAX_ROLLOUT_BYTES,
    TAIL_LEVELS,
    TEST_SEED,
    max_test_episodes,
    rollout,
)
from riskmarl.io import atomic_path, json_text
from riskmarl.policy import POLICY_FORMAT, QPolicy, load_policy, read_format_tag
from riskmarl.risk import RISK_FORMS
from riskmarl.text import memory_text, printable

if TYPE_CHECKING:
    from riskmarl.envs.pz import PZEnvSpec

#: The format tag of a training checkpoint (``riskmarl.training.CHECKPOINT_FORMAT``, written here so
#: that the training module is imported only for a checkpoint).
CHECKPOINT_TAG = "riskmarl-checkpoint"


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "evaluate",
        help="score a saved policy (run folder, policy file or checkpoint) on test episodes",
        description=(
            "Run a saved greedy policy on test episodes of its scenario, all as one batch, and print the "
            "paper's metrics: average return and CVaR_0.15 of the return (divided by 1000), violation "
            "percentage, mean AoI and mean sum power. PATH is a run folder (its policy.pt), a policy file "
            "(e.g. the behaviour policy DATASET.policy.pt saved by `riskmarl collect`) or a checkpoint "
            "(RUN/checkpoints/best.pt). Test episode b uses the environment seed SEED + b. The policy acts "
            "greedily on a risk measure of its return distribution: its own (the one it was trained for) unless "
            "--risk names another (deployment-time risk). Also printed: the CVaR of the return at 0.05, 0.15 and "
            "0.25 (the tail of the test returns). The seed of the test episodes is reported as eval_seed, the "
            "policy's training seed (from its metadata) as train_seed. Environment overrides (e.g. --p-risk 0.5) "
            "are named on stderr with the policy's own values, and in --json under overrides."
        ),
    )
    p.add_argument("path", metavar="PATH", help="run folder, policy file or checkpoint")
    p.add_argument(
        "--episodes",
        type=int,
        default=1000,
        help=(
            "test episodes (default 1000; the per-epoch evaluation uses 100); at most what fits in "
            f"{memory_text(MAX_ROLLOUT_BYTES)} of memory: {max_test_episodes(get_preset('paper-2uav')):,} for "
            f"paper-2uav ({max_test_episodes(get_preset('paper-2uav'), True):,} with --save-rollout)"
        ),
    )
    p.add_argument(
        "--seed",
        type=int,
        default=TEST_SEED,
        help=f"seed of test episode 0, reported as eval_seed (default {TEST_SEED})",
    )
    p.add_argument(
        "--violation-info",
        metavar="KEY",
        default=None,
        help=(
            "policies of PettingZoo envs: count a step as a violation when infos[agent][KEY] is true for any "
            "agent (violations_pct); without it no violation rate is reported"
        ),
    )
    p.add_argument(
        "--risk",
        metavar="SPEC",
        default=None,
        help=(
            "act greedily on this risk measure of the return instead of the policy's own: "
            f"{', '.join(RISK_FORMS)}. An implicit quantile head (the *-iqn presets) takes any measure; a "
            "fixed head with risk_level 1 (e.g. ma-ccqr) weights its quantiles by the measure's bin weights; a "
            "xi-scaled head (e.g. ma-ccqr-cvar, xi = 0.15) holds only the lowest xi of the distribution and "
            "takes only cvar:A with A <= xi; an expected-value network (N = 1) only mean. A measure the head "
            "cannot represent is refused (exit 2) with the reason"
        ),
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print the metrics (with risk, head, eval_seed, train_seed and overrides) as one JSON object",
    )
    p.add_argument(
        "--dataset",
        metavar="FILE",
        help=(
            "also count the test episodes that return less than this dataset's worst complete episode "
            "(default: the dataset a run folder was trained on, if its file is still there unchanged)"
        ),
    )
    p.add_argument(
        "--save-rollout",
        metavar="FILE.npz",
        help=(
            "also save the per-episode returns, every step's UAV cells (for trajectory plots), actions and risk "
            "flags, and the seed of test episode 0 (eval_seed) to FILE.npz "
            "(.npz is added when missing, as numpy does; the folder must exist; an existing file is replaced)"
        ),
    )
    add_trust_arguments(p)
    add_config_arguments(
        p,
        EnvConfig,
        "environment overrides (fields of EnvConfig; default: the policy's scenario, whatever its values)",
        show_defaults=False,
    )
    p.set_defaults(func=run)


def resolve_policy(path: str | Path) -> tuple[QPolicy, Path]:
    """The policy stored at ``path``: a run folder's policy.pt, a policy file or a checkpoint.

    The file's format tag (:func:`riskmarl.policy.read_format_tag`) chooses the loader.
    """
    p = Path(path)
    if p.is_dir():
        if not (p / "policy.pt").is_file():
            raise CheckpointError(
                f"{p}: a folder without policy.pt; allowed: a run folder, a policy file or a checkpoint"
            )
        p = p / "policy.pt"
    if not p.exists():
        raise CheckpointError(f"{p}: no such file or folder")
    tag = read_format_tag(p)
    if tag == POLICY_FORMAT:
        return load_policy(p), p
    if tag == CHECKPOINT_TAG:
        # lazy: import cost: torch only for this command, not for the parser
        from riskmarl.training import policy_from_checkpoint

        return policy_from_checkpoint(p), p
    raise CheckpointError(
        f"{p}: format: found {printable(repr(tag), 100)}; allowed: {POLICY_FORMAT!r} (a policy file) or "
        f"{CHECKPOINT_TAG!r} (a training checkpoint)"
    )


def rollout_target(text: str) -> Path:
    """The file ``--save-rollout TEXT`` writes, checked before the rollout runs.

    ``.npz`` is appended when missing (numpy's rule for ``savez``); the folder must exist and the
    target must not be a folder.
    """
    given = Path(text)
    target = given if text.endswith(".npz") else Path(text + ".npz")
    for path in (given, target):
        if path.is_dir():
            raise ConfigError(
                f"--save-rollout: {path} is a folder; allowed: a file path such as {path / 'rollout.npz'}"
            )
    if not target.parent.is_dir():
        raise ConfigError(
            f"--save-rollout: the folder {target.parent} does not exist; allowed: a file in an existing folder"
        )
    return target


def policy_on_risk(policy: QPolicy, spec: str | None) -> QPolicy:
    """``policy`` acting on the measure ``spec`` (``None``: its own); a measure its head cannot
    represent raises :class:`ConfigError` naming ``--risk``, the measure and the reason."""
    if spec is None:
        return policy
    try:
        return policy.with_risk(spec)
    except ConfigError as exc:
        text = str(exc)
        raise ConfigError("--risk: " + text.removeprefix("risk: ")) from None


def head_text(policy: QPolicy) -> str:
    """``fixed (8 quantiles over the lowest 0.15)`` or ``implicit (32 acting fractions)``."""
    if policy.head == "implicit":
        return f"implicit ({policy.n_acting_fractions} acting fractions)"
    n = policy.net.spec.n_quantiles
    if n == 1:
        return "fixed (expected value, 1 output per action)"
    tail = "of the whole distribution" if policy.risk_level >= 1.0 else f"over the lowest {policy.risk_level:g}"
    return f"fixed ({n} quantiles {tail})"


def policy_env(policy: QPolicy, overrides: dict[str, Any]) -> EnvConfig | PZEnvSpec:
    """The env ``evaluate`` runs the policy in: its own, with the scenario ``overrides`` (fields of
    :class:`EnvConfig`, for a UAV policy only) applied and checked against the network's shape."""
    if not overrides:
        return policy.env
    if policy.env_spec is not None:
        flags = ", ".join("--" + k.replace("_", "-") for k in overrides)
        raise ConfigError(
            f"{flags}: UAV scenario flags; this policy acts in the PettingZoo env {policy.env_spec.ref.text()}"
        )
    env = policy.env_config.replace(**overrides)
    if (
        env.n_uavs != policy.net.spec.n_agents
        or env.state_dim != policy.net.spec.in_dim
        or env.n_actions != policy.net.spec.n_actions
    ):
        raise ConfigError(
            f"environment overrides: the scenario has {env.n_uavs} UAVs, state dim {env.state_dim}, "
            f"{env.n_actions} actions; the policy needs {policy.net.spec.n_agents}, {policy.net.spec.in_dim}, "
            f"{policy.net.spec.n_actions}"
        )
    return env


#: How the text report names each metric (other keys are shown by name).
LABELS = {
    "violations_pct": "violations (% of steps)",
    "mean_aoi": "mean AoI (steps)",
    "sum_aoi": "sum AoI (steps)",
    "sum_power_w": "sum power (W)",
    "sum_power": "lambda x sum power",
}


def run(args: argparse.Namespace) -> int:
    policy, source = resolve_policy(args.path)
    trust_stored_env(args, policy.env_spec, source)
    own_risk = policy.risk
    policy = policy_on_risk(policy, args.risk)
    overrides: dict[str, Any] = overrides_from_args(args, EnvConfig)
    env = policy_env(policy, overrides)
    if args.violation_info is not None and env_meta(env).has_violations:
        raise ConfigError(
            "--violation-info: is for policies of PettingZoo envs; a UAV policy's violations are the risk region's"
        )
    meta = env_meta(env, args.violation_info)
    target = rollout_target(args.save_rollout) if args.save_rollout else None
    if target is not None and not episode_size(env).positions:
        raise ConfigError(f"--save-rollout: records the agents' cells; {meta.name} has none")
    own_config = policy.env_config if policy.env_spec is None else None
    dataset, worst = dataset_worst(args.dataset, source, policy.env_spec, own_config)
    changed = override_report(overrides, policy.env, "policy")
    print_overrides("evaluating", changed, "policy", "policy's scenario")
    result = rollout(
        policy, env, episodes=args.episodes, seed=args.seed, record_positions=target is not None,
        violation_key=args.violation_info,
    )
    metrics = result.metrics()
    tail = result.tail_metrics(worst)
    if target is not None:
        assert result.positions is not None and result.violation is not None and meta.violation_key is not None
        with atomic_path(target) as tmp, open(tmp, "wb") as fh:  # a file object: numpy adds no suffix
            arrays: dict[str, Any] = {
                "episode_returns": result.episode_returns(),
                "positions": result.positions,
                "actions": result.actions,
                meta.violation_key: result.violation,
                "eval_seed": np.int64(args.seed),
            }
            np.savez_compressed(fh, **arrays)
    info: dict[str, Any] = {
        "policy": str(source),
        "env": meta.name,
        "episodes": args.episodes,
        "eval_seed": args.seed,
        "train_seed": policy.meta.get("seed"),
        "risk": policy.risk,
        "head": policy.head,
        "policy_risk": own_risk,
        "overrides": changed,
        "violation_info": args.violation_info,
    }
    _add_meta(info, policy)
    if target is not None:
        info["rollout_file"] = str(target)
    if dataset is not None:
        info["dataset"], info["dataset_worst"] = str(dataset), worst
    if args.json:
        print(json_text({**info, **metrics, **tail}))
        return 0
    shown = {
        "train_seed" if k == "seed" else k: v
        for k, v in policy.meta.items()
        if isinstance(v, str | int | float) and len(str(v)) <= 80
    }
    details = ", ".join(f"{printable(k)} {printable(v)}" for k, v in shown.items())
    print(f"policy: {source} ({details or 'no metadata'})")
    print(f"env: {meta.name}, {meta.n_agents} agents")
    own = "its own measure" if policy.risk == own_risk else f"its own: {own_risk}"
    print(f"risk: {policy.risk} ({own}); head: {head_text(policy)}")
    print(
        f"{args.episodes} test episodes, eval_seed {args.seed} (environment seeds {args.seed} .. "
        f"{args.seed + args.episodes - 1})"
    )
    labels = {"return_avg": meta.return_label("average return"),
              "return_cvar": meta.return_label("CVaR_0.15 of the return"), **LABELS}
    for key, value in metrics.items():
        print(f"  {labels.get(key, key):<32} {value:.6g}")
    if not meta.has_violations:
        print(f"  {LABELS['violations_pct']:<32} n/a (no --violation-info)")
    _print_tail(tail, worst, args.episodes, f" {meta.return_unit}" if meta.return_unit else "")
    if target is not None:
        print(f"rollout saved to {target}")
    return 0


def _add_meta(info: dict[str, Any], policy: QPolicy) -> None:
    """The rest of the policy's metadata into ``info`` (its ``seed`` is ``train_seed``, apart from
    ``eval_seed``; a key ``info`` already has gets the prefix ``meta_``)."""
    for key, value in policy.meta.items():
        if key != "seed":
            info[f"meta_{key}" if key in info else key] = value


def _print_tail(tail: dict[str, float], worst: float | None, episodes: int, unit: str) -> None:
    """The tail lines after the metrics: CVaR at the levels other than 0.15 (printed above) and the
    test episodes worse than the dataset's worst. ``unit``: the returns' unit suffix (" / 1000")."""
    for level in TAIL_LEVELS:
        if level != 0.15:
            label = f"CVaR_{level:g} of the return{unit}"
            print(f"  {label:<32} {tail[f'return_cvar_{round(100 * level):02d}']:.6g}")
    if "worse_than_data" in tail:
        print(
            f"  {'worse than the dataset':<32} {tail['worse_than_data']:.0f} of {episodes} test episodes "
            f"returned less than the dataset's worst episode ({worst:.6g})"
        )


def dataset_worst(
    given: str | None, source: Path, env_spec: PZEnvSpec | None = None, env_config: EnvConfig | None = None
) -> tuple[Path | None, float | None]:
    """The dataset whose worst complete episode the test episodes are compared with, and that
    episode's return / 1000: ``--dataset`` if given, else the dataset a run folder was trained on
    when its file is still where the run recorded it, with the same checksum (else none).

    ``env_spec``: the PettingZoo env of the policy; a ``--dataset`` of another env (or a UAV one)
    is refused (:class:`~riskmarl.errors.DatasetError`), as is a PettingZoo dataset for a UAV policy.
    ``env_config``: the UAV scenario of the policy; a ``--dataset`` of another scenario is refused."""
    # lazy: import cost: h5py only when a dataset is read
    from riskmarl.data import load_dataset
    from riskmarl.data.card import worst_episode_return

    path: Path | None = Path(given) if given else None
    if path is None:
        recorded, sha = recorded_dataset(source)
        if recorded is None:
            return None, None
        data = load_dataset(recorded)
        if data.metadata.get("sha256") != sha:
            return None, None
        path = recorded
    else:
        data = load_dataset(path, expected_env=env_spec)
        if env_spec is None and data.env_spec is not None:
            raise ConfigError(
                f"--dataset: {path} is of the PettingZoo env {data.env_spec.ref.text()}; allowed: a dataset "
                "of the policy's UAV scenario"
            )
        if env_spec is None and env_config is not None:
            _same_scenario(path, data.env_config, env_config)
    return path, worst_episode_return(data)


def _same_scenario(path: Path, found: EnvConfig, own: EnvConfig) -> None:
    """A ``--dataset`` of another UAV scenario than the policy's (e.g. 3 UAVs for a 2-UAV policy)
    is refused in one line naming the first field that differs: its returns are not comparable."""
    # lazy: import cost: h5py only when a dataset is read
    from riskmarl.data.dataset import check_env

    try:
        check_env(str(path), found, own)
    except DatasetError as exc:  # FILE: env_config.FIELD: expected ..., found ...
        raise ConfigError(
            f"--dataset: {exc} (the policy's scenario against the dataset's); allowed: a dataset of the "
            "policy's own scenario, whose returns compare with the policy's"
        ) from None


#: The file names a run's own dataset may have for the default lookup of :func:`dataset_worst`
#: (what `riskmarl collect` and the registry write): any other path a config.json names is not opened.
DATASET_SUFFIXES = (".h5", ".hdf5")


def recorded_dataset(source: Path) -> tuple[Path | None, str | None]:
    """The dataset file a run folder's ``config.json`` records, and its recorded checksum, when it
    may be opened: a regular file named like a dataset (:data:`DATASET_SUFFIXES`) whose metadata
    (read alone, no array) holds the same checksum. Else ``(None, None)``, with nothing else opened:
    a config.json is a file, not the user, so the path it names is checked before it is read."""
    # lazy: import cost: h5py only when a dataset is read
    from riskmarl.data.dataset import dataset_metadata

    run_dir = source.parent.parent if source.parent.name == "checkpoints" else source.parent
    try:
        info = json.loads((run_dir / "config.json").read_text())
        recorded = Path(info["train"]["dataset"])
        sha = info["dataset_sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return None, None
    if not isinstance(sha, str) or recorded.suffix.lower() not in DATASET_SUFFIXES:
        return None, None
    if not recorded.is_absolute():
        recorded = Path.cwd() / recorded
    if recorded.is_symlink() or not recorded.is_file():
        return None, None
    try:
        if dataset_metadata(recorded).get("sha256") != sha:
            return None, None
    except DatasetError:  # not a readable dataset: no comparison
        return None, None
    return recorded, sha
