"""One online-DQN run per setting: a sweep over dataset fractions collects the behaviour's run once
and cuts every slice from it, each slice the same file as a direct collection; the progress bar's
text and its estimate of the time left; resume and caches of earlier versions.

The collector is riskmarl's own (tiny episodes); the online DQN is counted by wrapping
``riskmarl.data.collect.run_online_dqn``, in this process (a thread backend) or in each worker
process (``_ensure_counting``)."""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest
import torch
from fakes_sweep import FakeTrainer

import riskmarl.data.collect as collect_module
from riskmarl.data import behaviour_policy_path, collect_dataset, load_dataset
from riskmarl.envs import resolve
from riskmarl.errors import ConfigError
from riskmarl.experiments.cache import (
    DATASET_FILE,
    EXPERIENCE_DIR,
    KEY_FILE,
    CollectionProgress,
    ProgressFile,
    cached_dataset_path,
    ensure_dataset,
    read_progress,
)
from riskmarl.experiments.spec import DataParams, dataset_key, expand_grid, experience_key
from riskmarl.experiments.sweep import (
    BAR_FORMAT,
    CollectionState,
    SweepProgress,
    _advance,
    _CollectionTask,
    _show,
    format_duration,
    run_sweep,
)

torch.set_num_threads(1)

ENV = resolve("paper-2uav", episode_length=10)
EPISODES = 6
FRACTIONS = (0.2, 0.4)


