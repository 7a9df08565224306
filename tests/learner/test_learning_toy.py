"""A learning test of a few seconds: conservative Q-learning must solve a toy problem from random data.

The toy problem (:data:`TOY`): one UAV on a 4 x 4 grid, two devices in opposite corners, the 2 x 2
centre a risk region that always costs 10, a power weight lambda = 100, 10-step episodes. A good
policy stays out of the centre and serves the device with the older information every step.
Returns (the mean test return / 1000, the learner's evaluation):

* uniformly random actions: -0.051 (1,000 test episodes; -0.049 to -0.054 on 50-100 of them);
* the hand-written policy "serve the device with the larger AoI, hover": -0.0177;
* the optimum, by exact dynamic programming over (step, cell, AoI 1, AoI 2) with the expected risk
  cost and uniformly drawn start cells: -0.0170.

:data:`THRESHOLD` = -0.026 is three quarters of the way from random to optimal (-0.051 + 0.75 x
0.034). MA-CIQL (alpha = 1) trained 15 epochs on 100 random episodes scored -0.0182 to -0.0205
(mean of the last 3 epochs' evaluations, 3 datasets x 2 seeds) when the test was written; the same
run with a misconfigured alpha = 100 (the penalty drowns the TD error: the policy imitates the
random data) scored -0.036 to -0.067, and the untrained network -0.044. All three are checked, so
that the threshold can fail.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from riskmarl.data import OfflineDataset, collect_dataset, load_dataset
from riskmarl.envs import EnvConfig
from riskmarl.evaluate import evaluate_policy
from riskmarl.io import read_metrics_csv
from riskmarl.learner import OfflineLearner
from riskmarl.training import train, train_config

TOY = EnvConfig(
    n_uavs=1,
    devices=((0, 0), (3, 3)),
    grid_size=4,
    episode_length=10,
    risk_cells=((1, 1), (2, 1), (1, 2), (2, 2)),
    p_risk=1.0,
    risk_penalty=10.0,
    move_cells=1,
    power_weight=100.0,
)
THRESHOLD = -0.026
EPISODES = 50  # test episodes of every evaluation
#: MA-CIQL with a learning rate, target rate and discount for 10-step episodes and 480 gradient steps.
LEARNER = {"hidden": (64, 64), "lr": 1e-3, "target_tau": 1e-2, "batch_size": 32, "gamma": 0.9}


@pytest.fixture(scope="module")
def toy_dataset(tmp_path_factory: pytest.TempPathFactory) -> OfflineDataset:
    """100 episodes (1,000 transitions) of uniformly random actions."""
    path = tmp_path_factory.mktemp("toy") / "random.h5"
    collect_dataset(TOY, path, behaviour="random", fraction=1.0, start=0.0, episodes=100, seed=0, progress=False)
    return load_dataset(path)


def trained_return(dataset: OfflineDataset, out: Path, **overrides: float) -> float:
    """The mean test return of the last 3 of 15 epochs of MA-CIQL."""
    cfg = train_config(
        "ma-ciql", "toy.h5", epochs=15, eval_episodes=EPISODES, tensorboard=False, **{**LEARNER, **overrides}
    )
    train(cfg, out, dataset=dataset, progress=False)
    return float(np.mean([r["return_avg"] for r in read_metrics_csv(out / "metrics.csv")[-3:]]))


def test_conservative_q_learning_solves_the_toy_problem(toy_dataset: OfflineDataset, tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    random_score = evaluate_policy(lambda obs: rng.integers(0, TOY.n_actions, (len(obs), 1)), TOY, EPISODES)
    serve_older = evaluate_policy(lambda obs: 5 * obs[:, 2:].argmax(axis=1, keepdims=True), TOY, EPISODES)
    assert random_score["return_avg"] < THRESHOLD < serve_older["return_avg"]  # the threshold separates them

    untrained = OfflineLearner.for_env(train_config("ma-ciql", "toy.h5", **LEARNER).learner, TOY, seed=0)
    assert evaluate_policy(untrained.actor(), TOY, EPISODES)["return_avg"] < THRESHOLD

    learned = trained_return(toy_dataset, tmp_path / "ciql")
    assert learned >= THRESHOLD, f"MA-CIQL scored {learned:.4f}, below {THRESHOLD}"
    misconfigured = trained_return(toy_dataset, tmp_path / "alpha100", cql_alpha=100.0)
    assert misconfigured < THRESHOLD, f"MA-CIQL with alpha 100 scored {misconfigured:.4f}"
