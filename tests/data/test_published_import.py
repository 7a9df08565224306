"""``riskmarl dataset import --format published-csv``: the published code's CSV datasets, every row
checked against the model, the infos and risk events inferred, the provenance recorded, and every
refusal naming the row.

The CSVs are written here from riskmarl's own environment in the published layout (the README of
``shared/data``): a pandas header ``,0,1,...,31``, then the row index, the state, the actions as
floats, the reward as Python's ``repr`` of a float64, the next state (the true final state at an
episode end) and ``done``. Only the last test reads the real published file, and skips without it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data import import_published_csv, load_dataset, save_dataset
from riskmarl.data.published import PUBLISHED_CODE, REWARD_RTOL, published_columns
from riskmarl.envs import EnvConfig, VectorUAVEnv, resolve
from riskmarl.envs.dynamics import UAVTables, transition
from riskmarl.errors import DatasetError

REAL_FILE = Path(__file__).resolve().parents[3] / "shared" / "data" / "published-code-2uav-16pct-p300.csv"

#: A small world that sees risk events often: 10-step episodes, p_risk 0.5, P_risk 300.
OVERRIDES = {"risk_penalty": 300.0, "p_risk": 0.5, "episode_length": 10}
FIRST_INDEX = 1500  # as if the slice started at row 1500 of the run


@dataclass
class Published:
    """A CSV in the published layout, and what the environment said while writing it."""

    env: EnvConfig
    cells: list[list[str]]  # the data lines, cells as written
    obs: np.ndarray  # [T, S]
    actions: np.ndarray  # [T, I]
    rewards: np.ndarray  # [T] float64
    next_obs: np.ndarray  # [T, S]
    done: np.ndarray  # [T] bool
    info: dict[str, np.ndarray]  # the environment's infos, [T, ...]

    def write(self, path: Path, cells: list[list[str]] | None = None) -> Path:
        rows = self.cells if cells is None else cells
        n = 2 * self.env.state_dim + self.env.n_uavs + 2
        lines = [",".join(["", *map(str, range(n))]), *(",".join(r) for r in rows)]
        path.write_text("\n".join(lines) + "\n")
        return path

    def copy_cells(self) -> list[list[str]]:
        return [list(r) for r in self.cells]


def published(env: EnvConfig, episodes: int, seed: int) -> Published:
    """Random joint actions for ``episodes`` episodes, logged in the published code's format."""
    venv = VectorUAVEnv(env, num_envs=1)
    rng = np.random.default_rng(seed)
    obs, _ = venv.reset(seed=seed)
    log: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "actions", "rewards", "next_obs", "done")}
    info_log: dict[str, list[np.ndarray]] = {}
    for _ in range(episodes * env.episode_length):
        actions = rng.integers(0, env.n_actions, (1, env.n_uavs))
        next_obs, reward, term, trunc, info = venv.step(actions)
        for key, value in (("obs", obs), ("actions", actions), ("rewards", reward), ("done", term | trunc)):
            log[key].append(value[0])
        log["next_obs"].append(info["final_obs"][0])
        for key in ("in_risk_region", "risk_event", "mean_aoi", "sum_power", "sum_power_w", "penalty", "test_reward"):
            info_log.setdefault(key, []).append(np.asarray(info[key])[0])
        obs = next_obs
    arrays = {k: np.array(v) for k, v in log.items()}
    cells = [
        [
            str(FIRST_INDEX + t),
            *(repr(float(x)) for x in arrays["obs"][t]),
            *(repr(float(a)) for a in arrays["actions"][t]),
            repr(float(arrays["rewards"][t])),
            *(repr(float(x)) for x in arrays["next_obs"][t]),
            repr(float(arrays["done"][t])),
        ]
        for t in range(len(arrays["rewards"]))
    ]
    return Published(
        env,
        cells,
        arrays["obs"],
        arrays["actions"],
        arrays["rewards"].astype(np.float64),
        arrays["next_obs"],
        arrays["done"].astype(bool),
        {k: np.array(v) for k, v in info_log.items()},
    )


