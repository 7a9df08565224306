"""EnvMeta: what each env declares about its agents, return units and violations."""

from __future__ import annotations

import pytest

from riskmarl.envs import get_preset
from riskmarl.envs.meta import EnvMeta, env_meta
from riskmarl.errors import ConfigError


def test_uav_meta_reports_as_the_paper() -> None:
    meta = env_meta(get_preset("paper-3uav"))
    assert meta.agents == ("uav_0", "uav_1", "uav_2")
    assert meta.return_scale == 1000.0
    assert meta.return_label() == "average return / 1000"
    assert meta.scaled(-1500.0) == -1.5
    assert meta.violation_key == "in_risk_region" and meta.has_violations


def test_uav_meta_refuses_another_violation_key() -> None:
    with pytest.raises(ConfigError, match="PettingZoo"):
        env_meta(get_preset("paper-2uav"), violation_key="collision")


def test_meta_without_violation_key_has_none() -> None:
    meta = EnvMeta(kind="pettingzoo", name="x", agents=("a", "b"))
    assert not meta.has_violations
    assert meta.return_label("CVaR_0.15") == "CVaR_0.15"
    assert meta.with_violation_key("hit").violation_key == "hit"
    assert meta.with_violation_key(None) is meta


@pytest.mark.parametrize("bad", [{"agents": ()}, {"return_scale": 0.0}, {"return_scale": float("nan")},
                                 {"violation_key": ""}])
def test_meta_refuses_bad_fields(bad: dict) -> None:
    fields = {"kind": "pettingzoo", "name": "x", "agents": ("a",), **bad}
    with pytest.raises(ConfigError):
        EnvMeta(**fields)
