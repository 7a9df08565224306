"""Pictures of episodes of the grid world, drawn with matplotlib: frames, animations, filmstrips.

A *frame* shows the state after ``t`` steps of an episode (frame 0: the start): the grid with the
risk region shaded, every device as a square whose grey level and number give its age of
information (AoI), every UAV as a numbered disc in its colour (a disc sits in a corner of its cell,
so that the device under it stays readable), a line from each UAV to the device it served at step
``t``, a red star on each UAV that drew the risk penalty at step ``t``, and a header with the step,
the *return so far* (the paper's test reward summed over steps 1 .. t and divided by 1000, the unit
in which the paper reports returns) and the risk events so far.

- :class:`Episode` holds what the frames draw, for one episode. :func:`play` runs an action
  function (``obs [K, S] -> actions [K, I]``, e.g. ``QPolicy.actor()``) on ``K`` episodes at once,
  episode ``k`` with the environment seed ``seed + k`` like the test rollouts of
  :mod:`riskmarl.evaluate`; :func:`replay` steps the environment through recorded actions (a
  cell's ``trajectory.npz``): given its seed and the actions the environment is deterministic, so
  the recorded episode comes back, risk draws included.
- :class:`GridView` holds the artists of one frame on a matplotlib axes and redraws them in place.
- :func:`filmstrip_figure`: frames at chosen steps, one row per episode (``riskmarl render ... --out
  strip.png`` and the report's Fig. 6 section); :func:`write_filmstrip` saves it as a PNG.
- :func:`write_animation`: every frame of some episodes as a GIF (matplotlib's ``PillowWriter``;
  Pillow comes with matplotlib) or an MP4 (``FFMpegWriter``, which needs the ``ffmpeg`` program).
- :class:`HumanViewer`: the window of the PettingZoo environment's ``render_mode="human"``.

Only :class:`HumanViewer` imports pyplot (and with it a GUI backend), when its window opens;
everything else draws on matplotlib's Agg canvas. Files are written atomically
(:mod:`riskmarl.io`).
"""

from __future__ import annotations

import math
import os
import shutil
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon, Rectangle

from riskmarl.envs.config import N_DIRECTIONS, EnvConfig
from riskmarl.envs.render import UAV_COLOURS
from riskmarl.envs.uav import VectorUAVEnv
from riskmarl.errors import ConfigError, RiskmarlError
from riskmarl.io import atomic_path, temporary_dir
from riskmarl.validation import check_int, check_seed

