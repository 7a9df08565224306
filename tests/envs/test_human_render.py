"""The PettingZoo environment's render_mode="human": a matplotlib window drawn at reset and at
every step (checked with the non-interactive Agg backend), pyplot imported only when it opens."""

from __future__ import annotations

import subprocess
import sys

import matplotlib
import numpy as np
import pytest

from riskmarl.envs import make
from riskmarl.envs.parallel import UAVParallelEnv
from riskmarl.errors import RiskmarlError


def test_render_modes_follow_the_conventions() -> None:
    assert UAVParallelEnv.metadata["render_modes"] == ["rgb_array", "human"]
    assert UAVParallelEnv.metadata["render_fps"] > 0
    with pytest.raises(RiskmarlError, match=r"render_mode: 'ansi' is not supported; allowed: None, 'rgb_array' or"):
        make("paper-2uav", render_mode="ansi")


def test_human_mode_draws_each_step_with_agg() -> None:
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = make("paper-2uav", render_mode="human", episode_length=3)
    assert env._viewer is None  # no window before the first reset
    env.reset(seed=0)
    viewer = env._viewer
    assert viewer is not None and viewer.figure.number in plt.get_fignums() and not viewer.interactive
    assert viewer.frame.status.get_text().startswith("step 0 of 3   return so far (/ 1000): 0.0000")
    serve = {"uav_0": 5 * 0 + 1, "uav_1": 5 * env.config.n_devices}  # uav_0 serves device 0, uav_1 none
    _, _, _, _, infos = env.step(serve)
    assert env.render() is None  # human mode draws; it returns nothing
    status = viewer.frame.status.get_text()
    expected = infos["uav_0"]["test_reward"] / 1000
    assert status.startswith(f"step 1 of 3   return so far (/ 1000): {expected:.4f}")
    view = viewer.frame.view
    (segment,) = view.links.get_segments()  # one link: uav_0 to device 0
    np.testing.assert_allclose(segment[-1], env.config.devices[0])
    assert view.numbers[0].get_text() == "1" and view.numbers[1].get_text() == "2"
    # The figure was drawn: its canvas holds a rendered frame of the figure's size.
    width, height = viewer.figure.canvas.get_width_height()
    pixels = np.asarray(viewer.figure.canvas.buffer_rgba())
    assert pixels.shape == (height, width, 4) and pixels.min() < 255
    env.close()
    assert env._viewer is None and viewer.figure.number not in plt.get_fignums()


def test_no_gui_backend_is_imported_with_the_environment() -> None:
    code = (
        "import sys\n"
        "import riskmarl.envs, riskmarl.envs.animate\n"
        "env = riskmarl.envs.make('paper-2uav', render_mode='human')\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
