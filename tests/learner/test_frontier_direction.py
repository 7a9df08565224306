"""A slow learning test: the risk frontier points the right way on a small risk-or-power dataset.

The toy scenario (:data:`BANDIT`) is a one-step problem: one UAV on a 3 x 3 grid, one device in the
centre cell, which is also the risk region (P_risk = 3 with probability 0.1), cells of 300 m at a
height of 100 m, lambda = 161.3. From a start cell next to the centre, the UAV can serve the device
from the centre (cost 1 + 0.05 + 0.3 in expectation, but 4.05 in the worst 10 % of outcomes) or from
where it is (1.5 always); not serving costs 2. A risk-neutral policy enters the centre, a
CVaR_0.1 policy does not: violations must drop when the same trained model acts on ``cvar:0.1``
instead of ``mean``.

Trained for 20 epochs on 2,000 random one-step episodes (no conservative penalty: with alpha = 1
the penalty outweighs the 0.15 gap between the two choices on this data, and every learner hovers),
the violations (% of test steps, 400 test episodes) measured when the test was written:

* ``ma-ciqr-iqn`` (implicit head), seeds 0, 1, 2: mean 38.2 / 50.5 / 50.5 %, cvar:0.1 26.2 / 25.0 /
  38.2 %: 16.6 points lower on average;
* ``ma-qr-diqn`` (fixed head, xi = 1, bin weights), seeds 0, 1: mean 38.2 / 50.5 %, cvar:0.1
  26.2 / 13.0 %: 24.8 points lower.

The threshold, 8 points lower on average over the seeds, fails for a model that ignores the
measure (0 points) and for an untrained one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from riskmarl.data import OfflineDataset, collect_dataset, load_dataset
from riskmarl.envs import EnvConfig
from riskmarl.evaluate import rollout
from riskmarl.policy import QPolicy, load_policy
from riskmarl.training import train, train_config

BANDIT = EnvConfig(
    n_uavs=1,
    devices=((1, 1),),
    grid_size=3,
    episode_length=1,
    risk_cells=((1, 1),),
    p_risk=0.1,
    risk_penalty=3.0,
    move_cells=1,
    power_weight=161.3,
    cell_size_m=300.0,
)
LEARNER = {"hidden": (32, 32), "lr": 1e-3, "target_tau": 1e-2, "batch_size": 32, "cql_alpha": 0.0}
MIN_DROP = 8.0  # percentage points, averaged over the seeds
EPISODES = 400


@pytest.fixture(scope="module")
def bandit_dataset(tmp_path_factory: pytest.TempPathFactory) -> OfflineDataset:
    path = tmp_path_factory.mktemp("bandit") / "random.h5"
    collect_dataset(BANDIT, path, behaviour="random", fraction=1.0, start=0.0, episodes=2000, seed=0, progress=False)
    return load_dataset(path)


def violations(policy: QPolicy, risk: str) -> float:
    return rollout(policy.with_risk(risk), BANDIT, episodes=EPISODES).metrics()["violations_pct"]


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "seeds"), [("ma-ciqr-iqn", (0, 1, 2)), ("ma-qr-diqn", (0, 1))])
def test_cvar_acting_enters_the_risk_region_less(
    bandit_dataset: OfflineDataset, tmp_path: Path, algo: str, seeds: tuple[int, ...]
) -> None:
    drops, untrained = [], []
    for seed in seeds:
        cfg = train_config(algo, "bandit.h5", epochs=20, seed=seed, tensorboard=False, eval_episodes=50, **LEARNER)
        train(cfg, tmp_path / f"s{seed}", dataset=bandit_dataset, progress=False)
        policy = load_policy(tmp_path / f"s{seed}" / "policy.pt")
        neutral, averse = violations(policy, "mean"), violations(policy, "cvar:0.1")
        assert neutral >= 25.0, f"{algo} seed {seed}: the risk-neutral policy should enter the centre ({neutral} %)"
        drops.append(neutral - averse)
        cut = train(cfg.replace(epochs=1, learner=cfg.learner.replace(lr=1e-7)), tmp_path / f"u{seed}",
                    dataset=bandit_dataset, progress=False)
        assert cut["epochs"] == 1
        fresh = load_policy(tmp_path / f"u{seed}" / "policy.pt")
        untrained.append(violations(fresh, "mean") - violations(fresh, "cvar:0.1"))
    assert float(np.mean(drops)) >= MIN_DROP, f"{algo}: violations drop by {drops} points (mean < {MIN_DROP})"
    assert float(np.mean(untrained)) < MIN_DROP, f"{algo}: an untrained model already drops by {untrained}"
