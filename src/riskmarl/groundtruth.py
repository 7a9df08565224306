"""Exact ground truth of small UAV scenarios by dynamic programming (``docs/groundtruth.md``).

The UAV world's transition (:func:`riskmarl.envs.dynamics.transition`) is deterministic apart from
the per-UAV Bernoulli risk events: the UAVs' new cells and the new AoI depend on the state and the
joint action only, and a risk event changes the reward alone, by ``-P_risk`` per event. So a step
from state ``s`` with joint action ``a`` leads to one next state ``s' = f(s, a)`` and gives

    r(s, a) = c(s, a) - P_risk K,    K ~ Binomial(n(s, a), p_risk)                        (GT-1)

with ``c`` the deterministic part (``-mean AoI - lambda sum P``) and ``n(s, a)`` the number of
UAVs in the risk region after the move. On a scenario small enough to enumerate its reachable
states (positions x AoI vector, :class:`StateSpace`), both objectives below are solved exactly.

- **mean** (risk-neutral, discounted): ``V(s) = max_a E[r(s, a)] + gamma V(f(s, a))`` with
  ``E[r] = c - p_risk P_risk n`` (GT-2, the Bellman optimality equation).
- **cvar:alpha** (the iterated, nested, time-consistent CVaR of Ruszczynski 2010 and Chow et al.
  2015): ``V(s) = max_a CVaR_alpha[r(s, a) + gamma V(s')]``. Since ``s'`` is deterministic, this is
  ``c - P_risk ES_alpha(K) + gamma V(f(s, a))`` (GT-3), with the upper-tail mean of the event count
  ``ES_alpha(K) = (1 / alpha) int_{1 - alpha}^1 F_K^{-1}(u) du`` (GT-4), exact for the binomial
  (:func:`tail_events`); for one UAV ``ES_alpha = min(p_risk, alpha) / alpha``.

Two horizons: ``"episode"`` (default) is the env's own problem, finite-horizon backward induction
over its ``T`` steps with ``V_T = 0`` (GT-5), a policy per step (the state holds no time);
``"infinite"`` is stationary value iteration of GT-2 / GT-3 (GT-6), one policy for every step, as
the learners' stationary policies are; it stops when ``max_s |V_{k+1}(s) - V_k(s)| <= tol (1 - gamma)
v`` with ``v = max(1, max |step value| / (1 - gamma))``, so that ``|V_k - V*| <= tol v``.

A policy is evaluated exactly from the env's start distribution (:func:`evaluate_exact`: every
start cell of every UAV outside the region, uniform, AoI 1; each start gives one deterministic
path, on which only the number of events is random), and by Monte-Carlo episodes of the real env
(:func:`simulate`), which the tests set beside each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from riskmarl.envs import VectorUAVEnv
from riskmarl.envs.config import EnvConfig
from riskmarl.envs.dynamics import UAVTables, transition
from riskmarl.errors import ConfigError

#: The discount of the ground truth by default: the learners' (gamma 0.99).
DEFAULT_GAMMA = 0.99
#: The most reachable states (x joint actions) the enumeration builds.
MAX_STATES = 2_000_000
MAX_TABLE_ENTRIES = 20_000_000
#: The CVaR level of the reported test-return tail (the paper's Table III).
REPORT_CVAR_LEVEL = 0.15
HORIZONS = ("episode", "infinite")
#: Rows of one batched call of the transition while enumerating.
_CHUNK = 1_000_000


@dataclass(frozen=True)
class Objective:
    """``mean`` (GT-2) or ``cvar:alpha`` (GT-3), parsed from the project's risk text."""

    kind: str
    alpha: float = 1.0

    @classmethod
    def parse(cls, text: str | Objective) -> Objective:
        if isinstance(text, Objective):
            return text
        spec = str(text).strip().lower()
        if spec == "mean":
            return cls("mean")
        if spec.startswith("cvar:"):
            try:
                alpha = float(spec[5:])
            except ValueError:
                alpha = math.nan
            if not 0.0 < alpha <= 1.0:
                raise ConfigError(f"objective: {text!r}: the CVaR level is not in (0, 1]; allowed: mean or cvar:ALPHA")
            return cls("cvar", alpha)
        raise ConfigError(f"objective: {text!r} is not known; allowed: mean or cvar:ALPHA (e.g. cvar:0.1)")

    @property
    def text(self) -> str:
        return "mean" if self.kind == "mean" else f"cvar:{self.alpha:g}"


