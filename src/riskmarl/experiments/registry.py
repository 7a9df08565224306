"""The paper's experiments (Sec. VI-C) as data: for each one, its cells and its renderer.

An :class:`Experiment` says which algorithms run in which settings (scenario, dataset size,
lambda, P_risk), whether the online behaviour row is part of it, which extra results its figure
needs, and which renderer of :mod:`riskmarl.experiments.render` turns the finished run folders
into its figure, table and report section. Nothing here runs or writes anything.

What a figure needs besides the metrics is computed by a cell and stored in its run folder, so
that rendering needs no rollout:

- Figs. 5 and 8 (``idle_point``): an *idle* cell per scenario evaluates the idle policy (every
  UAV hovers and serves no device) on the profile's test episodes;
- Fig. 6 (``trajectories``): its seed-0 training cells carry the extra ``trajectory``, the first
  test episode of the final policy (``trajectory.npz``). The same cells are Fig. 4's; a finished
  cell that lacks the file computes it without training again.

The algorithm groups come from the presets' config fields (:mod:`riskmarl.experiments.groups`).

| experiment | scenario | P_risk | dataset | algorithms |
|---|---|---|---|---|
| fig4 | paper-2uav | 100 | 16 % | the five independent ones |
| fig5 | paper-2uav | lambda / 4, lambda swept | 16 %, one dataset per lambda | the five independent ones |
| fig6 | paper-2uav | 100 | 16 % | MA-CIQR, MA-CIQR-CVaR (trajectories) |
| fig7 | paper-3uav | 300 | 16 % and 6 % | all ten |
| fig8 | paper-3uav | lambda / 2.5, lambda swept | 6 % | MA-CIQL/CCQL, MA-CIQR/CCQR, MA-CIQR-CVaR/CCQR-CVaR |
| table3 | paper-3uav | lambda / 2.5 = 200 | 6 % | MA-DCQN, MA-QR-DCQN, MA-CCQL, MA-CCQR, MA-CCQR-CVaR + online MA-DQN |
| frontier | paper-2uav | 300 | 16 % | MA-CCQR-IQN, MA-CCQR on several risk measures; MA-CCQR-CVaR as reference |
| ablation | paper-3uav and paper-2uav | 200 and 300 | 6 % and 16 % | MA-CCQR, MA-CCQR-CVaR, six learner variants |

``frontier`` is not an experiment of the paper: one trained model acting on several risk measures
(deployment-time risk); its renderer (:mod:`riskmarl.experiments.render_frontier`) runs the
frontier's rollouts once and caches them beside its figure.

``ablation`` is not an experiment of the paper either: it trains MA-CCQR and MA-CCQR-CVaR with the
published code's defects switched on (:data:`ABLATION_VARIANTS`, :attr:`Experiment.variants`), one
at a time and all together, beside the paper's equations; its renderer is
:mod:`riskmarl.experiments.render_ablation`. A variant's learner overrides are part of its cells'
folder names, so the paper-equations variant's cells are Table III's and the frontier's cells.

``mpe`` (:data:`MPE`, ``riskmarl reproduce mpe``, not in ``all``) is not an experiment of the paper
nor of the UAV world: offline MARL baselines on mpe2's ``simple_spread``. Its cells are cells like
every other's, on a given dataset (:attr:`CellSpec.dataset`, as ``riskmarl sweep --dataset``):
the ``medium`` dataset that :mod:`riskmarl.experiments.reproduce` collects first (epsilon-greedy
rollouts of an online independent DQN), one train cell per algorithm of :data:`MPE_ALGOS` and
seed, each with a final test (:attr:`CellSpec.test_episodes`, ``test.json``), and one behaviour
cell per seed (the medium behaviour as it collected, its exploration drawn by the seed).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from riskmarl.errors import ConfigError
from riskmarl.experiments.groups import (
    CENTRALISED,
    CONSERVATIVE_PAIRS,
    CONSERVATIVE_QUANTILE_INDEPENDENT,
    INDEPENDENT,
)
from riskmarl.experiments.spec import BEHAVIOUR_ALGO, IDLE_ALGO, CellSpec, merge_cells
from riskmarl.validation import check_int

#: The lambda values of the trade-off figures (not stated in the paper; our choice).
TRADEOFF_POWER_WEIGHTS = (100.0, 250.0, 500.0, 1000.0, 2500.0)
#: Parameters in every reproduction cell's folder name.
NAME_KEYS = ("scenario", "fraction", "power_weight", "risk_penalty")
#: Parameters in an idle cell's folder name (it has no dataset and uses the scenario as it is).
IDLE_NAME_KEYS = ("scenario",)
EXPERIMENTS = ("fig4", "fig5", "fig6", "fig7", "fig8", "table3", "frontier", "ablation")
#: The algorithms of the frontier: an implicit quantile head and a fixed head with xi = 1, each acting
#: on several measures, and the paper's fixed-xi MA-CCQR-CVaR as reference (centralised, as Table III).
FRONTIER_ALGOS = ("ma-ccqr-iqn", "ma-ccqr", "ma-ccqr-cvar")
#: The risk measures of the frontier, in the order its figure connects them (risk-neutral first).
FRONTIER_MEASURES = ("mean", "cvar:0.5", "cvar:0.25", "cvar:0.15", "cvar:0.1", "cvar:0.05", "wang:-0.75")
#: Test episodes per run and measure of the frontier in the full profile ...
FRONTIER_EPISODES = 1000
#: ... that is, this many times the per-epoch test episodes of the cell (100 in the full profile),
#: at most the above.
FRONTIER_EPISODES_FACTOR = 10
#: The label of the variant without learner overrides (the paper's equations).
PAPER_VARIANT = "paper"
#: The variants of the ablation: a label and the learner overrides (published-code ablation switches
#: of :class:`riskmarl.algos.LearnerConfig`): the paper's equations, each switch on its own, all
#: three; then riskmarl's own options measured beside them (:data:`ABLATION_OPTIONS`).
ABLATION_VARIANTS: tuple[tuple[str, dict[str, Any]], ...] = (
    (PAPER_VARIANT, {}),
    ("quantile-loss", {"quantile_loss": "published-code"}),
    ("central-reward", {"central_reward": "per-agent"}),
    ("optimizer-reset", {"optimizer_reset_per_batch": True}),
    (
        "all-three",
        {"quantile_loss": "published-code", "central_reward": "per-agent", "optimizer_reset_per_batch": True},
    ),
    ("clip-observations", {"clip_observations": True}),
)
#: The ablation variants that are riskmarl options, not published-code switches (the paper's
#: equations with ``clip_observations``, the remedy for stuck episodes, docs/experiments.md).
ABLATION_OPTIONS: frozenset[str] = frozenset({"clip-observations"})
#: The algorithms of the ablation (centralised quantile learners: every switch applies to them).
ABLATION_ALGOS = ("ma-ccqr", "ma-ccqr-cvar")


@dataclass(frozen=True)
class Profile:
    """How long every cell runs. :data:`FULL` is the paper's; :data:`QUICK` a small smoke profile."""

    name: str
    epochs: int
    """Training epochs per cell (the paper's K = 150)."""
    eval_episodes: int
    """Test episodes after every epoch (the paper: 100)."""
    seeds: int
    """Training seeds per setting (default of --seeds)."""
    collect_episodes: int
    """Episodes of online-DQN experience collected per dataset (published: 300)."""
    power_weights: tuple[float, ...]
    """The lambda values of Figs. 5 and 8."""
    epsilon_decay_steps: int | None = None
    """Steps over which the behaviour DQN's exploration decays (None: its default, 10,000 steps,
    a third of the published 30,000-step run). A shorter collection keeps that proportion with a
    shorter decay, so that its dataset slice (from the midpoint) holds as little exploration."""
    fraction_scale: float = 1.0
    """Every setting's dataset fraction is multiplied by this (at most 0.5: the slice starts at the
    midpoint), so that a shorter collection still gives datasets to learn from while the settings
    keep their order (6 % < 16 %). 1: the settings' fractions as they are."""

    def adapt(self, setting: Setting) -> Setting:
        """``setting`` with its dataset fraction scaled by :attr:`fraction_scale` (see there)."""
        if self.fraction_scale == 1.0:
            return setting
        return replace(setting, fraction=min(0.5, round(setting.fraction * self.fraction_scale, 4)))

    def data_params(self) -> dict[str, Any]:
        """The collection parameters every dataset cell of the profile shares (``CellSpec.data``)."""
        out: dict[str, Any] = {"episodes": self.collect_episodes}
        if self.epsilon_decay_steps is not None:
            out["epsilon_decay_steps"] = self.epsilon_decay_steps
        return out

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["power_weights"] = list(self.power_weights)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Profile:
        d = dict(data)
        d["power_weights"] = tuple(float(x) for x in d["power_weights"])
        return cls(**d)


