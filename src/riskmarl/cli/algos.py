"""``riskmarl algos``: the paper's ten algorithms and the implicit-quantile presets, with their full configs."""

from __future__ import annotations

import argparse
import dataclasses

from riskmarl.algos import ALGORITHMS, OPTIONAL_FIELDS, LearnerConfig
from riskmarl.io import json_text


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "algos",
        help="list the paper's ten offline algorithms (and the presets beyond it) with their full configs",
        description=(
            "List the algorithm presets of the offline learner, the paper's ten (Secs. IV-V) and the two "
            "implicit-quantile presets ma-ciqr-iqn and ma-ccqr-iqn, with every field of their "
            "LearnerConfig. Any field can be overridden in `riskmarl train` with the flag of the same "
            "name (e.g. --cql-alpha 0.5)."
        ),
    )
    p.add_argument("--json", action="store_true", help="print one JSON object: name -> paper name, equations, config")
    p.set_defaults(func=run)


#: Fields that only the implicit head reads (shown as "-" for fixed heads).
IMPLICIT_ONLY = ("n_target_fractions", "fraction_sampling", "n_acting_fractions", "embedding_dim")


def full_config(config: LearnerConfig) -> dict[str, object]:
    """Every field of ``config`` in field order, those :meth:`LearnerConfig.to_dict` leaves out at
    their defaults (:data:`~riskmarl.algos.OPTIONAL_FIELDS`) included."""
    d = config.to_dict()
    return {f.name: d.get(f.name, OPTIONAL_FIELDS.get(f.name)) for f in dataclasses.fields(config)}


def run(args: argparse.Namespace) -> int:
    if args.json:
        out = {
            name: {
                "paper_name": a.paper_name,
                "equations": a.equations,
                "summary": a.summary,
                "config": a.config.to_dict(),
            }
            for name, a in ALGORITHMS.items()
        }
        print(json_text(out))
        return 0
    fields = [f.name for f in dataclasses.fields(LearnerConfig)]
    short = {
        "n_quantiles": "N",
        "risk_level": "xi",
        "quantile_head": "head",
        "n_target_fractions": "N'",
        "fraction_sampling": "sampling",
        "n_acting_fractions": "K",
        "embedding_dim": "E",
        "quantile_loss": "q-loss",
        "central_reward": "r-central",
        "optimizer_reset_per_batch": "opt-reset",
        "cql_alpha": "alpha",
        "mixing": "mixing",
        "lr": "lr",
        "gamma": "gamma",
        "batch_size": "batch",
        "target_tau": "tau",
        "grad_clip": "clip",
        "huber_kappa": "kappa",
        "hidden": "hidden",
    }
    head = ["name", "paper", "eqs.", *(short.get(f, f) for f in fields)]
    rows = []
    for name, a in ALGORITHMS.items():
        cfg = full_config(a.config)
        cells = [name, a.paper_name, a.equations]
        for f in fields:
            v = cfg[f]
            if f in IMPLICIT_ONLY and cfg["quantile_head"] != "implicit":
                cells.append("-")
                continue
            cells.append("x".join(map(str, v)) if isinstance(v, list) else f"{v:g}" if isinstance(v, float) else str(v))
        rows.append(cells)
    widths = [max(len(r[c]) for r in [head, *rows]) for c in range(len(head))]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True))  # noqa: E731
    print(line(head))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print(line(r))
    print()
    print("N: quantiles (1 = expected-value Q; implicit head: sampled fractions), xi: risk level, head: fixed or")
    print("implicit (IQN), risk: the measure of the next action, N' / K / E / sampling: the implicit head's target")
    print("fractions, acting fractions, cosines and how fractions are drawn, alpha: conservative weight, tau: soft")
    print("target update, clip: per-agent gradient norm (0 = off); q-loss, r-central, opt-reset: the published-code")
    print("ablation switches (off in every preset). See docs/algorithms.md and docs/risk.md.")
    return 0
