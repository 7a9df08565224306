"""Episode-steps per second of the batched core at B = 1, 100, 1000, and of the PettingZoo adapter.

The adapter steps the same episodes one at a time (one ``ParallelEnv`` per episode, dict actions),
which is how a per-episode simulator is driven. Both are measured in this run, side by side, on
pre-drawn uniform random actions, so the ratio is independent of the machine's speed.

    python benchmarks/env_throughput.py [--scenario paper-2uav] [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from riskmarl.envs import make, make_vector


def time_core(scenario: str, num_envs: int, min_seconds: float) -> float:
    env = make_vector(scenario, num_envs=num_envs)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, env.n_actions, size=(64, num_envs, env.n_uavs))
    steps, start = 0, time.perf_counter()
    while True:
        for k in range(64):
            env.step(actions[k])
        steps += 64
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return steps * num_envs / elapsed


def time_adapter(scenario: str, min_seconds: float) -> float:
    env = make(scenario)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    n_actions = env.action_space("uav_0").n
    agents = list(env.possible_agents)
    draws = rng.integers(0, n_actions, (256, len(agents)))
    pool = [{a: int(v) for a, v in zip(agents, row, strict=True)} for row in draws]
    steps, seed, start = 0, 0, time.perf_counter()
    while True:
        for k in range(256):
            if not env.agents:
                seed += 1
                env.reset(seed=seed)
            env.step(pool[k])
        steps += 256
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="paper-2uav")
    parser.add_argument("--seconds", type=float, default=1.0, help="minimum time per measurement")
    args = parser.parse_args()
    adapter = time_adapter(args.scenario, args.seconds)
    print(f"scenario {args.scenario}")
    print(f"{'engine':<34} {'episode-steps/s':>16} {'vs adapter':>11}")
    print(f"{'PettingZoo adapter (one episode)':<34} {adapter:>16,.0f} {1.0:>10.1f}x")
    for b in (1, 100, 1000):
        rate = time_core(args.scenario, b, args.seconds)
        print(f"{f'batched core, B = {b}':<34} {rate:>16,.0f} {rate / adapter:>10.1f}x")


if __name__ == "__main__":
    main()
