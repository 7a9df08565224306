"""`riskmarl render` on a PettingZoo env: the env's own rgb_array frames, played through its
parallel API by ParallelPolicy, written by the animation writers; one line for an env without them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from pz_policy_helpers import SPREAD_STEPS, random_policy, saved_run, spread_spec

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.envs.env_frames import play_frames, rgb_env
from riskmarl.envs.pz import spec_from_cli
from riskmarl.errors import ConfigError
from riskmarl.evaluate import TEST_SEED, rollout
from riskmarl.policy import ParallelPolicy


@pytest.fixture(autouse=True)
def _test_envs_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parent))


def test_render_of_an_mpe2_policy_to_a_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = spread_spec()
    run = saved_run(tmp_path / "run", spec, seed=1)
    out = tmp_path / "episode.gif"
    assert main(["render", str(run), "--out", str(out), "--episodes", "2", "--fps", "5", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    frames = 2 * (SPREAD_STEPS + 1)
    assert f"{frames} frames at 5 fps" in printed and "bound method" not in printed
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.n_frames == frames > 1
        width, height = gif.size
        assert width >= 100 and height >= 100
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.gif", "run"]  # no temporary left
    # the episodes are the test episodes: the returns printed are the rollouts' (env units, no "/ 1000")
    returns = rollout(random_policy(spec, seed=1).actor(), spec, 2, TEST_SEED).episode_returns()
    for k, value in enumerate(returns):
        assert f"episode {k} (seed {TEST_SEED + k}): return {value:.4f}, {SPREAD_STEPS} steps" in printed
    assert "/ 1000" not in printed


def test_filmstrip_of_env_frames(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = saved_run(tmp_path / "run", spread_spec())
    out = tmp_path / "strip.png"
    assert main(["render", str(run), "--out", str(out), "--steps", "0,2,5"]) == 0
    assert "1 row(s) of 3 frames at steps 0,2,5" in capsys.readouterr().out
    with Image.open(out) as png:
        assert png.format == "PNG" and png.size[0] > png.size[1]
    assert main(["render", str(run), "--out", str(out), "--steps", "0,9"]) == 2
    assert "--steps: 9 is out of range; allowed: an integer in [0, 5]" in error_line(capsys)


def test_an_env_without_rgb_array_frames_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = saved_run(tmp_path / "run", spec_from_cli("flag_env:FlagEnv"))
    assert main(["render", str(run), "--out", str(tmp_path / "e.gif")]) == 2
    line = error_line(capsys)
    assert "render: flag_env:FlagEnv {} has no rgb_array render" in line and "bound method" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_play_frames_keeps_a_frame_per_step_and_stops_at_the_limit() -> None:
    spec = spread_spec()
    env = rgb_env(spec)
    act = ParallelPolicy(random_policy(spec), env=env)
    (episode,) = play_frames(env, act, 1, seed=3)
    assert episode.frames.shape[0] == SPREAD_STEPS + 1 and episode.frames.dtype == np.uint8
    assert episode.frames.shape[-1] == 3 and episode.rewards.shape == (SPREAD_STEPS,)
    with pytest.raises(ConfigError, match="more than 8 frames"):
        play_frames(env, act, 2, seed=3, max_frames=8)
