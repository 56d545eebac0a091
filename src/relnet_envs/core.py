"""The contract shared by the vectorised env cores, the trainer and the exact solver.

A *core* is a pure, batched model of one world: it holds no episode state of its
own. ``reset(batch)`` returns a state whose arrays all have a leading batch
dimension B, and ``step(state, actions_BA)`` returns a new state (the input is
never modified) with per-agent rewards and end flags. Because states are plain
integer arrays, the exact solver can enumerate them (``encode``/``decode``), and
the trainer can roll out thousands of copies with array operations.

Dimension letters used in names throughout relnet: B batch (env copies), A agents,
O observation features, K actions, S seeds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

# Action numbering shared by both worlds (ma-gym's Switch numbering).
DOWN, LEFT, UP, RIGHT, NOOP = 0, 1, 2, 3, 4
N_ACTIONS = 5
ACTION_NAMES = ("DOWN", "LEFT", "UP", "RIGHT", "NOOP")
# (row, col) displacement of each action.
ACTION_DELTAS = np.array([(1, 0), (0, -1), (-1, 0), (0, 1), (0, 0)], dtype=np.int64)

AGENT_NAMES = ("red", "blue", "green", "yellow")


@dataclass(frozen=True)
class StepResult:
    """What one batched step returns besides the new state.

    ``reward_BA`` is zero for agents that had already finished before the step;
    ``terminated_BA`` marks agents whose episode ended for good *in this step*
    (goal reached, or all resources consumed); ``truncated_BA`` marks agents
    reaching the time limit in this step. Stepping a copy past its end is
    harmless (finished agents are absorbing), but a trainer resets it.
    """

    reward_BA: np.ndarray
    terminated_BA: np.ndarray
    truncated_BA: np.ndarray


class VectorCore(Protocol):
    """A batched, functional world model (see the module docstring)."""

    agents: tuple[str, ...]
    n_agents: int
    n_actions: int
    max_steps: int
    obs_dim: int
    state_dim: int

    def reset(self, batch: int) -> object:
        """Start states for ``batch`` copies."""
        ...

    def step(self, state: object, actions_BA: np.ndarray) -> tuple[object, StepResult]:
        """Advance every copy by one step; ``state`` is left untouched."""
        ...

    def observe(self, state: object) -> np.ndarray:
        """Observations ``obs_BAO`` (float32)."""
        ...

    def global_state(self, state: object) -> np.ndarray:
        """The centralised-training state ``state_BD`` (float32), e.g. for QMIX's mixer."""
        ...

    def action_mask(self, state: object) -> np.ndarray:
        """Allowed actions ``mask_BAK`` (bool) in the given states."""
        ...

    def encode(self, state: object) -> np.ndarray:
        """One int64 key per copy identifying its time-free state (for the solver)."""
        ...

    def decode(self, keys: np.ndarray) -> object:
        """Inverse of ``encode``; the step counter of the result is 0."""
        ...

    def reward_bounds(self) -> tuple[float, float]:
        """Lowest and highest reward one agent can get in one step."""
        ...
