"""Many runs as one batched model: R runs of one learner shape trained with a leading run dimension.

A sweep's cells are small: a mini-batch of 128, two hidden layers of 256, two or three agents. The
agents are already a tensor dimension (:class:`~riskmarl.nets.BatchedLinear`); here the *runs*
are one too. :class:`StackedLearner` takes R :class:`~riskmarl.learner.OfflineLearner` objects of
the same shape and keeps each parameter of theirs in one tensor ``[R, ...]`` (every learner's own
parameter becomes the view ``stacked[r]`` of it). One gradient step of all R runs is

1. each run's mini-batch, drawn from its own shuffling stream, gathered as ``[R, B, ...]``;
2. each run's implicit-head fractions, drawn from its own generator
   (:meth:`~riskmarl.learner.OfflineLearner.sample_fractions`);
3. the loss of every run in one call, ``torch.func.vmap`` over the run dimension of the learner's
   own :meth:`~riskmarl.learner.OfflineLearner.loss_at` (the batched matmuls of R runs become one
   ``bmm`` over ``R x I`` matrices);
4. one backward pass of the sum of the R losses: run r's parameters appear only in run r's term,
   so each run receives exactly its own gradient;
5. for each run, its own :meth:`~riskmarl.learner.OfflineLearner.apply_gradients`: its per-agent
   clip, its own Adam (its own learning rate) and its own soft target update (its own tau), on
   the views of the stacked tensors.

Each run keeps its own initialisation seed, shuffling stream, fraction generator, optimiser,
learning rate and target rate, so a stacked run computes what the same run trained alone
computes. On this machine's PyTorch the results are bit for bit the same (the tests compare the
``metrics.csv`` files, timing columns aside); a batched matmul is free to sum in another order on
other hardware, so the tests state the tolerance they would accept.

What must match for runs to stack (:func:`stack_key`): the dataset, the network shape and every
learner field except ``lr`` and ``target_tau``, which only enter step 5, and ``cql_alpha``,
``risk_level`` (xi) and ``risk``, which enter the loss only through tensors (the penalty's
weight, the fixed head's fractions and next-action weights, the implicit head's acting
fractions: :meth:`~riskmarl.learner.OfflineLearner.loss_constants`) that are stacked and mapped
over as well. So MA-CCQR and MA-CCQR-CVaR (xi = 1 and 0.15) stack, and an alpha sweep does.
Alpha must be positive for all runs of a stack or for none (the loss computes the penalty with a
gradient or without), and a fixed head's next action the plain mean of its quantiles for all or
for none. CFCQL's behaviour estimate (a second
network with its own optimiser, ``cql_penalty="counterfactual"`` with a temperature > 0) does not
stack; :func:`can_stack` says so.

:func:`train_stacked` runs R run folders as one job: each folder is written exactly as
:func:`riskmarl.training.train` writes it (its own ``config.json``, ``metrics.csv``, checkpoints,
``policy.pt`` and ``summary.json``), and each resumes from its own ``checkpoints/last.pt``. The
per-epoch evaluation of the R policies runs their test episodes as one vector env batch of
``R x eval_episodes`` episodes (:func:`riskmarl.evaluate.rollout_many`, on any env).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.func import functional_call, vmap

from riskmarl.errors import ConfigError
from riskmarl.evaluate import rollout_many, torch_threads
from riskmarl.learner import OfflineLearner, Transitions
from riskmarl.losses import LossTerms
from riskmarl.risk import head_weights, parse_risk
from riskmarl.training import RunState, TrainConfig, _progress_bar, metrics_row, run_folder_lock

if TYPE_CHECKING:
    from riskmarl.data.dataset import OfflineDataset

#: Learner fields that may differ between stacked runs: ``lr`` and ``target_tau`` act only after the
#: loss (each run's own Adam and soft update); ``cql_alpha``, ``risk_level`` (xi) and ``risk`` enter
#: the loss only through tensors (:meth:`~riskmarl.learner.OfflineLearner.loss_constants`) that are
#: stacked too. Alpha must be > 0 for all of them or for none, and a fixed head's next-action
#: weights the plain mean for all or for none (:func:`stack_key` keeps those two facts).
PER_RUN_FIELDS = ("lr", "target_tau", "cql_alpha", "risk_level", "risk")
#: Run fields that may differ between stacked runs (the preset name is only recorded; everything
#: else of the TrainConfig must match).
PER_RUN_TRAIN_FIELDS = ("algo", "seed", "tensorboard")

_FIELDS = (
    "observations",
    "actions",
    "rewards",
    "next_observations",
    "dones",
    "states",
    "next_states",
    "action_masks",
    "next_action_masks",
)


def can_stack(config: TrainConfig) -> str | None:
    """None if runs of ``config`` can be stacked; otherwise the reason, in one line."""
    learner = config.learner
    if learner.cql_penalty == "counterfactual" and learner.cfcql_temperature > 0:
        return "CFCQL's behaviour estimate (cfcql_temperature > 0) trains a second network of its own"
    return None


def stack_key(config: TrainConfig) -> str:
    """What stacked runs must share (see the module docstring), as a string: runs with equal keys
    stack."""
    train = config.to_dict()
    for name in PER_RUN_TRAIN_FIELDS:
        train.pop(name, None)
    learner = dict(train.pop("learner"))
    for name in PER_RUN_FIELDS:
        learner.pop(name, None)
    cfg = config.learner
    learner["cql_alpha > 0"] = cfg.cql_alpha > 0  # the loss's branch: the penalty with a gradient or not
    if cfg.quantile_head == "fixed":  # the next action: the plain mean of the quantiles, or weights
        learner["mean next action"] = head_weights(parse_risk(cfg.risk), cfg.n_quantiles, cfg.risk_level) is None
    return json.dumps({"train": train, "learner": learner}, sort_keys=True, default=str)


class _LossModule(torch.nn.Module):
    """A learner's networks as one module tree, so that ``functional_call`` can swap in one run's
    parameters; ``forward`` is the learner's own :meth:`~riskmarl.learner.OfflineLearner.loss_at`."""

    def __init__(self, learner: OfflineLearner) -> None:
        super().__init__()
        self.learner = [learner]  # a list: not a submodule (its networks are registered below)
        self.net = learner.net
        self.target = learner.target
        if learner.mixer is not None and learner.target_mixer is not None:
            self.mixer = learner.mixer
            self.target_mixer = learner.target_mixer

    def forward(
        self,
        fields: tuple[torch.Tensor | None, ...],
        fractions: tuple[torch.Tensor, torch.Tensor] | None,
        constants: dict[str, torch.Tensor],
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        terms = self.learner[0].loss_at(Transitions(*fields), fractions, constants)  # type: ignore[arg-type]
        return terms.total, terms.td, terms.cql


def _modules(learner: OfflineLearner) -> dict[str, torch.nn.Module]:
    out: dict[str, torch.nn.Module] = {"net": learner.net, "target": learner.target}
    if learner.mixer is not None and learner.target_mixer is not None:
        out["mixer"] = learner.mixer
        out["target_mixer"] = learner.target_mixer
    return out


class StackedLearner:
    """R learners of one shape trained as one batched model (see the module docstring).

    After construction every learner's parameters (and its target's) are views of the stacked
    tensors: each learner's ``state_dict``, ``actor()``, ``policy()`` and ``load_state_dict`` keep
    working on its own run, and its optimiser updates the stacked storage in place.
    """

    def __init__(self, learners: Sequence[OfflineLearner]) -> None:
        if not learners:
            raise ConfigError("learners: expected at least one learner to stack")
        self.learners = list(learners)
        first = self.learners[0]
        constants = [learner.loss_constants() for learner in self.learners]
        for other, own in zip(self.learners[1:], constants[1:], strict=True):
            if other.spec != first.spec or other.state_dim != first.state_dim:
                raise ConfigError(f"learners: network shapes differ ({other.spec} vs {first.spec}); they do not stack")
            a, b = other.config.to_dict(), first.config.to_dict()
            differ = sorted(k for k in a if a[k] != b[k] and k not in PER_RUN_FIELDS)
            if (other.config.cql_alpha > 0) != (first.config.cql_alpha > 0):
                differ.append("cql_alpha (> 0 for some runs, 0 for others)")
            if own.keys() != constants[0].keys():
                differ.append("risk / risk_level (the next action is the plain mean for some runs only)")
            if differ:
                raise ConfigError(f"learners: the fields {', '.join(differ)} differ; only {PER_RUN_FIELDS} may")
        for learner in self.learners:
            if learner.behaviour is not None:
                raise ConfigError("learners: CFCQL's behaviour estimate (cfcql_temperature > 0) does not stack")
        self._module = _LossModule(first)
        #: each loss constant of the runs, stacked [R, ...]; alpha only where it is > 0 (the loss
        #: then takes the branch it takes alone; alpha 0 stays the config's Python 0).
        self.constants = {
            name: torch.stack([c[name] for c in constants])
            for name in constants[0]
            if name != "cql_alpha" or first.config.cql_alpha > 0
        }
        #: name (as in ``_module``) -> the stacked tensor [R, ...]; online ones require gradients.
        self.stacked: dict[str, torch.Tensor] = {}
        #: name -> each learner's own parameter object (a view of the stacked tensor).
        self._owned: dict[str, list[torch.nn.Parameter]] = {}
        per_learner = [_modules(learner) for learner in self.learners]
        for prefix, module in per_learner[0].items():
            online = not prefix.startswith("target")
            for name, _ in module.named_parameters():
                params = [dict(mods[prefix].named_parameters())[name] for mods in per_learner]
                big = torch.stack([p.detach() for p in params])
                if online:
                    big.requires_grad_(True)
                for r, p in enumerate(params):
                    p.data = big.data[r]  # the learner's parameter now lives in the stacked storage
                self.stacked[f"{prefix}.{name}"] = big
                self._owned[f"{prefix}.{name}"] = params

    def __len__(self) -> int:
        return len(self.learners)

    def _one_loss(
        self,
        params: dict[str, torch.Tensor],
        fields: tuple[torch.Tensor | None, ...],
        fractions: tuple[torch.Tensor, torch.Tensor] | None,
        constants: dict[str, torch.Tensor],
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = functional_call(self._module, params, (fields, fractions, constants), strict=True)
        return out  # type: ignore[no-any-return]

    def batch(self, data: Transitions, index: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        """The runs' mini-batches ``[R, B, ...]`` of rows ``index [R, B]`` (one gather per field)."""
        return tuple(None if (v := getattr(data, f)) is None else v[index] for f in _FIELDS)

    def loss(self, fields: tuple[torch.Tensor | None, ...]) -> LossTerms:
        """Every run's loss at once: ``LossTerms`` of ``[R]`` tensors (``total`` with gradients)."""
        b = int(fields[2].shape[1])  # type: ignore[union-attr]
        drawn = [learner.sample_fractions(b) for learner in self.learners]
        fractions = None
        if drawn[0] is not None:  # each run's own draws, stacked: [R, B or 1, N] and [R, B or 1, N']
            fractions = (torch.stack([d[0] for d in drawn]), torch.stack([d[1] for d in drawn]))  # type: ignore[index]
        in_dims = (0, tuple(None if f is None else 0 for f in fields), None if fractions is None else (0, 0), 0)
        loss = vmap(self._one_loss, in_dims=in_dims, randomness="error")
        total, td, cql = loss(self.stacked, fields, fractions, self.constants)
        return LossTerms(total=total, td=td, cql=cql)

    def update(self, fields: tuple[torch.Tensor | None, ...]) -> LossTerms:
        """One gradient step of every run (steps 3-5 of the module docstring)."""
        for t in self.stacked.values():
            t.grad = None
        terms = self.loss(fields)
        terms.total.sum().backward()
        self.share_gradients()
        for learner in self.learners:
            learner.apply_gradients()
        return terms

    def share_gradients(self) -> None:
        """Give each learner's parameter its run's slice of the stacked gradient (a view)."""
        for name, params in self._owned.items():
            grad = self.stacked[name].grad
            if grad is None:
                continue
            for r, p in enumerate(params):
                p.grad = grad[r]

    def train_epoch(self, data: Transitions, rngs: Sequence[np.random.Generator]) -> list[dict[str, float]]:
        """One pass over the data for every run, each in its own shuffled order
        (:meth:`~riskmarl.learner.OfflineLearner.train_epoch`, stacked)."""
        n = len(data)
        device = data.rewards.device
        order = torch.stack([torch.from_numpy(rng.permutation(n)) for rng in rngs]).to(device)  # [R, n]
        sums = torch.zeros(len(self.learners), 3, dtype=torch.float64, device=device)
        batch_size = self.learners[0].config.batch_size
        for start in range(0, n, batch_size):
            index = order[:, start : start + batch_size]  # [R, B]
            terms = self.update(self.batch(data, index))
            sums += torch.stack([terms.total.detach(), terms.td, terms.cql], dim=1).double() * index.shape[1]
        out = []
        for row in (sums / n).tolist():
            loss, td, cql = row
            out.append({"loss": loss, "td_loss": td, "cql_loss": cql})
        return out


def train_stacked(
    configs: Sequence[TrainConfig],
    out_dirs: Sequence[str | os.PathLike[str]],
    resume: bool | Sequence[bool] = False,
    overwrite: bool | Sequence[bool] = False,
    progress: bool = True,
    dataset: OfflineDataset | None = None,
) -> list[dict[str, Any]]:
    """Train R runs (``configs[r]`` into ``out_dirs[r]``) as one stacked model; their summaries.

    Every run folder is checked, started, saved and resumed as :func:`riskmarl.training.train`
    does it (``resume`` / ``overwrite``: one flag for all runs, or one per run). The runs must
    share a dataset and a :func:`stack_key`; a ConfigError says which does not. A run already
    finished is only summarised; runs resumed at different epochs train together, each from its
    own epoch, and a run leaves the stack when it reaches its last epoch.
    """
    configs = list(configs)
    if not configs or len(configs) != len(out_dirs):
        raise ConfigError(
            f"configs / out_dirs: expected as many run folders as configs ({len(configs)} vs {len(out_dirs)})"
        )
    keys = {stack_key(c) for c in configs}
    if len(keys) != 1:
        raise ConfigError(
            f"configs: the runs differ in more than their seed and {', '.join(PER_RUN_FIELDS)}; they do not stack"
        )
    reasons = {why for c in configs if (why := can_stack(c)) is not None}
    if reasons:
        raise ConfigError(f"configs: these runs do not stack: {reasons.pop()}")
    resumes = [resume] * len(configs) if isinstance(resume, bool) else list(resume)
    overwrites = [overwrite] * len(configs) if isinstance(overwrite, bool) else list(overwrite)
    if dataset is None:  # load and validate the shared file once
        # lazy: import cost: h5py only when a dataset is read
        from riskmarl.data.dataset import load_dataset

        dataset = load_dataset(configs[0].dataset)
    with contextlib.ExitStack() as locks:
        for d in out_dirs:
            locks.enter_context(run_folder_lock(d))
        return _train_stacked(configs, out_dirs, resumes, overwrites, dataset, progress)


def _train_stacked(
    configs: list[TrainConfig],
    out_dirs: Sequence[str | os.PathLike[str]],
    resumes: list[bool],
    overwrites: list[bool],
    dataset: OfflineDataset,
    progress: bool,
) -> list[dict[str, Any]]:
    """:func:`train_stacked` with its run folders locked."""
    runs = [
        RunState(c, d, resume=rs, overwrite=ow, dataset=dataset)
        for c, d, rs, ow in zip(configs, out_dirs, resumes, overwrites, strict=True)
    ]
    shas = {run.sha for run in runs}
    if len(shas) != 1:
        raise ConfigError("configs: the runs name different datasets; they do not stack")
    first = configs[0]
    with torch_threads(first.threads):
        for run in runs:
            run.start()
        total = sum(c.epochs for c in configs)
        done = sum(len(run.history) for run in runs)
        with contextlib.ExitStack() as stack:
            for run in runs:
                stack.enter_context(run.logging())
            bar = stack.enter_context(_progress_bar(total, done, f"{first.algo} x{len(runs)}", progress))
            active: list[RunState] = []
            stacked: StackedLearner | None = None
            failures: dict[int, Exception] = {}
            while True:
                now = [run for k, run in enumerate(runs) if not run.finished and k not in failures]
                if not now:
                    break
                if now != active:  # a run finished (or failed): restack the others
                    active, stacked = now, StackedLearner([run.learner for run in now])
                assert stacked is not None
                for run, exc in _stacked_epoch(stacked, active, bar):
                    failures[runs.index(run)] = exc
        summaries = [None if k in failures else run.finish() for k, run in enumerate(runs)]
    if failures:
        raise StackedRunsFailed(failures, summaries)
    return summaries  # type: ignore[return-value]


class StackedRunsFailed(ConfigError):
    """Some runs of a stacked job stopped (a non-finite loss); the others finished.

    ``failures``: the index of each failed run and its error; ``summaries``: every run's summary
    (None for the failed ones)."""

    def __init__(self, failures: dict[int, Exception], summaries: list[dict[str, Any] | None]) -> None:
        first = next(iter(failures.values()))
        super().__init__(f"{len(failures)} of {len(summaries)} stacked runs failed (first: {first})")
        self.failures = failures
        self.summaries = summaries


def _stacked_epoch(stacked: StackedLearner, runs: list[RunState], bar: Any) -> list[tuple[RunState, Exception]]:
    """One epoch of every active run: the stacked pass, the evaluation as one batch, the files.
    A run whose epoch loss stops it (:meth:`~riskmarl.training.RunState.check_loss`) is returned
    with its error and records nothing; the others go on."""
    t0 = time.perf_counter()
    losses = stacked.train_epoch(runs[0].data, [run.shuffle for run in runs])
    train_s = (time.perf_counter() - t0) / len(runs)
    failed: list[tuple[RunState, Exception]] = []
    for run, loss in zip(runs, losses, strict=True):
        try:
            run.check_loss(loss)
        except ConfigError as exc:
            failed.append((run, exc))
    if failed:
        keep = [k for k, run in enumerate(runs) if all(run is not f for f, _ in failed)]
        runs, losses = [runs[k] for k in keep], [losses[k] for k in keep]
        if not runs:
            return failed
    t1 = time.perf_counter()
    actors = [run.learner.actor() for run in runs]
    cfg = runs[0].config
    rollouts = rollout_many(actors, runs[0].env, cfg.eval_episodes, cfg.eval_seed, cfg.violation_info)
    metrics = [metrics_row(r.metrics()) for r in rollouts]
    eval_s = (time.perf_counter() - t1) / len(runs)
    for run, loss, metric in zip(runs, losses, metrics, strict=True):
        run.record(loss, metric, train_s, eval_s)
    bar.update(len(runs))
    best = max(metrics, key=lambda m: m["return_avg"])
    bar.set_postfix(best_ret=f"{best['return_avg']:.4f}", runs=len(runs))
    return failed


__all__ = ["PER_RUN_FIELDS", "StackedLearner", "StackedRunsFailed", "can_stack", "stack_key", "train_stacked"]
