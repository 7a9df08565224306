"""What a cell computes besides training: evaluations of fixed policies and the files of a finished run.

The files a cell writes into its run folder ``DIR/runs/<cell name>/`` beside the learner's
(:mod:`riskmarl.experiments.cell` runs the cell):

- a behaviour or idle cell's evaluation (:func:`write_evaluation`): ``config.json``, a one-row
  ``metrics.csv`` (epoch 0) and ``summary.json``, as a trained run has them. A behaviour cell
  evaluates the policy that collected its dataset (:func:`behaviour_actor`): in a UAV scenario its
  greedy behaviour policy (Table III's online row); in a PettingZoo env the behaviour as it
  collected (epsilon-greedy around its policy, the dataset's ``behaviour.epsilon``, 0 for the
  online DQN's own data), the cell's seed drawing the exploration;
- ``trajectory.npz``: for a cell with the extra ``trajectory``, the first test episode (seed
  :data:`riskmarl.evaluate.TEST_SEED`) of its final policy: ``positions [T + 1, I, 2]``,
  ``in_risk_region [T, I]`` and ``actions [T, I]`` (what Fig. 6 and its filmstrips draw);
- ``frontier.csv``: for a cell with the extra ``frontier``, its final policy acting on each risk
  measure of the frontier experiment (:func:`record_frontier`), one row per measure;
- ``tail.npz`` / ``tail.json``: for a train or behaviour cell on any env, the *tail
  evaluation* of its final policy (a train cell's ``policy.pt``, a behaviour cell's behaviour
  policy beside its dataset) on the cell's test episodes (:func:`evaluation_settings`: the
  episodes and seed of the per-epoch evaluation), one rollout with the agents' cells recorded
  where the env has them (the UAV world).
  ``tail.npz``: ``episode_returns [E]`` (raw units, not divided by 1000), ``visit_counts [grid,
  grid]`` (indexed ``[x, y]``, :func:`riskmarl.evaluate.visit_counts`; ``[0, 0]`` without cells),
  the tail metrics as scalars and ``dataset_worst``; ``tail.json``: the tail metrics
  (:func:`riskmarl.evaluate.tail_metrics`: CVaR at 5, 15 and 25 % in the env's report units, the
  UAV world's divided by 1000, and
  ``worse_than_data``, the test episodes that returned less than the worst complete episode of
  the cell's dataset), ``dataset_worst`` (that episode's return / 1000, null for a dataset without
  a complete episode), ``episodes``, ``eval_seed``, ``return_scale``. ``tail.json`` is written last: it marks the
  evaluation as complete. A cell whose trainer saved no policy has none;
- ``test.json``: for a train cell with :attr:`~riskmarl.experiments.spec.CellSpec.test_episodes`,
  its final policy on that many test episodes from :data:`riskmarl.evaluate.TEST_SEED`
  (:func:`record_test`: ``return_avg``, ``return_cvar`` in the env's units, the episodes, the
  training and evaluation seconds of the run).

Every file is written through :mod:`riskmarl.io` (atomically).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from riskmarl.envs import EnvConfig
from riskmarl.errors import CheckpointError
from riskmarl.experiments.cache import cached_dataset_path
from riskmarl.experiments.spec import CellSpec, dataset_key, env_record
from riskmarl.io import atomic_path, atomic_write_json, file_sha256, write_metrics_csv

if TYPE_CHECKING:
    from riskmarl.envs.pz import PZEnvSpec

SUMMARY_FILE = "summary.json"
METRICS_FILE = "metrics.csv"
POLICY_FILE = "policy.pt"
TRAJECTORY_FILE = "trajectory.npz"
TAIL_FILE = "tail.json"
TAIL_ARRAYS_FILE = "tail.npz"
FRONTIER_FILE = "frontier.csv"
TEST_FILE = "test.json"
#: The output name of the tail evaluation: computed for every train and behaviour cell of the UAV
#: world that has a policy, like an extra that no experiment needs to ask for (:func:`cell_outputs`).
TAIL = "tail"
#: The output name of the final test (:attr:`CellSpec.test_episodes`).
TEST = "test"
#: The file each extra (:data:`riskmarl.experiments.spec.EXTRAS`), the tail evaluation and the
#: final test write into the run folder (the one whose presence marks the output as computed).
EXTRA_FILES: dict[str, str] = {
    "trajectory": TRAJECTORY_FILE,
    "frontier": FRONTIER_FILE,
    TAIL: TAIL_FILE,
    TEST: TEST_FILE,
}


def evaluate_env(act: Any, env: EnvConfig | PZEnvSpec, episodes: int, seed: int) -> dict[str, float]:
    """The test metrics of ``act`` on ``episodes`` test episodes of ``env`` from ``seed``
    (:func:`riskmarl.evaluate.evaluate_policy`, on any env: ``act(obs)`` for the UAV world,
    ``act(obs, mask)`` for a PettingZoo env; violations only where the env defines them)."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.evaluate import evaluate_policy

    return evaluate_policy(act, env, episodes, seed)


