"""Sweep cells: what one run of a sweep is, how a grid expands into cells, and how they are named.

A *cell* is one training run (or one evaluation of a behaviour policy): an algorithm preset, a
training seed, a scenario and three groups of overrides:

- ``env``: fields of :class:`~riskmarl.envs.EnvConfig` (``power_weight``, ``risk_penalty``, ...);
- ``data``: parameters of the offline dataset (:class:`DataParams`: ``behaviour``, ``fraction``,
  ``start``, ``episodes``, ``data_seed``);
- ``learner``: fields of the learner's config (``epochs``, ``eval_episodes``, ``lr``, ...).

The training seed varies per cell; the dataset seed ``data_seed`` (default 0) is a separate
parameter, so that a sweep over seeds trains several times on *one* dataset, as the paper does.

Each cell's run folder is named by its parameters, e.g.
``algo=ma-ccqr__fraction=0.06__power_weight=500__seed=0``: the algorithm first, then the keys in
:attr:`CellSpec.name_keys` (sorted), then the seed.

**The env of a cell** is a UAV scenario (``scenario`` and the ``env`` overrides, as the paper's
cells have), a PettingZoo env (:attr:`CellSpec.pz_env`, ``--env MODULE:CALLABLE --env-kwargs
JSON``), or the env of a given dataset (:attr:`CellSpec.dataset`, ``--dataset FILE|NAME``: the
UAV config or PettingZoo spec in its metadata). :meth:`CellSpec.env_spec` gives it as an
:class:`~riskmarl.envs.EnvConfig` or a :class:`~riskmarl.envs.pz.PZEnvSpec`. The PettingZoo env
and the given dataset enter a cell's identity (:meth:`CellSpec.canonical`) and its dataset key
only when they are set, so the identities and keys of UAV-scenario cells are what they were.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from riskmarl.configs import parse_value
from riskmarl.envs import EnvConfig, resolve
from riskmarl.envs.meta import env_meta
from riskmarl.errors import ConfigError
from riskmarl.experiments.keys import (
    ONLINE_BEHAVIOURS,
    _jsonable,
    dataset_env,
    dataset_key,
    env_from_record,
    env_record,
    experience_key,
    experience_params,
    probed_env,
)
from riskmarl.text import printable
from riskmarl.validation import check_int, check_number, check_seed

if TYPE_CHECKING:
    from riskmarl.envs.pz import PZEnvSpec


#: A cell trains an offline algorithm ("train"), evaluates the dataset's behaviour policy
#: ("behaviour": the online MA-DQN row of Table III) or evaluates the idle policy, every UAV
#: hovering and serving no device ("idle": the idle point of Figs. 5 and 8; it needs no dataset).
CellKind = Literal["train", "behaviour", "idle"]
CELL_KINDS: tuple[str, ...] = ("train", "behaviour", "idle")

#: The ``algo`` of a behaviour cell (the online MA-DQN that collected the dataset).
BEHAVIOUR_ALGO = "online-dqn"
#: The ``algo`` of an idle cell.
IDLE_ALGO = "idle"
#: What a training cell can compute from its finished run besides its metrics
#: (``trajectory``: ``trajectory.npz``, the first test episode of its final policy, for Fig. 6;
#: ``frontier``: ``frontier.csv``, its final policy acting on each risk measure of the frontier).
EXTRAS: tuple[str, ...] = ("trajectory", "frontier")


@dataclass(frozen=True)
class DataParams:
    """How the offline dataset of a cell is collected (arguments of ``riskmarl.data.collect_dataset``)."""

    behaviour: str = "online-dqn"
    """The behaviour policy that collects the experience (see docs/datasets.md)."""

    fraction: float = 0.16
    """Share of the behaviour's experience kept as the dataset (the paper: 0.16 or 0.06). In (0, 1]."""

    start: float = 0.5
    """Where the kept slice starts, as a share of the experience (as published: 0.5). In [0, 1)."""

    episodes: int = 300
    """Episodes of experience the behaviour policy collects (as published: 300 of 100 steps)."""

    data_seed: int = 0
    """Seed of the collection. Separate from the training seed, so seeds vary training on one dataset."""

    epsilon_decay_steps: int | None = None
    """Steps over which the online DQN's exploration decays (``OnlineDQNConfig.epsilon_decay_steps``);
    None: the DQN's default (10,000). Only for the online-dqn behaviour."""

    def __post_init__(self) -> None:
        if not isinstance(self.behaviour, str) or not self.behaviour:
            raise ConfigError(f"behaviour: {self.behaviour!r} is not a name; allowed: a behaviour policy name")
        check_number("fraction", self.fraction, 0.0, 1.0, low_open=True)
        check_number("start", self.start, 0.0, 1.0, high_open=True)
        check_int("episodes", self.episodes, 1)
        check_seed("data_seed", self.data_seed, self.episodes)
        if self.epsilon_decay_steps is not None:
            check_int("epsilon_decay_steps", self.epsilon_decay_steps, 1)
            if self.behaviour != "online-dqn":
                raise ConfigError(
                    f"epsilon_decay_steps: given for the behaviour {self.behaviour!r}; allowed: only with online-dqn"
                )

    def to_dict(self) -> dict[str, Any]:
        """The parameters; ``epsilon_decay_steps`` only when set (so that the cache keys of datasets
        collected with the default stay what they were)."""
        out = dataclasses.asdict(self)
        if out["epsilon_decay_steps"] is None:
            del out["epsilon_decay_steps"]
        return out


