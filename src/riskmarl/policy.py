"""Greedy policies from per-agent value networks, and their file format.

A policy file is a ``torch.save`` dict with only tensors and plain values, so that it loads with
``torch.load(..., weights_only=True)``::

    {"format": "riskmarl-policy", "version": 1, "net": NetSpec.to_dict(),
     "risk_level": xi, "state_dict": {...}, "env_config": EnvConfig.to_dict(), "meta": {...}}

The greedy action of agent i maximises the mean of its N quantile values (with N = 1, the Q-value).
With quantile midpoints at xi (2 j - 1) / (2 N) this mean is the CVaR_xi estimate of eq. (19).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from riskmarl.envs.config import EnvConfig
from riskmarl.errors import CheckpointError
from riskmarl.io import atomic_torch_save
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.risk import greedy_actions

POLICY_FORMAT = "riskmarl-policy"
POLICY_VERSION = 1


class QPolicy:
    """A greedy multi-agent policy: ``act(obs [B, state_dim]) -> actions [B, I]`` (numpy int64)."""

    def __init__(
        self, net: AgentMLP, env_config: EnvConfig, risk_level: float = 1.0, meta: dict[str, Any] | None = None
    ) -> None:
        self.net = net.eval()
        self.env_config = env_config
        self.risk_level = risk_level
        self.meta = dict(meta or {})

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        values = self.net(torch.as_tensor(obs, dtype=torch.float32))  # [B, I, A, N]
        return greedy_actions(values).numpy().astype(np.int64)

    def save(self, path: str | os.PathLike[str]) -> None:
        save_policy(path, self.net, self.env_config, self.risk_level, self.meta)


def policy_blob(
    net: AgentMLP, env_config: EnvConfig, risk_level: float = 1.0, meta: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The dict a policy file holds (see the module docstring)."""
    return {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "net": net.spec.to_dict(),
        "risk_level": float(risk_level),
        "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
        "env_config": env_config.to_dict(),
        "meta": dict(meta or {}),
    }


def policy_bytes(
    net: AgentMLP, env_config: EnvConfig, risk_level: float = 1.0, meta: dict[str, Any] | None = None
) -> bytes:
    """The bytes of a policy file, serialised in memory (for a writer that places them itself)."""
    buf = io.BytesIO()
    torch.save(policy_blob(net, env_config, risk_level, meta), buf)
    return buf.getvalue()


def save_policy(
    path: str | os.PathLike[str],
    net: AgentMLP,
    env_config: EnvConfig,
    risk_level: float = 1.0,
    meta: dict[str, Any] | None = None,
) -> None:
    """Write a policy file atomically (:func:`riskmarl.io.atomic_torch_save`)."""
    atomic_torch_save(policy_blob(net, env_config, risk_level, meta), path)


def _load_weights_only(path: Path, what: str) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unpickling errors, truncated files, foreign pickles
        raise CheckpointError(f"{path}: not a riskmarl {what} ({type(exc).__name__}: {str(exc)[:120]})") from None


def read_format_tag(path: str | os.PathLike[str], what: str = "policy file or checkpoint") -> str | None:
    """The ``"format"`` tag of a riskmarl file (``riskmarl-policy``, ``riskmarl-checkpoint``, ...).

    Loads with ``torch.load(weights_only=True)``; ``None`` when the file holds no dict with a
    string tag. A missing or unreadable file raises :class:`CheckpointError` naming ``what`` it
    should have been.
    """
    blob = _load_weights_only(Path(path), what)
    tag = blob.get("format") if isinstance(blob, dict) else None
    return tag if isinstance(tag, str) else None


def load_tagged(path: str | os.PathLike[str], fmt: str, version: int, what: str) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` of a dict tagged ``{"format": fmt, "version": version}``.

    There is no fallback to full unpickling: a missing, truncated or foreign file (or one of
    another format or version) raises :class:`CheckpointError` naming the file and ``what`` it
    should have been.
    """
    path = Path(path)
    blob = _load_weights_only(path, what)
    if not isinstance(blob, dict) or blob.get("format") != fmt:
        found = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(f"{path}: format: expected {fmt!r}, found {repr(found)[:100]}")
    if blob.get("version") != version:
        raise CheckpointError(f"{path}: version: expected {version}, found {repr(blob.get('version'))[:100]}")
    return blob


def load_policy(path: str | os.PathLike[str]) -> QPolicy:
    """Load a policy file (``weights_only=True``, no fallback); a foreign file raises CheckpointError."""
    blob = load_tagged(path, POLICY_FORMAT, POLICY_VERSION, "policy file")
    try:
        net = AgentMLP(NetSpec.from_dict(blob["net"]))
        net.load_state_dict(blob["state_dict"])
        env_config = EnvConfig.from_dict(blob["env_config"])
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{path}: inconsistent policy file ({type(exc).__name__}: {str(exc)[:160]})") from None
    return QPolicy(net, env_config, float(blob.get("risk_level", 1.0)), blob.get("meta"))
