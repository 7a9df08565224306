"""Pictures of episodes of any env from its own frames (``render_mode="rgb_array"``).

The UAV world draws annotated frames of its own (:mod:`riskmarl.envs.animate`); every other env is
drawn from the RGB images its ``render()`` returns:

- :func:`rgb_env` makes one copy of a PettingZoo env's spec with ``render_mode="rgb_array"``, or
  refuses in one line an env that has no such render (its callable rejects the keyword, or its
  ``metadata["render_modes"]`` does not list it);
- :func:`play_frames` plays episodes through the env's own parallel API with a dict-in, dict-out
  action function (:class:`riskmarl.policy.ParallelPolicy`), episode ``k`` reset with the seed
  ``seed + k`` as the test episodes are, and keeps the frame after the reset and after every step
  (:class:`FrameEpisode`);
- :func:`write_frames_animation` (.gif, .mp4) and :func:`write_frames_filmstrip` (.png) draw the
  frames with a header (episode, step, the return so far in the env's units) and write them through
  the writers of :mod:`riskmarl.envs.animate` (atomic files, ffmpeg check, frame limits).

The return so far after ``t`` steps is ``sum_{s <= t} sum_i r_i(s)``, the team reward summed over
the first ``t`` steps, divided by the env's ``return_scale`` (:class:`~riskmarl.envs.meta.EnvMeta`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from riskmarl.envs.animate import (
    ANIMATION_DPI,
    DEFAULT_FPS,
    FILMSTRIP_DPI,
    FILMSTRIP_FRAME_INCHES,
    MAX_FILMSTRIP_ROWS,
    MAX_PLAY_BYTES,
    check_animation,
    check_png,
    check_steps,
    default_steps,
    save_png,
    write_movie,
)
from riskmarl.envs.meta import EnvMeta
from riskmarl.envs.pz import EnvSpecError, PZEnvSpec, UntrustedEnvError
from riskmarl.envs.pz import _close as close_env
from riskmarl.errors import ConfigError
from riskmarl.validation import check_int, check_seed

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: ``act(observations, infos) -> actions``, dicts keyed by agent (ParallelPolicy fits).
DictActFn = Callable[[dict[str, Any], dict[str, Any]], dict[str, Any]]
#: Pixels above an animation frame for its two-line header.
HEADER_PX = 40
RENDER_MODE = "rgb_array"


@dataclass(frozen=True)
class FrameEpisode:
    """One played episode of ``T`` steps: its ``frames [T + 1, H, W, 3]`` uint8 (after the reset
    and after every step) and its team ``rewards [T]`` (the sum of the agents' rewards per step)."""

    seed: int
    frames: np.ndarray
    rewards: np.ndarray

    @property
    def steps(self) -> int:
        return int(self.rewards.shape[0])

    def return_so_far(self, step: int) -> float:
        """The team reward summed over steps 1 .. ``step`` (raw units)."""
        return float(self.rewards[:step].sum())


def rgb_env(spec: PZEnvSpec) -> Any:
    """One env of ``spec`` made with ``render_mode="rgb_array"`` (the spec's kwargs otherwise);
    :class:`ConfigError` in one line for an env that has no such render."""
    ref = spec.ref
    name = ref.text()
    try:
        env = ref.with_kwargs(render_mode=RENDER_MODE).make()
    except UntrustedEnvError:
        raise
    except EnvSpecError:
        raise ConfigError(
            f"render: {name} has no rgb_array render ({ref.import_path} does not take render_mode='rgb_array'); "
            "allowed: a policy of an env that renders RGB frames, or of the UAV world"
        ) from None
    modes = (getattr(env, "metadata", None) or {}).get("render_modes")
    if modes is not None and RENDER_MODE not in list(modes):
        close_env(env)
        raise ConfigError(
            f"render: {name} has no rgb_array render (its render modes: {list(modes)}); allowed: a policy of an "
            "env that renders RGB frames, or of the UAV world"
        )
    return env


def _frame(env: Any, name: str) -> np.ndarray:
    """The env's current frame as ``[H, W, 3]`` uint8 (an alpha channel is dropped)."""
    image = env.render()
    arr = np.asarray(image) if image is not None else None
    if arr is None or arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.shape[0] < 1 or arr.shape[1] < 1:
        found = "None" if arr is None else f"an array of shape {arr.shape}"
        raise ConfigError(f"render: {name}'s render() returned {found}; allowed: an RGB image [H, W, 3]")
    if arr.dtype != np.uint8:
        arr = np.clip(arr, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(arr[:, :, :3])


def play_frames(
    env: Any,
    act: DictActFn,
    episodes: int = 1,
    seed: int = 0,
    name: str = "env",
    max_frames: int | None = None,
    max_bytes: int = MAX_PLAY_BYTES,
) -> list[FrameEpisode]:
    """``episodes`` episodes of ``env`` (made by :func:`rgb_env`) through its parallel API, the
    agents acting by ``act(observations, infos)``; episode ``k`` reset with ``seed + k``. The frames
    of all episodes may number at most ``max_frames`` (None: no limit) and take ``max_bytes``:
    beyond either, :class:`ConfigError` (one line, naming ``--episodes``)."""
    check_int("episodes", episodes, 1)
    seed = check_seed("seed", seed, episodes)
    out: list[FrameEpisode] = []
    count, size = 0, 0

    def keep(frame: np.ndarray, frames: list[np.ndarray]) -> None:
        nonlocal count, size
        count, size = count + 1, size + frame.nbytes
        if max_frames is not None and count > max_frames:
            raise ConfigError(
                f"--episodes: {episodes} episodes of {name} make more than {max_frames} frames; allowed: at most "
                f"{max_frames} frames in one animation (fewer episodes)"
            )
        if size > max_bytes:
            raise ConfigError(
                f"--episodes: {episodes} episodes of {name} make more than {max_bytes // 2**20} MiB of frames "
                f"({frame.shape[1]} x {frame.shape[0]} pixels each); allowed: fewer episodes"
            )
        frames.append(frame)

    for k in range(episodes):
        obs, infos = env.reset(seed=seed + k)
        frames: list[np.ndarray] = []
        rewards: list[float] = []
        keep(_frame(env, name), frames)
        while env.agents:
            obs, rew, _, _, infos = env.step(act(obs, infos))
            rewards.append(float(sum(float(v) for v in rew.values())))
            keep(_frame(env, name), frames)
        shapes = {f.shape for f in frames}
        if len(shapes) != 1:
            raise ConfigError(f"render: {name}'s frames change size within an episode ({sorted(shapes)[:2]})")
        out.append(FrameEpisode(seed + k, np.stack(frames), np.asarray(rewards, dtype=np.float64)))
    return out


# ====================================================================================== drawing
def _header(meta: EnvMeta, episode: FrameEpisode, step: int, compact: bool = False) -> str:
    value = meta.scaled(episode.return_so_far(step))
    if compact:
        return f"step {step}: return {value:.3f}"
    return f"step {step} of {episode.steps}   {meta.return_label('return so far')}: {value:.4f}"


def _even(pixels: float) -> int:
    """``pixels`` rounded up to an even number (H.264 needs even sides)."""
    return 2 * math.ceil(pixels / 2)


def _animation_figure(height: int, width: int, dpi: int) -> tuple[Figure, Any, Any, Any]:
    """An Agg figure of the frame's size plus the header: the figure, its image, heading and status."""
    # lazy: plotting only (import cost of matplotlib)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w_px, h_px = _even(width), _even(height + HEADER_PX)
    fig = Figure(figsize=(w_px / dpi, h_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, width / w_px, height / h_px))
    ax.set_axis_off()
    image = ax.imshow(np.zeros((height, width, 3), dtype=np.uint8), interpolation="nearest")
    heading = fig.text(0.5, 1.0 - 4 / h_px, "", ha="center", va="top", fontsize=9)
    status = fig.text(0.5, 1.0 - 22 / h_px, "", ha="center", va="top", fontsize=8)
    return fig, image, heading, status


def write_frames_animation(
    episodes: Sequence[FrameEpisode],
    out: str | os.PathLike[str],
    meta: EnvMeta,
    fps: int = DEFAULT_FPS,
    title: str = "",
    progress: bool = True,
    dpi: int = ANIMATION_DPI,
) -> Path:
    """Every frame of each episode, one after the other, as ``out`` (.gif or .mp4, through
    :func:`riskmarl.envs.animate.write_movie`): the env's image at its own size, under a header
    naming the episode (``title``, episode k of K, its seed), the step and the return so far."""
    frames = sum(e.steps + 1 for e in episodes)
    path = check_animation(out, fps, frames)
    height, width = episodes[0].frames.shape[1:3]
    fig, image, heading, status = _animation_figure(height, width, dpi)

    def draw() -> Iterator[None]:
        for k, episode in enumerate(episodes):
            heading.set_text(f"{title + ': ' if title else ''}episode {k + 1} of {len(episodes)} (seed {episode.seed})")
            for step in range(episode.steps + 1):
                image.set_data(episode.frames[step])
                status.set_text(_header(meta, episode, step))
                yield None

    return write_movie(fig, path, fps, draw(), frames, dpi, progress)


def frames_filmstrip_figure(
    episodes: Sequence[FrameEpisode], meta: EnvMeta, steps: Sequence[int] | None = None, title: str = ""
) -> Figure:
    """The frames of each episode (one row per episode) at ``steps`` (default: evenly spaced,
    :func:`riskmarl.envs.animate.default_steps`), each titled with its step and return so far."""
    # lazy: plotting only (import cost of matplotlib)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not episodes:
        raise ConfigError("episodes: no episode to draw; allowed: at least one")
    if len(episodes) > MAX_FILMSTRIP_ROWS:
        raise ConfigError(f"episodes: {len(episodes)} rows; allowed: at most {MAX_FILMSTRIP_ROWS} in one filmstrip")
    length = min(e.steps for e in episodes)
    chosen = default_steps(length) if steps is None else check_steps(steps, length)
    fig = Figure(figsize=filmstrip_frames_size(len(episodes), len(chosen)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(episodes), len(chosen), squeeze=False)
    for episode, row in zip(episodes, axes, strict=True):
        for c, (ax, step) in enumerate(zip(row, chosen, strict=True)):
            ax.imshow(episode.frames[step], interpolation="antialiased")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(_header(meta, episode, step, compact=True), fontsize=7)
            if c == 0:
                ax.set_ylabel(f"seed {episode.seed}", fontsize=7)
    units = f"return: the team reward so far{' ' + meta.return_unit if meta.return_unit else ''}"
    fig.suptitle(f"{title}\n{units}" if title else units, fontsize=9)
    return fig


def filmstrip_frames_size(rows: int, columns: int) -> tuple[float, float]:
    """The size in inches of a filmstrip of env frames: :data:`FILMSTRIP_FRAME_INCHES` per frame
    plus 0.6 inch for the title."""
    return FILMSTRIP_FRAME_INCHES[0] * columns + 0.2, FILMSTRIP_FRAME_INCHES[1] * rows + 0.6


def write_frames_filmstrip(
    episodes: Sequence[FrameEpisode],
    out: str | os.PathLike[str],
    meta: EnvMeta,
    steps: Sequence[int] | None = None,
    title: str = "",
    dpi: int = FILMSTRIP_DPI,
) -> Path:
    """:func:`frames_filmstrip_figure` saved as the PNG ``out`` (through
    :func:`riskmarl.envs.animate.save_png`)."""
    path = check_png(out)
    return save_png(frames_filmstrip_figure(episodes, meta, steps, title), path, dpi)


__all__ = [
    "FrameEpisode",
    "close_env",
    "filmstrip_frames_size",
    "frames_filmstrip_figure",
    "play_frames",
    "rgb_env",
    "write_frames_animation",
    "write_frames_filmstrip",
]