FULL = Profile(
    "full", epochs=150, eval_episodes=100, seeds=5, collect_episodes=300, power_weights=TRADEOFF_POWER_WEIGHTS
)
#: A small profile that still learns: a third of the published collection with the exploration
#: decaying over the first third of it (3,333 steps, as the full protocol's 10,000 of 30,000),
#: dataset fractions x 5 (Table III's 6 % becomes 30 %, 3,000 transitions, where the full
#: protocol's 6 % of 30,000 steps is 1,800; 16 % becomes 50 %), 60 epochs (about 1,400 gradient
#: steps on 3,000 rows: the full protocol runs 2,100 on 1,800), 2 seeds.
QUICK = Profile(
    "quick",
    epochs=60,
    eval_episodes=50,
    seeds=2,
    collect_episodes=100,
    power_weights=(250.0, 500.0, 1000.0),
    epsilon_decay_steps=3333,
    fraction_scale=5.0,
)


@dataclass(frozen=True)
class Setting:
    """One environment / dataset setting of an experiment."""

    scenario: str
    fraction: float
    power_weight: float
    risk_penalty: float


@dataclass(frozen=True)
class Experiment:
    """One experiment of the paper: its cells (algorithms x settings x seeds, the online row, the
    idle cells) and the renderer that reads them (a key of :data:`riskmarl.experiments.render.RENDERERS`)."""

    name: str
    paper: str
    title: str
    algos: tuple[str, ...]
    base_settings: Callable[[Profile], list[Setting]]
    """The experiment's settings as the paper gives them (before :meth:`Profile.adapt`)."""
    renderer: str
    online_row: bool = False
    """Also evaluate the dataset's behaviour policy (Table III's online MA-DQN row)."""
    idle_point: bool = False
    """Also evaluate the idle policy on each scenario (the idle point of the trade-off figures)."""
    trajectories: bool = False
    """The seed-0 cells also record the first test episode of their final policy (Fig. 6)."""
    frontier: bool = False
    """Every cell also rolls its final policy out on each risk measure of the frontier."""
    variants: tuple[tuple[str, dict[str, Any]], ...] = field(default=((PAPER_VARIANT, {}),), hash=False)
    """Learner variants, each a label and learner overrides (fields of the learner config): every
    algorithm x setting x seed runs once per variant. The overrides' keys join the cells' folder
    names, so a variant without overrides gives the cells every other experiment has."""

    def variant_of(self, cell: CellSpec) -> str | None:
        """The label of the variant ``cell`` belongs to (None: none of them)."""
        keys = {k for _, overrides in self.variants for k in overrides}
        extra = {k: v for k, v in cell.learner.items() if k in keys}
        return next((label for label, overrides in self.variants if dict(overrides) == extra), None)

    def settings(self, profile: Profile) -> list[Setting]:
        """The settings the cells run in ``profile`` (:meth:`Profile.adapt` of the paper's)."""
        return [profile.adapt(s) for s in self.base_settings(profile)]

    def cells(self, profile: Profile, seeds: int) -> list[CellSpec]:
        """The cells whose metrics the experiment shows: every algorithm x setting x seed (and the
        online row)."""
        first = ("trajectory",) if self.trajectories else ()
        every = ("frontier",) if self.frontier else ()
        cells: list[CellSpec] = []
        for setting in self.settings(profile):
            for algo in self.algos:
                cells += [
                    make_cell(algo, seed, setting, profile, (*(first if seed == 0 else ()), *every), overrides)
                    for _, overrides in self.variants
                    for seed in range(seeds)
                ]
            if self.online_row:
                cells.append(make_cell(BEHAVIOUR_ALGO, 0, setting, profile))
        return cells

    def idle_cells(self, profile: Profile) -> list[CellSpec]:
        """The idle cells of the experiment: one per scenario of its settings (none without
        :attr:`idle_point`)."""
        if not self.idle_point:
            return []
        scenarios = dict.fromkeys(s.scenario for s in self.settings(profile))
        return [make_idle_cell(scenario, profile) for scenario in scenarios]

    def all_cells(self, profile: Profile, seeds: int) -> list[CellSpec]:
        return [*self.cells(profile, seeds), *self.idle_cells(profile)]


