"""Frames of the grid world drawn with matplotlib, and the window of ``render_mode="human"``.

A *frame* (:class:`FrameState`) shows the state after ``t`` steps of an episode (frame 0: the
start): the grid with the risk region shaded, every device as a square whose grey level and
number give its age of information (AoI), every UAV as a numbered disc in its colour (a disc sits
in a corner of its cell, so that the device under it stays readable), a line from each UAV to the
device it served at step ``t``, a red star on each UAV that drew the risk penalty at step ``t``,
and a header with the step, the *return so far* (the paper's test reward summed over steps 1 .. t
and divided by 1000, the unit in which the paper reports returns) and the risk events so far.

- :class:`GridView` holds the artists of one frame on a matplotlib axes and redraws them in place;
- :class:`AnimationFrame`: the figure of an animation or of the human window (grid, header, AoI
  colour bar, legend);
- :class:`HumanViewer`: the window of the PettingZoo environment's ``render_mode="human"``
  (:class:`riskmarl.envs.parallel.UAVParallelEnv`).

Only :class:`HumanViewer` imports pyplot (and with it a GUI backend), when its window opens;
everything else draws on matplotlib's Agg canvas. Episodes, animations and filmstrips, which run
the environment and write files, are :mod:`riskmarl.envs.animate`, above this module and above the
PettingZoo adapter that shows these frames.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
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

from riskmarl.envs.config import EnvConfig
from riskmarl.envs.render import UAV_COLOURS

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
#: The animation's size: 6.4 x 6.0 inches at 80 dpi, 512 x 480 pixels (even, as H.264 needs).
ANIMATION_INCHES = (6.4, 6.0)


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


def aoi_colourbar(fig: Figure, config: EnvConfig, **kwargs: Any) -> None:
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
        aoi_colourbar(fig, config, cax=self.cax)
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


# ====================================================================================== human mode
class HumanViewer:
    """A matplotlib window showing the current state (``render_mode="human"``).

    pyplot, and with it the GUI backend, is imported when the first viewer opens. With an
    interactive backend each :meth:`show` redraws the window and waits ``1 / fps`` seconds; with a
    non-interactive one (Agg) it draws the figure and returns (nothing is shown)."""

    def __init__(self, config: EnvConfig, fps: float) -> None:
        # lazy: pyplot (a GUI backend) only when the window opens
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
    "ANIMATION_INCHES",
    "RETURN_SCALE",
    "AnimationFrame",
    "FrameState",
    "GridView",
    "HumanViewer",
    "aoi_colourbar",
    "cell_axis_labels",
    "legend_handles",
    "status_text",
    "uav_point",
]
