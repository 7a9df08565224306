"""``riskmarl plot`` and :mod:`riskmarl.curves`: finding runs, grouping seeds into one band, the
metric checks, the output path, and a real run folder of the learner."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.curves import curves_figure, learning_curves, plot_learning_curves
from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.io import write_metrics_csv
from riskmarl.runfolder import METRICS_COLUMNS
from riskmarl.stats import bootstrap_band

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _returns(seed: int, epochs: int) -> list[float]:
    return [-1.0 + 0.05 * e + 0.01 * seed for e in range(1, epochs + 1)]


def fake_run(
    folder: Path, algo: str, seed: int, epochs: int = 5, sha: str = "ab" * 32, risk_level: float = 0.15
) -> Path:
    """A run folder as `riskmarl train` writes it (config.json, metrics.csv), with known returns."""
    folder.mkdir(parents=True)
    rows = [
        {c: 0.0 for c in METRICS_COLUMNS} | {"epoch": e, "return_avg": r, "return_cvar": r - 0.5}
        for e, r in enumerate(_returns(seed, epochs), start=1)
    ]
    write_metrics_csv(folder / "metrics.csv", METRICS_COLUMNS, rows)
    train = {
        "algo": algo,
        "dataset": f"/data/{seed}/d.h5",
        "seed": seed,
        "epochs": epochs,
        "threads": 1,
        "tensorboard": False,
        "eval_episodes": 100,
        "learner": {"risk_level": risk_level, "lr": 1e-4},
    }
    config = {"format": "riskmarl-run", "train": train, "dataset_sha256": sha}
    (folder / "config.json").write_text(json.dumps(config))
    return folder


def fake_sweep(root: Path) -> Path:
    """A sweep folder: cells.csv and runs/<cell>/ for two groups of two seeds, a behaviour cell
    (one row, epoch 0) and a cell that has not finished an epoch yet."""
    cells: list[dict[str, Any]] = []
    for penalty in (100, 300):
        for seed in (0, 1):
            group = f"algo=ma-ccqr__risk_penalty={penalty}"
            name = f"{group}__seed={seed}"
            fake_run(root / "runs" / name, "ma-ccqr", seed + penalty)
            cells.append({"name": name, "group": group, "algo": "ma-ccqr", "seed": seed})
    behaviour = root / "runs" / "algo=online__seed=0"
    behaviour.mkdir(parents=True)
    row = {"epoch": 0, "return_avg": -0.7, "return_cvar": -0.9}
    write_metrics_csv(behaviour / "metrics.csv", list(row), [row])
    cells.append({"name": behaviour.name, "group": "algo=online", "algo": "online", "seed": 0})
    pending = root / "runs" / "algo=ma-ccqr__risk_penalty=500__seed=0"
    pending.mkdir(parents=True)
    (pending / "metrics.csv").write_text(",".join(METRICS_COLUMNS) + "\n")
    with open(root / "cells.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, ["name", "group", "algo", "seed"])
        writer.writeheader()
        writer.writerows(cells)
    return root


def test_seeds_of_one_setting_are_one_band(tmp_path: Path) -> None:
    a = fake_run(tmp_path / "a0", "ma-ccqr", 0)
    b = fake_run(tmp_path / "a1", "ma-ccqr", 1, epochs=7)  # cut to the 5 epochs both have
    c = fake_run(tmp_path / "c0", "ma-ciql", 0)
    curves = learning_curves([a, b, c], ["return_avg"])["return_avg"]
    assert [(g.label, g.n) for g in curves] == [("ma-ccqr", 2), ("ma-ciql", 1)]
    both = curves[0]
    values = np.array([_returns(0, 5), _returns(1, 5)])
    np.testing.assert_allclose(both.epochs, [1, 2, 3, 4, 5])
    np.testing.assert_allclose(both.mean, values.mean(axis=0))
    low, high = bootstrap_band(values)
    np.testing.assert_allclose(both.low, low)
    np.testing.assert_allclose(both.high, high)
    assert (both.low <= both.mean).all() and (both.mean <= both.high).all() and (both.low < both.high).all()
    assert both.seeds == (0, 1)
    assert np.isnan(curves[1].low).all()  # one run: no band

    ranged = learning_curves([a, b], ["return_avg"], band="range")["return_avg"][0]
    np.testing.assert_allclose(ranged.low, values.min(axis=0))
    np.testing.assert_allclose(ranged.high, values.max(axis=0))


def test_other_settings_and_datasets_are_other_lines(tmp_path: Path) -> None:
    runs = [
        fake_run(tmp_path / "r0", "ma-ccqr", 0),
        fake_run(tmp_path / "r1", "ma-ccqr", 1, risk_level=0.3),
        fake_run(tmp_path / "r2", "ma-ccqr", 2, sha="cd" * 32),
    ]
    labels = [g.label for g in learning_curves(runs)["return_avg"]]
    assert len(labels) == 3 and len(set(labels)) == 3
    assert any("learner.risk_level=0.3" in label for label in labels)
    assert any("dataset=cdcdcdcdcdcd" in label for label in labels)


def test_a_sweep_folder_is_grouped_by_its_cells(tmp_path: Path) -> None:
    sweep = fake_sweep(tmp_path / "sweep")
    curves = learning_curves([sweep], ["return_avg"])["return_avg"]
    by_label = {g.label: g for g in curves}
    assert set(by_label) == {"ma-ccqr, risk_penalty=100", "ma-ccqr, risk_penalty=300", "online"}
    assert by_label["ma-ccqr, risk_penalty=100"].n == 2 and by_label["ma-ccqr, risk_penalty=100"].seeds == (0, 1)
    assert by_label["online"].evaluation_only and not by_label["ma-ccqr, risk_penalty=300"].evaluation_only
    fig = curves_figure(learning_curves([sweep], ["return_avg", "return_cvar"]))
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == ["return_avg", "return_cvar"]
    assert visible[0].get_ylabel() == "mean test return / 1000" and "/ 1000" in visible[1].get_ylabel()
    assert len(visible[0].collections) == 2  # the two trained groups' bands


def test_cli_writes_the_default_path_and_prints_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    fake_run(tmp_path / "runs" / "s0", "ma-ccqr", 0)
    fake_run(tmp_path / "runs" / "s1", "ma-ccqr", 1)
    monkeypatch.chdir(tmp_path)
    assert main(["plot", "runs"]) == 0
    out = capsys.readouterr().out.splitlines()
    path = tmp_path / "learning-curves-return_avg.png"
    assert out[-1] == f"wrote {path}"
    assert out[0] == "return_avg: ma-ccqr: 2 runs (seeds 0, 1), up to epoch 5"
    assert path.read_bytes().startswith(PNG_MAGIC)

    assert (
        main(
            [
                "plot",
                "runs/s0",
                "runs/s1/metrics.csv",
                "--metric",
                "return_avg",
                "--metric",
                "return_cvar",
                "--band",
                "range",
                "--out",
                "figs/c.pdf",
            ]
        )
        == 0
    )
    assert capsys.readouterr().out.splitlines()[-1] == "wrote figs/c.pdf"
    assert (tmp_path / "figs" / "c.pdf").read_bytes().startswith(b"%PDF")


def test_unknown_metric_lists_the_columns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = fake_run(tmp_path / "r", "ma-ccqr", 0)
    assert main(["plot", str(run), "--metric", "return_avgg", "--out", str(tmp_path / "x.png")]) == 2
    line = error_line(capsys)
    assert "--metric: 'return_avgg' is not a numeric column" in line
    assert "allowed: loss, td_loss, cql_loss, return_avg, return_cvar" in line and "epoch," not in line
    assert not (tmp_path / "x.png").exists()
    with pytest.raises(ConfigError, match="has no image suffix"):
        plot_learning_curves([run], out=tmp_path / "x.txt")


def test_missing_and_empty_runs_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "nothing").mkdir()
    assert main(["plot", str(tmp_path / "nothing")]) == 2
    assert "no metrics.csv found" in error_line(capsys)
    assert main(["plot", str(tmp_path / "absent")]) == 2
    assert "no such file or folder" in error_line(capsys)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "metrics.csv").write_text(",".join(METRICS_COLUMNS) + "\n")
    assert main(["plot", str(empty)]) == 2
    assert "an empty run (no finished epoch yet)" in error_line(capsys)
    with pytest.raises(CheckpointError, match="every run found is empty"):
        learning_curves([tmp_path])  # only the empty run is found under it
    sweep = fake_sweep(tmp_path / "sweep")  # its unfinished cell is skipped
    assert sum(g.n for g in learning_curves([sweep])["return_avg"]) == 5
    (sweep / "cells.csv").unlink()  # a sweep whose first run is still going: sweep.json, cells from the names
    (sweep / "sweep.json").write_text("{}")
    labels = {g.label: g.n for g in learning_curves([sweep])["return_avg"]}
    assert labels == {"ma-ccqr, risk_penalty=100": 2, "ma-ccqr, risk_penalty=300": 2, "online": 1}


def test_a_real_run_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from riskmarl.data import collect_dataset
    from riskmarl.envs import get_preset
    from riskmarl.training import train, train_config

    env = get_preset("paper-2uav").replace(episode_length=20)
    data = collect_dataset(
        env, tmp_path / "d.h5", behaviour="random", fraction=1.0, start=0.0, episodes=5, progress=False
    )
    for seed in (0, 1):
        config = train_config("ma-ciql", data, seed=seed, epochs=2, eval_episodes=2, tensorboard=False)
        train(config, tmp_path / "runs" / f"s{seed}", progress=False)
    assert main(["plot", str(tmp_path / "runs"), "--metric", "loss", "--out", str(tmp_path / "c.png")]) == 0
    assert capsys.readouterr().out.splitlines()[0] == "loss: ma-ciql: 2 runs (seeds 0, 1), up to epoch 2"
