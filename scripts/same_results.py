"""Check that this checkout gives the same UAV results as another commit: datasets and training runs.

The other commit is checked out in a temporary git worktree. Both trees, each in its own process:

1. collect the same UAV datasets at the same seeds (``online-dqn``, ``random``, ``replay``, and
   ``medium`` from the online run's behaviour policy) and compare the files' bytes (sha256);
2. train every one of the paper's ten presets for ``--epochs`` epochs on one of those datasets and
   compare each run's ``metrics.csv`` on the columns both trees write, timing columns aside
   (a column only one side writes is named, not compared).

Exit status 0 when everything is identical, 1 otherwise (each difference is printed).

Usage::

    .venv/bin/python scripts/same_results.py --base main [--epochs 2] [--episodes 12]
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER_PRESETS = (
    "ma-diqn", "ma-dcqn", "ma-qr-diqn", "ma-qr-dcqn", "ma-ciql", "ma-ccql", "ma-ciqr", "ma-ccqr",
    "ma-ciqr-cvar", "ma-ccqr-cvar",
)
TIMING = {"train_s", "eval_s"}


def riskmarl(tree: Path, args: list[str], cwd: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    done = subprocess.run([sys.executable, "-m", "riskmarl.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{tree}: riskmarl {' '.join(args[:2])} failed:\n{done.stderr[-2000:]}")


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="the commit to compare against")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=12, help="online-DQN episodes of the collected datasets")
    args = ap.parse_args()
    failures = 0
    with tempfile.TemporaryDirectory(prefix="riskmarl-same-") as tmp:
        work = Path(tmp)
        base = work / "base-tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base), args.base], check=True)
        try:
            trees = {"base": base, "this": ROOT}
            for side, tree in trees.items():
                (work / side).mkdir()
                common = ["--scenario", "paper-2uav", "--seed", "5", "--no-progress"]
                online = ["collect", "--out", "online.h5", "--episodes", str(args.episodes), *common]
                riskmarl(tree, online, work / side)
                riskmarl(tree, ["collect", "--out", "random.h5", "--behaviour", "random", "--episodes", "20",
                                *common], work / side)
                riskmarl(tree, ["collect", "--out", "replay.h5", "--behaviour", "replay", "--episodes",
                                str(args.episodes), *common], work / side)
                riskmarl(tree, ["collect", "--out", "medium.h5", "--behaviour", "medium", "--policy",
                                "online.policy.pt", "--episodes", "20", *common], work / side)
            for name in ("online.h5", "random.h5", "replay.h5", "medium.h5", "online.policy.pt"):
                same = sha(work / "base" / name) == sha(work / "this" / name)
                failures += not same
                print(f"{'same' if same else 'DIFFERENT':<10} dataset {name}")
            for algo in PAPER_PRESETS:
                for side, tree in trees.items():
                    riskmarl(tree, ["train", "--algo", algo, "--dataset", "online.h5", "--out", f"run-{algo}",
                                    "--epochs", str(args.epochs), "--eval-episodes", "20", "--no-progress",
                                    "--no-tensorboard"], work / side)
                (bcols, brows), (tcols, trows) = (rows(work / s / f"run-{algo}" / "metrics.csv") for s in trees)
                shared = [c for c in bcols if c in tcols and c not in TIMING]
                extra = sorted(set(tcols) ^ set(bcols))
                same = [{c: r[c] for c in shared} for r in brows] == [{c: r[c] for c in shared} for r in trows]
                failures += not same
                note = f" (compared {len(shared)} columns; only one side: {', '.join(extra)})" if extra else ""
                print(f"{'same' if same else 'DIFFERENT':<10} metrics.csv {algo}{note}", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)
    print("identical" if failures == 0 else f"{failures} difference(s)")
    return 0 if failures == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