DATA_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(DataParams))
ENV_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(EnvConfig))


# ---------------------------------------------------------------------------------------- cells
@dataclass
class CellSpec:
    """One cell of a sweep. Plain JSON-ready values only, so that it pickles and round-trips."""

    algo: str
    """Algorithm preset name (``riskmarl.algos``), or ``online-dqn`` for a behaviour cell."""

    seed: int
    """Training seed (for a behaviour cell: recorded only; the policy is the dataset's)."""

    scenario: str = "paper-2uav"
    """Scenario preset the env overrides apply to."""

    env: dict[str, Any] = field(default_factory=dict)
    """Overrides of EnvConfig fields."""

    data: dict[str, Any] = field(default_factory=dict)
    """Overrides of DataParams fields."""

    learner: dict[str, Any] = field(default_factory=dict)
    """Overrides of the learner config's fields."""

    name_keys: tuple[str, ...] = ()
    """Parameters shown in the folder name (besides algo and seed)."""

    kind: CellKind = "train"
    """``train`` (an offline algorithm), ``behaviour`` (evaluate the dataset's behaviour policy) or
    ``idle`` (evaluate the idle policy)."""

    extras: tuple[str, ...] = ()
    """Files computed from the finished run (:data:`EXTRAS`). Not part of the cell's identity
    (folder name, :meth:`canonical`): a finished cell that lacks one computes it without training
    again, and two requests of one cell with different extras are one cell with both."""

    pz_env: dict[str, Any] | None = None
    """A PettingZoo env instead of the UAV scenario: ``EnvRef.to_dict()`` (``import_path``,
    ``kwargs``). None: the UAV scenario ``scenario`` with the ``env`` overrides."""

    dataset: str | None = None
    """A given dataset file (resolved path) that the cell trains on instead of collecting one;
    the cell's env is the dataset's. None: the sweep collects the dataset of ``data``."""

    test_episodes: int | None = None
    """Test episodes of a train cell's final policy, from :data:`riskmarl.evaluate.TEST_SEED`,
    written to ``test.json`` after training (:func:`riskmarl.experiments.outputs.record_test`).
    None: no final test."""

    def __post_init__(self) -> None:
        self.name_keys = tuple(self.name_keys)
        self.extras = tuple(self.extras)
        if self.pz_env is not None and self.dataset is not None:
            raise ConfigError("env: a cell names a PettingZoo env or a dataset, not both; allowed: one of them")
        if (self.pz_env is not None or self.dataset is not None) and self.env:
            raise ConfigError(
                f"env: {', '.join(sorted(self.env))}: fields of the UAV scenario, for a cell whose env is "
                f"{'a PettingZoo env' if self.pz_env is not None else 'its dataset'}; allowed: none"
            )
        if self.dataset is not None and self.data:
            raise ConfigError(
                f"data: {', '.join(sorted(self.data))}: collection parameters, for a cell that trains on a given "
                "dataset; allowed: none"
            )
        if self.pz_env is not None:  # a cell built in code names its env; from_dict's (a file's) does not
            from riskmarl.envs.ref import trust_in_code  # lazy: import cost: gymnasium and PettingZoo

            trust_in_code(self.pz_env)
        if self.kind == "idle" and not self.is_scenario:
            raise ConfigError("kind: an idle cell evaluates a UAV scenario's idle policy; allowed: a UAV scenario")
        if self.test_episodes is not None:
            check_int("test_episodes", self.test_episodes, 1)
        if self.kind not in CELL_KINDS:
            raise ConfigError(f"kind: {self.kind!r} is not a cell kind; allowed: {', '.join(CELL_KINDS)}")
        for extra in self.extras:
            if extra not in EXTRAS or self.kind != "train":
                raise ConfigError(
                    f"extras: {extra!r} is not allowed for a {self.kind} cell; allowed: {', '.join(EXTRAS)} "
                    "for a train cell"
                )
        for key in self.name_keys:
            if self.param(key, _MISSING) is _MISSING:
                raise ConfigError(
                    f"name_keys: {key!r} is not a parameter of the cell; allowed: {', '.join(self.params())}"
                )

    # -------------------------------------------------------------- parameters
    @property
    def is_scenario(self) -> bool:
        """Whether the cell's env is a UAV scenario of its own (no PettingZoo env, no given dataset)."""
        return self.pz_env is None and self.dataset is None

    def env_label(self) -> str:
        """The env in one line: the scenario's name, the PettingZoo env's ``MODULE:CALLABLE {kwargs}``,
        or the given dataset's env (:attr:`riskmarl.envs.meta.EnvMeta.name`)."""
        if self.pz_env is not None:
            # lazy: import cost: gymnasium and PettingZoo only where an env is built
            from riskmarl.envs.pz import EnvRef

            return EnvRef.from_dict(self.pz_env).text()
        if self.dataset is not None:

            return env_meta(self.env_spec()).name
        return self.scenario

    def params(self) -> dict[str, Any]:
        """Every override by key (env, data, learner) plus ``scenario``; a cell whose env is not a
        scenario of its own has ``env`` (:meth:`env_label`) instead, and ``dataset`` if it has one."""
        if self.is_scenario:
            return {"scenario": self.scenario, **self.env, **self.data, **self.learner}
        given = {"dataset": self.dataset} if self.dataset is not None else {}
        return {"env": self.env_label(), **given, **self.data, **self.learner}

    def param(self, key: str, default: Any = None) -> Any:
        return self.params().get(key, default)

    @property
    def name(self) -> str:
        """The run folder's name: ``algo=A__k1=v1__k2=v2__seed=S`` (keys sorted)."""
        parts = [f"algo={format_value(self.algo)}"]
        parts += [f"{key}={format_value(self.param(key))}" for key in sorted(self.name_keys)]
        parts.append(f"seed={self.seed}")
        return "__".join(parts)

    @property
    def group(self) -> str:
        """The name without the seed: cells of one group differ only in their training seed."""
        return self.name.rsplit("__seed=", 1)[0]

    def env_spec(self) -> EnvConfig | PZEnvSpec:
        """The cell's env (module docstring): the scenario's config, the PettingZoo env's spec
        (probed once per process) or the given dataset's env."""
        if self.dataset is not None:
            return dataset_env(self.dataset)
        if self.pz_env is not None:
            return probed_env(json.dumps(self.pz_env, sort_keys=True))
        return resolve(self.scenario, **self.env)

    def env_config(self) -> EnvConfig:
        """The cell's UAV config; :class:`ConfigError` for a cell on another env."""
        env = self.env_spec()
        if not isinstance(env, EnvConfig):
            raise ConfigError(f"cell {self.name}: its env is {env.ref.text()}, not a UAV scenario")
        return env

    def data_params(self) -> DataParams:
        return DataParams(**self.data)

    def to_dict(self) -> dict[str, Any]:
        out = {
            "algo": self.algo,
            "seed": self.seed,
            "scenario": self.scenario,
            "env": dict(self.env),
            "data": dict(self.data),
            "learner": dict(self.learner),
            "name_keys": list(self.name_keys),
            "kind": self.kind,
        }
        if self.extras:
            out["extras"] = list(self.extras)
        for name in ("pz_env", "dataset", "test_episodes"):  # only when set: UAV cells keep their identity
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CellSpec:
        """The cell of :meth:`to_dict`, as read from a file: its PettingZoo env is not trusted."""
        from riskmarl.envs.ref import reading_file  # lazy: import cost: gymnasium and PettingZoo

        with reading_file():
            return cls._from_dict(data)

    @classmethod
    def _from_dict(cls, data: dict[str, Any]) -> CellSpec:
        return cls(
            algo=data["algo"],
            seed=int(data["seed"]),
            scenario=data.get("scenario", "paper-2uav"),
            env=dict(data.get("env", {})),
            data=dict(data.get("data", {})),
            learner=dict(data.get("learner", {})),
            name_keys=tuple(data.get("name_keys", ())),
            kind=data.get("kind", "train"),
            extras=tuple(data.get("extras", ())),
            pz_env=data.get("pz_env"),
            dataset=data.get("dataset"),
            test_episodes=data.get("test_episodes"),
        )

    def canonical(self) -> str:
        """A canonical JSON text of the cell (to detect a folder made with other parameters);
        without the :attr:`extras`, which are no parameter of the run."""
        data = self.to_dict()
        data.pop("extras", None)
        return json.dumps(_jsonable(data), sort_keys=True)

    def needs_dataset(self) -> bool:
        """Whether the cell trains on, or evaluates the behaviour policy of, a dataset."""
        return self.kind != "idle"