def policy_actor(policy: Any) -> Any:
    """What :func:`evaluate_env` calls for a loaded policy file: the policy itself (UAV world), or
    its masked actor (a PettingZoo env's policy, which knows its env spec)."""
    return policy.actor() if getattr(policy, "env_spec", None) is not None else policy


def behaviour_policy_of(dataset: Path) -> Path:
    """The policy file of the behaviour that collected ``dataset``: the one beside it
    (:func:`riskmarl.data.behaviour_policy_path`), else the file its metadata names
    (``behaviour.policy_file``, e.g. the online DQN's policy that a ``medium`` dataset was rolled
    out with) in the dataset's folder."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data import behaviour_policy_path, load_dataset

    path = Path(behaviour_policy_path(dataset))
    if path.is_file():
        return path
    named = load_dataset(dataset).metadata.get("behaviour", {}).get("policy_file")
    if isinstance(named, str) and named and (dataset.parent / named).is_file():
        return dataset.parent / named
    return path


def behaviour_actor(cell: CellSpec, dataset: Path) -> tuple[Any, dict[str, Any]]:
    """The behaviour that collected ``dataset`` as an actor of the cell's env, and what the
    cell's files record of it (module docstring)."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.policy import load_policy

    policy_path = behaviour_policy_of(dataset)
    record: dict[str, Any] = {"policy": str(policy_path), "dataset": str(dataset)}
    env = cell.env_spec()
    if isinstance(env, EnvConfig):
        return load_policy(policy_path), record
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data import load_dataset
    from riskmarl.data.pz_collect import load_pz_policy
    from riskmarl.envs.pz import masked_random_actions

    greedy = load_pz_policy(policy_path, env)
    epsilon = float(load_dataset(dataset).metadata.get("behaviour", {}).get("epsilon", 0.0))
    rng = np.random.default_rng(cell.seed)

    def act(obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        explore = rng.random(mask.shape[:2]) < epsilon  # each agent on its own draw
        return np.where(explore, masked_random_actions(mask, rng), greedy(obs, mask))

    return act, {**record, "epsilon": epsilon}


def evaluation_settings(cell: CellSpec) -> tuple[int, int]:
    """(test episodes, seed of test episode 0) of an evaluation cell: its learner keys
    ``eval_episodes`` / ``eval_seed``, else the learner's defaults."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.training import TrainConfig

    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    episodes = int(cell.learner.get("eval_episodes", defaults["eval_episodes"]))
    eval_seed = int(cell.learner.get("eval_seed", defaults["eval_seed"]))
    return episodes, eval_seed


def write_evaluation(cell: CellSpec, run_dir: Path, kind: str, act: Any, record: Mapping[str, Any]) -> None:
    """Evaluate ``act`` (a policy or an action function) on the cell's test episodes and write
    ``config.json``, a one-row ``metrics.csv`` (epoch 0) and ``summary.json``."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.training import metrics_row

    episodes, eval_seed = evaluation_settings(cell)
    env = cell.env_spec()
    t0 = time.perf_counter()
    metrics = evaluate_env(act, env, episodes, eval_seed)
    values = metrics_row(metrics)  # the metrics.csv columns of a run: those the env reports (as the learner's)
    row = {"epoch": 0, **values, "train_s": 0.0, "eval_s": time.perf_counter() - t0}
    atomic_write_json(
        run_dir / "config.json",
        {
            "kind": kind,
            **record,
            "eval_episodes": episodes,
            "eval_seed": eval_seed,
            **env_record(env),
        },
    )
    write_metrics_csv(run_dir / METRICS_FILE, list(row), [row])
    atomic_write_json(run_dir / SUMMARY_FILE, {"kind": kind, "final": row, **record})


def idle_actions(n_uavs: int, n_devices: int) -> Callable[[np.ndarray], np.ndarray]:
    """The idle policy: every UAV hovers (direction 0) and serves no device (device index M)."""
    idle_action = 5 * n_devices  # device M = "serve no device", direction 0 = hover

    def act(obs: np.ndarray) -> np.ndarray:
        return np.full((obs.shape[0], n_uavs), idle_action, dtype=np.int64)

    return act


def evaluate_idle(cell: CellSpec, run_dir: Path) -> None:
    """An idle cell: the idle policy on the cell's test episodes (the idle point of Figs. 5 and 8,
    measured with exactly the figures' metrics)."""
    env = cell.env_config()
    write_evaluation(cell, run_dir, "idle", idle_actions(env.n_uavs, env.n_devices), {"policy": "idle"})


def record_trajectory(cell: CellSpec, run_dir: Path) -> None:
    """The extra ``trajectory``: the first test episode of the run's final policy, with the UAVs'
    cells, as ``trajectory.npz`` (``positions [T + 1, I, 2]``, ``in_risk_region [T, I]``,
    ``actions [T, I]``)."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.evaluate import TEST_SEED, rollout
    from riskmarl.policy import load_policy

    policy = load_policy(run_dir / POLICY_FILE)
    traj = rollout(policy, cell.env_config(), episodes=1, seed=TEST_SEED, record_positions=True)
    assert traj.positions is not None and traj.violation is not None
    with atomic_path(run_dir / TRAJECTORY_FILE) as tmp, open(tmp, "wb") as handle:
        np.savez(
            handle,
            positions=traj.positions[:, 0],
            in_risk_region=traj.violation[:, 0],
            actions=traj.actions[:, 0],
            seed=np.int64(TEST_SEED),
        )



def cached_cell_dataset(cell: CellSpec, run_dir: Path) -> Path | None:
    """The cell's dataset if it is in the sweep's cache (collects nothing); None if it is not, or
    if the cell needs no dataset."""
    if not cell.needs_dataset():
        return None
    if cell.dataset is not None:
        return Path(cell.dataset)
    key = dataset_key(cell.env_spec(), cell.data_params())
    return cached_dataset_path(out_of(run_dir) / "datasets", key)


def tail_policy_path(cell: CellSpec, run_dir: Path) -> Path | None:
    """The policy file the tail evaluation of ``cell`` rolls out: a train cell's ``policy.pt``, a
    behaviour cell's behaviour policy beside its (cached) dataset. None for an idle cell, and when
    the file does not exist (a trainer that saves no policy): such a cell has no tail evaluation."""
    if cell.kind == "train":
        path = run_dir / POLICY_FILE
    elif cell.kind == "behaviour":
        dataset = cached_cell_dataset(cell, run_dir)
        if dataset is None:
            return None
        path = behaviour_policy_of(dataset)
    else:
        return None
    return path if path.is_file() else None


def dataset_worst_return(dataset: Path) -> float | None:
    """The return / 1000 of the worst complete episode of ``dataset``
    (:func:`riskmarl.data.card.worst_episode_return`); None for a dataset without a complete episode."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data import load_dataset
    from riskmarl.data.card import worst_episode_return

    return worst_episode_return(load_dataset(dataset))


def record_tail(cell: CellSpec, run_dir: Path) -> None:
    """The tail evaluation: one rollout of the cell's final policy (:func:`tail_policy_path`; a
    behaviour cell's behaviour as :func:`behaviour_actor` gives it) on its test episodes, on any env
    (the rollout recorder), with the agents' cells recorded where the env has them, written as
    ``tail.npz`` and then ``tail.json`` (see the module docstring). The dataset must be in the
    sweep's cache."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.envs.batch import episode_size
    from riskmarl.evaluate import rollout, visit_counts
    from riskmarl.policy import load_policy

    policy_path = tail_policy_path(cell, run_dir)
    if policy_path is None:
        raise CheckpointError(f"{run_dir}: tail evaluation: expected a policy file of the {cell.kind} cell, found none")
    dataset = cached_cell_dataset(cell, run_dir)
    if dataset is None:
        raise CheckpointError(f"{run_dir}: tail evaluation: expected the cell's dataset in the cache, found none")
    worst = dataset_worst_return(dataset)
    episodes, eval_seed = evaluation_settings(cell)
    env = cell.env_spec()
    act = behaviour_actor(cell, dataset)[0] if cell.kind == "behaviour" else policy_actor(load_policy(policy_path))
    cells = episode_size(env).positions
    result = rollout(act, env, episodes=episodes, seed=eval_seed, record_positions=cells)
    grid = getattr(env, "grid_size", 0)
    counts = visit_counts(result.positions, grid) if result.positions is not None else np.zeros((0, 0), np.int64)
    write_tail(
        run_dir,
        result.episode_returns(),
        counts,
        result.tail_metrics(dataset_worst=worst),
        worst,
        eval_seed,
        policy_path.name,
        result.meta.return_scale,
    )


def write_tail(
    run_dir: Path,
    episode_returns: np.ndarray,
    counts: np.ndarray,
    metrics: Mapping[str, float],
    dataset_worst: float | None,
    eval_seed: int,
    policy: str = POLICY_FILE,
    return_scale: float = 1000.0,
) -> None:
    """Write a tail evaluation into ``run_dir``: ``tail.npz`` (``episode_returns [E]`` raw,
    ``visit_counts [grid, grid]`` (``[0, 0]`` for an env without cells), the ``metrics`` and
    ``dataset_worst`` as scalars, NaN for none), then ``tail.json`` (the ``metrics``,
    ``dataset_worst``, ``episodes``, ``eval_seed``, ``policy``: the evaluated file's name,
    ``return_scale``: what the env's returns are divided by in the metrics, 1000 in the UAV
    world), each atomically."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.evaluate import TAIL_LEVELS

    returns = np.asarray(episode_returns, dtype=np.float64)
    arrays: dict[str, Any] = {
        "episode_returns": returns,
        "visit_counts": np.asarray(counts, dtype=np.int64),
        "tail_levels": np.asarray(TAIL_LEVELS, dtype=np.float64),
        "dataset_worst": np.float64(math.nan if dataset_worst is None else dataset_worst),
        "eval_seed": np.int64(eval_seed),
        **{key: np.float64(value) for key, value in metrics.items()},
    }
    with atomic_path(run_dir / TAIL_ARRAYS_FILE) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)
    record = {k: float(v) for k, v in metrics.items()}
    info = {**record, "dataset_worst": dataset_worst, "episodes": int(returns.size), "eval_seed": int(eval_seed)}
    atomic_write_json(run_dir / TAIL_FILE, {**info, "policy": policy, "return_scale": float(return_scale)})


