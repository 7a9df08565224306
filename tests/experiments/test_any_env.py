"""One experiment pipeline for every env: sweep cells on a PettingZoo env (--env) and on a given
dataset (--dataset FILE|NAME), summaries and learning curves in the env's units, the refusals, and
the identity of UAV-scenario cells (unchanged, so resumed sweeps and caches stay exact).

The sweeps run in this process (:class:`InlineBackend` in place of the process pool), so that the
tests stay fast; one end-to-end run on the real pool is marked slow."""

from __future__ import annotations

import concurrent.futures as cf
import csv
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from riskmarl.cli import main
from riskmarl.data import collect_dataset
from riskmarl.envs import resolve
from riskmarl.envs.pz import spec_from_cli
from riskmarl.experiments import sweep as sweep_module
from riskmarl.experiments.registry import QUICK, Setting, make_cell
from riskmarl.experiments.spec import CellSpec, DataParams, dataset_key, experience_key

MPE = "mpe2.simple_spread_v4:parallel_env"
MPE_KWARGS = '{"N": 2, "continuous_actions": false, "max_cycles": 10}'
TINY_LEARNER = ["--epochs", "1", "--eval-episodes", "2", "--no-progress"]


class InlineBackend:
    """Runs every task at once in this process (the scheduler's Backend protocol)."""

    name = "inline"
    capacity = 1

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future[Any]:
        future: cf.Future[Any] = cf.Future()
        try:
            future.set_result(fn(*args))
        except Exception as exc:
            future.set_exception(exc)
        return future

    def wait(self, handles: Sequence[Any], timeout: float | None) -> list[Any]:
        return list(handles)

    def result(self, handle: cf.Future[Any]) -> Any:
        return handle.result()

    def close(self, cancel: bool = False) -> None:
        pass


@pytest.fixture
def inline(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sweep_module, "make_backend", lambda *args, **kwargs: InlineBackend())


@pytest.fixture(scope="module")
def uav_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("uav") / "random.h5"
    env = resolve("paper-2uav")
    collect_dataset(env, path, behaviour="random", fraction=1.0, start=0.0, episodes=2, progress=False)
    return path


