"""The learner: configs and presets, gradients, per-agent independence, clipping, target updates."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from riskmarl.algos import ALGORITHMS, LearnerConfig, get_algorithm, learner_config
from riskmarl.data import OfflineDataset
from riskmarl.envs import EnvConfig
from riskmarl.errors import ConfigError
from riskmarl.learner import OfflineLearner, Transitions, transitions_from
from riskmarl.optim import clip_grad_norm_per_agent_
from riskmarl.training import TrainConfig, train_config

SMALL = (32, 32)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"lr": -1e-4}, "lr"),
        ({"lr": 0.0}, "lr"),
        ({"lr": 1.5}, "lr"),
        ({"n_quantiles": 8, "risk_level": 0.0}, "risk_level"),
        ({"n_quantiles": 8, "risk_level": 1.5}, "risk_level"),
        ({"risk_level": 0.15}, "risk_level"),  # xi needs quantiles
        ({"n_quantiles": 0}, "n_quantiles"),
        ({"cql_alpha": -1.0}, "cql_alpha"),
        ({"mixing": "qmx"}, "mixing"),
        ({"gamma": 1.0}, "gamma"),
        ({"batch_size": 0}, "batch_size"),
        ({"target_tau": 0.0}, "target_tau"),
        ({"grad_clip": -1.0}, "grad_clip"),
        ({"huber_kappa": 0.0}, "huber_kappa"),
        ({"hidden": ()}, "hidden"),
        ({"lr": float("nan")}, "lr"),
    ],
)
def test_bad_learner_config_names_the_field(overrides: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError, match=f"^{field}: "):
        LearnerConfig(**overrides)  # type: ignore[arg-type]


def test_unknown_algorithm_suggests_the_closest_name() -> None:
    with pytest.raises(ConfigError, match="did you mean 'ma-ccqr-cvar'"):
        get_algorithm("ma-ccqr-cvr")
    assert get_algorithm("MA_CIQL").name == "ma-ciql"
    with pytest.raises(ConfigError, match="unknown field"):
        learner_config("ma-ciql", alpha=1.0)


def test_train_config_validation_and_round_trip() -> None:
    cfg = train_config("ma-ccqr-cvar", "data.h5", epochs=3, cql_alpha=0.5)
    assert cfg.learner == ALGORITHMS["ma-ccqr-cvar"].config.replace(cql_alpha=0.5)
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match=r"^epochs: "):
        train_config("ma-ciql", "d", epochs=0)
    with pytest.raises(ConfigError, match=r"^eval_episodes: "):
        train_config("ma-ciql", "d", eval_episodes=0)
    with pytest.raises(ConfigError, match=r"^seed: "):
        train_config("ma-ciql", "d", seed=-1)


def _batch(data: OfflineDataset, n: int = 64) -> Transitions:
    return transitions_from(data).batch(torch.arange(n))


def test_transitions_are_the_dataset_as_tensors(tiny_dataset: OfflineDataset) -> None:
    trans = transitions_from(tiny_dataset)
    assert len(trans) == tiny_dataset.n_transitions
    assert trans.observations.dtype == trans.rewards.dtype == trans.dones.dtype == torch.float32
    assert torch.equal(trans.actions, torch.from_numpy(tiny_dataset.actions))
    assert torch.equal(trans.next_observations, torch.from_numpy(tiny_dataset.next_observations))
    # terminals end the bootstrapping; the time limit of the paper's scenarios is a termination
    assert trans.dones.tolist() == tiny_dataset.terminals.astype(float).tolist()
    assert trans.dones.sum().item() == 15


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_every_parameter_of_every_agent_receives_a_gradient(
    name: str, tiny_env: EnvConfig, tiny_dataset: OfflineDataset
) -> None:
    cfg = learner_config(name, hidden=SMALL)
    learner = OfflineLearner.for_env(cfg, tiny_env, seed=0)
    before = [p.detach().clone() for p in learner.net.parameters()]
    terms = learner.update(_batch(tiny_dataset))
    assert torch.isfinite(terms.total)
    for (pname, p), old in zip(learner.net.named_parameters(), before, strict=True):
        assert p.grad is not None, pname
        assert p.shape[0] == tiny_env.n_uavs
        per_agent = p.grad.abs().flatten(1).sum(dim=1)
        assert bool((per_agent > 0).all()), f"{name}: {pname} has an agent without gradient"
        assert not torch.equal(p.detach(), old), f"{name}: {pname} was not updated"
    # target networks never receive gradients
    assert not any(p.requires_grad for p in learner.target.parameters())


@pytest.mark.parametrize(("mixing", "coupled"), [("independent", False), ("vdn", True)])
def test_independent_agents_get_independent_gradients(
    mixing: str, coupled: bool, tiny_env: EnvConfig, tiny_dataset: OfflineDataset
) -> None:
    """Agent 0's gradient does not depend on agent 1's weights in independent mode (but does with VDN)."""
    cfg = learner_config("ma-ciqr", hidden=SMALL, mixing=mixing)
    batch = _batch(tiny_dataset)

    def grad_of_agent0(perturb: bool) -> list[torch.Tensor]:
        learner = OfflineLearner.for_env(cfg, tiny_env, seed=0)
        if perturb:
            with torch.no_grad():
                for p in list(learner.net.parameters()) + list(learner.target.parameters()):
                    p[1] += 0.5
        learner.optimizer.zero_grad()
        learner.loss(batch).total.backward()
        return [p.grad[0].clone() for p in learner.net.parameters()]  # type: ignore[index]

    same = all(torch.equal(a, b) for a, b in zip(grad_of_agent0(False), grad_of_agent0(True), strict=True))
    assert same is not coupled


def test_one_optimiser_equals_separate_per_agent_training(tiny_env: EnvConfig, tiny_dataset: OfflineDataset) -> None:
    """Independent mode: training 2 agents together = training each agent's network alone (same init)."""
    cfg = learner_config("ma-ciql", hidden=SMALL, grad_clip=0.5)
    trans = transitions_from(tiny_dataset)
    joint = OfflineLearner.for_env(cfg, tiny_env, seed=4)
    solo = OfflineLearner.for_env(cfg, tiny_env, seed=4)
    with torch.no_grad():  # agent 1 of "solo" starts elsewhere: agent 0 must not notice
        for p in list(solo.net.parameters()) + list(solo.target.parameters()):
            p[1] = torch.randn_like(p[1])
    for k in range(3):
        idx = torch.arange(k * 50, k * 50 + 50)
        joint.update(trans.batch(idx))
        solo.update(trans.batch(idx))
    for a, b in zip(joint.net.parameters(), solo.net.parameters(), strict=True):
        assert torch.allclose(a[0], b[0], atol=1e-6)