def record_frontier(cell: CellSpec, run_dir: Path) -> None:
    """The extra ``frontier``: the run's final policy acting greedily on each measure of
    :data:`riskmarl.experiments.registry.FRONTIER_MEASURES` its head can represent (a xi-scaled
    head, a *reference* run, acts on its own measure only), each on
    :func:`~riskmarl.experiments.registry.frontier_episodes` test episodes from
    :data:`riskmarl.evaluate.TEST_SEED`; the rows (:data:`riskmarl.experiments.frontier.COLUMNS`, the run
    labelled ``runs/<cell name>``) go to ``frontier.csv``."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.evaluate import TEST_SEED
    from riskmarl.experiments.frontier import FrontierRun, run_frontier, write_frontier_csv
    from riskmarl.experiments.registry import FRONTIER_MEASURES, frontier_episodes
    from riskmarl.policy import load_policy

    path = run_dir / POLICY_FILE
    policy = load_policy(path)
    reference = policy.head == "fixed" and policy.risk_level < 1.0
    run = FrontierRun(
        f"runs/{run_dir.name}", policy, "reference" if reference else "frontier", file_sha256(path)
    )
    episodes = frontier_episodes(evaluation_settings(cell)[0])
    measures = () if reference else FRONTIER_MEASURES
    rows = run_frontier([run], measures, episodes, TEST_SEED, warn=None)
    write_frontier_csv(run_dir / FRONTIER_FILE, rows)


def record_test(cell: CellSpec, run_dir: Path) -> None:
    """The final test: the run's final policy on :attr:`CellSpec.test_episodes` test episodes from
    :data:`riskmarl.evaluate.TEST_SEED`, written to ``test.json`` (module docstring)."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.evaluate import TEST_SEED
    from riskmarl.policy import load_policy

    assert cell.test_episodes is not None
    metrics = evaluate_env(
        policy_actor(load_policy(run_dir / POLICY_FILE)), cell.env_spec(), cell.test_episodes, TEST_SEED
    )
    summary = json.loads((run_dir / SUMMARY_FILE).read_text())
    record = {
        "algo": cell.algo,
        "seed": cell.seed,
        "return_avg": float(metrics["return_avg"]),
        "return_cvar": float(metrics["return_cvar"]),
        "episodes": int(cell.test_episodes),
        "test_seed": int(TEST_SEED),
        "train_s": float(summary.get("train_s_total", 0.0)),
        "eval_s": float(summary.get("eval_s_total", 0.0)),
    }
    atomic_write_json(run_dir / TEST_FILE, record)


