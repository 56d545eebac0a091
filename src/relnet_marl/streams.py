"""Every seed's own random streams, one per purpose.

Each seed draws its randomness from generators seeded from ``(seed, purpose)``: initial
weights, exploration and replay picks, env reset seeds, greedy tests, evaluations. So a
seed's numbers do not depend on which other seeds share its population, and a resumed
run continues every stream where the checkpoint left it (``state_dict``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

INIT, EXPLORE, ENV, TEST, EVAL = 0, 1, 2, 3, 4
"""The purposes (part of each stream's seed: never renumber them)."""


def seed_generators(seeds: Sequence[int], purpose: int) -> list[torch.Generator]:
    """One torch generator per seed, independent across seeds and purposes."""
    gens = []
    for seed in seeds:
        state = np.random.SeedSequence([seed, purpose]).generate_state(1, np.uint64)[0]
        gens.append(torch.Generator().manual_seed(int(state)))
    return gens


def streams(seeds: Sequence[int], purpose: int) -> list[np.random.Generator]:
    """One numpy generator per seed for ``purpose``."""
    return [np.random.default_rng([seed, purpose]) for seed in seeds]


def reset_seeds(rngs: Sequence[np.random.Generator]) -> list[int]:
    """One env reset seed per copy, each from its run seed's own stream."""
    return [int(rng.integers(2**31 - 1)) for rng in rngs]


class SeedStreams:
    """The streams a training run advances: exploration (with replay picks), env resets
    and greedy tests (evaluations get fresh ones: ``streams(seeds, EVAL)``)."""

    def __init__(self, seeds: Sequence[int]) -> None:
        self.explore = streams(seeds, EXPLORE)
        self.env = streams(seeds, ENV)
        self.test = streams(seeds, TEST)

    def uniforms(self, n_explore: int, n_picks: int) -> tuple[np.ndarray, np.ndarray]:
        """One episode's uniforms per seed: ``(S, n_explore)`` for exploration and
        ``(S, n_picks)`` for replay picks, from each seed's exploration stream."""
        u = np.stack([rng.random(n_explore + n_picks) for rng in self.explore])
        return u[:, :n_explore], u[:, n_explore:]

    def _named(self) -> dict[str, list[np.random.Generator]]:
        return {"explore": self.explore, "env": self.env, "test": self.test}

    def state_dict(self, members: Sequence[int] | None = None) -> dict[str, list[dict[str, Any]]]:
        """Every stream's position; with ``members``, those seeds' streams alone."""
        rows = range(len(self.explore)) if members is None else members
        return {
            name: [rngs[i].bit_generator.state for i in rows]
            for name, rngs in self._named().items()
        }

    def load_state_dict(self, state: dict[str, list[dict[str, Any]]]) -> None:
        for name, rngs in self._named().items():
            for rng, rng_state in zip(rngs, state[name], strict=True):
                rng.bit_generator.state = rng_state
