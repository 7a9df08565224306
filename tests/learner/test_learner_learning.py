"""Learning tests (slow): the algorithms' ordering on a dataset the project collects itself.

The dataset is the paper's: the 16 % slice (4,800 transitions from the midpoint) of 300 episodes
of online independent DQN on ``paper-2uav`` (P_risk = 100), collected with
``riskmarl.data.collect_dataset`` (about a minute). MA-CIQL and MA-DIQN train 30 epochs, MA-CCQR
and MA-CCQR-CVaR 60 (at 30 epochs their order is still noise). Each metric is the mean over
the last 5 epochs' evaluations (100 test episodes each), which smooths the epoch-to-epoch noise
of greedy policies. The whole file takes about 3 minutes on one core.

Margins measured when the tests were written (torch 2.13 CPU, 1 thread, the collector of
01:41 UTC on 2026-12-14; dataset sha256 61a3f097...):

* MA-CIQL vs MA-DIQN, seed 0: average return -4.21 vs -5.16, a gap of 0.96 in the paper's units;
  asserted: a gap of at least 0.3.
* MA-CCQR vs MA-CCQR-CVaR (presets with lr 1e-4, target tau 1e-3, clip 1), seeds 0, 1, 2:
  violations 17.7 / 19.0 / 20.6 % vs 15.5 / 18.9 / 19.8 %, a mean gap of 1.0 percentage point;
  asserted: the mean gap over the 3 seeds is positive. (With lr 1e-5, the paper's text value, the
  gap was larger: 14.0 / 10.1 / 5.8 % vs 1.1 / 2.2 / 1.3 %.)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from riskmarl.io import read_metrics_csv
from riskmarl.training import train, train_config

pytestmark = pytest.mark.slow

#: Epochs of the MA-CIQL / MA-DIQN runs and of the quantile runs (at 30 epochs the order of the
#: violation rates of MA-CCQR and MA-CCQR-CVaR is still noise).
EPOCHS_Q = 30
EPOCHS_QR = 60
LAST = 5


@pytest.fixture(scope="module")
def paper_dataset(tmp_path_factory: pytest.TempPathFactory) -> Any:
    import torch

    from riskmarl.data import collect_dataset, load_dataset

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("paper") / "paper-2uav-16.h5"
    collect_dataset("paper-2uav", out, behaviour="online-dqn", episodes=300, seed=0, progress=False)
    return load_dataset(out)


def tail_mean(dataset: Any, algo: str, seed: int, out: Path, key: str, epochs: int) -> float:
    """Train ``algo`` and return the mean of ``key`` over the last LAST epochs."""
    cfg = train_config(algo, "paper-2uav-16.h5", epochs=epochs, seed=seed, tensorboard=False)
    train(cfg, out / f"{algo}-{seed}", dataset=dataset, progress=False)
    rows = read_metrics_csv(out / f"{algo}-{seed}" / "metrics.csv")
    return float(np.mean([r[key] for r in rows[-LAST:]]))


def test_conservative_q_learning_beats_offline_dqn(paper_dataset: Any, tmp_path: Path) -> None:
    ciql = tail_mean(paper_dataset, "ma-ciql", 0, tmp_path, "return_avg", EPOCHS_Q)
    diqn = tail_mean(paper_dataset, "ma-diqn", 0, tmp_path, "return_avg", EPOCHS_Q)
    print(f"average return (mean of epochs {EPOCHS_Q - LAST + 1}-{EPOCHS_Q}): MA-CIQL {ciql:.4f}, MA-DIQN {diqn:.4f}")
    assert ciql > diqn + 0.3, f"MA-CIQL {ciql:.4f} vs MA-DIQN {diqn:.4f}"


def test_cvar_variant_violates_less_than_the_risk_neutral_one(paper_dataset: Any, tmp_path: Path) -> None:
    neutral = [tail_mean(paper_dataset, "ma-ccqr", s, tmp_path, "violations_pct", EPOCHS_QR) for s in (0, 1, 2)]
    cvar = [tail_mean(paper_dataset, "ma-ccqr-cvar", s, tmp_path, "violations_pct", EPOCHS_QR) for s in (0, 1, 2)]
    print(f"violations (mean of epochs {EPOCHS_QR - LAST + 1}-{EPOCHS_QR}): MA-CCQR {neutral}, MA-CCQR-CVaR {cvar}")
    gaps = np.subtract(neutral, cvar)
    assert gaps.mean() > 0, f"violations MA-CCQR {neutral} vs MA-CCQR-CVaR {cvar}"