#: How each extra (and the tail evaluation, and the final test) is computed from a finished run folder.
EXTRA_FUNCTIONS: dict[str, Callable[[CellSpec, Path], None]] = {
    "trajectory": record_trajectory,
    "frontier": record_frontier,
    TAIL: record_tail,
    TEST: record_test,
}


def cell_outputs(cell: CellSpec, run_dir: Path) -> tuple[str, ...]:
    """What ``cell`` computes from its finished run besides its metrics: its extras, then the tail
    evaluation (:data:`TAIL`, on any env) if it has a policy to evaluate (:func:`tail_policy_path`),
    then the final test (:data:`TEST`) of a train cell with :attr:`CellSpec.test_episodes`."""
    tail = (TAIL,) if tail_policy_path(cell, run_dir) is not None else ()
    test = (TEST,) if cell.kind == "train" and cell.test_episodes is not None else ()
    return (*cell.extras, *tail, *test)


def missing_extras(run_dir: Path, cell: CellSpec) -> list[str]:
    """The outputs (:func:`cell_outputs`) whose files are not in ``run_dir`` yet (for the tail
    evaluation: ``tail.json`` or ``tail.npz``)."""

    def files(output: str) -> tuple[str, ...]:
        return (EXTRA_FILES[output], TAIL_ARRAYS_FILE) if output == TAIL else (EXTRA_FILES[output],)

    return [e for e in cell_outputs(cell, run_dir) if not all((run_dir / f).is_file() for f in files(e))]


def out_of(run_dir: Path) -> Path:
    """The sweep folder ``DIR`` of a run folder ``DIR/runs/<cell name>``."""
    return run_dir.parent.parent


__all__ = [
    "EXTRA_FILES",
    "EXTRA_FUNCTIONS",
    "FRONTIER_FILE",
    "METRICS_FILE",
    "POLICY_FILE",
    "SUMMARY_FILE",
    "TAIL",
    "TAIL_ARRAYS_FILE",
    "TAIL_FILE",
    "TEST",
    "TEST_FILE",
    "TRAJECTORY_FILE",
    "behaviour_actor",
    "behaviour_policy_of",
    "cached_cell_dataset",
    "cell_outputs",
    "dataset_worst_return",
    "evaluate_env",
    "evaluate_idle",
    "evaluation_settings",
    "idle_actions",
    "missing_extras",
    "policy_actor",
    "record_frontier",
    "record_tail",
    "record_test",
    "record_trajectory",
    "tail_policy_path",
    "write_evaluation",
    "write_tail",
]