@pytest.fixture(scope="module")
def pub() -> Published:
    data = published(resolve("paper-2uav", **OVERRIDES), episodes=6, seed=3)
    events = data.info["risk_event"].sum(axis=1)
    # the fixture must exercise the inference: risk events, and rows with a UAV in the region but no event
    assert events.sum() >= 3 and (data.info["in_risk_region"].any(axis=1) & (events == 0)).any()
    return data


def _import(path: Path, scenario: str = "paper-2uav", **overrides: object) -> object:
    return import_published_csv(path, scenario, **{**OVERRIDES, **overrides})


def _refused(path: Path, **overrides: object) -> str:
    with pytest.raises(DatasetError) as info:
        _import(path, **overrides)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    return message


# ---------------------------------------------------------------------------------------- contents
def test_imported_arrays_and_infos_match_the_environment(pub: Published, tmp_path: Path) -> None:
    ds = import_published_csv(pub.write(tmp_path / "pub.csv"), "paper-2uav", **OVERRIDES)
    t = len(pub.rewards)
    assert ds.n_transitions == t and ds.env_config == pub.env
    np.testing.assert_array_equal(ds.observations, pub.obs)
    np.testing.assert_array_equal(ds.actions, pub.actions)
    np.testing.assert_array_equal(ds.next_observations, pub.next_obs)
    np.testing.assert_array_equal(ds.rewards, pub.rewards.astype(np.float32))
    np.testing.assert_array_equal(ds.terminals, pub.done)
    assert not ds.truncations.any() and ds.terminals.sum() == 6
    assert [(a, b, c) for a, b, c in ds.episodes()] == [(10 * e, 10 * e + 10, True) for e in range(6)]
    truncated = import_published_csv(tmp_path / "pub.csv", "paper-2uav", **OVERRIDES, time_limit_is_terminal=False)
    np.testing.assert_array_equal(truncated.truncations, pub.done)
    assert not truncated.terminals.any()
    np.testing.assert_array_equal(ds.infos["in_risk_region"], pub.info["in_risk_region"])
    for name in ("mean_aoi", "sum_power", "sum_power_w", "penalty", "test_reward"):
        np.testing.assert_allclose(ds.infos[name], pub.info[name], rtol=1e-6, err_msg=name)
    # the inferred penalties are the environment's, event for event
    np.testing.assert_array_equal(ds.infos["penalty"], 300.0 * pub.info["risk_event"].sum(axis=1))
    np.testing.assert_array_equal(ds.infos["risk_event"].sum(axis=1), pub.info["risk_event"].sum(axis=1))
    assert not (ds.infos["risk_event"] & ~ds.infos["in_risk_region"]).any()
    # only the count is known: the flags go to the first UAVs (in UAV order) in the region
    in_risk, count = ds.infos["in_risk_region"], ds.infos["risk_event"].sum(axis=1)
    np.testing.assert_array_equal(ds.infos["risk_event"], in_risk & (np.cumsum(in_risk, axis=1) <= count[:, None]))


def test_the_importer_and_the_environment_give_the_same_rewards(pub: Published, tmp_path: Path) -> None:
    """Both step with riskmarl.envs.dynamics.transition: on rows the environment wrote, the importer's
    model reward (with the inferred risk events) is the logged reward bit for bit, and so are the infos
    that depend only on the number of events; the function on the rows, with the environment's own
    events, gives the environment's rewards."""
    ds = import_published_csv(pub.write(tmp_path / "pub.csv"), "paper-2uav", **OVERRIDES)
    assert ds.metadata["source"]["max_reward_residual"] == 0.0
    for name in ("mean_aoi", "sum_power", "sum_power_w", "penalty", "test_reward"):
        np.testing.assert_array_equal(ds.infos[name], pub.info[name].astype(np.float32), err_msg=name)
    i, t = pub.env.n_uavs, len(pub.rewards)
    pos = pub.obs[:, : 2 * i].astype(np.int64).reshape(t, i, 2)
    aoi = np.concatenate([pub.obs[:, 2 * i :].astype(np.int64), np.ones((t, 1), np.int64)], axis=1)
    step = transition(UAVTables.from_config(pub.env), pos, aoi, pub.actions, risk_event=pub.info["risk_event"])
    np.testing.assert_array_equal(step.reward, pub.rewards)
    np.testing.assert_array_equal(step.test_reward, pub.info["test_reward"])
    np.testing.assert_array_equal(step.pos.reshape(t, -1), pub.next_obs[:, : 2 * i])