_MISSING = object()



def format_value(value: Any) -> str:
    """A short, file-name-safe text for a parameter value.

    Integers and integer-valued floats print without a decimal point (``500.0 -> 500``), other
    floats with :func:`repr` (``0.06``), booleans as ``true``/``false``. A value whose text has
    other characters than ``[A-Za-z0-9._+-]`` or is longer than 40 characters becomes ``h`` and
    10 hex digits of the SHA-256 of its JSON text.
    """
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, int):
        text = str(value)
    elif isinstance(value, float):
        text = str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)
    elif isinstance(value, str):
        text = value
    else:
        text = json.dumps(_jsonable(value), sort_keys=True, separators=(",", ":"))
    if len(text) > 40 or not re.fullmatch(r"[A-Za-z0-9._+-]+", text):
        text = "h" + hashlib.sha256(json.dumps(_jsonable(value), sort_keys=True).encode()).hexdigest()[:10]
    return text


# ------------------------------------------------------------------------- dataset cache key
# ------------------------------------------------------------------ parsing of sweep flags
#: The most training seeds one sweep takes, and the most cells one grid may have: checked before
#: anything is built (a sweep of ``0-100000000`` is refused at once, not after filling memory).
MAX_SEEDS = 10_000
MAX_CELLS = 100_000


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,2,5"``; ``"3"``; ``"0-2,7"``. Order kept, duplicates
    dropped; at most :data:`MAX_SEEDS` seeds."""
    seeds: dict[int, None] = {}
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d{1,19})(?:-(\d{1,19}))?", part)
        if not m:
            raise ConfigError(
                f"--seeds: {printable(text, 80)!r} is not a seed list; allowed: e.g. 0-4, 0,1,2 or 3 (integers >= 0)"
            )
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise ConfigError(f"--seeds: range {part!r} is empty; allowed: LOW-HIGH with LOW <= HIGH")
        if hi - lo + 1 > MAX_SEEDS:  # refused before the range is expanded
            raise ConfigError(
                f"--seeds: {printable(text, 80)!r} names more than {MAX_SEEDS:,} seeds; "
                f"allowed: at most {MAX_SEEDS:,} seeds in one sweep"
            )
        for seed in range(lo, hi + 1):
            seeds.setdefault(seed)
        if len(seeds) > MAX_SEEDS:
            raise ConfigError(
                f"--seeds: {printable(text, 80)!r} names more than {MAX_SEEDS:,} seeds; "
                f"allowed: at most {MAX_SEEDS:,} seeds in one sweep"
            )
    return list(seeds)


def split_set(text: str) -> tuple[str, list[str]]:
    """``"power_weight=100,500"`` -> ("power_weight", ["100", "500"]).

    A value that is JSON (starts with ``[`` or ``{``) is one value: ``devices=[[1,2],[3,4]]``; give
    several JSON values separated by ``;``.
    """
    if "=" not in text:
        raise ConfigError(f"--set: {text!r} has no '='; allowed: KEY=VALUE[,VALUE...]")
    key, _, values = text.partition("=")
    key = key.strip().replace("-", "_")
    if not key:
        raise ConfigError(f"--set: {text!r} has no key; allowed: KEY=VALUE[,VALUE...]")
    values = values.strip()
    if values.startswith(("[", "{")):
        items = [v.strip() for v in values.split(";")]
    else:
        items = [v.strip() for v in values.split(",")]
    if not values or any(not v for v in items):
        raise ConfigError(f"--set {key}: {values!r} has an empty value; allowed: KEY=VALUE[,VALUE...]")
    return key, items


def classify_key(key: str, learner_classes: Sequence[type] = ()) -> Literal["env", "data", "learner"]:
    """Which group a ``--set`` key belongs to. ``env.KEY`` / ``data.KEY`` / ``learner.KEY`` force a group."""
    if "." in key:
        group = key.split(".", 1)[0]
        if group in ("env", "data", "learner"):
            return group  # type: ignore[return-value]
    groups = []
    if key in ENV_KEYS:
        groups.append("env")
    if key in DATA_KEYS:
        groups.append("data")
    learner_keys = _learner_keys(learner_classes)
    if key in learner_keys:
        groups.append("learner")
    if len(groups) == 1:
        return groups[0]  # type: ignore[return-value]
    if len(groups) > 1:
        raise ConfigError(
            f"--set {key}: the key is a field of several configs ({', '.join(groups)}); "
            f"allowed: write {' or '.join(g + '.' + key for g in groups)}"
        )

    known = [*ENV_KEYS, *DATA_KEYS, *learner_keys]
    close = difflib.get_close_matches(key, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ConfigError(
        f"--set {key}: unknown key{hint}; allowed: fields of EnvConfig, the dataset parameters "
        f"({', '.join(DATA_KEYS)}) or fields of the learner config ({', '.join(learner_keys) or 'none available'})"
    )


#: Learner-config fields that a sweep sets itself (the training seed comes from ``--seeds``).
LEARNER_KEYS_SET_BY_SWEEP = ("algo", "dataset", "learner", "seed")


def _learner_keys(learner_classes: Sequence[type]) -> list[str]:
    keys: list[str] = []
    for cls in learner_classes:
        keys += [
            f.name for f in dataclasses.fields(cls) if f.name not in keys and f.name not in LEARNER_KEYS_SET_BY_SWEEP
        ]
    return keys


def parse_set_values(
    key: str, texts: Sequence[str], learner_classes: Sequence[type] = ()
) -> tuple[str, str, list[Any]]:
    """(group, field name, typed values) of one ``--set KEY=V1,V2`` flag, each value validated
    against its field's type with :func:`riskmarl.configs.parse_value`. ``learner_classes`` are the
    config dataclasses whose fields are learner keys (the first that has the field types it)."""
    group = classify_key(key, learner_classes)
    name = key.split(".", 1)[1] if "." in key else key
    cls: type | None
    if group == "env":
        cls = EnvConfig
    elif group == "data":
        cls = DataParams
    else:
        cls = next((c for c in learner_classes if name in {f.name for f in dataclasses.fields(c)}), None)
        if name in LEARNER_KEYS_SET_BY_SWEEP:
            cls = None
        if cls is None:
            raise ConfigError(
                f"--set {key}: {name!r} is not a learner field; allowed: {', '.join(_learner_keys(learner_classes))}"
            )
    values = [parse_value(cls, name, t) for t in texts]
    return group, name, values


def expand_grid(
    algos: Sequence[str],
    seeds: Sequence[int],
    grid: Sequence[tuple[str, str, Sequence[Any]]] = (),
    scenario: str = "paper-2uav",
    fixed_env: dict[str, Any] | None = None,
    fixed_data: dict[str, Any] | None = None,
    fixed_learner: dict[str, Any] | None = None,
    pz_env: dict[str, Any] | None = None,
    dataset: str | None = None,
) -> list[CellSpec]:
    """Every combination of ``algos x grid values x seeds`` as cells (seeds vary fastest).

    ``pz_env`` (a PettingZoo env, ``EnvRef.to_dict()``) or ``dataset`` (a dataset file) is every
    cell's env instead of ``scenario`` (:class:`CellSpec`).

    ``grid`` holds ``(group, field, values)`` triples (from :func:`parse_set_values`); every grid
    field is part of the folder names, even with a single value, so that adding a value later
    keeps the old folders. Each cell's env config and data parameters are validated here, before
    any work starts.
    """
    if not algos:
        raise ConfigError("--algos: no algorithm given; allowed: a comma-separated list of presets")
    if not seeds:
        raise ConfigError("--seeds: no seed given; allowed: e.g. 0-4")
    names = [name for _, name, _ in grid]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ConfigError(f"--set: {', '.join(sorted(dup))} given more than once; allowed: each key once")
    cells: list[CellSpec] = []
    value_lists = [list(values) for _, _, values in grid]
    total = len(algos) * len(seeds) * math.prod(len(v) for v in value_lists)
    if total > MAX_CELLS:
        raise ConfigError(
            f"--algos x --set x --seeds: {total:,} cells; allowed: at most {MAX_CELLS:,} cells in one sweep"
        )
    for algo in algos:
        for combo in itertools.product(*value_lists):
            groups: dict[str, dict[str, Any]] = {
                "env": dict(fixed_env or {}),
                "data": dict(fixed_data or {}),
                "learner": dict(fixed_learner or {}),
            }
            for (group, name, _), value in zip(grid, combo, strict=True):
                groups[group][name] = value
            for seed in seeds:
                cell = CellSpec(
                    algo=algo,
                    seed=int(seed),
                    scenario=scenario,
                    env=dict(groups["env"]),
                    data=dict(groups["data"]),
                    learner=dict(groups["learner"]),
                    name_keys=tuple(names),
                    kind="behaviour" if algo == BEHAVIOUR_ALGO else "train",
                    pz_env=pz_env,
                    dataset=dataset,
                )
                cells.append(cell)
    validate_cells(cells)
    return cells


def merge_cells(cells: Iterable[CellSpec]) -> list[CellSpec]:
    """Each cell once (by folder name, first occurrence's order), with the union of the
    :attr:`~CellSpec.extras` that its occurrences ask for."""
    unique: dict[str, CellSpec] = {}
    for cell in cells:
        first = unique.get(cell.name)
        if first is None:
            unique[cell.name] = cell
        elif not set(cell.extras) <= set(first.extras):
            extras = (*first.extras, *(e for e in cell.extras if e not in first.extras))
            unique[cell.name] = dataclasses.replace(first, extras=extras)
    return list(unique.values())


def validate_cells(cells: Iterable[CellSpec]) -> None:
    """Resolve every cell's env config and data parameters (raising ConfigError on a bad value)
    and refuse two cells with one folder name."""
    seen: dict[str, CellSpec] = {}
    for cell in cells:
        cell.env_spec()
        cell.data_params()
        prev = seen.get(cell.name)
        if prev is not None and prev.canonical() != cell.canonical():
            raise ConfigError(f"cells: two different cells share the folder name {cell.name!r}; name them by more keys")
        seen[cell.name] = cell


__all__ = [
    "BEHAVIOUR_ALGO",
    "CELL_KINDS",
    "DATA_KEYS",
    "ENV_KEYS",
    "EXTRAS",
    "IDLE_ALGO",
    "ONLINE_BEHAVIOURS",
    "CellKind",
    "CellSpec",
    "DataParams",
    "classify_key",
    "dataset_env",
    "dataset_key",
    "env_from_record",
    "env_record",
    "expand_grid",
    "experience_key",
    "experience_params",
    "format_value",
    "merge_cells",
    "parse_seeds",
    "parse_set_values",
    "split_set",
    "validate_cells",
]
