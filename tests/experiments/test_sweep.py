"""The sweep scheduler: resume after a failure and an interruption, failure isolation, the table,
the dataset cache. The learner and the collector are replaced by picklable fakes
(``fakes_sweep.py``) that write the same files, so these tests check the sweep's own logic."""

from __future__ import annotations

import csv
import json
import multiprocessing
from pathlib import Path

import pytest
import torch
from fakes_sweep import FakeTrainer, fake_collect, metric_value, slow_collect

from riskmarl.envs import resolve
from riskmarl.experiments.cache import ensure_dataset
from riskmarl.experiments.spec import DataParams, expand_grid

torch.set_num_threads(1)


def grid() -> list:
    return expand_grid(
        ["ma-ccqr"],
        [0, 1],
        [("env", "power_weight", [100.0, 500.0])],
        fixed_learner={"epochs": 3},
    )


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def calls(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "calls.txt").read_text().splitlines()]


def test_resume_after_failure_and_interruption(tmp_path: Path) -> None:
    from riskmarl.experiments.sweep import run_sweep

    cells = grid()
    names = [c.name for c in cells]
    assert names[0] == "algo=ma-ccqr__power_weight=100__seed=0"
    failing, interrupted = names[0], names[1]
    (tmp_path / f"fail-{failing}").touch()
    (tmp_path / f"interrupt-{interrupted}").touch()

    # First run, one worker so the order is known: the first cell fails, the second is interrupted.
    with pytest.raises(KeyboardInterrupt):
        run_sweep(cells, tmp_path, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    runs = tmp_path / "runs"
    assert "planned failure" in (runs / failing / "error.txt").read_text()
    status = json.loads((runs / failing / "cell_status.json").read_text())
    assert status["status"] == "failed" and "RuntimeError: planned failure" in status["error"]
    assert not (runs / interrupted / "summary.json").exists()
    assert json.loads((runs / interrupted / "checkpoints" / "last.pt").read_text())["epoch"] == 2

    # Second run: the failure is fixed; the interrupted cell resumes from epoch 2.
    (tmp_path / f"fail-{failing}").unlink()
    result = run_sweep(cells, tmp_path, workers=2, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    assert result.failed == []
    assert calls(runs / interrupted) == [{"resume": False, "start": 0}, {"resume": True, "start": 2}]
    assert calls(runs / failing)[-1] == {"resume": False, "start": 0}
    rows = read_rows(tmp_path / "cells.csv")
    assert sorted(r["name"] for r in rows) == sorted(names)  # exactly one row per cell
    assert all(r["status"] == "done" for r in rows)
    for cell in cells:
        metrics = read_rows(runs / cell.name / "metrics.csv")
        assert [int(float(m["epoch"])) for m in metrics] == [1, 2, 3]
        row = next(r for r in rows if r["name"] == cell.name)
        assert float(row["return_avg"]) == pytest.approx(metric_value(cell, 3))
        assert int(row["epochs_done"]) == 3
    # Two power weights -> two datasets, each collected once over both runs.
    collected = (tmp_path / "datasets" / "collect_calls.txt").read_text().splitlines()
    assert sorted(json.loads(c)["power_weight"] for c in collected) == [100.0, 500.0]

    # Third run: everything is finished, nothing is trained again, the table is the same.
    before = {n: (runs / n / "calls.txt").read_text() for n in names}
    run_sweep(cells, tmp_path, workers=2, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    assert {n: (runs / n / "calls.txt").read_text() for n in names} == before
    assert len(read_rows(tmp_path / "cells.csv")) == len(cells)


def test_failed_cell_does_not_stop_the_others(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from riskmarl.experiments.sweep import run_sweep

    cells = grid()
    bad = cells[2].name
    (tmp_path / f"fail-{bad}").touch()
    result = run_sweep(cells, tmp_path, workers=2, progress=True, trainer=FakeTrainer(), collect=fake_collect)
    assert [f["name"] for f in result.failed] == [bad]
    assert "planned failure" in result.failed[0]["error"]
    assert bad in capsys.readouterr().err
    status = {r["name"]: r["status"] for r in read_rows(tmp_path / "cells.csv")}
    assert status == {c.name: ("failed" if c.name == bad else "done") for c in cells}
    row = next(r for r in read_rows(tmp_path / "cells.csv") if r["name"] == bad)
    assert "planned failure" in row["error"]


def test_dead_worker_fails_its_cell_and_the_pool_restarts(tmp_path: Path) -> None:
    from riskmarl.experiments.sweep import run_sweep

    cells = grid()
    (tmp_path / f"die-{cells[1].name}").touch()
    result = run_sweep(cells, tmp_path, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    assert [f["name"] for f in result.failed] == [cells[1].name]
    assert "worker process died" in result.failed[0]["error"]
    assert [r["status"] for r in read_rows(tmp_path / "cells.csv")] == ["done", "failed", "done", "done"]
    (tmp_path / f"die-{cells[1].name}").unlink()
    assert (
        run_sweep(cells, tmp_path, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect).failed == []
    )


def test_collection_failure_fails_its_cells_only(tmp_path: Path) -> None:
    from riskmarl.experiments.sweep import run_sweep

    cells = grid()
    result = run_sweep(cells, tmp_path, workers=2, progress=False, trainer=FakeTrainer(), collect=broken_collect)
    assert {f["name"] for f in result.failed} == {c.name for c in cells if c.env["power_weight"] == 100.0}
    assert all("dataset collection failed" in f["error"] for f in result.failed)
    rows = read_rows(tmp_path / "cells.csv")
    assert sum(r["status"] == "done" for r in rows) == 2


def broken_collect(env_config, out, **kwargs):  # type: ignore[no-untyped-def]
    if env_config.power_weight == 100.0:
        raise RuntimeError("collector broke")
    return fake_collect(env_config, out, **kwargs)


def test_folder_with_other_parameters_is_refused(tmp_path: Path) -> None:
    from riskmarl.errors import ConfigError
    from riskmarl.experiments.sweep import run_sweep

    cells = grid()[:1]
    run_sweep(cells, tmp_path, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    changed = expand_grid(["ma-ccqr"], [0], [("env", "power_weight", [100.0])], fixed_learner={"epochs": 4})
    assert changed[0].name == cells[0].name
    (tmp_path / "runs" / cells[0].name / "summary.json").unlink()
    before = (tmp_path / "sweep.json").read_text()
    # Refused before any work: nothing trained, sweep.json as it was.
    with pytest.raises(ConfigError, match="other parameters"):
        run_sweep(changed, tmp_path, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    assert (tmp_path / "sweep.json").read_text() == before
    assert len(calls(tmp_path / "runs" / cells[0].name)) == 1


def _ensure(root: str) -> str:
    env = resolve("paper-2uav")
    return str(ensure_dataset(Path(root), env, DataParams(episodes=5), collect=slow_collect))


def test_dataset_cache_collects_once_under_concurrency(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2) as pool:
        paths = pool.map(_ensure, [str(tmp_path)] * 2)
    assert paths[0] == paths[1]
    assert len((tmp_path / "collect_calls.txt").read_text().splitlines()) == 1
    assert not list(tmp_path.glob("*.riskmarl-tmp"))  # no temporary folder left
    # The same request again reuses the file without collecting.
    assert _ensure(str(tmp_path)) == paths[0]
    assert len((tmp_path / "collect_calls.txt").read_text().splitlines()) == 1


def test_missing_ray_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    from riskmarl.errors import ConfigError
    from riskmarl.experiments.backends import import_ray

    real_import = builtins.__import__

    def no_ray(name: str, *args: object, **kwargs: object) -> object:
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ConfigError, match=r"pip install riskmarl\[ray\]"):
        import_ray()