def test_per_agent_gradient_clipping() -> None:
    p1 = torch.nn.Parameter(torch.zeros(2, 3, 4))
    p2 = torch.nn.Parameter(torch.zeros(2, 1, 4))
    p1.grad = torch.full((2, 3, 4), 1.0)
    p1.grad[1] *= 0.01
    p2.grad = torch.full((2, 1, 4), 1.0)
    p2.grad[1] *= 0.01
    norms = clip_grad_norm_per_agent_([p1, p2], max_norm=1.0)
    assert norms.tolist() == pytest.approx([4.0, 0.04])
    agent0 = torch.cat([p1.grad[0].flatten(), p2.grad[0].flatten()])
    agent1 = torch.cat([p1.grad[1].flatten(), p2.grad[1].flatten()])
    assert agent0.norm().item() == pytest.approx(1.0, rel=1e-5)  # clipped
    assert agent1.norm().item() == pytest.approx(0.04, rel=1e-5)  # untouched


def test_soft_target_update(tiny_env: EnvConfig, tiny_dataset: OfflineDataset) -> None:
    """After every step the target moves a quarter (tau = 0.25) of the way to the online net."""
    cfg = learner_config("ma-ccqr", hidden=SMALL, target_tau=0.25)
    learner = OfflineLearner.for_env(cfg, tiny_env, seed=0)
    for step in range(2):
        old_target = copy.deepcopy(learner.target.state_dict())
        learner.update(_batch(tiny_dataset))
        online = learner.net.state_dict()
        for k, new in learner.target.state_dict().items():
            gap = online[k] - old_target[k]  # how far the target was from the updated online net
            assert gap.abs().max() > 1e-5, f"step {step}: {k}: the online net did not move away from the target"
            moved = new - old_target[k]
            assert moved.abs().max() > 0, f"step {step}: {k}: the target did not move"
            assert torch.allclose(moved, 0.25 * gap, atol=1e-7), f"step {step}: {k}: moved by another amount"


def test_learner_is_deterministic(tiny_env: EnvConfig, tiny_dataset: OfflineDataset) -> None:
    cfg = learner_config("ma-ccqr-cvar", hidden=SMALL)
    trans = transitions_from(tiny_dataset)

    def run(seed: int) -> dict[str, float]:
        learner = OfflineLearner.for_env(cfg, tiny_env, seed=seed)
        learner.train_epoch(trans, np.random.default_rng(seed))
        return learner.train_epoch(trans, np.random.default_rng(seed + 1))

    assert run(0) == run(0)
    assert run(0) != run(1)


def test_initialisation_does_not_touch_global_rng(tiny_env: EnvConfig) -> None:
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    OfflineLearner.for_env(learner_config("ma-ciql", hidden=SMALL), tiny_env, seed=9)
    assert torch.equal(torch.rand(3), expected)
