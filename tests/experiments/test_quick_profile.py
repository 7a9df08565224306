"""The quick profile keeps the full protocol's proportions: a shorter exploration decay and a
minimum dataset size; the full profile's cells and dataset keys are unchanged."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from riskmarl.envs import resolve
from riskmarl.errors import ConfigError
from riskmarl.experiments import cache
from riskmarl.experiments.registry import EXPERIMENT_DEFS, FULL, QUICK, Setting
from riskmarl.experiments.render_paper import table3_claims
from riskmarl.experiments.spec import DataParams, dataset_key
from riskmarl.stats import Estimate


def test_full_profile_cells_are_unchanged() -> None:
    (cell, *_) = EXPERIMENT_DEFS["table3"].cells(FULL, 1)
    assert cell.data == {"fraction": 0.06, "episodes": 300}
    assert DataParams(**cell.data).to_dict() == {
        "behaviour": "online-dqn", "fraction": 0.06, "start": 0.5, "episodes": 300, "data_seed": 0
    }  # no epsilon_decay_steps key: the dataset cache keys of earlier runs still match


def test_quick_profile_scales_the_collection() -> None:
    assert QUICK.epsilon_decay_steps == round(10_000 * QUICK.collect_episodes / 300)
    s = QUICK.adapt(Setting("paper-3uav", 0.06, 500.0, 200.0))
    assert s.fraction == 0.3  # 3,000 of 100 x 100 transitions
    assert QUICK.adapt(Setting("paper-3uav", 0.16, 500.0, 200.0)).fraction == 0.5  # capped: the slice starts at 0.5
    assert FULL.adapt(s) == s
    fig7 = EXPERIMENT_DEFS["fig7"].settings(QUICK)
    assert [x.fraction for x in fig7] == [0.5, 0.3]  # the two dataset sizes stay apart
    (cell, *_) = EXPERIMENT_DEFS["table3"].cells(QUICK, 1)
    assert cell.data == {"fraction": 0.3, "episodes": 100, "epsilon_decay_steps": 3333}
    assert dataset_key(resolve("paper-3uav"), DataParams(**cell.data)) != dataset_key(
        resolve("paper-3uav"), DataParams(fraction=0.3, episodes=100)
    )
    with pytest.raises(ConfigError, match=r"^epsilon_decay_steps: "):
        DataParams(behaviour="random", epsilon_decay_steps=10)
    with pytest.raises(ConfigError, match=r"^epsilon_decay_steps: "):
        DataParams(epsilon_decay_steps=0)


def test_the_decay_reaches_the_collector(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    seen: dict[str, Any] = {}

    def fake(env_config: Any, out: Path, **kwargs: Any) -> Path:
        seen.update(kwargs)
        out.write_bytes(b"")
        return out

    monkeypatch.setattr("riskmarl.data.collect_dataset", fake)
    cache.default_collect(resolve("paper-2uav"), tmp_path / "d.h5", episodes=3, epsilon_decay_steps=123)
    assert seen["config"].epsilon_decay_steps == 123 and "epsilon_decay_steps" not in seen


def est(mean: float, n: int = 5, half: float = 0.01) -> Estimate:
    return Estimate(mean, mean - half, mean + half, n)


def test_table3_claims_by_hand() -> None:
    values = {
        "ma-dcqn": (-4.9, -5.5, 8.0), "ma-qr-dcqn": (-4.3, -4.6, 7.0), "ma-ccql": (-3.9, -4.5, 17.0),
        "ma-ccqr": (-1.4, -2.2, 8.6), "ma-ccqr-cvar": (-1.3, -1.9, 5.8),
    }
    metrics = ("return_avg", "return_cvar", "violations_pct")
    claims = table3_claims({(a, m): est(v[k]) for a, v in values.items() for k, m in enumerate(metrics)})
    assert len(claims) == 5 and all("**supported**, beyond the 95 % intervals" in c for c in claims), claims
    values["ma-ccql"] = (-4.5, -4.5, 17.0)  # below MA-QR-DCQN: the first claim fails
    claims = table3_claims({(a, m): est(v[k], n=2) for a, v in values.items() for k, m in enumerate(metrics)})
    assert "**not supported** (MA-CCQL -4.5 against MA-QR-DCQN -4.3)" in claims[0]
    assert "2 seeds: too few" in claims[1]