@pytest.fixture(scope="module")
def pz_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from riskmarl.data.pz_collect import collect_pz_dataset

    path = tmp_path_factory.mktemp("pz") / "random.h5"
    spec = spec_from_cli(MPE, MPE_KWARGS)
    collect_pz_dataset(spec, path, "random", fraction=1.0, start=0.0, episodes=6, seed=0, progress=False)
    return path


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def plot_labels(out: Path, tmp_path: Path) -> list[str]:
    """The y labels of ``riskmarl plot`` on ``out`` (the command's own figure)."""
    from riskmarl.curves import curves_figure, learning_curves

    metrics = ["--metric", "return_avg", "--metric", "return_cvar"]
    assert main(["plot", str(out), *metrics, "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").is_file()
    figure = curves_figure(learning_curves([out], ["return_avg", "return_cvar"]))
    return [ax.get_ylabel() for ax in figure.axes if ax.get_visible()]


# ------------------------------------------------------------------------------ identity
def test_uav_cells_keep_their_names_identities_and_dataset_keys() -> None:
    cell = make_cell("ma-ccqr", 0, Setting("paper-3uav", 0.06, 500.0, 200.0), QUICK)
    # The values of the version before cells could name other envs (resume and caches stay exact).
    assert cell.name == "algo=ma-ccqr__fraction=0.06__power_weight=500__risk_penalty=200__scenario=paper-3uav__seed=0"
    assert cell.canonical() == (
        '{"algo": "ma-ccqr", "data": {"episodes": 100, "epsilon_decay_steps": 3333, "fraction": 0.06}, '
        '"env": {"power_weight": 500.0, "risk_penalty": 200.0}, "kind": "train", "learner": {"epochs": 60, '
        '"eval_episodes": 50}, "name_keys": ["scenario", "fraction", "power_weight", "risk_penalty"], '
        '"scenario": "paper-3uav", "seed": 0}'
    )
    env, data = cell.env_spec(), cell.data_params()
    assert dataset_key(env, data, version="0.1.0") == "097ef3ef05457dea"
    assert experience_key(env, data, version="0.1.0") == "1e06c5211465884b"
    assert "env" not in cell.params() and cell.params()["scenario"] == "paper-3uav"


def test_a_pettingzoo_cell_carries_its_env_in_its_identity_and_dataset_key() -> None:
    ref = {"import_path": MPE, "kwargs": json.loads(MPE_KWARGS)}
    cell = CellSpec("ma-bc", 0, pz_env=ref)
    assert CellSpec.from_dict(json.loads(json.dumps(cell.to_dict()))).canonical() == cell.canonical()
    assert '"pz_env"' in cell.canonical() and cell.params()["env"].startswith(MPE)
    other = CellSpec("ma-bc", 0, pz_env={"import_path": MPE, "kwargs": {**ref["kwargs"], "N": 3}})
    data = DataParams()
    assert dataset_key(cell.env_spec(), data) != dataset_key(other.env_spec(), data)
    assert dataset_key(cell.env_spec(), data) != dataset_key(resolve("paper-2uav"), data)


# ------------------------------------------------------------------------------ --env
@pytest.mark.parametrize(
    ("algos", "seeds"),
    [pytest.param("ma-bc", "0", id="1x1"), pytest.param("ma-ccqr,ma-bc", "0-1", marks=pytest.mark.slow, id="2x2")],
)
def test_sweep_on_a_pettingzoo_env_collects_trains_summarizes_and_plots_in_its_units(
    tmp_path: Path, inline: None, capsys: pytest.CaptureFixture[str], algos: str, seeds: str
) -> None:
    out = tmp_path / "sweep"
    args = ["sweep", "--env", MPE, "--env-kwargs", MPE_KWARGS, "--algos", algos, "--seeds", seeds]
    args += ["--set", "behaviour=random", "--set", "episodes=6", "--set", "fraction=1", "--set", "start=0"]
    assert main([*args, *TINY_LEARNER, "--out", str(out), "--summary"]) == 0
    rows = read_rows(out / "cells.csv")
    n = len(algos.split(",")) * len(seeds.split("-"))
    assert len(rows) == n and {r["status"] for r in rows} == {"done"}
    assert {r["algo"] for r in rows} == set(algos.split(",")) and all(r["env"].startswith(MPE) for r in rows)
    assert len(list((out / "datasets").glob("*/dataset.h5"))) == 1  # one collection for every cell
    # summarize: the env as a column, the returns in the env's units, no UAV-only metric
    assert main(["summarize", str(out)]) == 0
    text = (out / "summary.md").read_text()
    assert MPE in text and "in the env's own units" in text and "/ 1000" not in text
    assert "sum_aoi" not in text and "return_cvar" in text
    summary = read_rows(out / "summary.csv")
    assert [r["algo"] for r in summary] == sorted(algos.split(",")) and all(r["env"].startswith(MPE) for r in summary)
    labels = plot_labels(out, tmp_path)
    assert labels == ["mean test return", "CVaR_0.15 of the test return"]
    assert not any("/ 1000" in label for label in labels)
    # a rerun resumes: every cell is finished
    capsys.readouterr()
    assert main([*args, *TINY_LEARNER, "--out", str(out)]) == 0
    assert f"{n} of {n} cells done, 0 failed" in capsys.readouterr().out


def test_a_pettingzoo_sweep_cell_has_its_tail_evaluation_and_only_the_envs_metrics(
    tmp_path: Path, inline: None
) -> None:
    from riskmarl.experiments.tails import TailGroup, read_tail

    out = tmp_path / "sweep"
    args = ["sweep", "--env", MPE, "--env-kwargs", MPE_KWARGS, "--algos", "ma-bc", "--seeds", "0"]
    args += ["--set", "behaviour=random", "--set", "episodes=6", "--set", "fraction=1", "--set", "start=0"]
    assert main([*args, *TINY_LEARNER, "--out", str(out), "--summary"]) == 0
    (run,) = (out / "runs").iterdir()
    record = read_tail(run)  # the tail evaluation, through the recorder, in the env's units
    assert record is not None and record.episodes == 2 and record.return_scale == 1.0
    assert record.visit_counts.shape == (0, 0)  # the env has no grid cells
    tail = json.loads((run / "tail.json").read_text())
    assert tail["return_cvar_05"] == float(record.episode_returns.min())  # the worst of 2 episodes
    np.testing.assert_array_equal(TailGroup("ma-bc", [record]).pooled_returns(), record.episode_returns)
    # metrics from the env: no violation key, no AoI or power, in any of the sweep's tables
    for table in (run / "metrics.csv", out / "cells.csv", out / "summary.csv"):
        columns = list(read_rows(table)[0])
        assert "return_avg" in columns or "return_avg_mean" in columns
        assert not [c for c in columns if c.startswith(("violations_pct", "mean_aoi", "sum_aoi", "sum_power"))]
    final = json.loads((run / "summary.json").read_text())["final"]
    assert "violations_pct" not in final and "mean_aoi" not in final


@pytest.mark.slow
def test_sweep_on_a_pettingzoo_env_on_the_process_pool(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    args = ["sweep", "--env", MPE, "--env-kwargs", MPE_KWARGS, "--algos", "ma-ccqr,ma-bc", "--seeds", "0-1"]
    args += ["--set", "behaviour=random", "--set", "episodes=6", "--set", "fraction=1", "--set", "start=0"]
    assert main([*args, *TINY_LEARNER, "--out", str(out), "--workers", "2"]) == 0
    assert {r["status"] for r in read_rows(out / "cells.csv")} == {"done"}


# ------------------------------------------------------------------------------ --dataset
def test_sweep_on_a_given_uav_dataset_by_registered_name_trains_without_collecting(
    tmp_path: Path, inline: None, uav_dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "registry"
    (root / "mine" / "random-v0").mkdir(parents=True)
    (root / "mine" / "random-v0" / "dataset.h5").write_bytes(uav_dataset.read_bytes())
    monkeypatch.setenv("RISKMARL_DATASETS", str(root))
    out = tmp_path / "sweep"
    args = ["sweep", "--dataset", "mine/random-v0", "--algos", "ma-bc,ma-ccqr", "--seeds", "0", "--set", "lr=0.001"]
    assert main([*args, *TINY_LEARNER, "--out", str(out), "--summary"]) == 0
    rows = read_rows(out / "cells.csv")
    assert len(rows) == 2 and {r["status"] for r in rows} == {"done"}
    assert {r["dataset"] for r in rows} == {str((root / "mine" / "random-v0" / "dataset.h5").absolute())}
    assert all(r["env"].startswith("UAV grid world (2 UAVs") for r in rows)
    assert not list((out / "datasets").iterdir())  # nothing collected
    assert (out / "runs" / "algo=ma-bc__lr=0.001__seed=0" / "tail.json").is_file()  # the UAV world's tail
    assert "/ 1000" in (out / "summary.md").read_text()
    # the dataset's own scenario is no contradiction; another one is refused before any work
    assert main([*args, *TINY_LEARNER, "--out", str(out), "--scenario", "paper-2uav"]) == 0


def test_sweep_on_a_given_pettingzoo_dataset(
    tmp_path: Path, inline: None, pz_dataset: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sweep"
    args = ["sweep", "--dataset", str(pz_dataset), "--algos", "ma-bc,ma-ccql", "--seeds", "0"]
    assert main([*args, *TINY_LEARNER, "--out", str(out), "--summary"]) == 0
    rows = read_rows(out / "cells.csv")
    assert len(rows) == 2 and {r["status"] for r in rows} == {"done"}
    assert all(r["env"].startswith(MPE) and r["dataset"] == str(pz_dataset.absolute()) for r in rows)
    assert not list((out / "datasets").iterdir())
    config = json.loads((out / "runs" / "algo=ma-bc__seed=0" / "config.json").read_text())
    assert config["env"]["ref"]["import_path"] == MPE
    assert "/ 1000" not in (out / "summary.md").read_text()
    assert not any("/ 1000" in label for label in plot_labels(out, tmp_path))


# ------------------------------------------------------------------------------ refusals
REFUSALS = [
    (["--env-kwargs", "{}"], "--env-kwargs: only with --env"),
    (["--env", MPE, "--dataset", "DATASET"], "--env or --dataset, not both"),
    (["--env", MPE, "--scenario", "paper-3uav"], "--scenario: flags of the UAV scenario"),
    (["--env", MPE, "--risk-penalty", "3"], "--risk-penalty: flags of the UAV scenario"),
    (["--env", MPE, "--set", "power_weight=100,500"], "--set power_weight: a field of the UAV scenario"),
    (["--env", "not a path"], "--env: 'not a path' is not an import path"),
    (["--dataset", "DATASET", "--scenario", "paper-3uav"], "--scenario: not the env of --dataset"),
    (["--dataset", "DATASET", "--risk-penalty", "3"], "--risk-penalty: not the env of --dataset"),
    (["--dataset", "DATASET", "--set", "fraction=0.06,0.16"], "--set fraction: a dataset parameter"),
    (["--dataset", "DATASET", "--set", "power_weight=100"], "--set power_weight: a field of the UAV scenario"),
    (["--dataset", "no/such-v0"], "no/such-v0: file: expected an existing dataset file or a registered"),
]


@pytest.mark.parametrize(("flags", "message"), REFUSALS, ids=[m for _, m in REFUSALS])
def test_sweep_refuses_flags_that_contradict_the_env_in_one_line(
    tmp_path: Path,
    uav_dataset: Path,
    flags: list[str],
    message: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("RISKMARL_DATASETS", str(tmp_path / "registry"))
    flags = [str(uav_dataset) if f == "DATASET" else f for f in flags]
    out = tmp_path / "sweep"
    assert main(["sweep", "--algos", "ma-bc", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()  # refused before any work


# ------------------------------------------------------------------------------ labels
def test_return_axis_labels_follow_the_runs_env(tmp_path: Path) -> None:
    from riskmarl.curves import axis_label, return_unit

    uav, pz = tmp_path / "uav", tmp_path / "pz"
    uav.mkdir()
    pz.mkdir()
    (uav / "config.json").write_text(json.dumps({"env_config": resolve("paper-2uav").to_dict()}))
    (pz / "config.json").write_text(json.dumps({"env": spec_from_cli(MPE, MPE_KWARGS).to_dict()}))
    assert return_unit([uav]) == "/ 1000" and axis_label("return_avg", return_unit([uav])) == "mean test return / 1000"
    assert return_unit([pz]) == "" and axis_label("return_cvar", "") == "CVaR_0.15 of the test return"
    assert axis_label("return_median", "") == "return_median" and axis_label("sum_aoi", "") == "sum AoI"
    assert "/ 1000" not in axis_label("return_avg", return_unit([uav, pz]))
