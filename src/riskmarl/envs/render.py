"""Drawing the grid world as an RGB array, with numpy only."""

from __future__ import annotations

import numpy as np

from riskmarl.envs.config import EnvConfig

CELL_PX = 32
#: Largest side of a rendered image: large grids get smaller cells (at least 1 pixel).
MAX_IMAGE_PX = 4096
BACKGROUND = (255, 255, 255)
GRID_LINE = (200, 200, 200)
RISK = (250, 200, 200)
DEVICE = (30, 30, 30)
UAV_COLOURS = ((31, 119, 180), (44, 160, 44), (255, 127, 14), (148, 103, 189), (140, 86, 75), (227, 119, 194))


def render_rgb(config: EnvConfig, positions: np.ndarray, cell_px: int | None = None) -> np.ndarray:
    """An image ``[H, W, 3]`` uint8 of the grid: risk cells shaded, devices as crosses, UAVs as
    filled squares (one colour per UAV). ``positions`` is ``[I, 2]`` cells. y grows upwards.

    ``cell_px`` (default: :data:`CELL_PX`, or fewer so that the image side stays within
    :data:`MAX_IMAGE_PX`) is the side of one cell in pixels.
    """
    g = config.grid_size
    if cell_px is None:
        cell_px = max(1, min(CELL_PX, MAX_IMAGE_PX // g))
    img = np.full((g * cell_px, g * cell_px, 3), BACKGROUND, dtype=np.uint8)

    def cell_slice(x: int, y: int, margin: int = 0) -> tuple[slice, slice]:
        row = g - 1 - y  # image rows grow downwards
        return (
            slice(row * cell_px + margin, (row + 1) * cell_px - margin),
            slice(x * cell_px + margin, (x + 1) * cell_px - margin),
        )

    for x, y in config.risk_cells:
        img[cell_slice(x, y)] = RISK
    if cell_px >= 4:  # smaller cells would be all grid line
        img[::cell_px, :] = GRID_LINE
        img[:, ::cell_px] = GRID_LINE
    k = np.arange(cell_px // 4, cell_px - cell_px // 4)
    for x, y in config.devices:
        rows, cols = cell_slice(x, y)
        img[rows.start + k, cols.start + k] = DEVICE
        img[rows.start + k, cols.start + cell_px - 1 - k] = DEVICE
    for i, (x, y) in enumerate(np.asarray(positions).reshape(-1, 2)):
        img[cell_slice(int(x), int(y), margin=cell_px // 5)] = UAV_COLOURS[i % len(UAV_COLOURS)]
    return img