def make_cell(
    algo: str,
    seed: int,
    s: Setting,
    profile: Profile,
    extras: Sequence[str] = (),
    learner: Mapping[str, Any] | None = None,
) -> CellSpec:
    """A cell of ``algo`` at setting ``s``; ``learner``: overrides of learner-config fields (beside
    the profile's epochs and test episodes), whose keys join the folder name (:data:`NAME_KEYS`)."""
    overrides = dict(learner or {})
    clash = sorted(set(overrides) & {"epochs", "eval_episodes"})
    if clash:
        raise ConfigError(f"learner: {', '.join(clash)} is set by the profile; allowed: other learner fields")
    return CellSpec(
        algo=algo,
        seed=seed,
        scenario=s.scenario,
        env={"power_weight": float(s.power_weight), "risk_penalty": float(s.risk_penalty)},
        data={"fraction": float(s.fraction), **profile.data_params()},
        learner={"epochs": profile.epochs, "eval_episodes": profile.eval_episodes, **overrides},
        name_keys=(*NAME_KEYS, *sorted(overrides)),
        kind="behaviour" if algo == BEHAVIOUR_ALGO else "train",
        extras=tuple(extras),
    )


def make_idle_cell(scenario: str, profile: Profile) -> CellSpec:
    """The idle policy on ``scenario`` as it is (its default lambda and P_risk: the idle policy
    uses no power and enters no risk region, so neither matters), on the profile's test episodes."""
    return CellSpec(
        algo=IDLE_ALGO,
        seed=0,
        scenario=scenario,
        learner={"eval_episodes": profile.eval_episodes},
        name_keys=IDLE_NAME_KEYS,
        kind="idle",
    )