class ThreadBackend:
    """The sweep's tasks on threads of this process, so that a wrapped function is seen by them."""

    name = "threads"

    def __init__(self, capacity: int = 2) -> None:
        self.capacity = capacity
        self._pool = cf.ThreadPoolExecutor(max_workers=capacity)

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future[Any]:
        return self._pool.submit(fn, *args)

    def wait(self, handles: Sequence[Any], timeout: float | None) -> list[Any]:
        done, _ = cf.wait(list(handles), timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return [h for h in handles if h in done]

    def result(self, handle: cf.Future[Any]) -> Any:
        return handle.result()

    def close(self, cancel: bool = False) -> None:
        self._pool.shutdown(wait=True, cancel_futures=cancel)


def count_dqn_runs(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Wrap the online DQN; the returned list gets one entry (the episodes) per run."""
    runs: list[int] = []
    real = collect_module.run_online_dqn

    def counting(env: Any, config: Any, episodes: int, *args: Any, **kwargs: Any) -> Any:
        runs.append(episodes)
        return real(env, config, episodes, *args, **kwargs)

    monkeypatch.setattr(collect_module, "run_online_dqn", counting)
    return runs


def fraction_cells(**fixed_data: Any) -> list:
    return expand_grid(
        ["ma-ccqr"],
        [0, 1],
        [("data", "fraction", list(FRACTIONS))],
        fixed_env={"episode_length": ENV.episode_length},
        fixed_data={"episodes": EPISODES, **fixed_data},
        fixed_learner={"epochs": 3},
    )


def direct(tmp: Path, name: str, **kwargs: Any) -> Path:
    """A direct collection into ``tmp/name/dataset.h5`` (the cache's file name)."""
    return collect_dataset(ENV, tmp / name / DATASET_FILE, episodes=EPISODES, seed=0, progress=False, **kwargs)


def assert_same_files(cached: Path, expected: Path) -> None:
    """The same dataset file, byte for byte, and the same behaviour policy beside it."""
    assert cached.read_bytes() == expected.read_bytes()
    a, b = load_dataset(cached), load_dataset(expected)
    assert a.metadata == b.metadata and a.metadata["sha256"] == b.metadata["sha256"]
    assert behaviour_policy_path(cached).read_bytes() == behaviour_policy_path(expected).read_bytes()


# ------------------------------------------------------------------------------ collect once
def test_sweep_over_two_fractions_collects_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    runs = count_dqn_runs(monkeypatch)
    cells = fraction_cells()
    backend = ThreadBackend(2)
    try:
        result = run_sweep(cells, tmp_path / "sweep", backend=backend, progress=False, trainer=FakeTrainer())
    finally:
        backend.close()
    assert result.failed == [] and all(r["status"] == "done" for r in result.rows)
    assert runs == [EPISODES]  # one online-DQN run for both fractions (before: one per fraction)
    root = tmp_path / "sweep" / "datasets"
    (experience,) = (root / EXPERIENCE_DIR).glob(f"*/{KEY_FILE}")
    assert experience.parent.name == experience_key(ENV, DataParams(fraction=0.2, episodes=EPISODES))
    run = load_dataset(experience.parent / DATASET_FILE)
    assert run.metadata["behaviour"]["name"] == "replay" and run.n_transitions == EPISODES * ENV.episode_length

    # Each slice is the file a direct collection with that fraction writes (the run collected again).
    for fraction in FRACTIONS:
        data = DataParams(fraction=fraction, episodes=EPISODES)
        cached = cached_dataset_path(root, dataset_key(ENV, data))
        assert cached is not None
        assert_same_files(cached, direct(tmp_path, f"direct-{fraction}", fraction=fraction))
        record = json.loads((cached.parent / KEY_FILE).read_text())
        assert record["experience"] == f"{EXPERIENCE_DIR}/{experience.parent.name}"
        assert record["data"] == data.to_dict()
    assert len(runs) == 3


def _ensure_counting(args: tuple[str, float]) -> str:
    """Worker: wrap the online DQN to log each run to ``root/dqn_runs.txt`` (slowed down, so that
    the other worker asks while it runs), then ask the cache for the slice ``fraction``."""
    root, fraction = args
    real = collect_module.run_online_dqn

    def counting(*a: Any, **k: Any) -> Any:
        with open(Path(root) / "dqn_runs.txt", "a") as handle:
            handle.write(f"{os.getpid()}\n")
        time.sleep(1.0)
        return real(*a, **k)

    collect_module.run_online_dqn = counting  # type: ignore[assignment]
    torch.set_num_threads(1)
    return str(ensure_dataset(Path(root), ENV, DataParams(fraction=fraction, episodes=EPISODES)))


def test_concurrent_processes_collect_one_experience(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2) as pool:
        paths = pool.map(_ensure_counting, [(str(tmp_path), f) for f in FRACTIONS], chunksize=1)
    assert len(set(paths)) == 2
    assert len((tmp_path / "dqn_runs.txt").read_text().splitlines()) == 1
    assert not list(tmp_path.rglob("*.riskmarl-tmp")) and not list(tmp_path.rglob("*.progress.json"))
    for fraction, path in zip(FRACTIONS, paths, strict=True):
        assert load_dataset(path).metadata["slice"]["fraction"] == fraction


def test_replay_and_online_dqn_share_one_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    runs = count_dqn_runs(monkeypatch)
    root = tmp_path / "cache"
    whole = ensure_dataset(root, ENV, DataParams(behaviour="replay", fraction=1.0, start=0.0, episodes=EPISODES))
    part = ensure_dataset(root, ENV, DataParams(fraction=0.3, start=0.1, episodes=EPISODES))
    assert len(runs) == 1
    assert_same_files(whole, direct(tmp_path, "replay", behaviour="replay"))
    assert_same_files(part, direct(tmp_path, "part", fraction=0.3, start=0.1))


def test_other_collection_settings_are_other_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    runs = count_dqn_runs(monkeypatch)
    root = tmp_path / "cache"
    base = DataParams(episodes=EPISODES)
    for data in (base, DataParams(episodes=EPISODES, data_seed=1), DataParams(episodes=EPISODES + 1)):
        ensure_dataset(root, ENV, data)
    ensure_dataset(root, ENV, DataParams(episodes=EPISODES, epsilon_decay_steps=20))
    ensure_dataset(root, ENV.replace(power_weight=100.0), base)
    assert len(runs) == 5
    assert len(list((root / EXPERIENCE_DIR).glob(f"*/{KEY_FILE}"))) == 5
    # A key of its own for each of them, the slice alone does not change it.
    keys = {experience_key(ENV, d) for d in (base, DataParams(episodes=EPISODES, data_seed=1))}
    assert len(keys) == 2 and experience_key(ENV, base) == experience_key(ENV, DataParams(fraction=0.5, episodes=6))
    assert experience_key(ENV, base) != experience_key(ENV, base, version="0.0.0")


def test_cut_slice_equals_direct_collection_of_random_behaviour(tmp_path: Path) -> None:
    whole = load_dataset(direct(tmp_path, "whole", behaviour="random", fraction=1.0, start=0.0))
    for fraction, start in ((0.25, 0.35), (0.5, 0.0), (1.0, 0.0)):
        expected = load_dataset(direct(tmp_path, f"r{fraction}", behaviour="random", fraction=fraction, start=start))
        cut = collect_module.cut_slice(whole, fraction, start)
        assert cut.metadata == {**expected.metadata, "sha256": ""}
        for name, array in expected.arrays().items():
            assert (cut.arrays()[name] == array).all() and cut.arrays()[name].dtype == array.dtype
    with pytest.raises(ConfigError, match="not a whole run"):
        collect_module.cut_slice(load_dataset(direct(tmp_path, "s", behaviour="random")), 0.1)
    with pytest.raises(ConfigError, match="not the behaviour of the run"):
        collect_module.cut_slice(whole, 0.1, 0.0, behaviour="online-dqn")


def test_a_slice_that_does_not_fit_is_refused_before_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    runs = count_dqn_runs(monkeypatch)
    with pytest.raises(ConfigError, match="replay keeps the whole run"):
        ensure_dataset(tmp_path, ENV, DataParams(behaviour="replay", episodes=EPISODES))
    with pytest.raises(ConfigError, match="fraction"):
        ensure_dataset(tmp_path, ENV, DataParams(fraction=0.8, start=0.5, episodes=EPISODES))
    assert runs == []
    # A sweep refuses a replay cell with a slice before any work.
    cells = fraction_cells(behaviour="replay")
    with pytest.raises(ConfigError, match="replay keeps the whole run"):
        run_sweep(cells, tmp_path / "sweep", backend=ThreadBackend(1), progress=False, trainer=FakeTrainer())
    assert not (tmp_path / "sweep" / "sweep.json").exists()


# ------------------------------------------------------------------------------ resume and old caches
def test_interrupted_sweep_resumes_without_collecting_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    runs = count_dqn_runs(monkeypatch)
    cells = fraction_cells()
    out = tmp_path / "sweep"
    out.mkdir()
    interrupted = cells[1].name
    (out / f"interrupt-{interrupted}").touch()
    backend = ThreadBackend(1)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_sweep(cells, out, backend=backend, progress=False, trainer=FakeTrainer())
    finally:
        backend.close(cancel=True)
    assert runs == [EPISODES]
    assert json.loads((out / "runs" / interrupted / "checkpoints" / "last.pt").read_text())["epoch"] == 2

    backend = ThreadBackend(2)
    try:
        result = run_sweep(cells, out, backend=backend, progress=False, trainer=FakeTrainer())
    finally:
        backend.close()
    assert result.failed == [] and all(r["status"] == "done" for r in result.rows)
    assert runs == [EPISODES]  # the experience and both slices came from the cache
    calls = [json.loads(line) for line in (out / "runs" / interrupted / "calls.txt").read_text().splitlines()]
    assert calls == [{"resume": False, "start": 0}, {"resume": True, "start": 2}]


def test_cache_of_an_earlier_version_keeps_working(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A dataset folder as earlier versions wrote it (collected directly, no experience) is used as
    it is; a slice it lacks is cut from one new run, the same file as a direct collection."""
    root = tmp_path / "cache"
    old = DataParams(fraction=0.2, episodes=EPISODES)
    old_key = dataset_key(ENV, old)
    old_file = direct(root, old_key, fraction=0.2)
    record = {"key": old_key, "file": DATASET_FILE, "env_config": ENV.to_dict(), "data": old.to_dict()}
    (root / old_key / KEY_FILE).write_text(json.dumps(record))
    before = old_file.read_bytes()

    runs = count_dqn_runs(monkeypatch)
    assert ensure_dataset(root, ENV, old) == old_file
    assert runs == [] and old_file.read_bytes() == before
    new = ensure_dataset(root, ENV, DataParams(fraction=0.4, episodes=EPISODES))
    assert len(runs) == 1
    assert_same_files(new, direct(tmp_path, "direct", fraction=0.4))


# ------------------------------------------------------------------------------ progress and ETA
def test_no_eta_before_a_cell_finished() -> None:
    state = SweepProgress(total=24, capacity=2)
    state.collections = {"a": CollectionState(300, running=True), "b": CollectionState(300)}
    assert state.eta(now=100.0) is None
    assert state.text(100.0) == "done 0, running 0, collecting 0/300 episodes, 1 collection queued, no ETA yet"
    state.collections["a"].done, state.collections["a"].rate = 120, 2.0
    assert state.eta(now=100.0) is None  # a collection rate, but no cell time yet
    assert "collecting 120/300 episodes" in state.text(100.0)
    # A skipped cell (finished in an earlier run) is no cell time either.
    state.cell_ended("skipped", {"status": "skipped", "wall_s": 0.0})
    assert state.done == 1 and state.eta(now=100.0) is None


def test_eta_from_cell_time_and_collection_rate() -> None:
    state = SweepProgress(total=10, done=2, capacity=2)
    state.cell_ended("c1", {"status": "done", "wall_s": 30.0})
    state.cell_ended("c2", {"status": "done", "wall_s": 50.0})  # 4 done, 40 s a cell
    state.cell_ended("c3", {"status": "failed", "error": "x", "wall_s": 1.0})  # not a cell time
    assert (state.done, state.failed, state.cell_seconds) == (4, 1, [30.0, 50.0])
    # No collection left: 5 cells x 40 s on 2 workers, less 10 s of a cell running since t = 90.
    state.running["c4"] = 90.0
    assert state.eta(now=100.0) == pytest.approx((5 * 40 - 10) / 2)
    assert state.text(100.0) == "done 4, running 1, failed 1, ETA 2 min"
    # A running collection: 200 episodes left at 2 / s = 100 s; a queued one of 300 at that rate.
    state.collections = {"a": CollectionState(300, done=100, rate=2.0, running=True), "b": CollectionState(300)}
    assert state.eta(now=100.0) == pytest.approx((100 + 150 + 190) / 2)
    # One long collection dominates: it and one cell after it.
    state.collections = {"a": CollectionState(3000, done=0, rate=1.0, running=True)}
    assert state.eta(now=100.0) == pytest.approx(3000 + 40)
    # A running collection without a rate yet: no estimate.
    state.collections = {"a": CollectionState(300, running=True)}
    assert state.eta(now=100.0) is None
    # A collection that only cuts slices (its run is cached) counts for nothing.
    state.collections = {"a": CollectionState(0, running=True)}
    assert state.eta(now=100.0) == pytest.approx(95.0) and "collecting" not in state.text(100.0)


def test_durations_and_the_bar_line() -> None:
    assert [format_duration(s) for s in (0, 44.6, 59.4, 60, 720, 3599, 9540)] == [
        "0 s", "45 s", "59 s", "1 min", "12 min", "1 h 0 min", "2 h 39 min",
    ]  # fmt: skip
    from tqdm import tqdm

    text = SweepProgress(total=24, capacity=2).text(0.0)
    line = tqdm.format_meter(0, 24, 300.0, ncols=120, prefix="sweep", bar_format=BAR_FORMAT, postfix=text)
    assert line.startswith("sweep: 0/24 cells |")
    assert line.endswith("| 05:00, done 0, running 0, no ETA yet")  # no tqdm rate, no tqdm estimate


class FakeBar:
    def __init__(self) -> None:
        self.texts: list[str] = []
        self.drawn: list[str] = []  # the status each move of the bar is drawn with

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        self.texts.append(text)

    def update(self, n: int) -> None:
        self.drawn.append(self.texts[-1])


def test_the_bar_moves_with_the_status_that_counts_the_cell() -> None:
    state = SweepProgress(total=2, capacity=1)
    state.running["c1"] = 0.0
    bar = FakeBar()
    bar.set_postfix_str(state.text(0.0))
    state.cell_ended("c1", {"status": "done", "wall_s": 5.0})
    _advance(bar, state)
    assert bar.drawn == ["done 1, running 0, ETA 5 s"]


def test_the_bar_reads_the_collectors_progress_files(tmp_path: Path) -> None:
    path = tmp_path / "abc.progress.json"
    writer = ProgressFile(path, 300)
    assert read_progress(path) == CollectionProgress(0, 300, None)
    record = json.loads(path.read_text())
    record.update(episodes_done=120, updated=record["started"] + 60.0)
    path.write_text(json.dumps(record))
    found = read_progress(path)
    assert found is not None and (found.episodes_done, found.episodes, found.rate) == (120, 300, 2.0)

    state = SweepProgress(total=4, capacity=2)
    state.collections = {"abc": CollectionState(300, running=True), "def": CollectionState(300, running=True)}
    tasks = {k: _CollectionTask({}, tmp_path / f"{k}.progress.json") for k in state.collections}
    bar = FakeBar()
    _show(bar, state, tasks)
    assert bar.texts == ["done 0, running 0, collecting 120/300 + 0/300 episodes, no ETA yet"]
    writer.remove()
    assert read_progress(path) is None
    (tmp_path / "def.progress.json").write_text("{not json")
    assert read_progress(tmp_path / "def.progress.json") is None


def test_the_collector_reports_its_episodes(tmp_path: Path) -> None:
    seen: list[tuple[int, int]] = []
    collect_dataset(ENV, tmp_path / "d.h5", episodes=3, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 3), (2, 3), (3, 3)]
    seen.clear()
    collect_dataset(ENV, tmp_path / "r.h5", "random", episodes=3, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(3, 3)]