def test_hand_computed_rows_of_the_published_file(tmp_path: Path) -> None:
    """Rows 15000 .. 15002 of the real file, checked against numbers worked out by hand."""
    text = (
        ",0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23,24,25,26,27,28,29,30,31\n"
        "15000,9.0,2.0,7.0,4.0,1.0,1.0,1.0,1.0,1.0,1.0,1.0,1.0,1.0,1.0,22.0,22.0,-4.38,"
        "7.0,2.0,5.0,4.0,2.0,2.0,2.0,2.0,1.0,2.0,2.0,2.0,2.0,2.0,0.0\n"
        "15001,7.0,2.0,5.0,4.0,2.0,2.0,2.0,2.0,1.0,2.0,2.0,2.0,2.0,2.0,22.0,39.0,-5.234999999999999,"
        "5.0,2.0,5.0,2.0,3.0,3.0,3.0,3.0,1.0,3.0,3.0,1.0,3.0,3.0,0.0\n"
        "15002,5.0,2.0,5.0,2.0,3.0,3.0,3.0,3.0,1.0,3.0,3.0,1.0,3.0,3.0,10.0,7.0,-309.82,"
        "5.0,2.0,3.0,2.0,4.0,1.0,1.0,4.0,2.0,4.0,4.0,2.0,4.0,4.0,0.0\n"
    )
    path = tmp_path / "three.csv"
    path.write_text(text)
    ds = import_published_csv(path, "paper-2uav", risk_penalty=300.0)
    # row 15000: both UAVs serve device 4 at (7, 5) moving -x: from (7, 2) d^2 = 9, from (5, 4) d^2 = 5;
    # P = 31 * 1e-12 * (100^2 + 100^2 d^2) / 1e-3 = 3.1e-3 W and 1.86e-3 W; AoI 2 except device 5: 1.9.
    assert ds.infos["sum_power_w"][0] == pytest.approx(4.96e-3)
    assert ds.infos["sum_power"][0] == pytest.approx(2.48)
    assert ds.infos["mean_aoi"][0] == pytest.approx(1.9)
    assert ds.infos["test_reward"][0] == pytest.approx(-1.9 - 2.48 / 2)
    # UAV 2's new cell (5, 4) is in the risk region, but the reward holds no penalty: no event drawn
    assert ds.infos["in_risk_region"][0].tolist() == [False, True]
    assert ds.infos["penalty"][0] == 0 and not ds.infos["risk_event"][0].any()
    # row 15002: UAV 1 hovers at (5, 2) serving device 2 at (6, 7) (d^2 = 26, 8.37e-3 W), UAV 2 moves -x to
    # (3, 2) serving device 1 at (7, 2) (d^2 = 16, 5.27e-3 W); both in the risk region; mean AoI 3.0:
    # -3 - 6.82 = -9.82, so the reward -309.82 holds one risk event of 300, given to UAV 1.
    assert ds.infos["sum_power"][2] == pytest.approx(6.82)
    assert ds.infos["in_risk_region"][2].tolist() == [True, True]
    assert ds.infos["risk_event"][2].tolist() == [True, False]
    assert ds.infos["penalty"][2] == 300.0
    assert ds.infos["test_reward"][2] == pytest.approx(-3.0 - (6.82 + 300.0) / 2)
    assert ds.metadata["source"]["inferred"]["risk_events"] == 1
    assert ds.metadata["slice"] == {
        "first_row": 15000,
        "n_rows": 3,
        "first_row_starts_episode": False,  # no episode end in three rows: not known to start one
        "rows": "the CSV's row index (rows of the published run's experience)",
    }