EXPERIMENT_DEFS: dict[str, Experiment] = {
    "fig4": Experiment(
        "fig4",
        "Fig. 4",
        "Average test return per epoch, independent training (2 UAVs, P_risk = 100, 16 %)",
        INDEPENDENT,
        lambda p: [Setting("paper-2uav", 0.16, 500.0, 100.0)],
        renderer="curves",
    ),
    "fig5": Experiment(
        "fig5",
        "Fig. 5",
        "Sum-AoI against sum-power, independent training (2 UAVs, P_risk = lambda / 4, 16 %)",
        INDEPENDENT,
        lambda p: [Setting("paper-2uav", 0.16, lam, lam / 4.0) for lam in p.power_weights],
        renderer="tradeoff",
        idle_point=True,
    ),
    "fig6": Experiment(
        "fig6",
        "Fig. 6",
        "Trajectories of MA-CIQR and MA-CIQR-CVaR (2 UAVs, P_risk = 100, 16 %)",
        CONSERVATIVE_QUANTILE_INDEPENDENT,
        lambda p: [Setting("paper-2uav", 0.16, 500.0, 100.0)],
        renderer="trajectories",
        trajectories=True,
    ),
    "fig7": Experiment(
        "fig7",
        "Fig. 7",
        "Average test return per epoch, independent vs centralised (3 UAVs, P_risk = 300, 16 % and 6 %)",
        INDEPENDENT + CENTRALISED,
        lambda p: [Setting("paper-3uav", 0.16, 500.0, 300.0), Setting("paper-3uav", 0.06, 500.0, 300.0)],
        renderer="curves",
    ),
    "fig8": Experiment(
        "fig8",
        "Fig. 8",
        "Sum-AoI against sum-power, both training styles (3 UAVs, P_risk = lambda / 2.5, 6 %)",
        CONSERVATIVE_PAIRS,
        lambda p: [Setting("paper-3uav", 0.06, lam, lam / 2.5) for lam in p.power_weights],
        renderer="tradeoff",
        idle_point=True,
    ),
    "table3": Experiment(
        "table3",
        "Table III",
        "Average return, CVaR_0.15 return and violations (3 UAVs, P_risk = lambda / 2.5 = 200, 6 %)",
        CENTRALISED,
        lambda p: [Setting("paper-3uav", 0.06, 500.0, 200.0)],
        renderer="table3",
        online_row=True,
    ),
    "frontier": Experiment(
        "frontier",
        "Risk frontier (beyond the paper)",
        "One model, several risk measures: return and CVaR_0.15 against violations (2 UAVs, P_risk = 300, 16 %)",
        FRONTIER_ALGOS,
        lambda p: [Setting("paper-2uav", 0.16, 500.0, 300.0)],
        renderer="frontier",
        frontier=True,
    ),
    "ablation": Experiment(
        "ablation",
        "Published-code ablation (beyond the paper)",
        "MA-CCQR and MA-CCQR-CVaR with the published code's defects, one at a time and together "
        "(3 UAVs, P_risk = 200, 6 %; 2 UAVs, P_risk = 300, 16 %)",
        ABLATION_ALGOS,
        lambda p: [Setting("paper-3uav", 0.06, 500.0, 200.0), Setting("paper-2uav", 0.16, 500.0, 300.0)],
        renderer="ablation",
        variants=ABLATION_VARIANTS,
    ),
}


