"""A run folder written before the risk fields existed (no learner.risk, no net.head) still resumes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from riskmarl.io import read_metrics_csv
from riskmarl.training import train, train_config

NEW_LEARNER_FIELDS = (
    "risk", "quantile_head", "n_target_fractions", "n_acting_fractions", "embedding_dim", "fraction_sampling",
)
NEW_NET_FIELDS = ("head", "embedding_dim")


def config(epochs: int) -> Any:
    return train_config(
        "ma-ccqr-cvar", "memory.h5", epochs=epochs, tensorboard=False, eval_episodes=8, hidden=(16, 16), batch_size=64
    )


def strip(d: dict[str, Any], keys: tuple[str, ...]) -> None:
    for key in keys:
        d.pop(key, None)


def test_old_run_resumes_to_the_uninterrupted_metrics(tmp_path: Path, tiny_dataset: Any) -> None:
    train(config(2), tmp_path / "full", dataset=tiny_dataset, progress=False)
    train(config(1), tmp_path / "old", dataset=tiny_dataset, progress=False)
    run = tmp_path / "old"
    info = json.loads((run / "config.json").read_text())
    strip(info["train"]["learner"], NEW_LEARNER_FIELDS)
    strip(info["net"], NEW_NET_FIELDS)
    (run / "config.json").write_text(json.dumps(info))
    last = run / "checkpoints" / "last.pt"
    blob = torch.load(last, weights_only=True)
    strip(blob["config"]["learner"], NEW_LEARNER_FIELDS)
    strip(blob["net"], NEW_NET_FIELDS)
    torch.save(blob, last)
    train(config(2), run, resume=True, dataset=tiny_dataset, progress=False)
    drop = ("train_s", "eval_s")
    rows = [{k: v for k, v in r.items() if k not in drop} for r in read_metrics_csv(run / "metrics.csv")]
    full = [{k: v for k, v in r.items() if k not in drop} for r in read_metrics_csv(tmp_path / "full" / "metrics.csv")]
    assert rows == full
