"""The risk frontier (`riskmarl.experiments.frontier`, `riskmarl frontier`): rows, intervals, skips, files."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
import torch

import riskmarl.evaluate
from riskmarl.cli import main
from riskmarl.envs import get_preset
from riskmarl.errors import ConfigError
from riskmarl.experiments.frontier import (
    COLUMNS,
    FRONTIER_COLUMNS,
    FrontierRun,
    difference_of_means,
    paired_relative_change,
    plan,
    read_frontier_csv,
    run_frontier,
    summarise,
    write_frontier_csv,
)
from riskmarl.experiments.frontier_figure import frontier_figure
from riskmarl.io import file_sha256
from riskmarl.nets import NetSpec, make_net
from riskmarl.policy import load_policy, save_policy

ENV = get_preset("paper-2uav").replace(episode_length=5)
EPISODES = ["--episodes", "6", "--no-progress"]


@pytest.fixture(autouse=True)
def _one_thread():  # type: ignore[no-untyped-def]
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def save(path: Path, head: str, risk_level: float, meta: dict[str, object], seed: int) -> Path:
    torch.manual_seed(seed)
    spec = NetSpec(ENV.n_uavs, ENV.state_dim, ENV.n_actions, 4, (8,), head, embedding_dim=4)  # type: ignore[arg-type]
    path.parent.mkdir(parents=True, exist_ok=True)
    save_policy(path, make_net(spec), ENV, risk_level, meta)
    return path


@pytest.fixture
def runs(tmp_path: Path) -> dict[str, Path]:
    """Two implicit-head runs (a run folder and a policy file), a fixed head with xi = 1, a
    xi = 0.15 head without a seed in its metadata, and a second xi = 0.15 head for reference."""
    return {
        "iqn0": save(tmp_path / "iqn0" / "policy.pt", "implicit", 1.0, {"algo": "ma-ccqr-iqn", "seed": 0}, 0).parent,
        "iqn1": save(tmp_path / "iqn1.pt", "implicit", 1.0, {"algo": "ma-ccqr-iqn", "seed": 1}, 1),
        "ccqr": save(tmp_path / "ccqr.pt", "fixed", 1.0, {"algo": "ma-ccqr", "seed": 0}, 2),
        "cvar": save(tmp_path / "cvar.pt", "fixed", 0.15, {"algo": "ma-ccqr-cvar"}, 3),
        "ref": save(tmp_path / "ref.pt", "fixed", 0.15, {"algo": "ma-ccqr-cvar", "seed": 4}, 4),
    }


def frontier_run(path: Path, role: str = "frontier") -> FrontierRun:
    return FrontierRun(str(path), load_policy(path), role, file_sha256(path))  # type: ignore[arg-type]


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


def test_the_command_writes_one_row_per_run_and_measure(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    given = [str(runs[k]) for k in ("iqn0", "iqn1", "ccqr", "cvar")]
    args = ["frontier", *given, "--risk", "mean,cvar:0.1", "--reference", str(runs["ref"]), "--out", str(out)]
    assert main([*args, *EPISODES]) == 0
    captured = capsys.readouterr()
    header, rows = read_rows(out / "frontier.csv")
    assert tuple(header[: len(FRONTIER_COLUMNS)]) == FRONTIER_COLUMNS and tuple(header) == COLUMNS
    # 3 runs x 2 measures, the xi = 0.15 run on cvar:0.1 only (mean skipped), the reference on its own
    assert [(r["run"], r["risk"], r["role"]) for r in rows] == [
        (given[0], "mean", "frontier"),
        (given[0], "cvar:0.1", "frontier"),
        (given[1], "mean", "frontier"),
        (given[1], "cvar:0.1", "frontier"),
        (given[2], "mean", "frontier"),
        (given[2], "cvar:0.1", "frontier"),
        (given[3], "cvar:0.1", "frontier"),
        (str(runs["ref"]), "cvar:0.15", "reference"),
    ]
    assert [r["seed"] for r in rows] == ["0", "0", "1", "1", "0", "0", "", "4"]
    assert {r["head"] for r in rows[:4]} == {"implicit"} and rows[4]["head"] == "fixed"
    assert {r["episodes"] for r in rows} == {"6"} and {r["test_seed"] for r in rows} == {"1000000000"}
    warnings = captured.err.strip().splitlines()
    assert len(warnings) == 1 and warnings[0].startswith("riskmarl: warning: ")
    assert "cvar.pt (ma-ccqr-cvar, fixed head, risk_level 0.15) cannot act on mean: skipped" in warnings[0]
    # the printed table: per group and measure, the references last
    assert "| MA-CCQR-IQN | cvar:0.1 | 2 |" in captured.out
    assert "| MA-CCQR-CVaR (reference) | cvar:0.15 | 1 |" in captured.out
    for suffix, magic in ((".png", b"\x89PNG"), (".pdf", b"%PDF")):
        data = (out / f"frontier{suffix}").read_bytes()
        assert data.startswith(magic) and len(data) > 1000
    # a row is what `riskmarl evaluate --risk` measures on the same episodes
    assert main(["evaluate", given[1], "--risk", "cvar:0.1", "--episodes", "6", "--json"]) == 0
    single = json.loads(capsys.readouterr().out)
    for key in ("return_avg", "return_cvar", "violations_pct", "mean_aoi", "sum_power_w", "return_cvar_05"):
        assert float(rows[3][key]) == single[key]
    # an existing folder is fine: the files are replaced
    assert main([*args, "--risk", "cvar:0.1", *EPISODES]) == 0
    assert len(read_rows(out / "frontier.csv")[1]) == 5
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporaries left


def test_bootstrap_intervals_over_runs_by_hand() -> None:
    rows = [
        {"run": "a", "role": "frontier", "algo": "x", "risk": "mean", "violations_pct": 0.0, "return_avg": -2.0},
        {"run": "b", "role": "frontier", "algo": "x", "risk": "mean", "violations_pct": 10.0, "return_avg": -2.0},
        {"run": "c", "role": "frontier", "algo": "y", "risk": "mean", "violations_pct": 4.0, "return_avg": -1.0},
    ]
    x, y = summarise(rows)
    # Two runs: the bootstrap means are 0, 5, 10 with probabilities 1/4, 1/2, 1/4, so the 2.5 % and
    # 97.5 % quantiles of 10,000 of them are the two values themselves.
    assert (x["n"], x["violations_pct_mean"], x["violations_pct_ci_low"], x["violations_pct_ci_high"]) == (2, 5, 0, 10)
    assert x["return_avg_ci_low"] == x["return_avg_ci_high"] == -2.0  # equal values: no width
    assert y["n"] == 1 and math.isnan(y["violations_pct_ci_low"])  # one run: no interval

    est = paired_relative_change([1.0, 1.0], [2.0, 2.0])
    assert (est.mean, est.low, est.high, est.n) == (-0.5, -0.5, -0.5, 2)
    # pairs resampled together: the resampled x-means are 0, 1, 2 and the y-mean stays 2
    est = paired_relative_change([0.0, 2.0], [2.0, 2.0])
    assert (est.mean, est.low, est.high) == (-0.5, -1.0, 0.0)
    # returns are negative: the change is relative to |baseline|
    assert paired_relative_change([-1.1], [-1.0]).mean == pytest.approx(-0.1)
    assert math.isnan(paired_relative_change([1.0], [1.0]).low)
    assert math.isnan(paired_relative_change([1.0, 2.0], [0.0, 0.0]).mean)  # no baseline to be relative to
    est = difference_of_means([0.0, 2.0], [1.0, 1.0])
    assert (est.mean, est.low, est.high, est.n) == (0.0, -1.0, 1.0, 2)
    with pytest.raises(ValueError, match="paired"):
        paired_relative_change([1.0, 2.0], [1.0])


def test_the_figure_connects_a_groups_measures_in_the_order_given() -> None:
    rows: list[dict[str, object]] = []
    for run, shift in (("a", 0.0), ("b", 2.0)):  # run b has 2 points more violations than run a
        for risk, violations, ret in (("mean", 10.0, -1.0), ("cvar:0.1", 4.0, -1.2), ("cvar:0.5", 7.0, -1.1)):
            rows.append(
                {"run": run, "role": "frontier", "algo": "ma-ccqr-iqn", "risk": risk,
                 "violations_pct": violations + shift, "return_avg": ret, "return_cvar": ret - 1}
            )
    rows.append(
        {"run": "r", "role": "reference", "algo": "ma-ccqr-cvar", "risk": "cvar:0.15", "violations_pct": 5.0,
         "return_avg": -1.3, "return_cvar": -2.0}
    )
    fig = frontier_figure(summarise(rows), ["mean", "cvar:0.5", "cvar:0.1"])
    left, right = fig.axes
    (line,) = [ln for ln in left.lines if len(ln.get_xdata()) == 3]  # type: ignore[arg-type]
    assert list(line.get_xdata()) == [11.0, 8.0, 5.0]  # group means, in the order of the measures
    assert list(line.get_ydata()) == [-1.0, -1.1, -1.2]
    (line,) = [ln for ln in right.lines if len(ln.get_xdata()) == 3]  # type: ignore[arg-type]
    assert list(line.get_ydata()) == [-2.0, -2.1, -2.2]
    labels = [t.get_text() for t in left.texts]
    assert labels == ["mean", "cvar:0.5", "cvar:0.1"]
    legend = [t.get_text() for t in left.get_legend().get_texts()]
    assert legend == ["MA-CCQR-IQN (n = 2)", "MA-CCQR-CVaR on its own cvar:0.15 (reference, n = 1)"]


def test_skips_warn_and_a_measure_no_run_can_represent_is_an_error(runs: dict[str, Path]) -> None:
    iqn, cvar, ref = frontier_run(runs["iqn1"]), frontier_run(runs["cvar"]), frontier_run(runs["ref"], "reference")
    warned: list[str] = []
    tasks = plan([cvar, iqn, ref], ["mean", "cvar:0.05"], warned.append)
    assert [(t.run.label, t.measure.spec) for t in tasks] == [
        (cvar.label, "cvar:0.05"),
        (iqn.label, "mean"),
        (iqn.label, "cvar:0.05"),
        (ref.label, "cvar:0.15"),
    ]
    assert len(warned) == 1 and "cannot act on mean" in warned[0] and "risk_level 0.15" in warned[0]
    # the reference does not count: no frontier run can act on mean
    with pytest.raises(ConfigError, match=r"--risk: mean cannot be represented by any of the 1 runs \(first: mean"):
        plan([cvar, ref], ["cvar:0.1", "mean"], warned.append)
    with pytest.raises(ConfigError, match="listed twice"):
        plan([iqn, iqn], ["mean"])


def test_cached_rows_are_reused_only_for_the_same_policy_file(
    runs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    a, b = frontier_run(runs["iqn0"] / "policy.pt"), frontier_run(runs["ccqr"])
    first = run_frontier([a, b], ["mean", "wang:-0.75"], episodes=6, warn=None)
    write_frontier_csv(tmp_path / "frontier.csv", first)
    cached = read_frontier_csv(tmp_path / "frontier.csv")
    assert cached == first  # exact floats survive the CSV

    calls: list[str] = []
    rollout = riskmarl.evaluate.rollout

    def counting(act, env, episodes, seed):  # type: ignore[no-untyped-def]
        calls.append(act.risk)
        return rollout(act, env, episodes=episodes, seed=seed)

    monkeypatch.setattr(riskmarl.evaluate, "rollout", counting)
    assert run_frontier([a, b], ["mean", "wang:-0.75"], episodes=6, warn=None, cached=cached) == first
    assert calls == []
    # another policy file (same label), other episodes, a new measure: computed again
    save(runs["iqn0"] / "policy.pt", "implicit", 1.0, {"algo": "ma-ccqr-iqn", "seed": 0}, 99)
    a2 = frontier_run(runs["iqn0"] / "policy.pt")
    again = run_frontier([a2, b], ["mean", "wang:-0.75", "cvar:0.5"], episodes=6, warn=None, cached=cached)
    assert calls == ["mean", "wang:-0.75", "cvar:0.5", "cvar:0.5"]
    assert again[3:5] == first[2:4] and again[0]["policy_sha256"] != first[0]["policy_sha256"]
    run_frontier([b], ["mean"], episodes=7, warn=None, cached=cached)
    assert calls[-1] == "mean"
    assert read_frontier_csv(tmp_path / "missing.csv") == []


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--risk", ""], "--risk: '' is empty"),
        (["--risk", "mean,mean"], "--risk: mean is listed twice"),
        (["--risk", "cvar:2"], "risk: 'cvar:2' is out of range"),
        (["--risk", "bogus"], "unknown measure 'bogus'"),
        (["--episodes", "0"], "--episodes: 0 is out of range"),
        (["--episodes", "10000000"], "--episodes: 10000000 test episodes need about"),
        (["--seed", "-1"], "--seed"),
    ],
)
def test_bad_input_is_one_line(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    assert main(["frontier", str(runs["iqn1"]), "--out", str(tmp_path / "o"), "--no-progress", *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: ") and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "o").exists()


def test_bad_runs_and_folders(runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def error(*args: str) -> str:
        assert main(["frontier", *args, "--no-progress", "--episodes", "2"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1
        return err

    assert "no such file or folder" in error(str(tmp_path / "missing"), "--out", str(tmp_path / "o"))
    assert "listed twice" in error(str(runs["iqn1"]), "--reference", str(runs["iqn1"]), "--out", str(tmp_path / "o"))
    assert "--risk: mean cannot be represented" in error(str(runs["cvar"]), "--risk", "mean", "--out", str(tmp_path))
    (tmp_path / "file").write_text("x")
    assert "--out: " in error(str(runs["iqn1"]), "--out", str(tmp_path / "file"))


def test_help_explains_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["frontier", "--help"])
    text = capsys.readouterr().out
    for needle in ("--reference", "--risk", "--episodes", "--seed", "--out", "--no-progress", "frontier.csv",
                   "frontier.png", "implicit quantile head", "cvar:A with A <= xi", "bootstrap", "skipped"):
        assert needle in text, needle


def _rows_without_violations() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for run in ("a", "b"):
        for risk, ret in (("mean", -60.0), ("cvar:0.5", -62.0)):
            rows.append(
                {"run": run, "role": "frontier", "algo": "ma-ccqr", "risk": risk, "violations_pct": math.nan,
                 "return_avg": ret, "return_cvar": ret - 30}
            )
    rows.append({"run": "r", "role": "reference", "algo": "ma-bc", "risk": "mean", "return_avg": -65.0,
                 "return_cvar": -90.0})  # violations left out, as an env without them reports
    return rows


def test_without_violations_the_figure_shows_the_returns_against_the_measure() -> None:
    from riskmarl.envs.meta import EnvMeta
    from riskmarl.experiments.frontier_figure import frontier_json, has_violations

    meta = EnvMeta(kind="pettingzoo", name="spread", agents=("agent_0", "agent_1"))
    summary = summarise(_rows_without_violations())
    assert not has_violations(summary)
    fig = frontier_figure(summary, ["mean", "cvar:0.5"], meta=meta)
    left, right = fig.axes
    for ax, expected in ((left, [-60.0, -62.0]), (right, [-90.0, -92.0])):
        (line,) = [ln for ln in ax.lines if len(ln.get_xdata()) == 2]  # type: ignore[arg-type]
        assert list(line.get_xdata()) == [0.0, 1.0] and list(line.get_ydata()) == expected
        assert [t.get_text() for t in ax.get_xticklabels()] == ["mean", "cvar:0.5"]
        labels = " ".join([ax.get_xlabel(), ax.get_ylabel(), ax.get_title()])
        assert "/ 1000" not in labels and "UAV" not in labels and "risk region" not in labels
    assert left.get_ylabel() == "average return" and "risk measure" in left.get_xlabel()
    # the UAV world keeps its units and its violation axis
    uav = frontier_figure(summarise([{**r, "violations_pct": 3.0} for r in _rows_without_violations()]), ["mean"])
    assert uav.axes[0].get_ylabel() == "average return / 1000" and "risk region" in uav.axes[0].get_xlabel()
    # strict JSON: the missing violations are left out, not NaN
    text = json.dumps(frontier_json(_rows_without_violations()), allow_nan=False)
    assert "violations_pct" not in text and "NaN" not in text
