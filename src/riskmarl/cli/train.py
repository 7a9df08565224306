"""``riskmarl train``: train one of the paper's offline algorithms on a dataset into a run folder."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from riskmarl.algos import ALGORITHMS, LearnerConfig, get_algorithm
from riskmarl.cli.common import add_config_file
from riskmarl.cli.trust import add_trust_arguments, trust_stored_env
from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.io import json_text
from riskmarl.protocols import resolve_protocol
from riskmarl.runfolder import CLI_OPTIONS, POLICY_FILE, refusals_name
from riskmarl.text import printable
from riskmarl.training import DivergenceWarning, TrainConfig, dataset_rewards, train


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "train",
        help="train an offline algorithm on a dataset (writes a run folder)",
        description=(
            "Train one of the paper's offline MARL algorithms on an offline dataset. Every epoch is one "
            "pass over the shuffled dataset followed by a greedy evaluation on fixed test episodes of "
            "the dataset's scenario. The run folder receives config.json, metrics.csv, checkpoints/, "
            "policy.pt, summary.json (and TensorBoard events). At the end it prints the final and the best "
            "epoch's test metrics (returns in the env's units: the UAV world's divided by 1000), where the run "
            "folder and the policy file are, and the training and evaluation time; --json prints summary.json "
            "instead (strict JSON: a metric without a value is null). See docs/training.md."
        ),
    )
    p.add_argument("--algo", required=True, help=f"algorithm preset; known: {', '.join(ALGORITHMS)}")
    p.add_argument("--dataset", required=True, help="offline dataset file (from `riskmarl collect`)")
    p.add_argument("--out", required=True, help="run folder (new or empty, unless --resume or --overwrite is given)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue the run in --out from checkpoints/last.pt")
    mode.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run in --out (only files riskmarl wrote; a folder that is not a run is refused)",
    )
    p.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    p.add_argument("--json", action="store_true", help="print the run's summary (summary.json) as JSON instead")
    add_trust_arguments(p)
    add_config_arguments(p, TrainConfig, "training (fields of TrainConfig)", exclude=("algo", "dataset", "learner"))
    add_config_arguments(
        p,
        LearnerConfig,
        "learner overrides (fields of LearnerConfig; defaults: the preset's, see `riskmarl algos`)",
        show_defaults=False,
    )
    p.set_defaults(func=run)
    add_config_file(p, "train", {"train": ("algo", "dataset", "out", TrainConfig), "learner": (LearnerConfig,)})


@contextmanager
def _divergence_warnings_as_lines() -> Iterator[None]:
    """Print a :class:`DivergenceWarning` as one line ``riskmarl: warning: ...`` on stderr."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", DivergenceWarning)
        default = warnings.showwarning

        def show(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
            if issubclass(category, DivergenceWarning):
                print(f"riskmarl: warning: {message}", file=sys.stderr)
            else:
                default(message, category, *args, **kwargs)

        warnings.showwarning = show
        yield


def run(args: argparse.Namespace) -> int:
    algo = get_algorithm(args.algo)
    learner = algo.config.replace(**overrides_from_args(args, LearnerConfig))
    train_fields = overrides_from_args(args, TrainConfig)
    train_fields = {k: v for k, v in train_fields.items() if k not in ("algo", "dataset", "learner")}
    config = TrainConfig(algo=algo.name, dataset=args.dataset, learner=learner, **train_fields)
    # lazy: import cost: h5py only where a dataset is read
    from riskmarl.data.dataset import dataset_env_spec

    trust_stored_env(args, dataset_env_spec(args.dataset), args.dataset)
    if config.protocol != "paper":  # its learner fields and epochs, where the command line sets none
        fixed = set(overrides_from_args(args, LearnerConfig)) | ({"epochs"} & set(train_fields))
        config = resolve_protocol(config, dataset_rewards(config.dataset), fixed)
    with _divergence_warnings_as_lines(), refusals_name(CLI_OPTIONS):
        summary = train(config, args.out, resume=args.resume, overwrite=args.overwrite, progress=not args.no_progress)
    if args.json:
        print(json_text(summary))
    else:
        print(summary_text(summary))
    return 0


#: The columns of the readable summary: label (the returns' with the env's unit added), metrics row
#: key, format. A column without a value in any row (violations of an env that defines none, AoI and
#: power off the UAV world) is left out.
SUMMARY_COLUMNS = (
    ("return", "return_avg", "{:.4f}"),
    ("CVaR_0.15", "return_cvar", "{:.4f}"),
    ("violations", "violations_pct", "{:.2f} %"),
    ("mean AoI", "mean_aoi", "{:.2f}"),
    ("sum power", "sum_power_w", "{:.4g} W"),
)
#: The columns that are returns, labelled with the env's unit (``summary["return_unit"]``).
RETURN_KEYS = ("return_avg", "return_cvar")


def return_unit(summary: dict[str, Any]) -> str:
    """The unit of a summary's returns: its ``return_unit`` (:meth:`EnvMeta.return_label`), or for a
    summary.json written before it, ``/ 1000`` (the UAV world) unless it names a PettingZoo env."""
    unit = summary.get("return_unit")
    if isinstance(unit, str):
        return unit
    return "" if "env" in summary else "/ 1000"


def _has_value(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _seconds(value: float) -> str:
    return f"{value:.1f} s" if value >= 1 else f"{value:.3f} s"


def summary_text(summary: dict[str, Any]) -> str:
    """The end of ``riskmarl train``: the final and the best epoch's test metrics (returns in the
    env's units: the UAV world's divided by 1000, as the paper reports them; only the metrics the env
    defines), the run folder, the policy file and the time spent."""
    folder = Path(summary["out_dir"])
    epochs = summary["epochs"]
    lines = [
        f"run: {summary['algo']} ({summary['paper_name']}), seed {summary['seed']}, {epochs} epochs on "
        f"{printable(summary['dataset'], 400)}"
    ]
    rows: list[tuple[str, dict[str, Any]]] = []
    if summary["final"]:
        rows.append((f"final (epoch {summary['final']['epoch']})", summary["final"]))
    if summary["best"]:
        rows.append((f"best (epoch {summary['best']['epoch']}, highest {summary['select_by']})", summary["best"]))
    unit = return_unit(summary)
    columns = [
        (f"{head} {unit}" if unit and key in RETURN_KEYS else head, key, fmt)
        for head, key, fmt in SUMMARY_COLUMNS
        if key in RETURN_KEYS or any(_has_value(row.get(key)) for _, row in rows)
    ]
    if "env" in summary:
        lines[0] += f" (env {printable(summary['env'], 400)})"
    if rows:
        cells = [
            [fmt.format(row[key]) if _has_value(row.get(key)) else "n/a" for _, key, fmt in columns] for _, row in rows
        ]
        first = max(len(label) for label, _ in rows)
        widths = [max(len(head), *(len(c[i]) for c in cells)) for i, (head, _, _) in enumerate(columns)]
        head = "  ".join(h.rjust(w) for (h, _, _), w in zip(columns, widths, strict=True))
        lines.append(f"  {'test metrics':<{first}}  {head}")
        for (label, _), values in zip(rows, cells, strict=True):
            lines.append(f"  {label:<{first}}  " + "  ".join(v.rjust(w) for v, w in zip(values, widths, strict=True)))
    lines += [
        f"run folder: {printable(folder, 400)} "
        "(config.json, metrics.csv, summary.json, checkpoints/last.pt and best.pt)",
        f"policy:     {printable(folder / POLICY_FILE, 400)} (the final epoch's greedy policy; "
        f"`riskmarl evaluate {printable(shlex.quote(str(folder)), 400)}` scores it)",
        f"time:       training {_seconds(summary['train_s_total'])}, evaluation {_seconds(summary['eval_s_total'])} "
        f"over {epochs} epochs",
    ]
    return "\n".join(lines)