def tail_events(n: int, p: float, alpha: float) -> float:
    """GT-4: ``ES_alpha(K)``, the mean of the upper ``alpha`` tail of ``K ~ Binomial(n, p)``
    (``(1 / alpha) int_{1-alpha}^1 F_K^{-1}(u) du``); ``alpha = 1`` gives the mean ``n p``."""
    left, total = alpha, 0.0
    pmf = binomial_pmf(n, p)
    for k in range(n, -1, -1):  # the largest counts first
        mass = min(left, float(pmf[k]))
        total += k * mass
        left -= mass
        if left <= 0.0:
            break
    return total / alpha


def binomial_pmf(n: int, p: float) -> np.ndarray:
    """``[n + 1]``: ``P(K = k)`` of ``K ~ Binomial(n, p)``, through log-gamma (no overflow for large ``n``)."""
    k = np.arange(n + 1)
    if p <= 0.0 or p >= 1.0:
        return (k == (n if p >= 1.0 else 0)).astype(np.float64)
    log_comb = np.array([math.lgamma(n + 1) - math.lgamma(x + 1) - math.lgamma(n - x + 1) for x in range(n + 1)])
    return np.exp(log_comb + k * math.log(p) + (n - k) * math.log1p(-p))


def penalty_per_count(env: EnvConfig, objective: Objective) -> np.ndarray:
    """``[I + 1]``: what a step with ``n`` UAVs in the region costs under the objective,
    ``p_risk P_risk n`` (GT-2) or ``P_risk ES_alpha(Binomial(n, p_risk))`` (GT-3)."""
    alpha = 1.0 if objective.kind == "mean" else objective.alpha
    return np.array([env.risk_penalty * tail_events(n, env.p_risk, alpha) for n in range(env.n_uavs + 1)])


@dataclass(frozen=True, eq=False)
class StateSpace:
    """The reachable states of a scenario and its deterministic transition table (GT-1)."""

    env: EnvConfig
    codes: np.ndarray
    """``[S]`` int64, sorted: each state's code (:meth:`encode`)."""
    next_state: np.ndarray
    """``[S, A^I]`` int64: the index of ``f(s, a)``."""
    reward: np.ndarray
    """``[S, A^I]`` float64: ``c(s, a)``, the team reward without penalties."""
    test_reward: np.ndarray
    """``[S, A^I]`` float64: the paper's test-return term without penalties."""
    n_in: np.ndarray
    """``[S, A^I]`` int8: UAVs in the risk region after the move."""
    starts: np.ndarray
    """``[K]`` int64: the start states, each of probability ``1 / K``."""

    @property
    def n_states(self) -> int:
        return int(self.codes.size)

    @property
    def n_joint(self) -> int:
        return int(self.next_state.shape[1])

    def encode(self, pos: np.ndarray, aoi: np.ndarray) -> np.ndarray:
        """The code of states ``pos [B, I, 2]``, ``aoi [B, >= M]`` (column M and beyond ignored)."""
        return _encode(self.env, pos, aoi)

    def index(self, pos: np.ndarray, aoi: np.ndarray) -> np.ndarray:
        """The state index of each row; an unknown state raises ``KeyError``."""
        codes = self.encode(pos, aoi)
        idx = np.minimum(np.searchsorted(self.codes, codes), self.n_states - 1)
        if not np.array_equal(self.codes[idx], codes):
            raise KeyError("a state outside the enumerated space")
        return idx

    def joint_actions(self, joint: np.ndarray) -> np.ndarray:
        """``[...] -> [..., I]``: the per-UAV actions of joint action indices (UAV 0 the slowest digit)."""
        return _joint_table(self.env)[joint]


