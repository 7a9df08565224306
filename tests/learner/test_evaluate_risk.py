"""`riskmarl evaluate --risk`: deployment-time risk on hand-built networks whose greedy action is
known for every measure.

Every network below has a constant torso, so its values do not depend on the state. Two actions
matter: SAFE (hover, serve no device) has the constant return 0.9 at every fraction; RISKY (move,
serve no device) has a higher mean (1) and a bad lower tail (-1). Every other action is worth -10.
A risk-neutral policy picks RISKY; a risk-averse one SAFE.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from riskmarl.cli import main
from riskmarl.envs import EnvConfig, get_preset
from riskmarl.nets import AgentMLP, ImplicitQuantileMLP, NetSpec
from riskmarl.policy import save_policy

ENV: EnvConfig = get_preset("paper-2uav").replace(episode_length=5)
SAFE = 5 * ENV.n_devices + 0  # hover, serve no device
RISKY = 5 * ENV.n_devices + 1  # move, serve no device


def implicit_net() -> ImplicitQuantileMLP:
    """``Z_SAFE(tau) = 0.9``; ``Z_RISKY(tau) = -1 + 2 (1 - cos(pi tau))``: mean 1, CVaR_0.1 about -0.97.

    Torso ``psi = (1, 1)``; embedding ``phi(tau) = (1, 1 - cos(pi tau))`` from the cosines
    ``(cos 0, cos(pi tau))``; the output layer reads ``Z_a = sum_h psi_h phi_h W_ha + b_a``.
    """
    spec = NetSpec(ENV.n_uavs, ENV.state_dim, ENV.n_actions, 8, (2,), "implicit", embedding_dim=2)
    net = ImplicitQuantileMLP(spec)
    with torch.no_grad():
        (torso,) = net.hidden
        torso.weight.zero_()
        torso.bias.fill_(1.0)
        net.embed.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, -1.0]]).expand(ENV.n_uavs, 2, 2))
        net.embed.bias.copy_(torch.tensor([[[0.0, 1.0]]]).expand(ENV.n_uavs, 1, 2))
        net.head.weight.zero_()
        net.head.bias.fill_(-10.0)
        net.head.bias[:, :, SAFE] = 0.0
        net.head.bias[:, :, RISKY] = 0.0
        net.head.weight[:, 0, SAFE] = 0.9
        net.head.weight[:, 0, RISKY] = -1.0
        net.head.weight[:, 1, RISKY] = 2.0
    return net


def fixed_net(n_quantiles: int = 4) -> AgentMLP:
    """A fixed head whose quantiles are its output biases: SAFE ``0.9`` four times, RISKY
    ``(-1, 1, 2, 2)`` (mean 1, lowest quantile -1)."""
    spec = NetSpec(ENV.n_uavs, ENV.state_dim, ENV.n_actions, n_quantiles, (1,))
    net = AgentMLP(spec)
    with torch.no_grad():
        (torso,) = net.hidden
        torso.weight.zero_()
        torso.bias.fill_(1.0)
        net.head.weight.zero_()
        bias = torch.full((ENV.n_actions, n_quantiles), -10.0)
        bias[SAFE] = 0.9
        bias[RISKY] = torch.tensor([-1.0, 1.0, 2.0, 2.0])
        net.head.bias.copy_(bias.reshape(1, 1, -1).expand(ENV.n_uavs, 1, -1))
    return net


@pytest.fixture
def policies(tmp_path: Path) -> dict[str, Path]:
    """The policy files: an implicit head, a fixed head with xi = 1, one with xi = 0.15, and an
    expected-value network (N = 1)."""
    paths = {name: tmp_path / f"{name}.pt" for name in ("implicit", "fixed", "cvar", "dqn")}
    save_policy(paths["implicit"], implicit_net(), ENV, 1.0, {"algo": "ma-ccqr-iqn", "seed": 7})
    save_policy(paths["fixed"], fixed_net(), ENV, 1.0, {"algo": "ma-ccqr", "seed": 1})
    save_policy(paths["cvar"], fixed_net(), ENV, 0.15, {"algo": "ma-ccqr-cvar", "seed": 2})
    dqn = AgentMLP(NetSpec(ENV.n_uavs, ENV.state_dim, ENV.n_actions, 1, (4,)))
    save_policy(paths["dqn"], dqn, ENV, 1.0, {"algo": "ma-dcqn"})
    return paths


def actions_taken(path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], *risk: str) -> set[int]:
    """The actions of every UAV at every step of 3 test episodes (from ``--save-rollout``)."""
    npz = tmp_path / "rollout.npz"
    args = ["evaluate", str(path), "--episodes", "3", "--save-rollout", str(npz), "--json"]
    assert main([*args, *(("--risk", risk[0]) if risk else ())]) == 0
    capsys.readouterr()
    with np.load(npz) as data:
        return set(np.unique(data["actions"]).tolist())


def evaluate_json(path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> dict[str, object]:
    assert main(["evaluate", str(path), "--episodes", "3", "--json", *extra]) == 0
    out: dict[str, object] = json.loads(capsys.readouterr().out)
    return out


def refusal(path: Path, capsys: pytest.CaptureFixture[str], risk: str) -> str:
    assert main(["evaluate", str(path), "--episodes", "3", "--risk", risk]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("riskmarl: error: --risk: ") and captured.err.count("\n") == 1
    return captured.err


def test_an_implicit_head_acts_on_any_measure(
    policies: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = policies["implicit"]
    assert actions_taken(path, tmp_path, capsys) == {RISKY}  # its own measure: mean
    assert actions_taken(path, tmp_path, capsys, "mean") == {RISKY}
    assert actions_taken(path, tmp_path, capsys, "cvar:0.1") == {SAFE}
    assert actions_taken(path, tmp_path, capsys, "cvar:0.05") == {SAFE}
    assert actions_taken(path, tmp_path, capsys, "cvar:1") == {RISKY}  # = the mean
    own = evaluate_json(path, capsys)
    assert own["risk"] == "mean" and own["head"] == "implicit" and own["policy_risk"] == "mean"
    averse = evaluate_json(path, capsys, "--risk", "cvar:0.1")
    assert averse["risk"] == "cvar:0.1" and averse["head"] == "implicit" and averse["policy_risk"] == "mean"
    assert averse["violations_pct"] == 0.0  # SAFE never moves, so never enters the risk region
    # the metric keys stay; the tail diagnostics are added; the test seed is not the training seed
    for key in ("policy", "episodes", "eval_seed", "algo", "return_avg", "return_cvar", "violations_pct", "sum_power"):
        assert key in averse
    assert averse["eval_seed"] == 1_000_000_000 and averse["train_seed"] == 7 and "seed" not in averse
    assert averse["return_cvar_15"] == averse["return_cvar"]
    tail = [float(averse[f"return_cvar_{p}"]) for p in ("05", "15", "25")]  # type: ignore[arg-type]
    assert tail == sorted(tail)


def test_a_fixed_head_with_xi_1_uses_the_bin_weights(
    policies: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = policies["fixed"]
    assert actions_taken(path, tmp_path, capsys) == {RISKY}  # mean: 1 > 0.9
    # cvar:0.25 weights (1, 0, 0, 0): -1 < 0.9; cvar:0.5 (1/2, 1/2, 0, 0): 0 < 0.9;
    # wang:-0.75 about (0.53, 0.24, 0.15, 0.08): 0.17 < 0.9
    for risk in ("cvar:0.25", "cvar:0.5", "wang:-0.75"):
        assert actions_taken(path, tmp_path, capsys, risk) == {SAFE}, risk
    assert actions_taken(path, tmp_path, capsys, "pow:2") == {RISKY}  # risk-seeking: more weight on the top
    out = evaluate_json(path, capsys, "--risk", "wang:-0.75")
    assert out["risk"] == "wang:-0.75" and out["head"] == "fixed"


def test_a_xi_scaled_head_takes_only_measures_inside_its_tail(
    policies: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = policies["cvar"]
    assert actions_taken(path, tmp_path, capsys) == {RISKY}  # its own cvar:0.15: the plain mean of the quantiles
    assert evaluate_json(path, capsys)["risk"] == "cvar:0.15"
    # cvar:0.05 on bins of 0.15 / 4 = 0.0375: weights (0.75, 0.25, 0, 0), so -0.5 < 0.9
    assert actions_taken(path, tmp_path, capsys, "cvar:0.05") == {SAFE}
    for risk in ("mean", "cvar:0.5", "wang:-0.75"):
        err = refusal(path, capsys, risk)
        assert f"--risk: {risk} reads the return distribution" in err
        assert "risk_level 0.15" in err and "cvar:A with A <= 0.15" in err


def test_refusals_name_the_measure_and_the_reason(
    policies: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    err = refusal(policies["dqn"], capsys, "cvar:0.1")
    assert "cvar:0.1 needs a return distribution" in err and "n_quantiles 1" in err
    assert "'banana'" in refusal(policies["implicit"], capsys, "banana")
    assert "cvar:1.5" in refusal(policies["implicit"], capsys, "cvar:1.5")
    assert "wang needs a parameter" in refusal(policies["fixed"], capsys, "wang")


def test_the_text_output_names_the_measure_the_head_and_the_tail(
    policies: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["evaluate", str(policies["implicit"]), "--episodes", "3", "--risk", "cvar:0.1"]) == 0
    text = capsys.readouterr().out
    assert "risk: cvar:0.1 (its own: mean); head: implicit (32 acting fractions)" in text
    for label in ("CVaR_0.05 of the return", "CVaR_0.15 of the return", "CVaR_0.25 of the return", "violations"):
        assert label in text
    assert main(["evaluate", str(policies["cvar"]), "--episodes", "3"]) == 0
    text = capsys.readouterr().out
    assert "risk: cvar:0.15 (its own measure); head: fixed (4 quantiles over the lowest 0.15)" in text
