"""`riskmarl render` and riskmarl.envs.animate: animations (GIF) and filmstrips (PNG) of test
episodes of a saved policy, the episodes they draw, and the command's one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from riskmarl.cli import main
from riskmarl.envs import EnvConfig, get_preset
from riskmarl.envs import animate as animate_module
from riskmarl.envs.animate import (
    ANIMATION_DPI,
    default_steps,
    filmstrip_figure,
    play,
    replay,
    write_animation,
)
from riskmarl.envs.frames import ANIMATION_INCHES, GridView
from riskmarl.errors import RiskmarlError
from riskmarl.evaluate import TEST_SEED, rollout
from riskmarl.io import is_temporary
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.policy import load_policy, save_policy

STEPS = 4  # episode length of the tiny scenario


@pytest.fixture
def tiny_run(tmp_path: Path) -> Path:
    """A run folder whose policy.pt is an untrained network on paper-2uav with 4-step episodes."""
    torch.manual_seed(0)
    env = get_preset("paper-2uav").replace(episode_length=STEPS)
    run = tmp_path / "run"
    run.mkdir()
    net = AgentMLP(NetSpec(env.n_uavs, env.state_dim, env.n_actions, n_quantiles=2, hidden=(8,)))
    save_policy(run / "policy.pt", net, env, 1.0, {"algo": "ma-ccqr"})
    return run


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("riskmarl: error: "), err
    return lines[0]


def random_actions(env: EnvConfig, seed: int = 0) -> animate_module.ActFn:
    rng = np.random.default_rng(seed)
    return lambda obs: rng.integers(0, env.n_actions, size=(obs.shape[0], env.n_uavs))


# ----------------------------------------------------------------------------------- the command
def test_gif_of_two_episodes_has_a_frame_per_step(
    tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "episode.gif"
    assert main(["render", str(tiny_run), "--out", str(out), "--episodes", "2", "--fps", "5", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    frames = 2 * (STEPS + 1)  # the start and every step, of each episode
    assert f"{frames} frames at 5 fps" in printed and f"episode 1 (seed {TEST_SEED + 1})" in printed
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.n_frames == frames
        assert gif.size == (ANIMATION_INCHES[0] * ANIMATION_DPI, ANIMATION_INCHES[1] * ANIMATION_DPI) == (512, 480)
        assert gif.info["duration"] == 200  # ms per frame at 5 fps
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.gif", "run"]  # no temporary left


def test_filmstrip_png_has_one_frame_per_chosen_step(
    tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "strip.png"
    assert main(["render", str(tiny_run), "--out", str(out), "--episodes", "2", "--steps", "0,4"]) == 0
    assert "2 row(s) of 2 frames at steps 0,4; 696 x 756 pixels" in capsys.readouterr().out
    # 120 dpi: 2 frames of 2.4 in + 1.0 in for the colour bar; 2 rows of 2.55 in + 1.2 in for legend and title.
    with Image.open(out) as png:
        assert png.format == "PNG" and png.size == (696, 756)
    # The default steps: 6 evenly spaced (every step of a 4-step episode: 5 frames), 2.4 in each.
    (episode,) = play(load_policy(tiny_run / "policy.pt").actor(), get_preset("paper-2uav").replace(episode_length=4))
    assert filmstrip_figure([episode]).get_size_inches().tolist() == [2.4 * 5 + 1.0, 2.55 + 1.2]
    assert default_steps(100) == [0, 20, 40, 60, 80, 100] and default_steps(4) == [0, 1, 2, 3, 4]


def test_mp4_without_ffmpeg_says_so_in_one_line(
    tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(animate_module, "ffmpeg_available", lambda: False)
    out = tmp_path / "episode.mp4"
    assert main(["render", str(tiny_run), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert "needs ffmpeg, which is not installed" in line and "write a .gif instead" in line
    assert not out.exists()
    env = get_preset("paper-2uav").replace(episode_length=2)
    episodes = play(random_actions(env), env)
    with pytest.raises(RiskmarlError, match="needs ffmpeg"):
        write_animation(episodes, out)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--out", "{tmp}/e.gif", "--episodes", "0"], "--episodes: 0 is out of range; allowed: an integer >= 1"),
        (["--out", "{tmp}/e.jpg"], "--out: e.jpg: unknown file type '.jpg'; allowed: .gif"),
        (["--out", "{tmp}/e"], "--out: e: no file type (extension); allowed: .gif"),
        (["--out", "{tmp}/missing/e.gif"], "the folder"),
        (["--out", "{tmp}/e.png", "--steps", "0,9"], "--steps: 9 is out of range; allowed: an integer in [0, 4]"),
        (["--out", "{tmp}/e.png", "--steps", "2,1"], "--steps: 2,1; allowed: distinct steps in increasing order"),
        (["--out", "{tmp}/e.png", "--steps", "x"], "--steps: 'x' is not a comma-separated list of integers"),
        (["--out", "{tmp}/e.png", "--fps", "4"], "--fps: applies to an animation"),
        (["--out", "{tmp}/e.gif", "--steps", "1"], "--steps: applies to a .png filmstrip"),
        (["--out", "{tmp}/e.gif", "--fps", "0"], "--fps: 0 is out of range; allowed: an integer in [1, 100]"),
        (["--out", "{tmp}/e.gif", "--episodes", "201"], "--episodes: 201 episodes of 4 steps make 1005 frames"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    argv = ["render", str(tiny_run), *(a.replace("{tmp}", str(tmp_path)) for a in args)]
    assert main(argv) == 2
    assert message in one_error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # nothing written


def test_missing_or_foreign_policy_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", str(tmp_path / "nope"), "--out", str(tmp_path / "e.gif")]) == 2
    assert "nope: no such file or folder" in one_error_line(capsys)
    assert main(["render", str(tmp_path), "--out", str(tmp_path / "e.gif")]) == 2
    assert "a folder without policy.pt" in one_error_line(capsys)
    (tmp_path / "junk.pt").write_bytes(b"not a policy")
    assert main(["render", str(tmp_path / "junk.pt"), "--out", str(tmp_path / "e.png")]) == 2
    assert "junk.pt" in one_error_line(capsys)


def test_a_failed_animation_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.animation import PillowWriter

    env = get_preset("paper-2uav").replace(episode_length=3)
    episodes = play(random_actions(env), env, 1)
    calls = {"n": 0}
    grab = PillowWriter.grab_frame

    def failing(self: PillowWriter, **kwargs: object) -> None:
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk gone")
        grab(self, **kwargs)

    monkeypatch.setattr(PillowWriter, "grab_frame", failing)
    with pytest.raises(RiskmarlError, match="could not be written"):
        write_animation(episodes, tmp_path / "e.gif", progress=False)
    assert list(tmp_path.iterdir()) == []
    assert not any(is_temporary(p) for p in tmp_path.iterdir())


# ----------------------------------------------------------------------------------- the episodes
def test_play_draws_the_test_episodes_of_the_rollouts(tiny_run: Path) -> None:
    policy = load_policy(tiny_run / "policy.pt")
    env = policy.env_config.replace(episode_length=12)
    episodes = play(policy.actor(), env, 3, TEST_SEED)
    result = rollout(policy, env, episodes=3, seed=TEST_SEED, record_positions=True)
    assert result.positions is not None
    for k, episode in enumerate(episodes):
        assert episode.seed == TEST_SEED + k
        np.testing.assert_array_equal(episode.positions, result.positions[:, k])
        np.testing.assert_array_equal(episode.actions, result.actions[:, k])
        np.testing.assert_array_equal(episode.risk_event, result.records["risk_event"][:, k])
        np.testing.assert_allclose(episode.test_reward, result.report_rewards[:, k])
        # The AoI the frames show: its mean over devices is the rollout's mean AoI.
        np.testing.assert_allclose(episode.aoi[1:].mean(axis=1), result.records["mean_aoi"][:, k])
        assert episode.test_return == pytest.approx(result.episode_returns()[k] / 1000)


def test_replay_gives_the_recorded_episode_back() -> None:
    env = get_preset("paper-2uav").replace(episode_length=30, p_risk=0.5)
    (episode,) = play(random_actions(env, 3), env, 1, seed=7)
    again = replay(env, 7, episode.actions)
    for name in ("positions", "aoi", "actions", "risk_event", "in_risk_region", "test_reward"):
        np.testing.assert_array_equal(getattr(again, name), getattr(episode, name))
    assert episode.risk_event.any()  # the risk draws come back too
    with pytest.raises(RiskmarlError, match=r"actions: expected integers of shape \(30, 2\)"):
        replay(env, 7, episode.actions[:5])


def test_frames_show_aoi_links_events_and_the_return_so_far() -> None:
    # Every cell but (0, 0) is in the risk region and every UAV in it draws the penalty: both UAVs
    # start in (0, 0) and, moving +x, draw it at every step.
    risk = [(x, y) for x in range(10) for y in range(10) if (x, y) != (0, 0)]
    env = get_preset("paper-2uav").replace(episode_length=20, p_risk=1.0, risk_cells=risk)
    serve_first = 5 * 0 + 1  # serve device 0, move +x
    (episode,) = play(lambda obs: np.full((obs.shape[0], env.n_uavs), serve_first), env, 1, seed=0)
    start = episode.frame(0)
    assert start.return_so_far == 0.0 and start.risk_events == 0 and start.aoi.tolist() == [1] * env.n_devices
    assert (start.served == env.n_devices).all()  # no link at the start
    state = episode.frame(5)
    assert state.return_so_far == pytest.approx(episode.test_reward[:5].sum() / 1000)
    assert state.risk_events == 10 and state.risk_event.tolist() == [True, True]
    assert state.aoi[0] == 1 and state.aoi[1] == 6  # device 0 served every step; device 1 never
    fig = filmstrip_figure([episode], [0, 5])
    view = GridView(fig.axes[1], env, cell_pt=20.0)
    view.draw(state)
    assert len(view.links.get_segments()) == env.n_uavs  # both UAVs serve device 0
    assert [t.get_text() for t in view.numbers[:2]] == ["1", "6"]
    assert [s.get_visible() for s in view.stars] == [True, True]
    header = f"step 5 of 20   return so far (/ 1000): {state.return_so_far:.4f}   10 risk events so far"
    assert view.title.get_text() == header
    view.draw(start)
    assert len(view.links.get_segments()) == 0 and not any(s.get_visible() for s in view.stars)
    compact = GridView(fig.axes[0], env, cell_pt=20.0, compact=True)
    compact.draw(state)
    assert compact.title.get_text() == f"step 5: return {state.return_so_far:.3f}\n10 risk events"
    with pytest.raises(RiskmarlError, match=r"step: 21 is out of range"):
        episode.frame(21)
