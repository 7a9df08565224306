"""The listings of datasets: the card summary of every registered dataset and of a sweep's cache.

:func:`list_datasets` gives the card summary of every registered dataset (:func:`summarize_dataset`:
scenario, behaviour, transitions, episodes, the behaviour's test return mean and CVaR_0.15, size on
disk); :func:`list_cache` gives the same for the entries of a sweep's content-addressed dataset
cache (``DIR/datasets/<hash>/``), with the parameters its ``key.json`` records, read as they are
(whatever fields the record holds). The names and folders are :mod:`riskmarl.data.registry`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from riskmarl.data.card import dataset_card
from riskmarl.data.dataset import load_dataset
from riskmarl.data.registry import CACHE_RECORD, cache_folder, dataset_root, registered_names, registered_path
from riskmarl.envs import PRESETS
from riskmarl.errors import DatasetError
from riskmarl.io import is_temporary
from riskmarl.text import printable


def folder_bytes(folder: Path) -> int:
    """The bytes of the files in ``folder`` (not following links)."""
    total = 0
    for entry in folder.rglob("*"):
        if entry.is_file() and not entry.is_symlink():
            total += entry.stat().st_size
    return total


def scenario_text(env_config: Any) -> str:
    """A short name of the scenario of an :class:`~riskmarl.envs.EnvConfig`: its preset's name
    (``paper-3uav``), with the fields that differ from it (``paper-2uav risk_penalty=300``; at most
    three), else ``I UAVs, M devices``."""
    found = env_config.to_dict()
    best: tuple[int, str, list[str]] | None = None
    for preset, config in PRESETS.items():
        if config.n_uavs != env_config.n_uavs or config.n_devices != env_config.n_devices:
            continue
        want = config.to_dict()
        diffs = [key for key in want if want[key] != found.get(key)]
        if best is None or len(diffs) < best[0]:
            best = (len(diffs), preset, diffs)
    if best is not None and best[0] <= 3:
        return " ".join([best[1], *(f"{key}={_value_text(found[key])}" for key in best[2])])
    return f"{env_config.n_uavs} UAVs, {env_config.n_devices} devices"


def _value_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return json.dumps(value, separators=(",", ":")) if isinstance(value, list | dict) else str(value)


def behaviour_text(card: dict[str, Any]) -> str:
    """The behaviour policy and the slice of a card: ``online-dqn 6 % from 50 %`` (the share of the
    behaviour's transitions kept, from where)."""
    name = printable((card.get("behaviour") or {}).get("name"), 40)
    sl = card.get("slice")
    fraction, start = (sl.get("fraction"), sl.get("start")) if isinstance(sl, dict) else (None, None)
    if isinstance(fraction, int | float) and isinstance(start, int | float) and not isinstance(fraction, bool):
        return f"{name} {100 * fraction:g} % from {100 * start:g} %"
    return name


def summarize_dataset(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The card summary of a dataset file: ``path``, ``scenario``, ``behaviour`` (with its slice),
    ``transitions``, ``episodes`` (complete ones), ``return_mean`` and ``return_cvar`` (the
    behaviour's test return / 1000 over the complete episodes: mean and CVaR_0.15), ``sha256`` and
    ``size_bytes`` (the files of its folder). A file that does not load gives ``path``,
    ``size_bytes`` and ``error`` (the one-line :class:`DatasetError`)."""
    path = Path(path)
    size = folder_bytes(path.parent) if path.parent.is_dir() else 0
    try:
        ds = load_dataset(path)
    except DatasetError as exc:
        return {"path": str(path), "error": str(exc), "size_bytes": size}
    card = dataset_card(ds)
    ret = card["behaviour_return"]
    return {
        "path": str(path),
        "scenario": scenario_text(ds.env_config) if ds.env_spec is None else ds.env_spec.ref.text(),
        "behaviour": behaviour_text(card),
        "transitions": card["transitions"],
        "episodes": card["episodes"]["complete"],
        "return_mean": ret["mean"],
        "return_cvar": ret["cvar_0.15"],
        "sha256": card["sha256"],
        "size_bytes": size,
    }


def list_datasets(root: str | os.PathLike[str] | None = None) -> list[dict[str, Any]]:
    """The card summary (:func:`summarize_dataset`) of every registered dataset, with its ``name``,
    in name order (versions ascending)."""
    base = Path(root) if root is not None else dataset_root()
    return [{"name": name, **summarize_dataset(registered_path(name, base))} for name in registered_names(base)]


def _cache_dataset_file(entry: Path, record: Any) -> Path | None:
    """The dataset of a cache entry: the file its record names (a ``file`` field, if it names a
    file of the entry), else the entry's only ``*.h5`` file."""
    named = record.get("file") if isinstance(record, dict) else None
    if isinstance(named, str) and "/" not in named and (entry / named).is_file():
        return entry / named
    found = sorted(p for p in entry.glob("*.h5") if p.is_file() and not is_temporary(p))
    return found[0] if len(found) == 1 else None


def list_cache(folder: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every entry of a sweep's dataset cache (:func:`cache_folder`), in hash order: ``hash`` (the
    entry's folder name), ``record`` (its ``key.json`` as read, or None with ``error``) and the card
    summary of its dataset (:func:`summarize_dataset`). Folders without a record (collections in
    progress, temporaries) are skipped."""
    base = cache_folder(folder)
    out: list[dict[str, Any]] = []
    for entry in sorted(base.iterdir()):
        if not entry.is_dir() or is_temporary(entry) or not (entry / CACHE_RECORD).is_file():
            continue
        try:
            record: Any = json.loads((entry / CACHE_RECORD).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            out.append({"hash": entry.name, "record": None, "error": f"{entry / CACHE_RECORD}: unreadable ({exc})"})
            continue
        dataset = _cache_dataset_file(entry, record)
        if dataset is None:
            out.append(
                {
                    "hash": entry.name,
                    "record": record,
                    "path": str(entry),
                    "error": f"{entry}: no dataset file (expected the file its {CACHE_RECORD} names, or one *.h5)",
                    "size_bytes": folder_bytes(entry),
                }
            )
            continue
        out.append({"hash": entry.name, "record": record, **summarize_dataset(dataset)})
    return out


__all__ = [
    "behaviour_text",
    "folder_bytes",
    "list_cache",
    "list_datasets",
    "scenario_text",
    "summarize_dataset",
]