def test_metadata_records_the_provenance(pub: Published, tmp_path: Path) -> None:
    path = pub.write(tmp_path / "runs.csv")
    ds = import_published_csv(path, "paper-2uav", **OVERRIDES)
    src = ds.metadata["source"]
    assert src["format"] == "published-csv" and src["code"] == PUBLISHED_CODE
    assert "Eslam211/Conservative-and-Distributional-MARL" in src["code"]
    assert src["file"] == "runs.csv" and src["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert src["bytes"] == path.stat().st_size
    assert src["rows"] == 60 and src["index"] == [FIRST_INDEX, FIRST_INDEX + 59] and src["episode_ends"] == 6
    assert src["scenario"] == "paper-2uav"
    assert src["overrides"] == {"episode_length": 10, "p_risk": 0.5, "risk_penalty": 300.0}
    assert src["inferred"]["risk_events"] == int(pub.info["risk_event"].sum())
    assert src["inferred"]["rows_with_risk_events"] == int(pub.info["risk_event"].any(axis=1).sum())
    assert "first k UAVs" in src["inferred"]["risk_event"]
    assert src["max_reward_residual"] < 1e-9
    assert ds.metadata["behaviour"]["name"] == "published-code" and ds.metadata["seed"] is None
    assert ds.metadata["slice"]["first_row"] == FIRST_INDEX and ds.metadata["slice"]["first_row_starts_episode"]
    assert ds.metadata["env_config"] == pub.env.to_dict()
    # saved and loaded, it is an ordinary checked dataset of that scenario
    out = save_dataset(ds, tmp_path / "runs.h5")
    again = load_dataset(out, expected_env=pub.env)
    assert again.metadata["source"] == src
    np.testing.assert_array_equal(again.infos["risk_event"], ds.infos["risk_event"])


def test_a_slice_that_starts_and_ends_mid_episode(pub: Published, tmp_path: Path) -> None:
    ds = import_published_csv(pub.write(tmp_path / "mid.csv", pub.cells[3:-2]), "paper-2uav", **OVERRIDES)
    assert ds.n_transitions == 55 and ds.metadata["slice"]["first_row"] == FIRST_INDEX + 3
    assert not ds.metadata["slice"]["first_row_starts_episode"]
    complete = [e for e in ds.episodes() if e[2]]
    assert len(complete) == 4 and len(ds.episodes()) == 6  # rows 0-6 and the last 8 rows are partial


def test_reward_tolerance(pub: Published, tmp_path: Path) -> None:
    """Rewards that went through float32 or 7 significant digits pass; a change of 1e-3 does not."""
    for write in (lambda r: repr(float(np.float32(r))), lambda r: f"{r:.7g}"):
        cells = pub.copy_cells()
        for row, r in zip(cells, pub.rewards, strict=True):
            row[17] = write(r)
        import_published_csv(pub.write(tmp_path / "rounded.csv", cells), "paper-2uav", **OVERRIDES)
    cells = pub.copy_cells()
    r = pub.rewards[4]
    assert REWARD_RTOL * max(1.0, abs(r)) < 1e-3
    cells[4][17] = repr(r + 1e-3)
    assert f"row {FIRST_INDEX + 4} (line 6): reward (column 16)" in _refused(pub.write(tmp_path / "off.csv", cells))


# ---------------------------------------------------------------------------------------- refusals
def _row_with(pub: Published, condition: Callable[[int], bool], start: int = 1) -> int:
    return next(t for t in range(start, len(pub.rewards)) if condition(t))


def _set(col: int, value: Callable[[str], str], row: Callable[[Published], int]) -> Callable[..., tuple[list, int]]:
    def edit(pub: Published) -> tuple[list[list[str]], int]:
        cells, t = pub.copy_cells(), row(pub)
        cells[t][col] = value(cells[t][col])
        return cells, t

    return edit


MID = 12  # a row in the middle of the second episode
S = 14
REFUSALS: dict[str, tuple[Callable[[Published], tuple[list[list[str]], int]], list[str]]] = {
    "tampered reward": (_set(17, lambda c: repr(float(c) + 0.5), lambda p: MID), ["reward (column 16)", "expected"]),
    "a risk penalty where no UAV is in the region": (
        _set(
            17,
            lambda c: repr(float(c) - 300.0),
            lambda p: _row_with(p, lambda t: not p.info["in_risk_region"][t].any()),
        ),
        ["reward (column 16)", "integer k = 0", "= 1 P_risk"],
    ),
    "more risk events than UAVs in the region": (
        _set(
            17,
            lambda c: repr(float(c) - 600.0),
            lambda p: _row_with(
                p, lambda t: p.info["in_risk_region"][t].sum() == 1 and not p.info["risk_event"][t].any()
            ),
        ),
        ["reward (column 16)", "k in [0, 1]", "is P_risk (--risk-penalty) right?"],
    ),
    "tampered next position": (
        _set(1 + S + 2 + 1, lambda c: repr((float(c) + 1) % 10), lambda p: MID),
        ["next state x1 (column 17)", "x of UAV 1: from ("],
    ),
    "tampered next AoI": (
        _set(1 + S + 2 + 1 + 4 + 2, lambda c: repr(float(c) + 1), lambda p: MID),
        ["next state A3 (column 23)", "device 3"],
    ),
    "a non-numeric cell": (
        _set(4, lambda c: "abc", lambda p: MID),
        ["state y2 (column 3)", "a finite number", "'abc'"],
    ),
    "a NaN cell": (_set(9, lambda c: "nan", lambda p: MID), ["state A5 (column 8)", "'nan'"]),
    "a number that overflows": (_set(17, lambda c: "-1e999", lambda p: MID), ["reward (column 16)", "found -inf"]),
    "a number with an underscore": (_set(17, lambda c: "1_0", lambda p: MID), ["reward (column 16)", "'1_0'"]),
    "an action out of range": (
        _set(15, lambda c: "55.0", lambda p: MID),
        ["action of UAV 1 (column 14)", "an integer action in [0, 55)", "found 55"],
    ),
    "a fractional action": (_set(16, lambda c: "3.5", lambda p: MID), ["action of UAV 2 (column 15)", "found 3.5"]),
    "a state off the grid": (_set(1, lambda c: "10.0", lambda p: MID), ["state x1 (column 0)", "[0, 9]", "found 10"]),
    "an AoI above A_max": (_set(5, lambda c: "101.0", lambda p: MID), ["state A1 (column 4)", "[1, 100]"]),
    "done neither 0 nor 1": (_set(32, lambda c: "2.0", lambda p: MID), ["done (column 31)", "0 or 1"]),
    "an index that skips": (_set(0, lambda c: str(int(c) + 1), lambda p: MID), ["index", f"{FIRST_INDEX + MID}"]),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_refusals_name_the_row(case: str, pub: Published, tmp_path: Path) -> None:
    edit, words = REFUSALS[case]
    cells, t = edit(pub)
    message = _refused(pub.write(tmp_path / "bad.csv", cells))
    index = int(cells[t][0]) if cells[t][0].isdigit() else FIRST_INDEX + t
    assert f": row {index} (line {t + 2}): " in message, message
    for word in words:
        assert word in message, (word, message)


def test_bad_column_count_names_the_row(pub: Published, tmp_path: Path) -> None:
    cells = pub.copy_cells()
    del cells[5][-1]
    message = _refused(pub.write(tmp_path / "short.csv", cells))
    assert f"row {FIRST_INDEX + 5} (line 7): columns: expected 33 columns" in message and "found 32 columns" in message
    cells = pub.copy_cells()
    cells[8].append("1.0")
    assert f"row {FIRST_INDEX + 8} (line 10): columns" in _refused(pub.write(tmp_path / "long.csv", cells))


def test_states_of_another_scenario_are_refused(pub: Published, tmp_path: Path) -> None:
    path = pub.write(tmp_path / "two.csv")
    message = _refused(path, n_uavs=3)  # 2-UAV rows read as a 3-UAV scenario
    assert "line 1: header: expected 38 columns" in message and "I = 3, M = 10" in message
    with pytest.raises(DatasetError, match="line 1: header: expected 48 columns"):
        import_published_csv(path, "paper-3uav")


def test_a_wrong_risk_penalty_is_refused_at_the_first_risk_event(pub: Published, tmp_path: Path) -> None:
    first = int(np.flatnonzero(pub.info["risk_event"].any(axis=1))[0])
    message = _refused(pub.write(tmp_path / "p.csv"), risk_penalty=100.0)
    assert f"row {FIRST_INDEX + first} (line {first + 2}): reward" in message
    assert "= 3 P_risk" in message or "= 6 P_risk" in message
    # p_risk = 0: no row may hold a risk event
    message = _refused(pub.write(tmp_path / "p.csv"), p_risk=0.0)
    assert f"row {FIRST_INDEX + first} (line {first + 2}): reward" in message and "integer k = 0" in message


def test_inconsistent_done_flags(pub: Published, tmp_path: Path) -> None:
    # an episode end without done: the next state is not the next row's state
    cells = pub.copy_cells()
    cells[9][32] = "0.0"
    message = _refused(pub.write(tmp_path / "no-end.csv", cells))
    assert f"row {FIRST_INDEX + 9} (line 11): next state: expected the state of row {FIRST_INDEX + 10}" in message
    assert "done is 0" in message
    # done in the middle of an episode: the episode is too short
    cells = pub.copy_cells()
    cells[14][32] = "1.0"
    message = _refused(pub.write(tmp_path / "early.csv", cells))
    assert f"row {FIRST_INDEX + 14} (line 16): done (column 31): expected 0 (step 5 of the 10 steps" in message
    assert f"episode that starts at row {FIRST_INDEX + 10}), found 1" in message
    # after done, a row from the middle of an episode: not a start state
    cells = pub.copy_cells()[:10] + pub.copy_cells()[13:30]
    for t, row in enumerate(cells):
        row[0] = str(FIRST_INDEX + t)
    message = _refused(pub.write(tmp_path / "spliced.csv", cells))
    assert (
        f"row {FIRST_INDEX + 10} (line 12): state: expected the first state of an episode after done at row" in message
    )
    assert "every AoI 1, no UAV in the risk region" in message
    # an episode of the wrong length (a scenario with longer episodes)
    message = _refused(pub.write(tmp_path / "len.csv"), episode_length=12)
    assert "done (column 31): expected 0 (step 10 of the 12 steps" in message
    # the trailing rows run past the episode length without done
    cells = pub.copy_cells()[:20]
    cells[19][32] = "0.0"
    message = _refused(pub.write(tmp_path / "tail.csv", cells), episode_length=10)
    assert f"row {FIRST_INDEX + 19} (line 21): done (column 31): expected 1 (the last of the 10 steps" in message


def test_header_and_file_refusals(pub: Published, tmp_path: Path) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert "line 1: header" in _refused(empty) and "an empty file" in _refused(empty)
    header_only = pub.write(tmp_path / "header.csv", [])
    assert "rows: expected at least one row after the header, found none" in _refused(header_only)
    no_header = tmp_path / "no-header.csv"
    no_header.write_text("\n".join(",".join(r) for r in pub.cells) + "\n")
    assert "line 1: header: expected the published code's header ',0,1,...,31'" in _refused(no_header)
    binary = tmp_path / "binary.csv"
    binary.write_bytes(pub.write(tmp_path / "ok.csv").read_bytes()[:200] + b"\xff\xfe\x00")
    assert "a readable UTF-8 CSV file" in _refused(binary)
    assert "no such file" in _refused(tmp_path / "missing.csv")


def test_published_columns_follow_the_readme() -> None:
    names = published_columns(resolve("paper-2uav"))
    assert len(names) == 32
    assert names[:4] == ["state x1", "state y1", "state x2", "state y2"] and names[13] == "state A10"
    assert names[14:17] == ["action of UAV 1", "action of UAV 2", "reward"]
    assert names[17] == "next state x1" and names[-1] == "done"


# ---------------------------------------------------------------------------------------- the CLI
def test_cli_import_info_check(pub: Published, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = pub.write(tmp_path / "pub.csv")
    out = tmp_path / "pub.h5"
    flags = ["--risk-penalty", "300", "--p-risk", "0.5", "--episode-length", "10"]
    args = ["dataset", "import", "--format", "published-csv", str(csv_path), "--scenario", "paper-2uav", *flags]
    assert main([*args, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"wrote {out}" in text and "source          published-csv file pub.csv, 60 rows" in text
    assert f"imported 60 rows (CSV rows {FIRST_INDEX} .. {FIRST_INDEX + 59})" in text
    assert "(--episode-length 10 --p-risk 0.5 --risk-penalty 300)" in text
    assert main(["dataset", "check", str(out), "--scenario", "paper-2uav", *flags]) == 0
    assert capsys.readouterr().out.startswith(f"OK: {out}: 60 transitions")
    assert main(["dataset", "info", str(out), "--json"]) == 0
    card = json.loads(capsys.readouterr().out)
    assert card["source"]["format"] == "published-csv" and card["episodes"] == {"complete": 6, "partial": 0}
    assert card["behaviour"]["name"] == "published-code"
    # an existing --out is refused, then replaced with --overwrite
    assert main([*args, "--out", str(out)]) == 2
    assert "exists" in error_line(capsys)
    assert main([*args, "--out", str(out), "--overwrite"]) == 0
    capsys.readouterr()
    # a bad row: one line, exit status 2, nothing written
    cells = pub.copy_cells()
    cells[MID][17] = repr(float(cells[MID][17]) + 0.5)
    bad = pub.write(tmp_path / "bad.csv", cells)
    new = tmp_path / "new.h5"
    args[4] = str(bad)
    assert main([*args, "--out", str(new)]) == 2
    assert f"row {FIRST_INDEX + MID} (line {MID + 2}): reward" in error_line(capsys)
    assert not new.exists()
    with pytest.raises(SystemExit):  # argparse: --format is required
        main(["dataset", "import", str(csv_path), "--scenario", "paper-2uav", "--out", str(new)])
    assert "--format" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------- the real file
@pytest.mark.skipif(not REAL_FILE.is_file(), reason="the published dataset (shared/data) is not in this checkout")
def test_the_published_file_agrees_with_the_model(tmp_path: Path) -> None:
    ds = import_published_csv(REAL_FILE, "paper-2uav", risk_penalty=300.0)
    assert ds.n_transitions == 4800 and ds.terminals.sum() == 48
    assert sum(complete for *_, complete in ds.episodes()) == 48
    src = ds.metadata["source"]
    assert src["index"] == [15000, 19799] and src["sha256"] == hashlib.sha256(REAL_FILE.read_bytes()).hexdigest()
    assert src["max_reward_residual"] < 1e-9  # float64 noise only
    assert src["inferred"]["risk_events"] == int(ds.infos["risk_event"].sum()) > 0
    assert ds.metadata["slice"]["first_row_starts_episode"]
    save_dataset(ds, tmp_path / "pub.h5")
    assert (
        load_dataset(tmp_path / "pub.h5", expected_env=resolve("paper-2uav", risk_penalty=300.0)).n_transitions == 4800
    )
