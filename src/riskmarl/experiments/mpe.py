"""``riskmarl reproduce mpe``: offline MARL baselines on mpe2's ``simple_spread`` (beyond the paper).

Not part of ``reproduce all``. The steps, each cached in the output folder (a rerun resumes):

1. **Behaviour.** An online independent DQN (:func:`riskmarl.data.pz_collect.collect_pz_dataset`,
   ``online-dqn``) learns in ``simple_spread`` with ``N = 3`` agents and discrete actions; its
   final networks are the behaviour policy (``DIR/mpe/datasets/online-dqn.policy.pt``).
2. **The ``medium`` dataset.** Epsilon-greedy rollouts (epsilon :attr:`MpeProfile.medium_epsilon`)
   of that policy (``DIR/mpe/datasets/medium.h5``), as the UAV env's ``medium`` behaviour.
3. **Training.** Each algorithm of :data:`MPE_ALGOS` trains on it with seeds 0 .. S-1
   (:func:`riskmarl.learner.train`, per-agent observations, run folders ``DIR/mpe/runs/ALGO__seed=K``).
4. **Test.** Each final policy runs :attr:`MpeProfile.test_episodes` test episodes (env seeds
   ``TEST_SEED + e``); the behaviour policy runs the same episodes with S exploration seeds (its
   row's spread is that of its epsilon-greedy draws).

Outputs in ``DIR/mpe/``: ``mpe.csv`` (one row per run), ``mpe.md`` (mean and 95 % bootstrap interval
over seeds of the average return and the CVaR_0.15 of the return, in the env's units: the episode
sum of the agents' rewards) and ``report.md``.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from riskmarl.envs.pz import spec_from_cli
from riskmarl.errors import ConfigError
from riskmarl.evaluate import TEST_SEED
from riskmarl.experiments.report import markdown_table
from riskmarl.io import atomic_write_json
from riskmarl.stats import estimate
from riskmarl.validation import check_int

#: The env of the experiment and its kwargs (mpe2 1.2.0 names it simple_spread_v4).
MPE_ENV = "mpe2.simple_spread_v4:parallel_env"
MPE_KWARGS: dict[str, Any] = {"N": 3, "continuous_actions": False, "max_cycles": 25}
#: The rows of the table, in order (the behaviour policy is added as the last row).
MPE_ALGOS = ("ma-bc", "ma-ccql", "ma-qmix-cql", "ma-ccqr", "ma-ccqr-iqn", "ma-cfcql")
#: The label of the behaviour policy's row.
BEHAVIOUR_ROW = "behaviour (medium)"


@dataclass(frozen=True)
class MpeProfile:
    """The sizes of the experiment (``--quick`` shrinks them)."""

    dqn_episodes: int = 1000
    """Episodes of the online DQN that becomes the behaviour policy."""
    dqn_updates_per_step: int = 4
    """Its gradient steps per step of the 16 env copies."""
    dqn_epsilon_decay_steps: int = 15_000
    """Its exploration's decay, in environment steps."""
    medium_episodes: int = 200
    """Episodes of the medium dataset (25 steps each)."""
    medium_epsilon: float = 0.3
    """The medium behaviour's epsilon (the UAV env's default for medium)."""
    epochs: int = 30
    eval_episodes: int = 10
    """Test episodes after every epoch (the learning curve in metrics.csv)."""
    test_episodes: int = 200
    """Test episodes of each final policy (the table)."""
    seeds: int = 5


FULL_MPE = MpeProfile()
QUICK_MPE = MpeProfile(
    dqn_episodes=160, medium_episodes=40, epochs=3, eval_episodes=5, test_episodes=20, seeds=2
)


def _spec() -> Any:
    try:
        return spec_from_cli(MPE_ENV, json.dumps(MPE_KWARGS))
    except ConfigError as exc:
        raise ConfigError(f"{exc} (reproduce mpe needs the optional extra: pip install 'riskmarl[mpe]')") from None


