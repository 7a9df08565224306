"""``riskmarl render``: test episodes of a saved policy as an animation (.gif, .mp4) or a filmstrip (.png)."""

from __future__ import annotations

import argparse
from pathlib import Path

from riskmarl.cli.evaluate import resolve_policy
from riskmarl.cli.trust import add_trust_arguments, trust_stored_env
from riskmarl.envs.animate import (
    ANIMATION_DPI,
    DEFAULT_FILMSTRIP_FRAMES,
    DEFAULT_FPS,
    FILMSTRIP_DPI,
    MAX_FILMSTRIP_ROWS,
    MAX_FRAMES,
    check_output,
    check_steps,
    default_steps,
    filmstrip_size,
    play,
    write_animation,
    write_filmstrip,
)
from riskmarl.envs.config import EnvConfig
from riskmarl.envs.frames import ANIMATION_INCHES
from riskmarl.errors import ConfigError
from riskmarl.evaluate import TEST_SEED
from riskmarl.experiments.groups import paper_name
from riskmarl.policy import QPolicy
from riskmarl.text import printable
from riskmarl.validation import check_int, check_seed


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "render",
        help="draw test episodes of a saved policy as an animation (.gif, .mp4) or a filmstrip (.png)",
        description=(
            "Run a saved greedy policy on test episodes of its env and draw them. The UAV world draws annotated "
            "frames: the grid with the risk region, the devices with their age of information (grey level and "
            "number), each UAV with a line to the device it serves at that step, a red star where a UAV draws the "
            "risk penalty, and a header with the step, the return so far (the paper's test return, divided by 1000) "
            "and the risk events so far. Any other env is drawn from its own frames (render_mode='rgb_array'), "
            "played through its parallel API, under a header with the step and the return so far in the env's own "
            "units; an env without that render mode is refused in one line. "
            "--out FILE.gif or FILE.mp4 (needs ffmpeg) writes every step of every episode as an animation "
            f"(UAV world: {ANIMATION_INCHES[0] * ANIMATION_DPI:.0f} x {ANIMATION_INCHES[1] * ANIMATION_DPI:.0f} "
            "pixels; other envs: their frame's size plus a header); FILE.png writes a filmstrip, one row per episode "
            "and one frame per chosen step. Episode k uses the environment seed SEED + k, as `riskmarl evaluate` "
            "does: with the default seed, episode 0 is the first test episode (the one Fig. 6 of the report shows). "
            "See docs/visualisation.md."
        ),
    )
    p.add_argument("path", metavar="RUN|POLICY", help="run folder (its policy.pt), policy file or checkpoint")
    p.add_argument(
        "--out", required=True, metavar="FILE", help="FILE.gif or FILE.mp4 (an animation) or FILE.png (a filmstrip)"
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=1,
        help=(
            f"test episodes to draw (default 1); an animation holds at most {MAX_FRAMES} frames (T + 1 per "
            f"episode: {MAX_FRAMES // 101} episodes of 100 steps), a filmstrip at most {MAX_FILMSTRIP_ROWS} rows"
        ),
    )
    p.add_argument("--seed", type=int, default=TEST_SEED, help=f"seed of episode 0 (default {TEST_SEED})")
    p.add_argument(
        "--fps", type=int, default=None, help=f"frames per second of an animation, 1 .. 100 (default {DEFAULT_FPS})"
    )
    p.add_argument(
        "--steps",
        metavar="LIST",
        default=None,
        help=(
            "the steps a filmstrip shows, comma-separated, increasing, 0 (the start) to T (e.g. 0,10,50,100; "
            f"default: {DEFAULT_FILMSTRIP_FRAMES} evenly spaced from 0 to T)"
        ),
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_trust_arguments(p)
    p.set_defaults(func=run)


def parse_steps(text: str) -> list[int]:
    """``"0,10,50"`` -> ``[0, 10, 50]`` (the range is checked against the episode later)."""
    try:
        return [int(part) for part in text.split(",")]
    except ValueError:
        raise ConfigError(
            f"--steps: {printable(repr(text), 80)} is not a comma-separated list of integers; allowed: e.g. 0,10,50,100"
        ) from None


def run(args: argparse.Namespace) -> int:
    # Every flag is checked before the policy is loaded or anything is drawn.
    out = check_output(args.out, "--out")
    filmstrip = out.suffix.lower() == ".png"
    check_int("--episodes", args.episodes, 1)
    check_seed("--seed", args.seed, args.episodes)
    if filmstrip:
        if args.fps is not None:
            raise ConfigError("--fps: applies to an animation (.gif, .mp4); a .png filmstrip has no frame rate")
        if args.episodes > MAX_FILMSTRIP_ROWS:
            raise ConfigError(
                f"--episodes: {args.episodes}; allowed: at most {MAX_FILMSTRIP_ROWS} for a filmstrip (one row each)"
            )
    elif args.steps is not None:
        raise ConfigError("--steps: applies to a .png filmstrip; an animation (.gif, .mp4) shows every step")
    fps = DEFAULT_FPS if args.fps is None else args.fps
    check_int("--fps", fps, 1, 100)
    steps = parse_steps(args.steps) if args.steps is not None else None

    policy, source = resolve_policy(args.path)
    trust_stored_env(args, policy.env_spec, source)
    algo = policy.meta.get("algo")
    title = f"{paper_name(algo) if isinstance(algo, str) else 'policy'} ({printable(Path(source).as_posix(), 80)})"
    draw = _draw_grid if isinstance(policy.env, EnvConfig) else _draw_env_frames  # annotated frames: UAV world
    for line in draw(policy, source, args, out, fps, steps, title):
        print(line)
    return 0


def _draw_grid(
    policy: QPolicy,
    source: Path,
    args: argparse.Namespace,
    out: Path,
    fps: int,
    steps: list[int] | None,
    title: str,
) -> list[str]:
    """The UAV world's annotated frames (:mod:`riskmarl.envs.animate`); the lines to print."""
    filmstrip = out.suffix.lower() == ".png"
    env = policy.env_config
    length = env.episode_length
    if filmstrip:
        steps = default_steps(length) if steps is None else check_steps(steps, length, "--steps")
    elif args.episodes * (length + 1) > MAX_FRAMES:
        raise ConfigError(
            f"--episodes: {args.episodes} episodes of {length} steps make {args.episodes * (length + 1)} frames; "
            f"allowed: at most {MAX_FRAMES} frames ({max(1, MAX_FRAMES // (length + 1))} episodes of this scenario)"
        )
    episodes = play(policy.actor(), env, args.episodes, args.seed)
    lines = []
    if filmstrip:
        assert steps is not None
        write_filmstrip(episodes, out, steps, title=title)
        width, height = filmstrip_size(len(episodes), len(steps))
        size = f"{width * FILMSTRIP_DPI:.0f} x {height * FILMSTRIP_DPI:.0f} pixels"
        shown = ",".join(map(str, steps))
        lines.append(f"filmstrip: {out} ({len(episodes)} row(s) of {len(steps)} frames at steps {shown}; {size})")
    else:
        write_animation(episodes, out, fps, title=title, progress=not args.no_progress)
        frames = sum(e.steps + 1 for e in episodes)
        lines.append(
            f"animation: {out} ({len(episodes)} episode(s), {frames} frames at {fps} fps, {frames / fps:.1f} s)"
        )
    lines.append(f"policy: {printable(str(source))}; risk: {policy.risk}")
    for k, episode in enumerate(episodes):
        inside = int(episode.in_risk_region.any(axis=1).sum())
        lines.append(
            f"  episode {k} (seed {episode.seed}): test return / 1000 {episode.test_return:.4f}, "
            f"{int(episode.risk_event.sum())} risk events, {inside} of {episode.steps} steps with a UAV in the "
            "risk region"
        )
    return lines


def _draw_env_frames(
    policy: QPolicy,
    source: Path,
    args: argparse.Namespace,
    out: Path,
    fps: int,
    steps: list[int] | None,
    title: str,
) -> list[str]:
    """Any other env from its own ``rgb_array`` frames (:mod:`riskmarl.envs.env_frames`), played through
    its parallel API by :class:`~riskmarl.policy.ParallelPolicy`; the lines to print."""
    # lazy: import cost: PettingZoo and matplotlib only for this path
    from riskmarl.envs.env_frames import (
        close_env,
        filmstrip_frames_size,
        play_frames,
        rgb_env,
        write_frames_animation,
        write_frames_filmstrip,
    )
    from riskmarl.envs.meta import env_meta
    from riskmarl.policy import ParallelPolicy

    spec = policy.env_spec
    assert spec is not None
    meta = env_meta(spec)
    filmstrip = out.suffix.lower() == ".png"
    env = rgb_env(spec)
    try:
        limit = None if filmstrip else MAX_FRAMES
        act = ParallelPolicy(policy, env=env)
        episodes = play_frames(env, act, args.episodes, args.seed, spec.ref.text(), max_frames=limit)
    finally:
        close_env(env)
    lines = []
    if filmstrip:
        length = min(e.steps for e in episodes)
        steps = default_steps(length) if steps is None else check_steps(steps, length, "--steps")
        write_frames_filmstrip(episodes, out, meta, steps, title=title)
        width, height = filmstrip_frames_size(len(episodes), len(steps))
        size = f"{width * FILMSTRIP_DPI:.0f} x {height * FILMSTRIP_DPI:.0f} pixels"
        shown = ",".join(map(str, steps))
        lines.append(f"filmstrip: {out} ({len(episodes)} row(s) of {len(steps)} frames at steps {shown}; {size})")
    else:
        write_frames_animation(episodes, out, meta, fps, title=title, progress=not args.no_progress)
        frames = sum(e.steps + 1 for e in episodes)
        lines.append(
            f"animation: {out} ({len(episodes)} episode(s), {frames} frames at {fps} fps, {frames / fps:.1f} s; "
            "the env's own rgb_array frames)"
        )
    lines.append(f"policy: {printable(str(source))}; risk: {policy.risk}; env: {printable(spec.text(), 160)}")
    label = meta.return_label("return")
    for k, episode in enumerate(episodes):
        lines.append(
            f"  episode {k} (seed {episode.seed}): {label} {meta.scaled(episode.return_so_far(episode.steps)):.4f}, "
            f"{episode.steps} steps"
        )
    return lines