def _joint_table(env: EnvConfig) -> np.ndarray:
    """``[A^I, I]`` int64: every joint action, UAV 0's action the slowest digit."""
    grids = np.meshgrid(*[np.arange(env.n_actions)] * env.n_uavs, indexing="ij")
    return np.stack([g.reshape(-1) for g in grids], axis=1).astype(np.int64)


def _encode(env: EnvConfig, pos: np.ndarray, aoi: np.ndarray) -> np.ndarray:
    g2, code = env.grid_size**2, np.zeros(len(pos), dtype=np.int64)
    for i in range(env.n_uavs):
        code = code * g2 + pos[:, i, 0] * env.grid_size + pos[:, i, 1]
    for m in range(env.n_devices):
        code = code * env.aoi_max + (aoi[:, m] - 1)
    return code


def _decode(env: EnvConfig, codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    codes = codes.copy()
    aoi = np.ones((len(codes), env.n_devices + 1), dtype=np.int64)
    for m in range(env.n_devices - 1, -1, -1):
        aoi[:, m] = codes % env.aoi_max + 1
        codes //= env.aoi_max
    pos = np.zeros((len(codes), env.n_uavs, 2), dtype=np.int64)
    g2 = env.grid_size**2
    for i in range(env.n_uavs - 1, -1, -1):
        cell = codes % g2
        pos[:, i, 0], pos[:, i, 1] = cell // env.grid_size, cell % env.grid_size
        codes //= g2
    return pos, aoi


def _step_all(env: EnvConfig, tables: UAVTables, codes: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every joint action from every state of ``codes``: ``(next codes, c, test term, n_in)``, each ``[S, A^I]``."""
    joint = _joint_table(env)
    a_j = len(joint)
    outs: list[list[np.ndarray]] = [[], [], [], []]
    per = max(1, _CHUNK // a_j)
    for first in range(0, len(codes), per):
        pos, aoi = _decode(env, codes[first : first + per])
        b = len(pos)
        pos_r, aoi_r = np.repeat(pos, a_j, axis=0), np.repeat(aoi, a_j, axis=0)
        acts = np.tile(joint, (b, 1))
        step = transition(tables, pos_r, aoi_r, acts, risk_event=np.zeros((b * a_j, env.n_uavs), dtype=bool))
        outs[0].append(_encode(env, step.pos, step.aoi).reshape(b, a_j))
        outs[1].append(step.reward.reshape(b, a_j))
        outs[2].append(step.test_reward.reshape(b, a_j))
        outs[3].append(step.in_risk.sum(axis=1).astype(np.int8).reshape(b, a_j))
    return tuple(np.concatenate(o) for o in outs)


def start_codes(env: EnvConfig) -> np.ndarray:
    """The codes of the env's start states: every UAV on any cell outside the region (uniform,
    independently, as :class:`~riskmarl.envs.VectorUAVEnv` draws them), every AoI 1."""
    outside = np.argwhere(~UAVTables.from_config(env).risk_mask).astype(np.int64)  # [C, 2]
    combos = np.stack(np.meshgrid(*[np.arange(len(outside))] * env.n_uavs, indexing="ij"), -1).reshape(-1, env.n_uavs)
    pos = outside[combos]  # [K, I, 2]
    return _encode(env, pos, np.ones((len(pos), env.n_devices + 1), dtype=np.int64))


def enumerate_states(env: EnvConfig, max_states: int = MAX_STATES) -> StateSpace:
    """Breadth-first search of the states reachable from the starts (:class:`StateSpace`).

    Raises :class:`ConfigError` (one line) when the scenario's codes do not fit 62 bits or more than
    ``max_states`` states (or ``MAX_TABLE_ENTRIES`` state-action pairs) are reachable."""
    n_joint = env.n_actions**env.n_uavs
    if (env.grid_size**2) ** env.n_uavs * env.aoi_max**env.n_devices >= 2**62:
        raise ConfigError(
            "groundtruth: positions x AoI vectors do not fit a 62-bit code; allowed: a smaller grid, fewer "
            "UAVs or devices, or a smaller aoi_max"
        )
    tables = UAVTables.from_config(env)
    known = np.unique(start_codes(env))
    frontier = known
    while frontier.size:
        nxt = np.unique(_step_all(env, tables, frontier)[0])
        frontier = np.setdiff1d(nxt, known, assume_unique=True)
        known = np.union1d(known, frontier)
        if known.size > max_states or known.size * n_joint > MAX_TABLE_ENTRIES:
            raise ConfigError(
                f"groundtruth: more than {known.size} reachable states x {n_joint} joint actions; allowed: at most "
                f"{max_states} states and {MAX_TABLE_ENTRIES} state-action pairs (a smaller grid, fewer devices "
                "or UAVs, or a smaller aoi_max)"
            )
    next_codes, reward, test_reward, n_in = _step_all(env, tables, known)
    next_state = np.searchsorted(known, next_codes)
    starts = np.searchsorted(known, start_codes(env))
    return StateSpace(env, known, next_state, reward, test_reward, n_in, starts)


@dataclass(frozen=True, eq=False)
class Solution:
    """An optimal policy of one objective and its values."""

    objective: Objective
    horizon: str
    gamma: float
    policy: np.ndarray
    """``[T, S]`` int64 joint actions (``T = 1`` for the infinite horizon: the same at every step)."""
    values: np.ndarray
    """``[T, S]``: the optimal value of each state at each step (GT-5) or ``[1, S]`` (GT-6)."""
    iterations: int

    def action(self, t: int | np.ndarray, states: np.ndarray) -> np.ndarray:
        """The joint action at step ``t`` in ``states``."""
        return self.policy[np.minimum(t, len(self.policy) - 1), states]


def solve(
    space: StateSpace,
    objective: str | Objective = "mean",
    gamma: float = DEFAULT_GAMMA,
    horizon: str = "episode",
    tol: float = 1e-9,
    max_iterations: int = 100_000,
) -> Solution:
    """The optimal policy of ``objective`` (GT-2 / GT-3) by backward induction over the episode
    (GT-5, ``horizon="episode"``) or value iteration to ``tol`` (GT-6, ``horizon="infinite"``).
    Ties go to the lowest joint action index."""
    obj = Objective.parse(objective)
    if horizon not in HORIZONS:
        raise ConfigError(f"horizon: {horizon!r} is not known; allowed: {', '.join(HORIZONS)}")
    if not 0.0 <= gamma <= 1.0 or (horizon == "infinite" and gamma >= 1.0):
        raise ConfigError(f"gamma: {gamma!r}; allowed: in [0, 1] (below 1 for the infinite horizon)")
    step_value = space.reward - penalty_per_count(space.env, obj)[space.n_in]  # [S, A^I]
    if horizon == "episode":
        length = space.env.episode_length
        values = np.zeros((length + 1, space.n_states))
        policy = np.zeros((length, space.n_states), dtype=np.int64)
        for t in range(length - 1, -1, -1):
            q = step_value + gamma * values[t + 1][space.next_state]
            policy[t] = q.argmax(axis=1)
            values[t] = q[np.arange(space.n_states), policy[t]]
        return Solution(obj, horizon, gamma, policy, values[:-1], length)
    v = np.zeros(space.n_states)
    scale = max(1.0, float(np.abs(step_value).max()) / (1.0 - gamma))
    iterations, delta = 0, math.inf
    while iterations < max_iterations and delta > tol * scale * (1.0 - gamma):
        new = (step_value + gamma * v[space.next_state]).max(axis=1)
        delta = float(np.abs(new - v).max())
        v, iterations = new, iterations + 1
    q = step_value + gamma * v[space.next_state]
    pol = q.argmax(axis=1)
    return Solution(obj, horizon, gamma, pol[None], v[None], iterations)


def _paths(space: StateSpace, solution: Solution) -> dict[str, np.ndarray]:
    """The deterministic path of every start (``[K, T]`` arrays of c, test term, n_in, the states)."""
    length, k = space.env.episode_length, len(space.starts)
    s = space.starts.copy()
    out = {name: np.zeros((k, length)) for name in ("reward", "test_reward", "n_in")}
    out["state"] = np.zeros((k, length), dtype=np.int64)
    for t in range(length):
        a = solution.action(t, s)
        out["state"][:, t] = s
        out["reward"][:, t] = space.reward[s, a]
        out["test_reward"][:, t] = space.test_reward[s, a]
        out["n_in"][:, t] = space.n_in[s, a]
        s = space.next_state[s, a]
    return out


def lower_tail_mean(values: np.ndarray, probs: np.ndarray, level: float) -> float:
    """The CVaR of a discrete distribution: the mean of its lowest ``level`` of probability mass."""
    order = np.argsort(values, kind="stable")
    v, p = values[order], probs[order]
    taken = np.minimum(p, np.maximum(0.0, level - (np.cumsum(p) - p)))
    return float((v * taken).sum() / level)


def evaluate_exact(
    space: StateSpace, solution: Solution, gamma: float | None = None, objective: str | Objective | None = None
) -> dict[str, float]:
    """Exact metrics of a policy from the start distribution (module docstring), with
    ``d_t = gamma^t``, ``n_t`` the UAVs in the region at step t and ``E`` the mean over starts:

    - ``discounted_return = E sum_t d_t (c_t - p_risk P_risk n_t)`` (the team reward, GT-1);
    - ``objective_value = E sum_t d_t (c_t - pi(n_t))``, the value of the solution's own objective
      over the episode (GT-2 / GT-3 along the path, ``pi`` of :func:`penalty_per_count`); for the
      ``"episode"`` horizon it equals ``E V_0(s_0)``. ``objective`` evaluates the policy under
      another objective instead (e.g. the nested CVaR of the mean-optimal policy);
    - ``return_avg = E sum_t (test_t - p_risk P_risk n_t / I) / 1000`` (the paper's test return);
    - ``return_cvar``: CVaR_0.15 of that test return, exactly: from start k the penalty count is
      ``Binomial(sum_t n_t, p_risk)``, each event costing ``P_risk / I``;
    - ``violations_pct = 100 E mean_t [n_t >= 1]`` (the project's violations, Table III),
      ``uav_steps_in_region_pct = 100 E mean_t n_t / I``;
    - ``risk_events_per_episode = p_risk E sum_t n_t``.
    """
    env = space.env
    g = solution.gamma if gamma is None else gamma
    paths = _paths(space, solution)
    disc = g ** np.arange(env.episode_length)
    n_in = paths["n_in"]
    expected_penalty = env.p_risk * env.risk_penalty * n_in
    objective_penalty = penalty_per_count(env, solution.objective if objective is None else Objective.parse(objective))
    det_test = paths["test_reward"].sum(axis=1)
    counts = n_in.sum(axis=1).astype(np.int64)
    values, probs = [], []
    for d, n in zip(det_test.tolist(), counts.tolist(), strict=True):
        j = np.arange(n + 1)
        pmf = binomial_pmf(n, env.p_risk)
        values.append((d - env.risk_penalty / env.n_uavs * j) / 1000.0)
        probs.append(pmf / len(counts))
    return {
        "discounted_return": float(((paths["reward"] - expected_penalty) * disc).sum(axis=1).mean()),
        "objective_value": float(((paths["reward"] - objective_penalty[n_in.astype(np.int64)]) * disc).sum(1).mean()),
        "return_avg": float((det_test - env.p_risk * env.risk_penalty / env.n_uavs * counts).mean() / 1000.0),
        "return_cvar": lower_tail_mean(np.concatenate(values), np.concatenate(probs), REPORT_CVAR_LEVEL),
        "violations_pct": float(100.0 * (n_in >= 1).mean()),
        "uav_steps_in_region_pct": float(100.0 * n_in.mean() / env.n_uavs),
        "risk_events_per_episode": float(env.p_risk * counts.mean()),
    }


def region_saving(space: StateSpace, entering: Solution, avoiding: Solution) -> float:
    """The saving ``s`` of a step in the region that the trade-off rests on (``docs/scenarios.md``):
    the discounted penalty-free return of the ``entering`` policy minus the ``avoiding`` one's, per
    discounted UAV-step that ``entering`` spends in the region, ``E sum_t d_t (c_t - c'_t) / E sum_t
    d_t n_t`` (NaN when it never enters)."""
    disc = entering.gamma ** np.arange(space.env.episode_length)
    a, b = _paths(space, entering), _paths(space, avoiding)
    steps = float((a["n_in"] * disc).sum(axis=1).mean())
    gain = float(((a["reward"] - b["reward"]) * disc).sum(axis=1).mean())
    return gain / steps if steps > 0 else math.nan


def ground_truth(
    env: EnvConfig,
    objectives: tuple[str, ...] = ("mean", "cvar:0.1"),
    gamma: float = DEFAULT_GAMMA,
    horizon: str = "episode",
    episodes: int = 0,
    seed: int = 0,
) -> dict[str, Any]:
    """Every objective's optimal policy on ``env`` with its exact metrics (:func:`evaluate_exact`)
    and, with ``episodes > 0``, its Monte-Carlo metrics on the real env (:func:`simulate`, under
    ``"simulated"``); JSON-ready."""
    space = enumerate_states(env)
    rows: list[dict[str, Any]] = []
    for text in objectives:
        solution = solve(space, text, gamma=gamma, horizon=horizon)
        row: dict[str, Any] = {"objective": solution.objective.text, **evaluate_exact(space, solution)}
        if episodes > 0:
            row["simulated"] = simulate(space, solution, episodes=episodes, seed=seed)
        rows.append(row)
    return {
        "states": space.n_states,
        "joint_actions": space.n_joint,
        "gamma": gamma,
        "horizon": horizon,
        "penalty": {"p_risk": env.p_risk, "risk_penalty": env.risk_penalty},
        "policies": rows,
    }


def simulate(
    space: StateSpace, solution: Solution, episodes: int = 2000, seed: int = 0, gamma: float | None = None
) -> dict[str, Any]:
    """Monte-Carlo episodes of the policy on the real env (:class:`~riskmarl.envs.VectorUAVEnv`,
    reset with ``seed``): the means of :func:`evaluate_exact`'s per-episode quantities (not the
    CVaR) and their standard errors (``*_se``)."""
    env = space.env
    g = solution.gamma if gamma is None else gamma
    venv = VectorUAVEnv(env, num_envs=episodes, autoreset=False)
    venv.reset(seed=seed)
    disc_ret, test_ret = np.zeros(episodes), np.zeros(episodes)
    viol, in_region, events = np.zeros(episodes), np.zeros(episodes), np.zeros(episodes)
    for t in range(env.episode_length):
        pos = venv.positions
        aoi = venv.state()[:, 2 * env.n_uavs :].astype(np.int64)
        joint = solution.action(t, space.index(pos, aoi))
        _, reward, _, _, info = venv.step(space.joint_actions(joint))
        disc_ret += g**t * reward
        test_ret += info["test_reward"]
        viol += info["in_risk_region"].any(axis=1)
        in_region += info["in_risk_region"].sum(axis=1) / env.n_uavs
        events += info["risk_event"].sum(axis=1)
    per_episode = {
        "discounted_return": disc_ret,
        "return_avg": test_ret / 1000.0,
        "violations_pct": 100.0 * viol / env.episode_length,
        "uav_steps_in_region_pct": 100.0 * in_region / env.episode_length,
        "risk_events_per_episode": events,
    }
    out: dict[str, Any] = {"episodes": episodes}
    for name, x in per_episode.items():
        out[name] = float(x.mean())
        out[f"{name}_se"] = float(x.std(ddof=1) / math.sqrt(episodes)) if episodes > 1 else math.nan
    return out


__all__ = [
    "DEFAULT_GAMMA",
    "HORIZONS",
    "Objective",
    "Solution",
    "StateSpace",
    "binomial_pmf",
    "enumerate_states",
    "evaluate_exact",
    "ground_truth",
    "lower_tail_mean",
    "penalty_per_count",
    "region_saving",
    "simulate",
    "solve",
    "start_codes",
    "tail_events",
]
