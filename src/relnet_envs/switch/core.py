"""Switch: the world (ma-gym's one-corridor switch) and its vectorised core.

Cells are numbered ``row * 7 + col`` on the 3 x 7 grid. The rules are those of
``relnet_envs.switch_v0`` (its docstring is the documentation page); this module
holds the shared tables and the batched step that the trainer and the solver use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from relnet_envs.core import ACTION_DELTAS, AGENT_NAMES, N_ACTIONS, StepResult

ROWS, COLS = 3, 7
N_CELLS = ROWS * COLS
WALLS = frozenset((r, c) for r in (0, 2) for c in (2, 3, 4))
STARTS = ((0, 1), (0, 5), (2, 1), (2, 5))
GOALS = ((0, 6), (0, 0), (2, 6), (2, 0))
MIN_AGENTS, MAX_AGENTS = 2, 4


def cell_of(rc: tuple[int, int]) -> int:
    return rc[0] * COLS + rc[1]


def _next_cell_table() -> np.ndarray:
    """``NEXT[cell, action]``: the target cell, or -1 when it is off the grid or a wall."""
    table = np.full((N_CELLS, N_ACTIONS), -1, dtype=np.int64)
    for r in range(ROWS):
        for c in range(COLS):
            for a, (dr, dc) in enumerate(ACTION_DELTAS):
                tr, tc = r + int(dr), c + int(dc)
                if 0 <= tr < ROWS and 0 <= tc < COLS and (tr, tc) not in WALLS:
                    table[r * COLS + c, a] = tr * COLS + tc
    return table


NEXT = _next_cell_table()
# ma-gym's observation of a position: [round(row / 2, 2), round(col / 6, 2)].
CELL_OBS = np.array(
    [
        [round(r / (ROWS - 1), 2), round(c / (COLS - 1), 2)]
        for r in range(ROWS)
        for c in range(COLS)
    ],
    dtype=np.float32,
)
START_CELLS = np.array([cell_of(s) for s in STARTS], dtype=np.int64)
GOAL_CELLS = np.array([cell_of(g) for g in GOALS], dtype=np.int64)


@dataclass(frozen=True)
class SwitchConfig:
    """Parameters of one Switch world."""

    n_agents: int = 2
    """How many agents take part (2, 3 or 4): red, blue, then green, then yellow."""
    max_steps: int = 50
    """Time limit: after this many steps every remaining agent is truncated."""
    step_cost: float = -0.1
    """Reward of a live agent for a step that does not end on its goal."""
    goal_reward: float = 5.0
    """Reward for the step on which an agent reaches its goal (instead of the step cost)."""
    full_observable: bool = False
    """Every agent sees all agents' positions (ma-gym's v1/v3) instead of its own."""
    clock: bool = False
    """Append t / max_steps to each agent's vector (ma-gym's v2/v3)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.n_agents, int) and MIN_AGENTS <= self.n_agents <= MAX_AGENTS):
            raise ValueError(
                f"n_agents must be 2, 3 or 4 (Switch has four start cells), got {self.n_agents!r}"
            )
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ValueError(f"max_steps must be a positive integer, got {self.max_steps!r}")

    @property
    def agents(self) -> tuple[str, ...]:
        return AGENT_NAMES[: self.n_agents]

    @property
    def obs_dim(self) -> int:
        per_agent = 2 + int(self.clock)
        return per_agent * (self.n_agents if self.full_observable else 1)


@dataclass(frozen=True)
class SwitchState:
    """A batch of Switch states: ``cell_BA`` positions, ``done_BA`` finished, ``t_B`` steps."""

    cell_BA: np.ndarray
    done_BA: np.ndarray
    t_B: np.ndarray


class SwitchCore:
    """Batched Switch dynamics, identical step for step to ``switch_v0.parallel_env``."""

    n_actions = N_ACTIONS

    def __init__(self, config: SwitchConfig | None = None) -> None:
        self.config = config or SwitchConfig()
        self.agents = self.config.agents
        self.n_agents = self.config.n_agents
        self.max_steps = self.config.max_steps
        self.obs_dim = self.config.obs_dim
        self.state_dim = 2 * self.n_agents + 1
        self._goal_A = GOAL_CELLS[: self.n_agents]

    def reset(self, batch: int) -> SwitchState:
        cell = np.broadcast_to(START_CELLS[: self.n_agents], (batch, self.n_agents)).copy()
        return SwitchState(
            cell_BA=cell,
            done_BA=np.zeros((batch, self.n_agents), dtype=bool),
            t_B=np.zeros(batch, dtype=np.int64),
        )

    def step(self, state: SwitchState, actions_BA: np.ndarray) -> tuple[SwitchState, StepResult]:
        cfg = self.config
        cell = state.cell_BA.copy()
        batch, n = cell.shape
        assert actions_BA.shape == (batch, n), (actions_BA.shape, (batch, n))
        live_BA = ~state.done_BA
        target_BA = NEXT[cell, actions_BA]
        # Agents resolve in index order; an earlier agent already stands on its new cell.
        for i in range(n):
            target = target_BA[:, i]
            free = live_BA[:, i] & (target >= 0)
            for j in range(n):
                if j != i:
                    free &= cell[:, j] != target
            cell[:, i] = np.where(free, target, cell[:, i])
        reached_BA = live_BA & (cell == self._goal_A)
        reward = np.where(reached_BA, cfg.goal_reward, np.where(live_BA, cfg.step_cost, 0.0))
        done = state.done_BA | reached_BA
        t = state.t_B + 1
        truncated = (t == self.max_steps)[:, None] & ~done
        return SwitchState(cell, done, t), StepResult(reward, reached_BA, truncated)

    def observe(self, state: SwitchState) -> np.ndarray:
        obs_BAF = CELL_OBS[state.cell_BA]  # (B, A, 2)
        if self.config.clock:
            clock = (state.t_B / self.max_steps).astype(np.float32)
            clock_BA1 = np.broadcast_to(clock[:, None, None], (*state.cell_BA.shape, 1))
            obs_BAF = np.concatenate([obs_BAF, clock_BA1], axis=2)
        batch, n, per_agent = obs_BAF.shape
        if self.config.full_observable:
            joint = obs_BAF.reshape(batch, 1, n * per_agent)
            return np.ascontiguousarray(np.broadcast_to(joint, (batch, n, n * per_agent)))
        return obs_BAF

    def global_state(self, state: SwitchState) -> np.ndarray:
        batch = state.cell_BA.shape[0]
        clock_B1 = (state.t_B / self.max_steps).astype(np.float32)[:, None]
        return np.concatenate([CELL_OBS[state.cell_BA].reshape(batch, -1), clock_B1], axis=1)

    def action_mask(self, state: SwitchState) -> np.ndarray:
        return np.ones((*state.cell_BA.shape, N_ACTIONS), dtype=bool)

    def encode(self, state: SwitchState) -> np.ndarray:
        # Finished agents stand on their goals and nobody else can, so cells alone
        # identify the time-free state.
        radix = N_CELLS ** np.arange(self.n_agents, dtype=np.int64)
        return state.cell_BA @ radix

    def decode(self, keys: np.ndarray) -> SwitchState:
        keys = np.asarray(keys, dtype=np.int64)
        cell = np.stack([(keys // N_CELLS**i) % N_CELLS for i in range(self.n_agents)], axis=1)
        return SwitchState(cell, cell == self._goal_A, np.zeros(len(keys), dtype=np.int64))

    def reward_bounds(self) -> tuple[float, float]:
        values = (self.config.step_cost, self.config.goal_reward, 0.0)
        return min(values), max(values)
