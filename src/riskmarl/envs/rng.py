"""Counter-based random numbers for the grid world.

Every random draw of the environment is a pure function of
``(episode seed, episode number, time step, uav, purpose)``, computed with the SplitMix64
finaliser over a linear combination of those integers. This makes the batched core
reproducible independently of the batch size: episode ``b`` of a vector environment reset with
``seed=s`` draws exactly the numbers of a single environment reset with ``seed=s + b``
(the Gymnasium convention for seeding vector environments), whatever the other episodes do.
The draws are vectorised numpy ``uint64`` arithmetic, with no Python loop over episodes.
"""

from __future__ import annotations

import numpy as np

_U64 = np.uint64
_GOLDEN = _U64(0x9E3779B97F4A7C15)
_M1 = _U64(0xBF58476D1CE4E5B9)
_M2 = _U64(0x94D049BB133111EB)
# Odd multipliers that spread the key components over 64 bits.
_K_EPISODE = _U64(0xD6E8FEB86659FD93)
_K_STEP = _U64(0xA0761D6478BD642F)
_K_AGENT = _U64(0xE7037ED1A0B428DB)
_K_PURPOSE = _U64(0x8EBC6AF09C88C6E3)

#: Purposes of draws, so that different uses never share a stream.
PURPOSE_START = 1
PURPOSE_RISK = 2


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser (wrapping uint64 arithmetic)."""
    z = (z ^ (z >> _U64(30))) * _M1
    z = (z ^ (z >> _U64(27))) * _M2
    return z ^ (z >> _U64(31))


def uniform(
    seeds: np.ndarray, episodes: np.ndarray, step: np.ndarray | int, n_agents: int, purpose: int
) -> np.ndarray:
    """Uniform numbers in [0, 1), shape ``[B, n_agents]``.

    ``seeds``, ``episodes`` and ``step`` are broadcast over the batch (shape ``[B]``).
    """
    with np.errstate(over="ignore"):
        base = (
            _mix(seeds.astype(_U64) * _GOLDEN + _U64(purpose) * _K_PURPOSE)
            + episodes.astype(_U64) * _K_EPISODE
            + np.asarray(step).astype(_U64) * _K_STEP
        )  # [B]
        agents = (np.arange(1, n_agents + 1, dtype=_U64) * _K_AGENT)[None, :]  # [1, I]
        bits = _mix(_mix(base[:, None] + agents))  # [B, I]
    return (bits >> _U64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def entropy_seed() -> int:
    """A fresh seed from the operating system, used when ``reset`` is called without one."""
    return int(np.random.SeedSequence().entropy % (2**62))  # type: ignore[operator]