def frontier_episodes(profile: Profile | int) -> int:
    """Test episodes per run and measure of the frontier, for a profile or a cell's per-epoch test
    episodes: :data:`FRONTIER_EPISODES_FACTOR` x ``eval_episodes``, at most :data:`FRONTIER_EPISODES`
    (1000 in the full profile)."""
    eval_episodes = profile if isinstance(profile, int) else profile.eval_episodes
    return min(FRONTIER_EPISODES, FRONTIER_EPISODES_FACTOR * eval_episodes)


def resolve_profile(
    quick: bool, epochs: int | None = None, eval_episodes: int | None = None, collect_episodes: int | None = None
) -> Profile:
    """:data:`QUICK` or :data:`FULL`, with the given fields replaced (validated)."""
    profile = QUICK if quick else FULL
    for name, value in (("epochs", epochs), ("eval_episodes", eval_episodes), ("collect_episodes", collect_episodes)):
        if value is None:
            continue
        check_int(f"--{name.replace('_', '-')}", value, 1)
        profile = replace(profile, **{name: value})  # type: ignore[arg-type]
    return profile


def experiment_names(experiment: str) -> list[str]:
    if experiment == "all":
        return list(EXPERIMENTS)
    if experiment not in EXPERIMENT_DEFS:
        raise ConfigError(f"EXPERIMENT: {experiment!r} is not known; allowed: {', '.join(EXPERIMENTS)}, all")
    return [experiment]


# ------------------------------------------------------------------------------------------- mpe
#: The env of ``reproduce mpe`` and its kwargs (mpe2 1.2.0 names it simple_spread_v4).
MPE_ENV = "mpe2.simple_spread_v4:parallel_env"
MPE_KWARGS: dict[str, Any] = {"N": 3, "continuous_actions": False, "max_cycles": 25}
#: The rows of its table, in order (the behaviour policy is added as the last row).
MPE_ALGOS = ("ma-bc", "ma-ccql", "ma-qmix-cql", "ma-ccqr", "ma-ccqr-iqn", "ma-cfcql")
#: The label of the behaviour policy's row.
BEHAVIOUR_ROW = "behaviour (medium)"


