"""Time the paper's dataset collection: 300 episodes (30,000 steps) of online DQN on paper-2uav.

Prints the wall time of the online collection (target on the project's 2-core machine: <= 60 s;
the authors' code takes about 420 s there), the time per step split into its parts, and the rate
of the random tier (batched rollouts) in transitions per second.

    .venv/bin/python benchmarks/collect.py               # the full 300 episodes
    .venv/bin/python benchmarks/collect.py --episodes 50 # shorter

The floor of one online step is the arithmetic of the networks: per gradient step, the online
forward and backward (about 3x the forward FLOPs) plus the target forward, over a batch of 32,
plus one forward of batch 1 to act; the script prints that count and the rate it implies.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from riskmarl.data import collect_dataset, dataset_card, load_dataset
from riskmarl.data.online_dqn import OnlineDQN, OnlineDQNConfig
from riskmarl.envs import VectorUAVEnv, resolve


def _per_call_us(fn: Callable[[], object], repeats: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats * 1e6


def parts(scenario: str) -> None:
    """Microbenchmarks of one online step's parts (1 thread)."""
    env_config = resolve(scenario)
    config = OnlineDQNConfig()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    try:
        agents = OnlineDQN(env_config, config, seed=0)
        b, s, i = config.batch_size, env_config.state_dim, env_config.n_uavs
        gen = torch.Generator().manual_seed(0)
        obs = torch.randint(0, 10, (b, s), generator=gen).float()
        actions = torch.randint(0, env_config.n_actions, (b, i), generator=gen)
        rewards = -torch.rand(b, generator=gen) * 20
        dones = torch.zeros(b)
        update = _per_call_us(lambda: agents.update(obs, actions, rewards, obs, dones), 300)
        act = _per_call_us(lambda: agents.greedy(obs[:1].numpy()), 1000)
        env = VectorUAVEnv(env_config, num_envs=1)
        env.reset(seed=0)
        zero = np.zeros((1, i), np.int64)
        step = _per_call_us(lambda: env.step(zero), 2000)
        flops = agents.net.flops_per_sample()
        update_flops = 4 * flops * b  # online forward + backward (~3x) + target forward
        matmul_us = _per_call_us(lambda: agents.target(obs), 300)
        gflops = flops * b / (matmul_us * 1e-6) / 1e9
    finally:
        torch.set_num_threads(threads)
        torch.set_flush_denormal(False)
    print(f"  one gradient step (all {i} agents)  {update:8.1f} us")
    print(f"  one greedy action (batch 1)       {act:8.1f} us")
    print(f"  one environment step (batch 1)    {step:8.1f} us")
    floor_us = update_flops / (gflops * 1e9) * 1e6
    print(
        f"  floor: {update_flops / 1e6:.1f} MFLOP per gradient step; the target forward alone runs at "
        f"{gflops:.1f} GFLOP/s here, so the arithmetic needs >= {floor_us:.0f} us; "
        f"the gradient step takes {update / floor_us:.1f}x that"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=300, help="online DQN episodes (default 300)")
    parser.add_argument("--random-episodes", type=int, default=3000, help="random-tier episodes (default 3000)")
    parser.add_argument("--scenario", default="paper-2uav")
    args = parser.parse_args()

    env_config = resolve(args.scenario)
    steps = args.episodes * env_config.episode_length
    print(f"scenario {args.scenario}, torch {torch.__version__}, {torch.get_num_threads()} threads available")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "online.h5"
        start = time.perf_counter()
        collect_dataset(env_config, out, episodes=args.episodes, seed=0, progress=False)
        online_s = time.perf_counter() - start
        card = dataset_card(load_dataset(out))
        print(
            f"online-dqn: {args.episodes} episodes = {steps} steps in {online_s:.1f} s "
            f"({steps / online_s:.0f} steps/s; {online_s / steps * 1e6:.0f} us per step); "
            f"dataset {card['transitions']} rows, behaviour test return {card['behaviour_return']['mean']:.3f}"
        )
        if args.episodes != 300:
            print(f"  extrapolated to 300 episodes: {online_s * 300 / args.episodes:.1f} s (target <= 60 s)")

        out = Path(tmp) / "random.h5"
        start = time.perf_counter()
        collect_dataset(
            env_config, out, "random", fraction=1.0, start=0.0, episodes=args.random_episodes, progress=False
        )
        random_s = time.perf_counter() - start
        rows = args.random_episodes * env_config.episode_length
        print(
            f"random: {args.random_episodes} episodes = {rows} transitions in {random_s:.2f} s "
            f"({rows / random_s:,.0f} transitions/s, including the HDF5 write)"
        )
    print("parts of one online step:")
    parts(args.scenario)


if __name__ == "__main__":
    main()