def _datasets(root: Path, profile: MpeProfile, progress: bool) -> tuple[Path, Path]:
    """The behaviour policy and the medium dataset (collected once; reused when present)."""
    # lazy: import cost: torch and h5py only where data is collected or read
    from riskmarl.data.collect import behaviour_policy_path
    from riskmarl.data.pz_collect import collect_pz_dataset

    spec = _spec()
    folder = root / "datasets"
    folder.mkdir(parents=True, exist_ok=True)
    dqn = folder / "online-dqn.h5"
    policy = behaviour_policy_path(dqn)
    if not (dqn.is_file() and policy.is_file()):
        collect_pz_dataset(
            spec,
            dqn,
            "online-dqn",
            episodes=profile.dqn_episodes,
            seed=0,
            progress=progress,
            updates_per_step=profile.dqn_updates_per_step,
            epsilon_decay_steps=profile.dqn_epsilon_decay_steps,
        )
    medium = folder / "medium.h5"
    if not medium.is_file():
        collect_pz_dataset(
            spec,
            medium,
            "medium",
            fraction=1.0,
            start=0.0,
            episodes=profile.medium_episodes,
            seed=1,
            progress=progress,
            policy=str(policy),
            epsilon=profile.medium_epsilon,
        )
    return policy, medium


def _train_one(algo: str, seed: int, dataset: str, run_dir: str, profile: MpeProfile) -> dict[str, Any]:
    """One run (resumed when its folder holds one) and its final policy's test metrics."""
    # lazy: import cost: torch only where a run trains
    from riskmarl.learner import train, train_config
    from riskmarl.policy import load_policy
    from riskmarl.pz_evaluate import rollout_pz

    run = Path(run_dir)
    test_file = run / "test.json"
    if test_file.is_file():
        stored: dict[str, Any] = json.loads(test_file.read_text())
        if stored.get("profile") == asdict(profile):
            return stored
    config = train_config(
        algo, dataset, epochs=profile.epochs, seed=seed, eval_episodes=profile.eval_episodes, tensorboard=False
    )
    summary = train(config, run, resume=True, progress=False)
    policy = load_policy(run / "policy.pt")
    assert policy.env_spec is not None
    result = rollout_pz(policy.actor(), policy.env_spec, profile.test_episodes, TEST_SEED)
    metrics = result.metrics()
    row = {
        "algo": algo,
        "seed": seed,
        "return_avg": metrics["return_avg"],
        "return_cvar": metrics["return_cvar"],
        "train_s": summary["train_s_total"],
        "eval_s": summary["eval_s_total"],
        "profile": asdict(profile),
    }
    atomic_write_json(test_file, row, sort_keys=False)
    return row


def _behaviour_rows(policy_file: Path, profile: MpeProfile) -> list[dict[str, Any]]:
    """The behaviour policy (epsilon-greedy, as it collected the data) on the same test episodes,
    one row per exploration seed."""
    # lazy: import cost: torch and h5py only where data is collected or read
    from riskmarl.data.pz_collect import load_pz_policy
    from riskmarl.envs.pz import masked_random_actions
    from riskmarl.pz_evaluate import rollout_pz

    spec = _spec()
    greedy = load_pz_policy(policy_file, spec)
    rows = []
    for seed in range(profile.seeds):
        rng = np.random.default_rng(seed)

        def act(obs: np.ndarray, mask: np.ndarray, rng: np.random.Generator = rng) -> np.ndarray:
            explore = rng.random(mask.shape[:2]) < profile.medium_epsilon  # each agent on its own draw
            return np.where(explore, masked_random_actions(mask, rng), greedy(obs, mask))

        metrics = rollout_pz(act, spec, profile.test_episodes, TEST_SEED).metrics()
        row = {"algo": BEHAVIOUR_ROW, "seed": seed}
        rows.append(row | {k: metrics[k] for k in ("return_avg", "return_cvar")})
    return rows


