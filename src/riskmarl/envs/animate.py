"""Pictures of episodes of the grid world, drawn with matplotlib: animations, filmstrips.

The frames themselves (what one frame shows, :class:`~riskmarl.envs.frames.GridView`, the human
window) are :mod:`riskmarl.envs.frames`; this module runs episodes and writes their pictures.

- :class:`Episode` holds what the frames draw, for one episode. :func:`play` runs an action
  function (``obs [K, S] -> actions [K, I]``, e.g. ``QPolicy.actor()``) on ``K`` episodes at once,
  episode ``k`` with the environment seed ``seed + k`` like the test rollouts of
  :mod:`riskmarl.evaluate`; :func:`replay` steps the environment through recorded actions (a
  cell's ``trajectory.npz``): given its seed and the actions the environment is deterministic, so
  the recorded episode comes back, risk draws included.
- :func:`filmstrip_figure`: frames at chosen steps, one row per episode (``riskmarl render ... --out
  strip.png`` and the report's Fig. 6 section); :func:`write_filmstrip` saves it as a PNG.
- :func:`write_animation`: every frame of some episodes as a GIF (matplotlib's ``PillowWriter``;
  Pillow comes with matplotlib) or an MP4 (``FFMpegWriter``, which needs the ``ffmpeg`` program).

Everything here draws on matplotlib's Agg canvas. Files are written atomically
(:mod:`riskmarl.io`).
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from riskmarl.envs.batch import UAVBatchEnv
from riskmarl.envs.config import N_DIRECTIONS, EnvConfig
from riskmarl.envs.frames import (
    ANIMATION_INCHES,
    RETURN_SCALE,
    AnimationFrame,
    FrameState,
    GridView,
    aoi_colourbar,
    cell_axis_labels,
    legend_handles,
)
from riskmarl.envs.record import MAX_EPISODE_STEPS, record_episodes
from riskmarl.errors import ConfigError, RiskmarlError
from riskmarl.io import atomic_path, temporary_dir
from riskmarl.validation import check_int, check_seed

#: Memory the per-step records of :func:`play` may take.
MAX_PLAY_BYTES = 2**30
#: The most frames one animation may hold (Pillow keeps every GIF frame in memory, ~0.7 MiB each).
MAX_FRAMES = 1000
#: The most rows (episodes) and columns (steps) of a filmstrip.
MAX_FILMSTRIP_ROWS = 20
MAX_FILMSTRIP_COLUMNS = 20
#: Frames of a filmstrip when no steps are given: evenly spaced from the start to the last step.
DEFAULT_FILMSTRIP_FRAMES = 6
#: The animation's dpi: :data:`~riskmarl.envs.frames.ANIMATION_INCHES` at 80 dpi, 512 x 480 pixels.
ANIMATION_DPI = 80
DEFAULT_FPS = 8
#: A filmstrip frame's size in inches, and the figure's margins (colour bar; legend and title).
FILMSTRIP_FRAME_INCHES = (2.4, 2.55)
FILMSTRIP_MARGIN_INCHES = (1.0, 1.2)
FILMSTRIP_DPI = 120
#: File types of :func:`write_animation` and :func:`write_filmstrip`.
ANIMATION_SUFFIXES = (".gif", ".mp4")
FILMSTRIP_SUFFIX = ".png"

ActFn = Callable[[np.ndarray], np.ndarray]


# ====================================================================================== episodes
@dataclass(frozen=True)
class Episode:
    """One episode of ``T`` steps, as the frames draw it (the start is step 0)."""

    config: EnvConfig
    seed: int
    positions: np.ndarray  # [T + 1, I, 2] int64
    aoi: np.ndarray  # [T + 1, M] int64
    actions: np.ndarray  # [T, I] int64
    risk_event: np.ndarray  # [T, I] bool
    in_risk_region: np.ndarray  # [T, I] bool
    test_reward: np.ndarray  # [T] the paper's test reward per step (raw units)

    @property
    def steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def test_return(self) -> float:
        """The episode's test return / 1000 (the paper's unit)."""
        return float(self.test_reward.sum()) / RETURN_SCALE

    def frame(self, step: int) -> FrameState:
        """The state after ``step`` steps (0 .. :attr:`steps`)."""
        if not 0 <= step <= self.steps:
            raise ConfigError(f"step: {step} is out of range; allowed: an integer in [0, {self.steps}]")
        m = self.config.n_devices
        if step == 0:
            served = np.full(self.config.n_uavs, m, dtype=np.int64)
            events = np.zeros(self.config.n_uavs, dtype=bool)
        else:
            served, events = self.actions[step - 1] // N_DIRECTIONS, self.risk_event[step - 1]
        return FrameState(
            positions=self.positions[step],
            aoi=self.aoi[step],
            served=served,
            risk_event=events,
            step=step,
            episode_length=self.steps,
            return_so_far=float(self.test_reward[:step].sum()) / RETURN_SCALE,
            risk_events=int(self.risk_event[:step].sum()),
        )


def play_bytes(config: EnvConfig, episodes: int) -> int:
    """Memory of :func:`play`'s records for ``episodes`` episodes, in bytes: per step the int64
    cells and the float32 state (the start too), the int64 actions, two flags per UAV and six
    float64 records (the rewards and the env's step metrics, :func:`~riskmarl.envs.record.record_episodes`)."""
    t, i, m = config.episode_length, config.n_uavs, config.n_devices
    return episodes * ((t + 1) * (i * 2 * 8 + (2 * i + m) * 4) + t * (i * 8 + 2 * i + 6 * 8))


def _check_episodes(config: EnvConfig, episodes: Any) -> int:
    if isinstance(episodes, np.integer):
        episodes = int(episodes)
    check_int("episodes", episodes, 1)
    need = play_bytes(config, episodes)
    if need > MAX_PLAY_BYTES:
        high = max(1, MAX_PLAY_BYTES // play_bytes(config, 1))
        raise ConfigError(
            f"episodes: {episodes} episodes of {config.episode_length} steps need about {need / 2**20:.0f} MiB "
            f"of records; allowed: an integer in [1, {high}] (at most {MAX_PLAY_BYTES // 2**20} MiB)"
        )
    return int(episodes)


def _run(config: EnvConfig, episodes: int, seed: int, choose: Callable[[int, np.ndarray], np.ndarray]) -> list[Episode]:
    """Step ``episodes`` episodes (seeds ``seed + k``) with ``choose(t, obs [K, S]) -> actions [K, I]``,
    recorded by the rollout recorder (:func:`riskmarl.envs.record.record_episodes`, the cells and
    the states kept; the AoI are the state's last M entries)."""
    steps = iter(range(MAX_EPISODE_STEPS))

    def act(obs: np.ndarray) -> np.ndarray:
        return np.asarray(choose(next(steps), obs))

    env = UAVBatchEnv(config, episodes)
    rec = record_episodes(env, act, seed, seed, record_positions=True, record_states=True)
    assert rec.positions is not None and rec.states is not None and rec.violation is not None
    aoi = rec.states[..., 2 * config.n_uavs :].astype(np.int64)  # [T + 1, K, M]
    return [
        Episode(
            config,
            seed + k,
            rec.positions[:, k],
            aoi[:, k],
            rec.actions[:, k],
            rec.records["risk_event"][:, k],
            rec.violation[:, k],
            rec.report_rewards[:, k],
        )
        for k in range(episodes)
    ]


def play(act: ActFn, config: EnvConfig, episodes: int = 1, seed: int = 0) -> list[Episode]:
    """``episodes`` episodes of the action function ``act`` (``obs [K, S] -> actions [K, I]``,
    e.g. ``policy.actor()``), all as one batch; episode ``k`` uses the environment seed ``seed + k``
    (as :func:`riskmarl.evaluate.rollout` does, so ``seed = TEST_SEED`` gives the test episodes)."""
    episodes = _check_episodes(config, episodes)
    seed = check_seed("seed", seed, episodes)
    return _run(config, episodes, seed, lambda _t, obs: act(obs))


def replay(config: EnvConfig, seed: int, actions: np.ndarray) -> Episode:
    """The episode of environment seed ``seed`` stepped through the recorded joint ``actions [T, I]``
    (the environment is deterministic given both: the recorded episode, risk draws included)."""
    acts = np.asarray(actions)
    expected = (config.episode_length, config.n_uavs)
    if acts.shape != expected or not np.issubdtype(acts.dtype, np.integer):
        raise ConfigError(
            f"actions: expected integers of shape {expected} (steps, UAVs), found shape {acts.shape} "
            f"of dtype {acts.dtype}"
        )
    seed = check_seed("seed", seed)
    return _run(config, 1, seed, lambda t, _obs: acts[t][None])[0]


# ====================================================================================== drawing
def animation_figure(config: EnvConfig) -> AnimationFrame:
    """A new :class:`AnimationFrame` on an Agg figure of :data:`ANIMATION_INCHES`."""
    fig = Figure(figsize=ANIMATION_INCHES, dpi=ANIMATION_DPI)
    FigureCanvasAgg(fig)
    return AnimationFrame(fig, config)


def default_steps(episode_length: int, frames: int = DEFAULT_FILMSTRIP_FRAMES) -> list[int]:
    """``frames`` steps evenly spaced from 0 to ``episode_length`` (fewer for a short episode)."""
    check_int("frames", frames, 1, MAX_FILMSTRIP_COLUMNS)
    return sorted(set(np.rint(np.linspace(0, episode_length, frames)).astype(int).tolist()))


def check_steps(steps: Sequence[int], episode_length: int, name: str = "steps") -> list[int]:
    """``steps`` as a list: 1 .. :data:`MAX_FILMSTRIP_COLUMNS` distinct integers in [0, T], ascending."""
    out = list(steps)
    if not 1 <= len(out) <= MAX_FILMSTRIP_COLUMNS:
        raise ConfigError(f"{name}: {len(out)} steps; allowed: 1 to {MAX_FILMSTRIP_COLUMNS} steps of the episode")
    for s in out:
        check_int(name, s, 0, episode_length)
    if out != sorted(set(out)):
        raise ConfigError(f"{name}: {','.join(map(str, out))}; allowed: distinct steps in increasing order")
    return out


def filmstrip_size(rows: int, columns: int) -> tuple[float, float]:
    """The size in inches of a filmstrip of ``rows`` episodes and ``columns`` steps."""
    return (
        FILMSTRIP_FRAME_INCHES[0] * columns + FILMSTRIP_MARGIN_INCHES[0],
        FILMSTRIP_FRAME_INCHES[1] * rows + FILMSTRIP_MARGIN_INCHES[1],
    )


def filmstrip_figure(
    episodes: Sequence[Episode], steps: Sequence[int] | None = None, title: str = "", row_labels: Sequence[str] = ()
) -> Figure:
    """Frames of each episode (one row per episode) at ``steps`` (default: :func:`default_steps`),
    with one AoI colour bar and one legend. ``row_labels`` (default: ``seed S``) head each row."""
    if not episodes:
        raise ConfigError("episodes: no episode to draw; allowed: at least one")
    if len(episodes) > MAX_FILMSTRIP_ROWS:
        raise ConfigError(f"episodes: {len(episodes)} rows; allowed: at most {MAX_FILMSTRIP_ROWS} in one filmstrip")
    config = episodes[0].config
    length = min(e.steps for e in episodes)
    chosen = default_steps(length) if steps is None else check_steps(steps, length)
    fig = Figure(figsize=filmstrip_size(len(episodes), len(chosen)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(episodes), len(chosen), squeeze=False)
    ylabel = cell_axis_labels(config)[1]
    cell_pt = 0.8 * min(FILMSTRIP_FRAME_INCHES) * 72.0 / config.grid_size
    labels = list(row_labels) or [f"seed {e.seed}" for e in episodes]
    for r, (episode, row) in enumerate(zip(episodes, axes, strict=True)):
        for c, (ax, step) in enumerate(zip(row, chosen, strict=True)):
            GridView(ax, config, cell_pt, compact=True).draw(episode.frame(step))
            ax.tick_params(labelsize=6)
            if c == 0:
                ax.set_ylabel(f"{labels[r]}\n{ylabel}", fontsize=7)
            if r == len(episodes) - 1:
                ax.set_xlabel("x (cell index)", fontsize=7)
    aoi_colourbar(fig, config, ax=axes.ravel().tolist(), shrink=0.8)
    fig.legend(handles=legend_handles(config), loc="outside lower center", ncol=4, fontsize=7, frameon=False)
    units = f"return: the test return so far / 1000; one cell is L_c = {config.cell_size_m:g} m"
    fig.suptitle(f"{title}\n{units}" if title else units, fontsize=9)
    return fig


# ====================================================================================== files
def ffmpeg_available() -> bool:
    """Whether matplotlib finds the ``ffmpeg`` program (needed for .mp4)."""
    # lazy: plotting only (import cost of matplotlib)
    from matplotlib import animation

    return bool(animation.writers.is_available("ffmpeg"))


def check_output(out: str | os.PathLike[str], flag: str = "out") -> Path:
    """The file to write, checked before any work: a ``.gif``, ``.mp4`` (with ffmpeg installed) or
    ``.png`` in an existing folder, not a folder itself."""
    path = Path(out)
    suffix = path.suffix.lower()
    if suffix not in (*ANIMATION_SUFFIXES, FILMSTRIP_SUFFIX):
        found = f"unknown file type {suffix!r}" if suffix else "no file type (extension)"
        raise ConfigError(
            f"{flag}: {path.name}: {found}; allowed: .gif (an animation), .mp4 (an animation, needs ffmpeg) "
            "or .png (a filmstrip)"
        )
    if path.is_dir():
        raise ConfigError(f"{flag}: {path} is a folder; allowed: a file path such as {path / ('episode' + suffix)}")
    if not path.parent.is_dir():
        raise ConfigError(f"{flag}: the folder {path.parent} does not exist; allowed: a file in an existing folder")
    if suffix == ".mp4" and not ffmpeg_available():
        raise RiskmarlError(
            f"{flag}: {path.name}: writing .mp4 needs ffmpeg, which is not installed (not on PATH); install ffmpeg "
            "or write a .gif instead"
        )
    return path


@contextmanager
def _suffixed_atomic(out: Path) -> Iterator[Path]:
    """A temporary file with ``out``'s suffix (the movie writers choose the format by it) in a
    temporary folder beside ``out``; on a clean exit it replaces ``out`` atomically."""
    folder = temporary_dir(out)
    try:
        inner = folder / f"frames{out.suffix.lower()}"
        with atomic_path(out) as tmp:
            yield inner
            os.replace(inner, tmp)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _bar(total: int, progress: bool) -> Any:
    # lazy: import cost, only with a progress bar
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="render", unit="frame", disable=not progress or not sys.stderr.isatty(), leave=False)


def check_animation(out: str | os.PathLike[str], fps: int, frames: int) -> Path:
    """The file of an animation of ``frames`` frames at ``fps``, checked before any drawing: a
    ``.gif`` or ``.mp4`` (:func:`check_output`), 1 to 100 fps, 1 to :data:`MAX_FRAMES` frames."""
    path = check_output(out)
    if path.suffix.lower() not in ANIMATION_SUFFIXES:
        raise ConfigError(f"out: {path.name}: an animation is written as .gif or .mp4")
    check_int("fps", fps, 1, 100)
    if frames < 1:
        raise ConfigError("episodes: no episode to draw; allowed: at least one")
    if frames > MAX_FRAMES:
        raise ConfigError(f"episodes: {frames} frames; allowed: at most {MAX_FRAMES} frames in one animation")
    return path


def write_movie(
    fig: Figure, path: Path, fps: int, frames: Iterable[Any], total: int, dpi: int, progress: bool = True
) -> Path:
    """Grab ``fig`` once per item of ``frames`` (an iterable that redraws the figure before it yields
    each frame) into the animation ``path`` checked by :func:`check_animation`: a GIF (matplotlib's
    ``PillowWriter``) or an MP4 (``FFMpegWriter``), written atomically; ``total`` frames for the
    progress bar. :func:`write_animation` and the env-frame animations of :mod:`riskmarl.envs.frames`
    both write through it."""
    # lazy: plotting only (import cost of matplotlib)
    from matplotlib.animation import FFMpegWriter, PillowWriter

    writer: Any = PillowWriter(fps=fps) if path.suffix.lower() == ".gif" else FFMpegWriter(fps=fps)
    bar = _bar(total, progress)
    try:
        with _suffixed_atomic(path) as tmp, writer.saving(fig, str(tmp), dpi):
            for _ in frames:
                writer.grab_frame()
                bar.update(1)
    finally:
        bar.close()
    return path


def write_animation(
    episodes: Sequence[Episode],
    out: str | os.PathLike[str],
    fps: int = DEFAULT_FPS,
    title: str = "",
    progress: bool = True,
) -> Path:
    """Every frame (steps 0 .. T) of each episode, one after the other, as ``out`` (.gif or .mp4):
    ``sum(T + 1)`` frames at ``fps`` frames per second, :data:`ANIMATION_INCHES` at
    :data:`ANIMATION_DPI`. The header names the episode (``title``, episode k of K, its seed)."""
    frames = sum(e.steps + 1 for e in episodes)
    path = check_animation(out, fps, frames)
    view = animation_figure(episodes[0].config)
    view.freeze()

    def draw() -> Iterator[None]:
        for k, episode in enumerate(episodes):
            heading = f"{title + ': ' if title else ''}episode {k + 1} of {len(episodes)} (seed {episode.seed})"
            for step in range(episode.steps + 1):
                view.draw(episode.frame(step), heading)
                yield None

    return write_movie(view.fig, path, fps, draw(), frames, ANIMATION_DPI, progress)


def check_png(out: str | os.PathLike[str]) -> Path:
    """The file of a filmstrip, checked before any drawing: a ``.png`` (:func:`check_output`)."""
    path = check_output(out)
    if path.suffix.lower() != FILMSTRIP_SUFFIX:
        raise ConfigError(f"out: {path.name}: a filmstrip is written as .png")
    return path


def save_png(fig: Figure, path: Path, dpi: int = FILMSTRIP_DPI) -> Path:
    """``fig`` saved atomically as the PNG ``path`` (checked by :func:`check_png`) at ``dpi``."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return path


def write_filmstrip(
    episodes: Sequence[Episode],
    out: str | os.PathLike[str],
    steps: Sequence[int] | None = None,
    title: str = "",
    dpi: int = FILMSTRIP_DPI,
) -> Path:
    """:func:`filmstrip_figure` saved as the PNG ``out`` (:func:`filmstrip_size` at ``dpi``)."""
    path = check_png(out)
    return save_png(filmstrip_figure(episodes, steps, title), path, dpi)


__all__ = [
    "ANIMATION_DPI",
    "DEFAULT_FPS",
    "FILMSTRIP_DPI",
    "MAX_FRAMES",
    "Episode",
    "animation_figure",
    "check_animation",
    "check_output",
    "check_png",
    "check_steps",
    "default_steps",
    "ffmpeg_available",
    "filmstrip_figure",
    "filmstrip_size",
    "play",
    "play_bytes",
    "replay",
    "save_png",
    "write_animation",
    "write_filmstrip",
    "write_movie",
]