#: Returns are shown divided by this (the paper's unit; :data:`riskmarl.evaluate.RETURN_SCALE`).
RETURN_SCALE = 1000.0
#: The UAVs' colours (those of the ``rgb_array`` rendering), as matplotlib colours.
UAV_HEX = tuple("#{:02x}{:02x}{:02x}".format(*rgb) for rgb in UAV_COLOURS)
RISK_FACE = "#f4b6b6"
EVENT_COLOUR = "#e00000"
#: Devices are grey: light when fresh (AoI 1), black at A_max; it clashes with no UAV colour.
AOI_CMAP = "Greys"
#: Where each UAV's disc sits in its cell (cycled for more UAVs), in cells from the cell's centre.
UAV_OFFSETS = ((0.25, 0.25), (-0.25, 0.25), (-0.25, -0.25), (0.25, -0.25))
UAV_RADIUS = 0.2
DEVICE_HALF = 0.27
#: Memory the per-step records of :func:`play` may take.
MAX_PLAY_BYTES = 2**30
#: The most frames one animation may hold (Pillow keeps every GIF frame in memory, ~0.7 MiB each).
MAX_FRAMES = 1000
#: The most rows (episodes) and columns (steps) of a filmstrip.
MAX_FILMSTRIP_ROWS = 20
MAX_FILMSTRIP_COLUMNS = 20
#: Frames of a filmstrip when no steps are given: evenly spaced from the start to the last step.
DEFAULT_FILMSTRIP_FRAMES = 6
#: The animation's size: 6.4 x 6.0 inches at 80 dpi, 512 x 480 pixels (even, as H.264 needs).
ANIMATION_INCHES = (6.4, 6.0)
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
class FrameState:
    """What one frame shows: the state after ``step`` steps and what happened at that step."""

    positions: np.ndarray  # [I, 2] cells
    aoi: np.ndarray  # [M] steps
    served: np.ndarray  # [I] the device each UAV served at this step; M = none (and at the start)
    risk_event: np.ndarray  # [I] bool: drew the risk penalty at this step
    step: int
    episode_length: int
    return_so_far: float  # the test return of steps 1 .. step, / 1000
    risk_events: int  # penalties drawn in steps 1 .. step, all UAVs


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
    """Memory of :func:`play`'s records for ``episodes`` episodes, in bytes."""
    t, i, m = config.episode_length, config.n_uavs, config.n_devices
    return episodes * (t + 1) * (i * 2 * 8 + m * 8 + i * 8 + 2 * i + 8)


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
    """Step ``episodes`` episodes (seeds ``seed + k``) with ``choose(t, obs [K, S]) -> actions [K, I]``."""
    env = VectorUAVEnv(config, num_envs=episodes, autoreset=False)
    obs, _ = env.reset(seed=seed)
    t_max, i = config.episode_length, config.n_uavs
    positions = np.zeros((t_max + 1, episodes, i, 2), dtype=np.int64)
    aoi = np.zeros((t_max + 1, episodes, config.n_devices), dtype=np.int64)
    actions = np.zeros((t_max, episodes, i), dtype=np.int64)
    risk_event = np.zeros((t_max, episodes, i), dtype=bool)
    in_risk = np.zeros((t_max, episodes, i), dtype=bool)
    reward = np.zeros((t_max, episodes))
    positions[0], aoi[0] = env.positions, obs[:, 2 * i :]
    steps = t_max
    for t in range(t_max):
        act = np.asarray(choose(t, obs))
        obs, _, terminations, truncations, info = env.step(act)
        actions[t], risk_event[t], in_risk[t] = act, info["risk_event"], info["in_risk_region"]
        reward[t] = info["test_reward"]
        positions[t + 1], aoi[t + 1] = env.positions, obs[:, 2 * i :]
        if np.any(terminations | truncations):  # every episode of a scenario has the same length
            steps = t + 1
            break
    return [
        Episode(
            config,
            seed + k,
            positions[: steps + 1, k],
            aoi[: steps + 1, k],
            actions[:steps, k],
            risk_event[:steps, k],
            in_risk[:steps, k],
            reward[:steps, k],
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
def _star(centre: tuple[float, float], radius: float, points: int = 5) -> np.ndarray:
    """The vertices ``[2 points, 2]`` of a star around ``centre``."""
    angles = np.pi / 2 + np.arange(2 * points) * np.pi / points
    radii = np.where(np.arange(2 * points) % 2 == 0, radius, 0.45 * radius)
    return np.stack([centre[0] + radii * np.cos(angles), centre[1] + radii * np.sin(angles)], axis=1)


def uav_point(i: int, cell: Sequence[float]) -> tuple[float, float]:
    """Where UAV ``i``'s disc is drawn in its cell (a corner, so that the cell's device stays visible)."""
    dx, dy = UAV_OFFSETS[i % len(UAV_OFFSETS)]
    return float(cell[0]) + dx, float(cell[1]) + dy


def cell_axis_labels(config: EnvConfig) -> tuple[str, str]:
    """The axis labels of a grid picture: cell indices, with the cell side L_c in metres."""
    return f"x (cell index; one cell is L_c = {config.cell_size_m:g} m)", "y (cell index)"


def status_text(state: FrameState, compact: bool = False) -> str:
    """The frame's header: step, return so far (/ 1000) and risk events so far."""
    events = f"{state.risk_events} risk event{'' if state.risk_events == 1 else 's'}"
    if compact:
        return f"step {state.step}: return {state.return_so_far:.3f}\n{events}"
    return (
        f"step {state.step} of {state.episode_length}   return so far (/ 1000): {state.return_so_far:.4f}   "
        f"{events} so far"
    )


class GridView:
    """The artists of one frame on ``ax``: built once, redrawn in place by :meth:`draw`.

    ``cell_pt`` is the side of a cell in points (for the size of the AoI numbers, which are left
    out below 4-point type); ``compact`` chooses the short header (for filmstrips).
    """

    def __init__(self, ax: Axes, config: EnvConfig, cell_pt: float, compact: bool = False) -> None:
        self.ax, self.config, self.compact = ax, config, compact
        g = config.grid_size
        self.norm = Normalize(vmin=1.0, vmax=float(max(config.aoi_max, 2)))
        ax.set_xlim(-0.5, g - 0.5)
        ax.set_ylim(-0.5, g - 0.5)
        ax.set_aspect("equal")
        step = max(1, math.ceil(g / 10))
        ax.set_xticks(range(0, g, step))
        ax.set_yticks(range(0, g, step))
        risk = PatchCollection(
            [Rectangle((x - 0.5, y - 0.5), 1.0, 1.0) for x, y in config.risk_cells],
            facecolor=RISK_FACE,
            edgecolor="none",
            zorder=0,
        )
        ax.add_collection(risk)
        #: The artists that never change (drawn once into an animation's background).
        self.static: list[Artist] = [risk]
        if g <= 50:  # cell borders
            edges = np.arange(-0.5, g, 1.0)
            lines = [[(e, -0.5), (e, g - 0.5)] for e in edges] + [[(-0.5, e), (g - 0.5, e)] for e in edges]
            borders = LineCollection(lines, colors="#d0d0d0", linewidths=0.5, zorder=1)
            ax.add_collection(borders)
            self.static.append(borders)
        side = 2 * DEVICE_HALF
        self.devices = PatchCollection(
            [Rectangle((x - DEVICE_HALF, y - DEVICE_HALF), side, side) for x, y in config.devices],
            cmap=AOI_CMAP,
            norm=self.norm,
            edgecolor="black",
            linewidth=0.6,
            zorder=2,
        )
        self.devices.set_array(np.ones(config.n_devices))
        ax.add_collection(self.devices)
        size = 0.32 * cell_pt
        self.numbers = []
        if size >= 4.0:
            for x, y in config.devices:
                self.numbers.append(ax.text(x, y, "", ha="center", va="center", fontsize=size, zorder=3))
        self.links = LineCollection([], linewidths=1.8, alpha=0.9, zorder=4)
        ax.add_collection(self.links)
        self.uavs: list[Circle] = []
        self.labels = []
        self.stars: list[Polygon] = []
        for i in range(config.n_uavs):
            colour = UAV_HEX[i % len(UAV_HEX)]
            disc = Circle((0.0, 0.0), UAV_RADIUS, facecolor=colour, edgecolor="black", linewidth=0.8, zorder=5)
            ax.add_patch(disc)
            self.uavs.append(disc)
            label = ax.text(
                0.0,
                0.0,
                str(i + 1),
                ha="center",
                va="center",
                color="white",
                fontsize=max(size * 0.8, 3.0),
                fontweight="bold",
                zorder=6,
            )
            self.labels.append(label)
            star = Polygon(
                _star((0.0, 0.0), 0.42),
                closed=True,
                facecolor=EVENT_COLOUR,
                edgecolor="black",
                linewidth=0.6,
                zorder=4.5,
                visible=False,
            )
            ax.add_patch(star)
            self.stars.append(star)
        self.title = ax.set_title("", fontsize=7 if compact else 9)
        #: The artists that :meth:`draw` changes.
        self.dynamic: list[Artist] = [self.devices, *self.numbers, self.links, *self.uavs, *self.labels, *self.stars]

    def draw(self, state: FrameState) -> None:
        """Show ``state`` (the figure is redrawn by its next draw or save)."""
        m = self.config.n_devices
        aoi = np.asarray(state.aoi, dtype=np.float64)
        self.devices.set_array(aoi)
        for text, value in zip(self.numbers, aoi, strict=True):
            text.set_text(f"{value:.0f}")
            text.set_color("white" if self.norm(value) > 0.5 else "black")  # readable on dark grey
        segments, colours = [], []
        for i, (cell, device, event) in enumerate(zip(state.positions, state.served, state.risk_event, strict=True)):
            point = uav_point(i, cell)
            self.uavs[i].center = point
            self.labels[i].set_position(point)
            self.stars[i].set_xy(_star(point, 0.42))
            self.stars[i].set_visible(bool(event))
            if int(device) < m:
                segments.append([point, self.config.devices[int(device)]])
                colours.append(UAV_HEX[i % len(UAV_HEX)])
        self.links.set_segments(segments)
        self.links.set_colors(colours)
        self.title.set_text(status_text(state, self.compact))


def legend_handles(config: EnvConfig) -> list[Any]:
    """Proxy artists for a frame's legend: risk region, device, UAVs, link, risk event."""
    handles: list[Any] = [
        Patch(facecolor=RISK_FACE, edgecolor="none", label="risk region"),
        Patch(facecolor="#bbbbbb", edgecolor="black", label="device (grey level and number: AoI)"),
    ]
    for i in range(config.n_uavs):
        colour = UAV_HEX[i % len(UAV_HEX)]
        handles.append(
            Line2D(
                [],
                [],
                marker="o",
                linestyle="none",
                markerfacecolor=colour,
                markeredgecolor="black",
                markersize=8,
                label=f"UAV {i + 1}",
            )
        )
    handles.append(Line2D([], [], color="#555555", linewidth=1.8, label="serves (this step)"))
    handles.append(
        Line2D(
            [],
            [],
            marker="*",
            linestyle="none",
            markerfacecolor=EVENT_COLOUR,
            markeredgecolor="black",
            markersize=11,
            label="risk event (this step)",
        )
    )
    return handles


def _aoi_colourbar(fig: Figure, config: EnvConfig, **kwargs: Any) -> None:
    mappable = ScalarMappable(norm=Normalize(1.0, float(max(config.aoi_max, 2))), cmap=AOI_CMAP)
    bar = fig.colorbar(mappable, **kwargs)
    bar.set_label("AoI (steps)", fontsize=8)
    bar.ax.tick_params(labelsize=7)


class AnimationFrame:
    """The figure of an animation (or of the human window): one grid, a two-line header, the AoI
    colour bar and the legend, at fixed places so that frames do not jitter."""

    def __init__(self, fig: Figure, config: EnvConfig) -> None:
        self.fig = fig
        width, height = fig.get_size_inches()
        ax = fig.add_axes((0.1, 0.2, 0.68, 0.7))
        xlabel, ylabel = cell_axis_labels(config)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.tick_params(labelsize=7)
        side_in = min(0.68 * width, 0.7 * height)
        self.view = GridView(ax, config, cell_pt=side_in * 72.0 / config.grid_size)
        self.view.title.set_visible(False)  # the header shows the status
        self.cax = fig.add_axes((0.84, 0.24, 0.025, 0.62))
        _aoi_colourbar(fig, config, cax=self.cax)
        self.legend = fig.legend(
            handles=legend_handles(config), loc="lower center", ncol=3, fontsize=7, frameon=False, borderaxespad=0.3
        )
        self.heading = fig.text(0.5, 0.975, "", ha="center", va="top", fontsize=10)
        self.status = fig.text(0.5, 0.935, "", ha="center", va="top", fontsize=8.5)

    def draw(self, state: FrameState, heading: str) -> None:
        self.view.draw(state)
        self.heading.set_text(heading)
        self.status.set_text(status_text(state))

    def freeze(self) -> None:
        """Draw what never changes (grid, risk region, axes, colour bar, legend) once, as a
        background image, and hide it, so that each frame draws only what changes (about ten
        times faster). For files only: the background has the figure's size and dpi, which a
        window may change."""
        view, fig = self.view, self.fig
        moving = [*view.dynamic, self.heading, self.status]
        shown = [a.get_visible() for a in moving]
        for artist in moving:
            artist.set_visible(False)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        background = np.asarray(canvas.buffer_rgba()).copy()
        for artist, visible in zip(moving, shown, strict=True):
            artist.set_visible(visible)
        ax = view.ax
        for artist in (*view.static, ax.patch, ax.xaxis, ax.yaxis, *ax.spines.values(), self.cax, self.legend):
            artist.set_visible(False)
        fig.patch.set_visible(False)
        fig.figimage(background, xo=0, yo=0, origin="upper", zorder=-1)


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
    _aoi_colourbar(fig, config, ax=axes.ravel().tolist(), shrink=0.8)
    fig.legend(handles=legend_handles(config), loc="outside lower center", ncol=4, fontsize=7, frameon=False)
    units = f"return: the test return so far / 1000; one cell is L_c = {config.cell_size_m:g} m"
    fig.suptitle(f"{title}\n{units}" if title else units, fontsize=9)
    return fig


# ====================================================================================== files
def ffmpeg_available() -> bool:
    """Whether matplotlib finds the ``ffmpeg`` program (needed for .mp4)."""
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


# ====================================================================================== human mode
class HumanViewer:
    """A matplotlib window showing the current state (``render_mode="human"``).

    pyplot, and with it the GUI backend, is imported when the first viewer opens. With an
    interactive backend each :meth:`show` redraws the window and waits ``1 / fps`` seconds; with a
    non-interactive one (Agg) it draws the figure and returns (nothing is shown)."""

    def __init__(self, config: EnvConfig, fps: float) -> None:
        import matplotlib.pyplot as plt

        self._plt = plt
        self.fps = float(fps)
        self.figure = plt.figure(figsize=ANIMATION_INCHES)
        self.frame = AnimationFrame(self.figure, config)
        manager = self.figure.canvas.manager
        if manager is not None:
            manager.set_window_title("riskmarl: UAV grid world")

    @property
    def is_open(self) -> bool:
        return bool(self._plt.fignum_exists(self.figure.number))

    @property
    def interactive(self) -> bool:
        """Whether the figure's canvas belongs to a GUI toolkit (Qt, Tk, GTK, macOS, wx)."""
        return getattr(self.figure.canvas, "required_interactive_framework", None) is not None

    def show(self, state: FrameState, heading: str) -> None:
        self.frame.draw(state, heading)
        if self.interactive:
            self.figure.canvas.draw_idle()
            self._plt.pause(1.0 / self.fps)  # shows the window (not blocking) and runs its events
        else:
            self.figure.canvas.draw()

    def close(self) -> None:
        self._plt.close(self.figure)


__all__ = [
    "ANIMATION_DPI",
    "ANIMATION_INCHES",
    "DEFAULT_FPS",
    "FILMSTRIP_DPI",
    "MAX_FRAMES",
    "AnimationFrame",
    "Episode",
    "FrameState",
    "GridView",
    "HumanViewer",
    "animation_figure",
    "cell_axis_labels",
    "check_animation",
    "check_output",
    "check_png",
    "check_steps",
    "default_steps",
    "ffmpeg_available",
    "filmstrip_figure",
    "filmstrip_size",
    "legend_handles",
    "play",
    "play_bytes",
    "replay",
    "save_png",
    "status_text",
    "write_animation",
    "write_filmstrip",
    "write_movie",
]
