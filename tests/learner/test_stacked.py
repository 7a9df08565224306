"""Stacked runs (riskmarl.stacked): R runs as one batched model compute what each run alone computes.

The comparison is of whole run folders: ``metrics.csv`` (timing columns aside), the final
weights and the checkpoints' RNG streams. On this machine the stacked arithmetic is the
unstacked arithmetic bit for bit (a batched matmul over R x I matrices computes each matrix as
the I-matrix one does, and every reduction runs over the same per-run axes), so the tolerance
asserted is 0. Other hardware may sum a batched matmul in another order; ``TOLERANCE`` is what
such a difference could be allowed to reach after 3 epochs, and is only used where
``torch.equal`` fails (it never does here: the test reports the largest difference).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from riskmarl.envs import get_preset
from riskmarl.errors import ConfigError
from riskmarl.evaluate import rollout, rollout_many
from riskmarl.io import read_metrics_csv
from riskmarl.learner import OfflineLearner
from riskmarl.policy import load_policy
from riskmarl.stacked import StackedLearner, StackedRunsFailed, can_stack, stack_key, train_stacked
from riskmarl.training import (
    RunState,
    TrainConfig,
    check_device_name,
    load_checkpoint,
    resolve_device,
    train,
    train_config,
)

TIMINGS = ("train_s", "eval_s")
#: QMIX's mixer is made of ``nn.Linear`` layers, which under ``vmap`` run as one batched matmul
#: instead of R ``addmm`` calls: the same sums of 32 or 64 float32 products in another order, so
#: each weight can differ by a few units in the last place (about 1e-7 relative) per step. After 3
#: epochs of the tiny runs the largest measured difference is 1.5e-8; Adam's steps are bounded
#: by ``lr`` per weight, so rounding cannot grow past a few ulps of the weights over so few
#: steps. 1e-6 (absolute, or relative to values above 1) is that with a wide margin.
QMIX_TOLERANCE = 1e-6


def tiny(algo: str = "ma-ccqr-cvar", epochs: int = 3, seed: int = 0, **learner: Any) -> TrainConfig:
    fields = {"hidden": (32, 32), "batch_size": 64, **learner}
    return train_config(algo, "memory.h5", epochs=epochs, seed=seed, tensorboard=False, eval_episodes=8, **fields)


def rows(run: Path) -> list[dict[str, float]]:
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in read_metrics_csv(run / "metrics.csv")]


def assert_same_run(a: Path, b: Path, exact: bool = True) -> None:
    """Run folders ``a`` and ``b`` hold the same run: bit for bit (``exact``), or within
    ``QMIX_TOLERANCE`` (see :func:`test_stacked_qmix_runs_match_within_rounding`)."""
    ra, rb = rows(a), rows(b)
    if exact:
        assert ra == rb
    else:
        assert [r.keys() for r in ra] == [r.keys() for r in rb]
        for x, y in zip(ra, rb, strict=True):
            assert all(abs(x[k] - y[k]) <= QMIX_TOLERANCE * max(1.0, abs(x[k])) for k in x), (x, y)
    wa, wb = load_policy(a / "policy.pt").net.state_dict(), load_policy(b / "policy.pt").net.state_dict()
    worst = max(float((wa[k] - wb[k]).abs().max()) for k in wa)
    assert worst <= (0.0 if exact else QMIX_TOLERANCE), worst
    ca, cb = load_checkpoint(a / "checkpoints/last.pt"), load_checkpoint(b / "checkpoints/last.pt")
    assert ca["rng"]["shuffle"] == cb["rng"]["shuffle"]
    if exact:
        for k, v in ca["learner"]["optimizer"]["state"].items():
            assert torch.equal(v["exp_avg_sq"], cb["learner"]["optimizer"]["state"][k]["exp_avg_sq"])


@pytest.mark.parametrize("algo", ["ma-ciql", "ma-ccqr-cvar", "ma-ccqr-iqn", "ma-ccql", "ma-bc"])
def test_stacked_runs_equal_the_runs_trained_alone(tmp_path: Path, tiny_dataset: Any, algo: str) -> None:
    configs = [tiny(algo, seed=s) for s in (0, 1, 2)]
    for c in configs:
        train(c, tmp_path / f"alone{c.seed}", dataset=tiny_dataset, progress=False)
    summaries = train_stacked(
        configs, [tmp_path / f"stack{c.seed}" for c in configs], dataset=tiny_dataset, progress=False
    )
    assert [s["seed"] for s in summaries] == [0, 1, 2]
    for c in configs:
        assert_same_run(tmp_path / f"alone{c.seed}", tmp_path / f"stack{c.seed}")
    # the seeds differ: the runs are not copies of each other
    assert rows(tmp_path / "stack0") != rows(tmp_path / "stack1")


def test_stacked_qmix_runs_match_within_rounding(tmp_path: Path, tiny_dataset: Any) -> None:
    configs = [tiny("ma-qmix-cqr", seed=s) for s in (0, 1)]
    for c in configs:
        train(c, tmp_path / f"alone{c.seed}", dataset=tiny_dataset, progress=False)
    train_stacked(configs, [tmp_path / f"stack{c.seed}" for c in configs], dataset=tiny_dataset, progress=False)
    for c in configs:
        assert_same_run(tmp_path / f"alone{c.seed}", tmp_path / f"stack{c.seed}", exact=False)


def test_per_run_learning_rate_and_target_rate(tmp_path: Path, tiny_dataset: Any) -> None:
    configs = [tiny(seed=0, lr=1e-4), tiny(seed=0, lr=3e-3, target_tau=0.05)]
    assert stack_key(configs[0]) == stack_key(configs[1])
    for k, c in enumerate(configs):
        train(c, tmp_path / f"alone{k}", dataset=tiny_dataset, progress=False)
    train_stacked(configs, [tmp_path / "stack0", tmp_path / "stack1"], dataset=tiny_dataset, progress=False)
    for k in range(2):
        assert_same_run(tmp_path / f"alone{k}", tmp_path / f"stack{k}")
    assert rows(tmp_path / "stack0") != rows(tmp_path / "stack1")


def test_a_killed_stacked_job_resumes_exactly(tmp_path: Path, tiny_dataset: Any) -> None:
    configs = [tiny(epochs=3, seed=s) for s in (0, 1)]
    dirs = [tmp_path / "full0", tmp_path / "full1"]
    train_stacked(configs, dirs, dataset=tiny_dataset, progress=False)
    # the kill: run 0 saved epoch 2, run 1 only epoch 1 (and its metrics row of epoch 1 is lost)
    cut = [tmp_path / "cut0", tmp_path / "cut1"]
    train_stacked([tiny(epochs=2, seed=0)], cut[:1], dataset=tiny_dataset, progress=False)
    train_stacked([tiny(epochs=1, seed=1)], cut[1:], dataset=tiny_dataset, progress=False)
    (cut[1] / "metrics.csv").write_text((cut[1] / "metrics.csv").read_text().splitlines()[0] + "\n")
    for d in cut:
        (d / "policy.pt").unlink()
    torch.manual_seed(123)
    train_stacked(configs, cut, resume=True, dataset=tiny_dataset, progress=False)
    for a, b in zip(dirs, cut, strict=True):
        assert_same_run(a, b)
    # a finished stacked job resumed again changes nothing
    before = rows(cut[0])
    train_stacked(configs, cut, resume=True, dataset=tiny_dataset, progress=False)
    assert rows(cut[0]) == before


def test_algorithms_that_differ_in_alpha_xi_and_measure_stack(tmp_path: Path, tiny_dataset: Any) -> None:
    # MA-CCQR (xi = 1), MA-CCQR-CVaR (xi = 0.15, greedy on CVaR_0.15) and MA-CCQR with alpha 3:
    # one stack, each run exactly as alone (its own alpha, fractions and measure in the loss)
    configs = [tiny("ma-ccqr"), tiny("ma-ccqr-cvar", seed=1), tiny("ma-ccqr", seed=2, cql_alpha=3.0),
               tiny("ma-ccqr", seed=3, risk="wang:-0.5"), tiny("ma-ccqr", seed=4, risk="cvar:0.25")]
    assert len({stack_key(c) for c in configs[:3]}) == 1
    assert len({stack_key(c) for c in configs[3:]}) == 1 != len({stack_key(c) for c in configs[2:4]})
    for k, c in enumerate(configs):
        train(c, tmp_path / f"alone{k}", dataset=tiny_dataset, progress=False)
    for group in (configs[:3], configs[3:]):
        first = configs.index(group[0])
        dirs = [tmp_path / f"stack{first + k}" for k in range(len(group))]
        train_stacked(group, dirs, dataset=tiny_dataset, progress=False)
    for k in range(len(configs)):
        assert_same_run(tmp_path / f"alone{k}", tmp_path / f"stack{k}")
    # implicit heads acting on different measures stack as well (their acting fractions differ)
    iqn = [tiny("ma-ccqr-iqn"), tiny("ma-ccqr-iqn", seed=1, risk="cvar:0.2", cql_alpha=0.5)]
    for k, c in enumerate(iqn):
        train(c, tmp_path / f"iqn-alone{k}", dataset=tiny_dataset, progress=False)
    train_stacked(iqn, [tmp_path / "iqn-stack0", tmp_path / "iqn-stack1"], dataset=tiny_dataset, progress=False)
    for k in range(2):
        assert_same_run(tmp_path / f"iqn-alone{k}", tmp_path / f"iqn-stack{k}")


def test_runs_that_do_not_stack_are_refused(tmp_path: Path, tiny_dataset: Any) -> None:
    # alpha > 0 for one run and 0 for the other: the loss takes another branch
    with pytest.raises(ConfigError, match="do not stack"):
        train_stacked([tiny(seed=0), tiny(seed=1, cql_alpha=0.0)], [tmp_path / "a", tmp_path / "b"],
                      dataset=tiny_dataset, progress=False)
    # another network shape
    with pytest.raises(ConfigError, match="do not stack"):
        train_stacked([tiny(seed=0), tiny(seed=1, n_quantiles=4)], [tmp_path / "a", tmp_path / "b"],
                      dataset=tiny_dataset, progress=False)
    # a fixed head greedy on the plain mean against one greedy on other weights
    with pytest.raises(ConfigError, match="do not stack"):
        train_stacked([tiny("ma-ccqr"), tiny("ma-ccqr", seed=1, risk="cvar:0.5")], [tmp_path / "a", tmp_path / "b"],
                      dataset=tiny_dataset, progress=False)
    with pytest.raises(ConfigError, match="the fields"):
        learners = [OfflineLearner.for_env(tiny(seed=s, cql_alpha=a).learner, tiny_dataset.env_config, seed=s)
                    for s, a in ((0, 1.0), (1, 0.0))]
        StackedLearner(learners)
    cf = tiny("ma-cfcql")
    assert can_stack(cf) is not None and "behaviour" in str(can_stack(cf))
    with pytest.raises(ConfigError, match="behaviour estimate"):
        train_stacked([cf, tiny("ma-cfcql", seed=1)], [tmp_path / "a", tmp_path / "b"], dataset=tiny_dataset,
                      progress=False)
    with pytest.raises(ConfigError, match="as many run folders"):
        train_stacked([tiny()], [tmp_path / "a", tmp_path / "b"], dataset=tiny_dataset, progress=False)
    assert not (tmp_path / "a").exists()  # refused before any folder is made


def test_stacked_learner_keeps_each_learner_usable(tiny_env: Any) -> None:
    learners = [OfflineLearner.for_env(tiny().learner, tiny_env, seed=s) for s in (0, 1)]
    before = [learner.state_dict()["model"] for learner in learners]
    stacked = StackedLearner(learners)
    assert len(stacked) == 2
    for learner, b in zip(learners, before, strict=True):  # each learner keeps its own weights
        assert all(torch.equal(learner.net.state_dict()[k], b[k]) for k in b)
    name = next(iter(stacked.stacked))
    assert stacked.stacked[name].shape[0] == 2
    # a learner's parameter is a view of the stacked tensor: a write to one shows in the other
    p = next(learners[1].net.parameters())
    with torch.no_grad():
        p.add_(1.0)
    assert torch.equal(stacked.stacked[name][1], p)


def test_rollout_many_equals_one_rollout_per_policy() -> None:
    # Table III's scenario and a training run's 100 test episodes of 100 steps: enough for numpy's
    # pairwise sums to depend on the memory layout (a strided slice of the batch sums in another
    # order than the rollout alone, and its mean power then differs in the last digit)
    env = get_preset("paper-3uav")
    learners = [OfflineLearner.for_env(tiny().learner, env, seed=s) for s in range(5)]
    actors = [learner.actor() for learner in learners]
    many = rollout_many(actors, env, episodes=100, seed=50)
    for actor, got in zip(actors, many, strict=True):
        alone = rollout(actor, env, episodes=100, seed=50)
        assert got.metrics() == alone.metrics()
        assert np.array_equal(got.actions, alone.actions)
        assert np.array_equal(got.report_rewards, alone.report_rewards)


def test_device_names_and_the_cpu_fallback(tmp_path: Path, tiny_dataset: Any) -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    for bad in ("gpu", "cuda:x", "", 3):
        with pytest.raises(ConfigError, match="is not a device"):
            check_device_name(bad)
        with pytest.raises(ConfigError, match="is not a device"):
            tiny().replace(device=bad)
    if not torch.cuda.is_available():
        assert resolve_device("auto") == torch.device("cpu")
        with pytest.raises(ConfigError, match="sees no GPU"):
            resolve_device("cuda")
        with pytest.raises(ConfigError, match="sees no GPU"):
            train(tiny(epochs=1).replace(device="cuda:0"), tmp_path / "gpu", dataset=tiny_dataset, progress=False)
    summary = train(tiny(epochs=1).replace(device="auto"), tmp_path / "auto", dataset=tiny_dataset, progress=False)
    assert summary["device"] == str(resolve_device("auto"))
    # a run may be resumed on another device: device is one of the resumable fields
    train(tiny(epochs=2).replace(device="cpu"), tmp_path / "auto", resume=True, dataset=tiny_dataset, progress=False)


def test_a_run_stopped_by_its_loss_leaves_the_stack_and_the_others_go_on(
    tmp_path: Path, tiny_dataset: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    configs = [tiny(epochs=3, seed=s) for s in (0, 1, 2)]
    for c in (configs[0], configs[2]):
        train(c, tmp_path / f"alone{c.seed}", dataset=tiny_dataset, progress=False)
    original = RunState.check_loss

    def diverges(self: RunState, losses: dict[str, float]) -> None:
        if self.config.seed == 1 and len(self.history) == 1:  # run 1's epoch 2: as a non-finite loss
            raise ConfigError("loss: became nan in epoch 2; allowed: a finite loss (try a smaller lr)")
        original(self, losses)

    monkeypatch.setattr(RunState, "check_loss", diverges)
    with pytest.raises(StackedRunsFailed, match="1 of 3 stacked runs failed") as info:
        train_stacked(configs, [tmp_path / f"stack{c.seed}" for c in configs], dataset=tiny_dataset, progress=False)
    assert list(info.value.failures) == [1] and "nan" in str(info.value.failures[1])
    assert info.value.summaries[1] is None and info.value.summaries[0] is not None
    for seed in (0, 2):  # the others are exactly what they are alone
        assert_same_run(tmp_path / f"alone{seed}", tmp_path / f"stack{seed}")
    assert len(rows(tmp_path / "stack1")) == 1  # the stopped run kept its first epoch, resumable
