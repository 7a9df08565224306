"""The training protocols (riskmarl.protocols) and the learner fields they set: reward_scale and
hard target copies (target_update_every). Values by hand; the paper protocol changes nothing."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from riskmarl.algos import get_algorithm
from riskmarl.cli import main
from riskmarl.data import OfflineDataset
from riskmarl.diagnostics import bellman_iterations, joint_values
from riskmarl.errors import ConfigError
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.protocols import PROTOCOLS, Protocol, ProtocolPlan, apply_protocol, resolve_protocol, reward_scale_of
from riskmarl.training import TrainConfig, train_config


def test_new_learner_fields_are_left_out_of_config_files_at_their_defaults() -> None:
    config = get_algorithm("ma-ccqr").config
    assert "reward_scale" not in config.to_dict() and "target_update_every" not in config.to_dict()
    scaled = config.replace(reward_scale=0.05, target_update_every=100)
    d = scaled.to_dict()
    assert d["reward_scale"] == 0.05 and d["target_update_every"] == 100
    assert type(config).from_dict(d) == scaled
    assert "protocol" not in train_config("ma-ccqr", "d.h5").to_dict()
    assert train_config("ma-ccqr", "d.h5", protocol="converged").to_dict()["protocol"] == "converged"


@pytest.mark.parametrize(
    ("field", "value"), [("reward_scale", 0.0), ("reward_scale", -1.0), ("target_update_every", -1)]
)
def test_bad_values_are_refused(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        get_algorithm("ma-ccqr").config.replace(**{field: value})
    with pytest.raises(ConfigError, match="protocol"):
        train_config("ma-ccqr", "d.h5", protocol="fast")  # type: ignore[arg-type]


def test_reward_scale_is_the_loss_of_scaled_rewards(tiny_dataset: OfflineDataset, tiny_env: object) -> None:
    """A learner with reward_scale c on rewards r computes the loss of the same learner on c r."""
    data = transitions_from(tiny_dataset)
    batch = data.batch(torch.arange(64))
    base = get_algorithm("ma-ccqr").config
    scaled = OfflineLearner.for_env(base.replace(reward_scale=0.25), tiny_env, seed=1)  # type: ignore[arg-type]
    plain = OfflineLearner.for_env(base, tiny_env, seed=1)  # type: ignore[arg-type]
    fields = dict(batch.__dict__)
    fields["rewards"] = batch.rewards * 0.25
    by_hand = type(batch)(**fields)
    assert torch.equal(scaled.loss(batch).total, plain.loss(by_hand).total)
    assert not torch.equal(plain.loss(batch).total, plain.loss(by_hand).total)


def test_diagnostics_report_values_in_reward_units(tiny_dataset: OfflineDataset, tiny_env: object) -> None:
    data = transitions_from(tiny_dataset)
    base = get_algorithm("ma-ccqr").config
    one = joint_values(OfflineLearner.for_env(base, tiny_env, seed=2), data)  # type: ignore[arg-type]
    tenth = joint_values(OfflineLearner.for_env(base.replace(reward_scale=0.1), tiny_env, seed=2), data)  # type: ignore[arg-type]
    np.testing.assert_allclose(tenth, one * 10.0, rtol=1e-6)


def test_hard_target_copies_every_k_steps(tiny_dataset: OfflineDataset, tiny_env: object) -> None:
    data = transitions_from(tiny_dataset)
    config = get_algorithm("ma-ccqr").config.replace(target_update_every=3, lr=1e-3)
    learner = OfflineLearner.for_env(config, tiny_env, seed=0)  # type: ignore[arg-type]
    start = [p.detach().clone() for p in learner.target_params]
    for step in range(1, 7):
        learner.update(data.batch(torch.arange(step * 10, step * 10 + 32)))
        same_as_online = all(torch.equal(t, o) for t, o in zip(learner.target_params, learner.params, strict=False))
        unchanged = all(torch.equal(t, s) for t, s in zip(learner.target_params, start, strict=True))
        if step < 3:
            assert unchanged and not same_as_online
        elif step % 3 == 0:
            assert same_as_online
        else:
            assert not same_as_online and not unchanged
    assert bellman_iterations(learner.updates, config.target_tau, config.target_update_every) == 2.0
    assert bellman_iterations(1900, 1e-3) == pytest.approx(1.9)


def test_the_paper_protocol_changes_nothing() -> None:
    config = train_config("ma-ccqr", "d.h5", epochs=7)
    assert resolve_protocol(config, np.array([-1.0, -3.0])) is config
    assert dict(apply_protocol("paper", config.learner, np.ones(3)).overrides) == {}


def test_the_converged_protocol_by_hand() -> None:
    rewards = np.array([-1.0, -3.0, 0.0, -4.0] * 250)  # T = 1000, mean |r| = 2
    assert reward_scale_of(rewards) == 0.5
    assert reward_scale_of(np.zeros(4)) == 1.0
    scaling = Protocol("scaled", "a protocol that scales the rewards", {"target_update_every": 50}, True, 100)
    with_scale = ProtocolPlan("scaled", {"reward_scale": 0.5, "target_update_every": 50}, 100)
    PROTOCOLS["scaled"] = scaling
    try:
        plan = apply_protocol("scaled", get_algorithm("ma-ccqr").config, rewards)
        assert dict(plan.overrides) == dict(with_scale.overrides) and plan.updates == 100
    finally:
        del PROTOCOLS["scaled"]
    protocol = PROTOCOLS["converged"]
    config = train_config("ma-ccqr", "d.h5", protocol="converged")
    resolved = resolve_protocol(config, rewards)
    assert resolved.learner.reward_scale == (0.5 if protocol.scale_rewards else 1.0)
    for key, value in protocol.learner.items():
        assert getattr(resolved.learner, key) == value
    assert protocol.updates is not None
    per_epoch = math.ceil(1000 / resolved.learner.batch_size)
    assert resolved.epochs == math.ceil(protocol.updates / per_epoch)
    # fields the user sets win
    mine_config = config.replace(epochs=3, learner=config.learner.replace(lr=5e-5))
    mine = resolve_protocol(mine_config, rewards, {"lr", "epochs"})
    assert mine.epochs == 3 and mine.learner.lr == 5e-5 and mine.learner.target_tau == resolved.learner.target_tau
    # behaviour cloning learns no values: only its steps change
    bc = resolve_protocol(train_config("ma-bc", "d.h5", protocol="converged"), rewards)
    assert bc.learner == get_algorithm("ma-bc").config


def test_train_cli_takes_the_protocol(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    code = main(
        ["train", "--algo", "ma-ccqr", "--dataset", str(tiny_dataset_file), "--out", str(out), "--protocol",
         "converged", "--epochs", "1", "--eval-episodes", "2", "--no-progress", "--no-tensorboard"]
    )
    assert code == 0
    config = json.loads((out / "config.json").read_text())["train"]
    assert config["protocol"] == "converged" and config["epochs"] == 1
    for key, value in PROTOCOLS["converged"].learner.items():
        assert config["learner"][key] == value
    assert TrainConfig.from_dict(config).protocol == "converged"
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["train", "--algo", "ma-ccqr", "--dataset", "x.h5", "--out", str(tmp_path / "r2"), "--protocol", "x"])
    assert "protocol" in capsys.readouterr().err