def reproduce_mpe(
    out: str | os.PathLike[str],
    seeds: int | None = None,
    dqn_episodes: int | None = None,
    quick: bool = False,
    workers: int | None = None,
    epochs: int | None = None,
    eval_episodes: int | None = None,
    progress: bool = True,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the experiment (module docstring) into ``out/mpe``; returns the table's rows and paths."""
    profile = QUICK_MPE if quick else FULL_MPE
    if seeds is not None:
        check_int("--seeds", seeds, 1)
        profile = replace(profile, seeds=seeds)
    if dqn_episodes is not None:
        check_int("--collect-episodes", dqn_episodes, 1)
        profile = replace(profile, dqn_episodes=dqn_episodes)
    if epochs is not None:
        check_int("--epochs", epochs, 1)
        profile = replace(profile, epochs=epochs)
    if eval_episodes is not None:
        check_int("--eval-episodes", eval_episodes, 1)
        profile = replace(profile, eval_episodes=eval_episodes)
    n_workers = (os.cpu_count() or 1) if workers is None else workers
    check_int("--workers", n_workers, 1)
    root = Path(out) / "mpe"
    start = time.perf_counter()
    policy_file, medium = _datasets(root, profile, progress)
    tasks = [(algo, seed) for algo in MPE_ALGOS for seed in range(profile.seeds)]
    rows: list[dict[str, Any]] = []
    bar = None
    if progress and sys.stderr.isatty():
        # lazy: import cost, only with a progress bar
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), unit="run", desc="mpe", dynamic_ncols=True)
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=get_context("spawn")) as pool:
        futures = {
            pool.submit(_train_one, algo, seed, str(medium), str(root / "runs" / f"{algo}__seed={seed}"), profile): (
                algo,
                seed,
            )
            for algo, seed in tasks
        }
        for future in as_completed(futures):
            rows.append(future.result())
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    rows.sort(key=lambda r: (MPE_ALGOS.index(r["algo"]), r["seed"]))
    rows += _behaviour_rows(policy_file, profile)
    wall = time.perf_counter() - start
    written = _write(root, rows, profile, wall, medium)
    echo(written["table"])
    return {"rows": rows, "wall_s": wall, **{k: v for k, v in written.items() if k != "table"}}


def table_rows(rows: list[dict[str, Any]]) -> list[list[str]]:
    """One line per algorithm (and the behaviour): mean ± half the 95 % bootstrap interval over seeds."""
    out = []
    for name in (*MPE_ALGOS, BEHAVIOUR_ROW):
        mine = [r for r in rows if r["algo"] == name]
        if not mine:
            continue
        avg = estimate(r["return_avg"] for r in mine)
        cvar = estimate(r["return_cvar"] for r in mine)
        out.append([name, avg.format(2), cvar.format(2), str(avg.n)])
    return out


def _write(root: Path, rows: list[dict[str, Any]], profile: MpeProfile, wall: float, medium: Path) -> dict[str, Any]:
    # lazy: import cost: torch and h5py only where data is collected or read
    from riskmarl.data import load_dataset
    from riskmarl.data.card import dataset_card, format_card

    root.mkdir(parents=True, exist_ok=True)
    with open(root / "mpe.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["algo", "seed", "return_avg", "return_cvar"], extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    columns = ["algorithm", "average return", "CVaR_0.15 return", "n"]
    table = markdown_table(columns, table_rows(rows))
    (root / "mpe.md").write_text(table + "\n")
    card = format_card(dataset_card(load_dataset(medium)), str(medium))
    report = "\n".join(
        [
            "# Offline MARL baselines on mpe2 simple_spread (beyond the paper)",
            "",
            f"Env `{MPE_ENV}` with `{json.dumps(MPE_KWARGS)}`; a medium dataset of {profile.medium_episodes} "
            f"episodes (epsilon {profile.medium_epsilon} around an online independent DQN of "
            f"{profile.dqn_episodes} episodes); {profile.epochs} epochs per run; {profile.test_episodes} test "
            f"episodes per final policy; mean ± half the 95 % bootstrap interval over {profile.seeds} seeds; "
            "returns: the episode sum of the agents' rewards. "
            f"Wall time {wall:.0f} s.",
            "",
            table,
            "",
            "## The dataset",
            "",
            "```",
            card,
            "```",
            "",
        ]
    )
    (root / "report.md").write_text(report)
    return {"table": table, "csv": root / "mpe.csv", "markdown": root / "mpe.md", "report": root / "report.md"}


__all__ = [
    "BEHAVIOUR_ROW",
    "FULL_MPE",
    "MPE_ALGOS",
    "MPE_ENV",
    "MPE_KWARGS",
    "QUICK_MPE",
    "MpeProfile",
    "reproduce_mpe",
    "table_rows",
]
