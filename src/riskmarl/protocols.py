"""Training protocols: how long a learner trains and how its targets and rewards are scaled.

A protocol turns a preset's learner config and a dataset into the config a run trains with and
its number of gradient steps (:func:`apply_protocol`). Two are defined (docs/protocols.md gives
the measurements that chose the second):

- ``paper``: the paper's (Table II): the preset exactly as it is, for the run's ``epochs``. Every
  paper preset and reproduction uses it, so that their numbers stay what they are.
- ``converged``: beyond the paper. A higher learning rate, a faster soft target update and ``U``
  gradient steps whatever the dataset's size (the epochs follow: ``ceil(U / ceil(T / B))``), that
  is ``U tau`` Bellman iterations. Of the variants measured (docs/protocols.md) it is the one whose
  learned values are on the data's scale. A protocol may also scale the rewards into the loss
  (``scale_rewards``: ``c = REWARD_UNIT / mean |r|`` over the dataset,
  :attr:`~riskmarl.algos.LearnerConfig.reward_scale`) and copy the target every ``K`` steps
  (:attr:`~riskmarl.algos.LearnerConfig.target_update_every`); the measured variants that did so
  learned values the conservative penalty lifts far above the data's, and none is defined.

The paper's protocol refreshes the target ``updates x tau`` times: 1.9 times in the 50 epochs of
the 2-UAV setting, so that the learned values hold a few steps of reward (docs/diagnostics.md).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, TypeVar
from typing import Protocol as TypingProtocol

import numpy as np

from riskmarl.algos import LearnerConfig
from riskmarl.errors import ConfigError

#: The mean |reward| per step the converged protocol scales the data's rewards to.
REWARD_UNIT = 1.0


@dataclass(frozen=True)
class Protocol:
    """A named protocol: fixed learner overrides, the reward scaling rule and the gradient steps."""

    name: str
    summary: str
    learner: Mapping[str, Any] = field(default_factory=dict)
    scale_rewards: bool = False
    updates: int | None = None  # gradient steps; None: the run's own epochs


@dataclass(frozen=True)
class ProtocolPlan:
    """What a protocol makes of one preset on one dataset."""

    protocol: str
    overrides: Mapping[str, Any]  # learner fields to replace
    updates: int | None  # gradient steps; None: the run's epochs as given

    def epochs(self, n_transitions: int, batch_size: int, default: int) -> int:
        """Epochs of ``n_transitions`` transitions in mini-batches of ``batch_size`` that make
        :attr:`updates` gradient steps (``default`` where the protocol keeps the run's epochs)."""
        if self.updates is None:
            return int(default)
        per_epoch = max(1, math.ceil(int(n_transitions) / int(batch_size)))
        return max(1, math.ceil(self.updates / per_epoch))


PROTOCOLS: dict[str, Protocol] = {
    "paper": Protocol("paper", "the paper's (Table II): the preset as it is, for the run's epochs"),
    "converged": Protocol(
        "converged",
        "lr 3e-4, a soft target rate of 0.02 and 12,000 gradient steps (240 Bellman iterations)",
        learner=MappingProxyType({"lr": 3e-4, "target_tau": 0.02}),
        scale_rewards=False,
        updates=12_000,
    ),
}

#: The protocol of ``train``, ``sweep`` and ``reproduce`` when none is named (docs/protocols.md).
DEFAULT_PROTOCOL = "paper"


def get_protocol(name: str) -> Protocol:
    """The protocol called ``name``; an unknown name lists the known ones."""
    if name not in PROTOCOLS:
        raise ConfigError(f"protocol: unknown name {name!r}; allowed: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


def reward_scale_of(rewards: np.ndarray) -> float:
    """``c = REWARD_UNIT / mean |r|`` of the data's rewards (1 for rewards that are all 0)."""
    r = np.abs(np.asarray(rewards, dtype=np.float64))
    mean = float(r.mean()) if r.size else 0.0
    if not math.isfinite(mean) or mean <= 0.0:
        return 1.0
    return float(REWARD_UNIT / mean)


def apply_protocol(name: str, config: LearnerConfig, rewards: np.ndarray) -> ProtocolPlan:
    """The plan of protocol ``name`` for a preset's ``config`` on a dataset of ``rewards``.

    The paper's protocol changes nothing. The converged one leaves a learner that learns no values
    (behaviour cloning: ``objective bc``) as it is, apart from its steps."""
    protocol = get_protocol(name)
    overrides: dict[str, Any] = {}
    if config.objective == "td":
        overrides.update(protocol.learner)
        if protocol.scale_rewards:
            overrides["reward_scale"] = reward_scale_of(rewards)
    return ProtocolPlan(protocol.name, MappingProxyType(overrides), protocol.updates)


class _RunConfig(TypingProtocol):
    """What :func:`resolve_protocol` reads of a run's config (:class:`riskmarl.training.TrainConfig`)."""

    @property
    def protocol(self) -> str: ...

    @property
    def learner(self) -> LearnerConfig: ...

    @property
    def epochs(self) -> int: ...

    def replace(self, **overrides: Any) -> Any: ...


_C = TypeVar("_C", bound=_RunConfig)


def resolve_protocol(config: _C, rewards: np.ndarray, fixed: Collection[str] = ()) -> _C:
    """``config`` with its protocol's plan applied (:func:`apply_protocol` on the data's
    ``rewards``): the plan's learner fields replace the config's, except the ``fixed`` ones (those
    the user set), and the plan's epochs replace ``config.epochs`` unless ``"epochs"`` is fixed.
    The paper's protocol returns ``config`` itself."""
    if config.protocol == "paper":
        return config
    plan = apply_protocol(config.protocol, config.learner, rewards)
    learner = config.learner.replace(**{k: v for k, v in plan.overrides.items() if k not in fixed})
    epochs = config.epochs
    if "epochs" not in fixed:
        epochs = plan.epochs(len(np.asarray(rewards).reshape(-1)), learner.batch_size, config.epochs)
    return config.replace(learner=learner, epochs=epochs)  # type: ignore[no-any-return]


__all__ = [
    "DEFAULT_PROTOCOL",
    "PROTOCOLS",
    "REWARD_UNIT",
    "Protocol",
    "ProtocolPlan",
    "apply_protocol",
    "get_protocol",
    "resolve_protocol",
    "reward_scale_of",
]
