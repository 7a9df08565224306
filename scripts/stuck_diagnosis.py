"""Where a trained policy's worst test episodes come from (docs/experiments.md, "Stuck episodes").

    python scripts/stuck_diagnosis.py RUN [--dataset FILE] [--episodes 300] [--seed 123]

RUN is a run folder of ``riskmarl train`` (its ``policy.pt``; its dataset from ``config.json``
unless ``--dataset`` is given). Prints, for the policy as it is and for the same policy acting on
states clipped to the dataset's range (``clip_observations``, no retraining): the average and
CVaR_0.15 return, the stuck episodes, the episodes below -2.5; and, for the policy as it is, what
the worst 15 % of the episodes lose per term (AoI, power, risk penalty) against the others, and
how many of them reach a mean AoI above the largest AoI in the dataset.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from riskmarl.data import load_dataset
from riskmarl.evaluate import CVAR_LEVEL, RETURN_SCALE, rollout, stuck_episodes
from riskmarl.policy import load_policy, observation_box
from riskmarl.risk import empirical_cvar


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path)
    parser.add_argument("--dataset", type=Path, default=None)
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args()
    policy = load_policy(args.run / "policy.pt")
    dataset_path = args.dataset or Path(json.loads((args.run / "config.json").read_text())["train"]["dataset"])
    data = load_dataset(dataset_path)
    env = policy.env_config
    i = env.n_uavs
    low, high = observation_box(data.observations, data.next_observations)
    data_aoi_max = float(high[2 * i :].max())
    act = policy.actor()
    clipped = lambda o: act(np.clip(o, low, high))  # noqa: E731
    for name, fn in (("as trained", act), ("states clipped to the dataset's range", clipped)):
        r = rollout(fn, env, episodes=args.episodes, seed=args.seed, record_positions=True)
        assert r.positions is not None
        ret = r.episode_returns()
        cvar = empirical_cvar(ret, CVAR_LEVEL) / RETURN_SCALE
        stuck = 100 * stuck_episodes(r.positions).mean()
        below = 100 * np.mean(ret / RETURN_SCALE < -2.5)
        print(
            f"{name}: average {ret.mean() / RETURN_SCALE:.3f}, CVaR_0.15 {cvar:.3f}, "
            f"stuck {stuck:.1f} %, below -2.5 {below:.1f} %"
        )
        if name != "as trained":
            continue
        order = np.argsort(ret)
        tail, rest = order[: int(np.ceil(CVAR_LEVEL * ret.size))], order[int(np.ceil(CVAR_LEVEL * ret.size)) :]
        terms = {
            "AoI": r.mean_aoi.sum(axis=0),
            "power": r.sum_power.sum(axis=0) / i,
            "risk penalty": r.penalty.sum(axis=0) / i,
        }
        for term, per_episode in terms.items():
            print(
                f"  {term} term per episode / 1000: worst 15 % {per_episode[tail].mean() / RETURN_SCALE:.3f}, "
                f"others {per_episode[rest].mean() / RETURN_SCALE:.3f}"
            )
        beyond = r.mean_aoi.max(axis=0) > data_aoi_max
        print(
            f"  episodes whose mean AoI exceeds the dataset's largest AoI ({data_aoi_max:.0f}): "
            f"worst 15 % {100 * beyond[tail].mean():.0f} %, others {100 * beyond[rest].mean():.0f} %"
        )


if __name__ == "__main__":
    main()
