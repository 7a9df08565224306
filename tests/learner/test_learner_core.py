"""The learner: configs and presets, gradients, per-agent independence, clipping, target updates."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from riskmarl.algos import ALGORITHMS, LearnerConfig, get_algorithm, learner_config
from riskmarl.envs import EnvConfig
from riskmarl.errors import ConfigError, DatasetError
from riskmarl.learner import OfflineLearner, TrainConfig, train_config, transitions_from
from riskmarl.optim import clip_grad_norm_per_agent_

SMALL = (32, 32)


def test_presets_are_the_published_hyperparameters() -> None:
    assert list(ALGORITHMS) == [
        "ma-diqn", "ma-dcqn", "ma-ciql", "ma-ccql", "ma-qr-diqn",
        "ma-qr-dcqn", "ma-ciqr", "ma-ccqr", "ma-ciqr-cvar", "ma-ccqr-cvar",
    ]
    for name, algo in ALGORITHMS.items():
        c = algo.config
        assert c.gamma == 0.99 and c.batch_size == 128 and c.hidden == (256, 256)
        assert c.mixing == ("vdn" if "-dc" in name or "-cc" in name else "independent")
        assert c.cql_alpha == (1.0 if "-ci" in name or "-cc" in name else 0.0)
        if "qr" in name and c.mixing == "vdn":  # as the published centralised experiments ran
            assert (c.n_quantiles, c.lr, c.target_tau, c.grad_clip, c.huber_kappa) == (8, 1e-4, 1e-3, 1.0, 1.0)
            assert c.risk_level == (0.15 if name.endswith("cvar") else 1.0)
        elif "qr" in name:
            assert (c.n_quantiles, c.lr, c.target_tau, c.grad_clip, c.huber_kappa) == (8, 1e-5, 1e-2, 0.0, 1.0)
            assert c.risk_level == (0.15 if name.endswith("cvar") else 1.0)
        else:
            assert (c.n_quantiles, c.lr, c.target_tau, c.grad_clip, c.risk_level) == (1, 1e-4, 1e-3, 1.0, 1.0)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"lr": -1e-4}, "lr"),
        ({"lr": 0.0}, "lr"),
        ({"n_quantiles": 8, "risk_level": 0.0}, "risk_level"),
        ({"n_quantiles": 8, "risk_level": 1.5}, "risk_level"),
        ({"risk_level": 0.15}, "risk_level"),  # xi needs quantiles
        ({"n_quantiles": 0}, "n_quantiles"),
        ({"cql_alpha": -1.0}, "cql_alpha"),
        ({"mixing": "qmix"}, "mixing"),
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


def _batch(env: EnvConfig, data: object, n: int = 64):  # type: ignore[no-untyped-def]
    trans = transitions_from(data, env)
    return trans.batch(torch.arange(n))


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_every_parameter_of_every_agent_receives_a_gradient(
    name: str, tiny_env: EnvConfig, tiny_dataset: object
) -> None:
    cfg = learner_config(name, hidden=SMALL)
    learner = OfflineLearner.for_env(cfg, tiny_env, seed=0)
    before = [p.detach().clone() for p in learner.net.parameters()]
    terms = learner.update(_batch(tiny_env, tiny_dataset))
    assert torch.isfinite(terms.total)
    for (pname, p), old in zip(learner.net.named_parameters(), before, strict=True):
        assert p.grad is not None, pname
        assert p.shape[0] == tiny_env.n_uavs
        per_agent = p.grad.abs().flatten(1).sum(dim=1)
        assert bool((per_agent > 0).all()), f"{name}: {pname} has an agent without gradient"
        assert not torch.equal(p.detach(), old), f"{name}: {pname} was not updated"
    # target networks never receive gradients, and moved by the soft update
    assert all(p.grad is None and not p.requires_grad for p in learner.target.parameters())


@pytest.mark.parametrize(("mixing", "coupled"), [("independent", False), ("vdn", True)])
def test_independent_agents_get_independent_gradients(
    mixing: str, coupled: bool, tiny_env: EnvConfig, tiny_dataset: object
) -> None:
    """Agent 0's gradient does not depend on agent 1's weights in independent mode (but does with VDN)."""
    cfg = learner_config("ma-ciqr", hidden=SMALL, mixing=mixing)
    batch = _batch(tiny_env, tiny_dataset)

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


def test_one_optimiser_equals_separate_per_agent_training(tiny_env: EnvConfig, tiny_dataset: object) -> None:
    """Independent mode: training 2 agents together = training each agent's network alone (same init)."""
    cfg = learner_config("ma-ciql", hidden=SMALL, grad_clip=0.5)
    trans = transitions_from(tiny_dataset, tiny_env)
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


def test_soft_target_update(tiny_env: EnvConfig, tiny_dataset: object) -> None:
    cfg = learner_config("ma-ccqr", hidden=SMALL, target_tau=0.25)
    learner = OfflineLearner.for_env(cfg, tiny_env, seed=0)
    old_target = copy.deepcopy(learner.target.state_dict())
    learner.update(_batch(tiny_env, tiny_dataset))
    online = learner.net.state_dict()
    for k, v in learner.target.state_dict().items():
        assert torch.allclose(v, 0.75 * old_target[k] + 0.25 * online[k], atol=1e-7)


def test_learner_is_deterministic(tiny_env: EnvConfig, tiny_dataset: object) -> None:
    cfg = learner_config("ma-ccqr-cvar", hidden=SMALL)
    trans = transitions_from(tiny_dataset, tiny_env)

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


def test_bad_dataset_arrays_raise_dataset_error(tiny_env: EnvConfig, tiny_dataset: object) -> None:
    good = copy.copy(tiny_dataset)
    transitions_from(good, tiny_env)
    cases = {
        "actions": lambda d: setattr(d, "actions", d.actions + tiny_env.n_actions),
        "observations": lambda d: setattr(d, "observations", d.observations[:, :-1]),
        "rewards": lambda d: setattr(d, "rewards", np.where(np.arange(len(d.rewards)) == 3, np.nan, d.rewards)),
        "terminals": lambda d: setattr(d, "terminals", d.terminals.astype(np.float32)),
    }
    for field, spoil in cases.items():
        bad = copy.copy(tiny_dataset)
        spoil(bad)
        with pytest.raises(DatasetError, match=f"{field}: expected"):
            transitions_from(bad, tiny_env, "x.h5")
    # a 3-UAV dataset for a 2-UAV scenario
    with pytest.raises(DatasetError, match="expected shape"):
        transitions_from(tiny_dataset, tiny_env.replace(n_uavs=3, devices=tiny_env.devices))
