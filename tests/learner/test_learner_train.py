"""The training loop: the run folder, determinism, resume equality, refusals, foreign checkpoints."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from learner_helpers import random_dataset, variant

from riskmarl.data import OfflineDataset
from riskmarl.errors import CheckpointError, ConfigError, DatasetError
from riskmarl.evaluate import evaluate_policy
from riskmarl.io import read_metrics_csv
from riskmarl.policy import load_policy
from riskmarl.training import METRICS_COLUMNS, TrainConfig, load_checkpoint, policy_from_checkpoint, train, train_config

TIMINGS = ("train_s", "eval_s")


def tiny_config(algo: str = "ma-ccqr-cvar", epochs: int = 3, **kw: Any) -> TrainConfig:
    learner = {"hidden": (32, 32), "batch_size": 64}
    learner.update({k: v for k, v in kw.items() if k not in ("seed", "tensorboard", "eval_episodes", "select_by")})
    rest = {k: v for k, v in kw.items() if k in ("seed", "tensorboard", "eval_episodes", "select_by")}
    rest.setdefault("tensorboard", False)
    rest.setdefault("eval_episodes", 8)
    return train_config(algo, "memory.h5", epochs=epochs, **rest, **learner)


def without_timings(rows: list[dict[str, float]]) -> list[dict[str, float]]:
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]


def test_run_folder_contents(tmp_path: Path, tiny_dataset: Any) -> None:
    cfg = tiny_config(epochs=2)
    summary = train(cfg, tmp_path / "run", dataset=tiny_dataset, progress=False)
    run = tmp_path / "run"
    files = ("config.json", "metrics.csv", "summary.json", "policy.pt", "checkpoints/last.pt", "checkpoints/best.pt")
    for name in files:
        assert (run / name).is_file(), name
    info = json.loads((run / "config.json").read_text())
    assert info["dataset_sha256"] == tiny_dataset.metadata["sha256"]
    assert TrainConfig.from_dict(info["train"]) == cfg
    assert info["env_config"] == tiny_dataset.env_config.to_dict()
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == METRICS_COLUMNS
    rows = read_metrics_csv(run / "metrics.csv")
    assert [r["epoch"] for r in rows] == [1, 2]
    assert summary["final"] == rows[-1] == json.loads((run / "summary.json").read_text())["final"]
    # policy.pt is the last epoch's greedy policy: re-evaluating it reproduces the last row exactly
    policy = load_policy(run / "policy.pt")
    assert policy.risk_level == 0.15 and policy.meta["algo"] == "ma-ccqr-cvar"
    again = evaluate_policy(policy, tiny_dataset.env_config, episodes=8)
    assert again == {k: rows[-1][k] for k in again}
    best = policy_from_checkpoint(run / "checkpoints/best.pt")
    assert best.meta["epoch"] == summary["best"]["epoch"]


def test_same_seed_same_metrics_other_seed_other_metrics(tmp_path: Path, tiny_dataset: Any) -> None:
    for name, seed in (("a", 1), ("b", 1), ("c", 2)):
        train(tiny_config(epochs=2, seed=seed), tmp_path / name, dataset=tiny_dataset, progress=False)
    rows = [without_timings(read_metrics_csv(tmp_path / x / "metrics.csv")) for x in "abc"]
    assert rows[0] == rows[1]
    assert rows[0] != rows[2]


@pytest.mark.parametrize("algo", ["ma-ciql", "ma-ccqr-cvar", "ma-ccqr-iqn"])
def test_resume_gives_exactly_the_uninterrupted_metrics(tmp_path: Path, tiny_dataset: Any, algo: str) -> None:
    train(tiny_config(algo, epochs=3), tmp_path / "full", dataset=tiny_dataset, progress=False)
    train(tiny_config(algo, epochs=2), tmp_path / "cut", dataset=tiny_dataset, progress=False)
    # simulate a kill after the checkpoint of epoch 2 but before its metrics row was written
    csv = tmp_path / "cut" / "metrics.csv"
    csv.write_text("\n".join(csv.read_text().splitlines()[:2]) + "\n")
    (tmp_path / "cut" / "policy.pt").unlink()
    torch.manual_seed(999)  # the resumed run restores the RNG states it saved
    train(tiny_config(algo, epochs=3), tmp_path / "cut", resume=True, dataset=tiny_dataset, progress=False)
    full = without_timings(read_metrics_csv(tmp_path / "full" / "metrics.csv"))
    resumed = without_timings(read_metrics_csv(tmp_path / "cut" / "metrics.csv"))
    assert resumed == full
    a = load_policy(tmp_path / "full" / "policy.pt").net.state_dict()
    b = load_policy(tmp_path / "cut" / "policy.pt").net.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    # the global RNG state after the run is the uninterrupted run's as well
    assert load_checkpoint(tmp_path / "cut" / "checkpoints/last.pt")["rng"]["shuffle"] == load_checkpoint(
        tmp_path / "full" / "checkpoints/last.pt"
    )["rng"]["shuffle"]


def test_resume_of_a_finished_run_changes_nothing(tmp_path: Path, tiny_dataset: Any) -> None:
    first = train(tiny_config(epochs=1), tmp_path / "r", dataset=tiny_dataset, progress=False)
    again = train(tiny_config(epochs=1), tmp_path / "r", resume=True, dataset=tiny_dataset, progress=False)
    assert first["final"] == again["final"]


def test_out_folder_holding_a_run_is_refused(tmp_path: Path, tiny_dataset: Any) -> None:
    out = tmp_path / "r"
    train(tiny_config(epochs=1), out, dataset=tiny_dataset, progress=False)
    with pytest.raises(ConfigError, match="already holds a run"):
        train(tiny_config(epochs=1), out, dataset=tiny_dataset, progress=False)
    with pytest.raises(ConfigError, match=r"holds a different run \(learner.lr: 0.0001 in the folder, 0.001 given"):
        train(tiny_config(epochs=2, lr=1e-3), out, resume=True, dataset=tiny_dataset, progress=False)
    with pytest.raises(ConfigError, match="at most one"):
        train(tiny_config(epochs=1), out, resume=True, overwrite=True, dataset=tiny_dataset, progress=False)
    summary = train(tiny_config(epochs=1, lr=1e-3), out, overwrite=True, dataset=tiny_dataset, progress=False)
    assert json.loads((out / "config.json").read_text())["train"]["learner"]["lr"] == 1e-3
    assert summary["epochs"] == 1
    # a non-empty folder that is not a run
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="holds no riskmarl run"):
        train(tiny_config(epochs=1), other, dataset=tiny_dataset, progress=False)
    with pytest.raises(ConfigError, match=r"holds no riskmarl run \(overwrite replaces only a run\)"):
        train(tiny_config(epochs=1), other, overwrite=True, dataset=tiny_dataset, progress=False)
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]  # nothing written among the user's files
    assert (other / "notes.txt").read_text() == "mine"


def test_resume_with_another_dataset_is_refused(tmp_path: Path, tiny_dataset: Any, tiny_env: Any) -> None:
    train(tiny_config(epochs=1), tmp_path / "r", dataset=tiny_dataset, progress=False)
    other = random_dataset(tiny_env, episodes=15, seed=4, folder=tmp_path)
    with pytest.raises(ConfigError, match="checksum"):
        train(tiny_config(epochs=2), tmp_path / "r", resume=True, dataset=other, progress=False)


class NotOurs:
    """A picklable object that is not a tensor or a plain value (weights_only refuses it)."""


@pytest.mark.parametrize(
    "content",
    [b"garbage bytes", "foreign-dict", "foreign-object", "truncated"],
)
def test_foreign_checkpoint_is_refused(tmp_path: Path, tiny_dataset: Any, content: object) -> None:
    out = tmp_path / "r"
    train(tiny_config(epochs=1), out, dataset=tiny_dataset, progress=False)
    last = out / "checkpoints" / "last.pt"
    if content == "foreign-dict":
        torch.save({"format": "someone-else", "state_dict": {}}, last)
    elif content == "foreign-object":
        torch.save({"x": NotOurs()}, last)
    elif content == "truncated":
        last.write_bytes(last.read_bytes()[:1000])
    else:
        last.write_bytes(content)  # type: ignore[arg-type]
    with pytest.raises(CheckpointError, match=str(last)):
        train(tiny_config(epochs=2), out, resume=True, dataset=tiny_dataset, progress=False)


def test_nothing_branches_on_the_preset_name(tmp_path: Path, tiny_dataset: Any) -> None:
    """Two presets given the same learner config train identically."""
    a = tiny_config("ma-ciql", epochs=1)
    b = TrainConfig(algo="ma-diqn", dataset=a.dataset, learner=a.learner, epochs=1, eval_episodes=8, tensorboard=False)
    ra = train(a, tmp_path / "a", dataset=tiny_dataset, progress=False)["final"]
    rb = train(b, tmp_path / "b", dataset=tiny_dataset, progress=False)["final"]
    assert {k: v for k, v in ra.items() if k not in TIMINGS} == {k: v for k, v in rb.items() if k not in TIMINGS}


def test_dataset_without_checksum_is_refused(tmp_path: Path, tiny_dataset: Any) -> None:
    import dataclasses

    meta = {k: v for k, v in tiny_dataset.metadata.items() if k != "sha256"}
    with pytest.raises(DatasetError, match=r"^memory.h5: metadata.sha256: expected present, found missing$"):
        train(tiny_config(epochs=1), tmp_path / "r", dataset=dataclasses.replace(tiny_dataset, metadata=meta))
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    ("field", "message"),
    [
        ("actions", r"actions\[0, 0\]: expected an action in \[0, 55\)"),
        ("observations", r"observations.shape: expected \[T=300, S=14\]"),
        ("rewards", r"rewards\[3\]: expected a finite number, found nan"),
        ("terminals", "terminals.dtype: expected bool, found float32"),
        ("not-a-dataset", "expected a riskmarl.data.OfflineDataset, found dict"),
    ],
)
def test_bad_datasets_are_refused_by_the_datasets_validation(
    tmp_path: Path, tiny_dataset: OfflineDataset, field: str, message: str
) -> None:
    """The learner relies on riskmarl.data's validation of a dataset given in memory (a file is
    validated by load_dataset): one line naming the field, nothing written."""
    d = tiny_dataset
    spoilt: Any = {
        "actions": lambda: variant(d, actions=d.actions + d.env_config.n_actions),
        "observations": lambda: variant(d, observations=d.observations[:, :-1]),
        "rewards": lambda: variant(d, rewards=np.where(np.arange(len(d.rewards)) == 3, np.nan, d.rewards)),
        "terminals": lambda: variant(d, terminals=d.terminals.astype(np.float32)),
        "not-a-dataset": lambda: {"observations": d.observations},
    }[field]()
    with pytest.raises(DatasetError, match=f"^x.h5: {message}"):
        train(tiny_config(epochs=1).replace(dataset="x.h5"), tmp_path / "r", dataset=spoilt, progress=False)
    assert not (tmp_path / "r").exists()


def test_tensorboard_events_are_written(tmp_path: Path, tiny_dataset: Any) -> None:
    pytest.importorskip("tensorboard")
    train(tiny_config(epochs=1, tensorboard=True), tmp_path / "r", dataset=tiny_dataset, progress=False)
    assert any((tmp_path / "r" / "tensorboard").glob("events.out.tfevents.*"))


def test_overwrite_with_a_bad_dataset_keeps_the_old_run(tmp_path: Path, tiny_dataset: Any) -> None:
    out = tmp_path / "r"
    train(tiny_config(epochs=1), out, dataset=tiny_dataset, progress=False)
    bad = variant(tiny_dataset, actions=tiny_dataset.actions * 0 - 1)
    with pytest.raises(DatasetError, match="actions"):
        train(tiny_config(epochs=1), out, overwrite=True, dataset=bad, progress=False)
    assert (out / "config.json").is_file() and (out / "checkpoints" / "last.pt").is_file()


def test_checkpoint_of_another_run_is_refused(tmp_path: Path, tiny_dataset: Any) -> None:
    import shutil

    train(tiny_config(epochs=1), tmp_path / "a", dataset=tiny_dataset, progress=False)
    train(tiny_config(epochs=1, lr=1e-3), tmp_path / "b", dataset=tiny_dataset, progress=False)
    shutil.copy(tmp_path / "b" / "checkpoints" / "last.pt", tmp_path / "a" / "checkpoints" / "last.pt")
    with pytest.raises(CheckpointError, match="does not belong to this run"):
        train(tiny_config(epochs=2), tmp_path / "a", resume=True, dataset=tiny_dataset, progress=False)