@dataclass(frozen=True)
class MpeProfile:
    """The sizes of ``reproduce mpe`` (``--quick`` shrinks them)."""

    dqn_episodes: int = 1000
    """Episodes of the online DQN that becomes the behaviour policy."""
    dqn_updates_per_step: int = 4
    """Its gradient steps per step of the 16 env copies."""
    dqn_epsilon_decay_steps: int = 15_000
    """Its exploration's decay, in environment steps."""
    medium_episodes: int = 200
    """Episodes of the medium dataset (25 steps each)."""
    medium_epsilon: float = 0.3
    """The medium behaviour's epsilon (the UAV env's default for medium)."""
    epochs: int = 30
    eval_episodes: int = 10
    """Test episodes after every epoch (the learning curve in metrics.csv)."""
    test_episodes: int = 200
    """Test episodes of each final policy (the table)."""
    seeds: int = 5


FULL_MPE = MpeProfile()
QUICK_MPE = MpeProfile(
    dqn_episodes=160, medium_episodes=40, epochs=3, eval_episodes=5, test_episodes=20, seeds=2
)


def resolve_mpe_profile(
    quick: bool,
    seeds: int | None = None,
    dqn_episodes: int | None = None,
    epochs: int | None = None,
    eval_episodes: int | None = None,
) -> MpeProfile:
    """:data:`QUICK_MPE` or :data:`FULL_MPE` (read when called), with the given fields replaced
    (validated, named by their flags)."""
    profile = QUICK_MPE if quick else FULL_MPE
    for flag, name, value in (
        ("--seeds", "seeds", seeds),
        ("--collect-episodes", "dqn_episodes", dqn_episodes),
        ("--epochs", "epochs", epochs),
        ("--eval-episodes", "eval_episodes", eval_episodes),
    ):
        if value is not None:
            check_int(flag, value, 1)
            profile = replace(profile, **{name: value})  # type: ignore[arg-type]
    return profile


def mpe_cells(dataset: str, profile: MpeProfile) -> list[CellSpec]:
    """The cells of ``reproduce mpe`` on the medium dataset file ``dataset``: every algorithm of
    :data:`MPE_ALGOS` x seed (``profile.epochs`` epochs, ``profile.eval_episodes`` test episodes
    after each, a final test on ``profile.test_episodes``), then the behaviour on the final test's
    episodes once per seed."""
    learner = {"epochs": profile.epochs, "eval_episodes": profile.eval_episodes}
    cells = [
        CellSpec(algo, seed, learner=dict(learner), dataset=dataset, test_episodes=profile.test_episodes)
        for algo in MPE_ALGOS
        for seed in range(profile.seeds)
    ]
    cells += [
        CellSpec(
            BEHAVIOUR_ALGO, seed, learner={"eval_episodes": profile.test_episodes}, kind="behaviour", dataset=dataset
        )
        for seed in range(profile.seeds)
    ]
    return cells


def experiment_cells(names: Sequence[str], profile: Profile, seeds: int) -> list[CellSpec]:
    """The cells of the experiments ``names`` (idle cells included), each cell once, with the
    extras that any of the experiments asks of it."""
    return merge_cells(cell for name in names for cell in EXPERIMENT_DEFS[name].all_cells(profile, seeds))


__all__ = [
    "ABLATION_ALGOS",
    "ABLATION_OPTIONS",
    "ABLATION_VARIANTS",
    "BEHAVIOUR_ROW",
    "EXPERIMENTS",
    "EXPERIMENT_DEFS",
    "FRONTIER_ALGOS",
    "FRONTIER_EPISODES",
    "FRONTIER_EPISODES_FACTOR",
    "FRONTIER_MEASURES",
    "FULL",
    "FULL_MPE",
    "IDLE_NAME_KEYS",
    "MPE_ALGOS",
    "MPE_ENV",
    "MPE_KWARGS",
    "NAME_KEYS",
    "PAPER_VARIANT",
    "QUICK",
    "QUICK_MPE",
    "TRADEOFF_POWER_WEIGHTS",
    "Experiment",
    "MpeProfile",
    "Profile",
    "Setting",
    "experiment_cells",
    "experiment_names",
    "frontier_episodes",
    "make_cell",
    "make_idle_cell",
    "mpe_cells",
    "resolve_mpe_profile",
    "resolve_profile",
]
