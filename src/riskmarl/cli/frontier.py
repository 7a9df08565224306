"""``riskmarl frontier``: trained policies on several risk measures, as a table and a figure."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from riskmarl.cli.owned import check_frontier_outputs
from riskmarl.cli.trust import add_trust_arguments, trust_stored_env
from riskmarl.envs.meta import env_meta
from riskmarl.errors import ConfigError
from riskmarl.evaluate import MAX_ROLLOUT_BYTES, TEST_SEED
from riskmarl.risk import RISK_FORMS, parse_risk_list
from riskmarl.text import memory_text

if TYPE_CHECKING:
    from riskmarl.envs.meta import EnvMeta

HELP = """\
what it does:
  For each RUN and each measure of --risk, one batched greedy rollout of --episodes test episodes
  (episode b on the environment seed SEED + b, the same episodes for every run and measure) with
  the policy acting on that measure of its return distribution (as `riskmarl evaluate --risk`).
  Runs are grouped by their algorithm (the policy file's metadata); each group's point at a measure
  is the mean over its runs with a 95 % percentile-bootstrap interval over the runs, on both axes.

which head takes which measure:
  implicit quantile head (ma-ciqr-iqn, ma-ccqr-iqn)    any measure
  fixed head, risk_level 1 (ma-ciqr, ma-ccqr, ...)     any measure, by its bin weights
  fixed head, risk_level xi < 1 (ma-ccqr-cvar, 0.15)   only cvar:A with A <= xi
  expected-value network (ma-ccql, ...)                only mean
  A run that cannot represent a measure is skipped for it with a warning; a measure that no RUN
  can represent is an error (exit 2).

outputs (DIR may exist; every file is written atomically; a file of yours under these names is
refused and kept unless --overwrite is given):
  DIR/frontier.csv   one row per run and measure: run, seed (the training seed, empty if unknown),
                     risk, return_avg, return_cvar (CVaR_0.15), violations_pct, mean_aoi,
                     sum_power_w, then algo, head, role (frontier / reference), return_cvar_05,
                     return_cvar_25, episodes, test_seed, policy_sha256; returns in the env's
                     units (the UAV world's divided by 1000); a metric the env does not define
                     (violations without --violation-info, AoI and power off the UAV world) is empty
  DIR/frontier.png   two panels: average return and CVaR_0.15 of the return against violations,
  DIR/frontier.pdf   a group's measures connected in the order of --risk; references as stars;
                     for an env without violations, the two returns against the risk measure
  --json             prints the rows as strict JSON instead of the table (no NaN: a metric
                     without a value is left out)

examples:
  riskmarl frontier results/quick/runs/algo=ma-ccqr-iqn__* results/quick/runs/algo=ma-ccqr__* \
      --reference results/quick/runs/algo=ma-ccqr-cvar__* --out frontier
  riskmarl frontier runA runB --risk mean,cvar:0.1 --episodes 200 --reference runC --out DIR
"""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    # lazy: import cost: the experiments only for this command
    from riskmarl.experiments.frontier import DEFAULT_MEASURES

    p = sub.add_parser(
        "frontier",
        help="the risk frontier: policies on several risk measures (return and CVaR against violations)",
        description=(
            "Evaluate trained policies on a list of risk measures (deployment-time risk: the same model acting "
            "greedily on each measure) and write the frontier as DIR/frontier.csv and a two-panel figure "
            "DIR/frontier.png / .pdf. RUN is a run folder (its policy.pt), a policy file or a checkpoint."
        ),
        epilog=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", metavar="RUN", nargs="+", help="run folders, policy files or checkpoints")
    p.add_argument(
        "--risk",
        metavar="LIST",
        default=DEFAULT_MEASURES,
        help=f"comma-separated risk measures, each one of {', '.join(RISK_FORMS)} (default {DEFAULT_MEASURES})",
    )
    p.add_argument(
        "--reference",
        metavar="RUN",
        nargs="+",
        default=[],
        help=(
            "runs evaluated on their own measure only, drawn as reference points (e.g. the paper's fixed-xi "
            "ma-ccqr-cvar runs, which act on cvar:0.15)"
        ),
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=1000,
        help=f"test episodes per run and measure (default 1000; at most what fits in {memory_text(MAX_ROLLOUT_BYTES)})",
    )
    p.add_argument("--seed", type=int, default=TEST_SEED, help=f"seed of test episode 0 (default {TEST_SEED})")
    p.add_argument("--out", metavar="DIR", default="frontier", help="output folder (default ./frontier)")
    p.add_argument(
        "--violation-info",
        metavar="KEY",
        default=None,
        help=(
            "policies of PettingZoo envs: count a step as a violation when infos[agent][KEY] is true for any "
            "agent (violations_pct); without it their violation rate is empty"
        ),
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help=(
            "torch threads of the rollouts (default 1, as the per-epoch evaluation of training: the same numbers "
            "on any machine; 0 = torch's default: faster only on an idle machine with several cores, far slower "
            "on a busy one)"
        ),
    )
    p.add_argument("--title", default="", help="title of the figure (default none)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON (strict: no NaN) instead of the table")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (it shows only on a terminal)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help=(
            "replace DIR/frontier.csv, .png and .pdf even when they are not a frontier's (without it, a file of "
            "yours under those names is refused and kept; a frontier's own are replaced)"
        ),
    )
    add_trust_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: import cost: torch only for this command, not for the parser
    from riskmarl.cli.evaluate import resolve_policy
    from riskmarl.experiments.frontier import TABLE_COLUMNS, FrontierRun, Role, run_frontier, summarise, summary_table
    from riskmarl.experiments.frontier_figure import frontier_json, has_violations, write_frontier
    from riskmarl.experiments.report import markdown_table
    from riskmarl.io import file_sha256
    from riskmarl.text import printable

    measures = parse_risk_list(args.risk)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} is a file; allowed: a folder (new or existing)")
    check_frontier_outputs(out, args.overwrite)
    runs = []
    roles: tuple[tuple[Role, list[str]], ...] = (("frontier", args.runs), ("reference", args.reference))
    for role, given in roles:
        for text in given:
            policy, source = resolve_policy(text)
            trust_stored_env(args, policy.env_spec, source)
            runs.append(FrontierRun(text, policy, role, file_sha256(source)))
    meta = _env_meta(runs, args.violation_info)
    start = time.perf_counter()
    rows = run_frontier(
        runs,
        measures,
        args.episodes,
        args.seed,
        not args.no_progress,
        threads=args.threads,
        violation_info=args.violation_info,
    )
    wall = time.perf_counter() - start
    written = write_frontier(out, rows, measures, args.title, meta)
    if args.json:
        print(json.dumps({"rows": frontier_json(rows), "written": [str(p) for p in written]}, indent=2,
                         allow_nan=False))
        return 0
    units = f"returns {meta.return_unit}" if meta.return_unit else "returns in the env's own units"
    print(markdown_table(TABLE_COLUMNS, summary_table(summarise(rows), measures)))
    print(
        f"{len(rows)} rollouts of {args.episodes} test episodes (seeds {args.seed} .. "
        f"{args.seed + args.episodes - 1}) in {wall:.1f} s; {units}, mean ± half-width of the 95 % "
        "bootstrap interval over the runs"
    )
    if not has_violations(summarise(rows)):
        print(
            f"no violations: {printable(meta.name, 120)} defines none (--violation-info KEY names an info flag); "
            "the figure shows the returns against the risk measure"
        )
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _env_meta(runs: list[Any], violation_info: str | None) -> EnvMeta:
    """The env metadata of the runs' policies (their return unit must agree: one figure's axes)."""

    metas = [env_meta(r.policy.env, violation_info if r.policy.env_spec is not None else None) for r in runs]
    units = sorted({m.return_unit for m in metas})
    if len(units) > 1:
        raise ConfigError(
            f"RUN: the runs report returns in different units ({', '.join(repr(u) for u in units)}: a UAV world "
            "and another env); allowed: runs of envs that share one figure's axes"
        )
    return metas[0]
