"""ResourceGrid's vectorised core: the rules of ``relnet_envs.resource_grid_v0`` on batches.

Cells are numbered ``row * cols + col``. Everything static (walls, which agent may
consume which resource, budgets) lives in tables built once per world; the state
is five small integer arrays, so a batch of 1024 worlds steps in a few array ops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from relnet_envs.core import ACTION_DELTAS, LEFT, N_ACTIONS, NOOP, RIGHT, StepResult
from relnet_envs.resource_grid.layout import GridConfig

CONSUME_REWARD = 10.0
PENALTY_PER_RESOURCE = 1.0


@dataclass(frozen=True)
class GridState:
    """A batch of ResourceGrid states (all arrays lead with the batch dimension B)."""

    cell_BA: np.ndarray
    battery_BA: np.ndarray
    """Non-NOOP actions left (0 for agents without a budget, who never spend)."""
    consumed_BA: np.ndarray
    gone_BR: np.ndarray
    t_B: np.ndarray

    @property
    def done_BA(self) -> np.ndarray:
        """Agents are done together, once every resource is gone."""
        return np.broadcast_to(self.gone_BR.all(axis=1)[:, None], self.cell_BA.shape)


class ResourceGridCore:
    """Batched ResourceGrid dynamics, identical step for step to the ParallelEnv."""

    n_actions = N_ACTIONS

    def __init__(self, config: GridConfig) -> None:
        self.config = config
        rows, cols = config.rows, config.cols
        self.agents = config.agents
        self.n_agents = len(config.agents)
        self.n_resources = len(config.resources)
        self.max_steps = config.max_steps
        self.obs_dim = config.obs_dim
        self.state_dim = config.obs_dim + (0 if config.clock else 1)
        n_cells = rows * cols
        nxt = np.full((n_cells, N_ACTIONS), -1, dtype=np.int64)
        for r in range(rows):
            for c in range(cols):
                for a, (dr, dc) in enumerate(ACTION_DELTAS):
                    tr, tc = r + int(dr), c + int(dc)
                    if 0 <= tr < rows and 0 <= tc < cols and (tr, tc) not in config.walls:
                        nxt[r * cols + c, a] = tr * cols + tc
        self.next_cell = nxt
        self.resource_of_cell = np.full(n_cells, -1, dtype=np.int64)
        for k, res in enumerate(config.resources):
            self.resource_of_cell[res.cell[0] * cols + res.cell[1]] = k
        self.may_consume_AR = np.array(
            [[res.consumable_by(a) for res in config.resources] for a in config.agents]
        )
        self.limited_A = np.array([b is not None for b in config.battery])
        self.budget_A = np.array([b or 0 for b in config.battery], dtype=np.int64)
        self.vertical_A = np.array(config.vertical_only)
        self.start_cells_A = np.array([r * cols + c for r, c in config.starts], dtype=np.int64)
        self.row_obs = np.repeat(np.arange(rows) / max(rows - 1, 1), cols).astype(np.float32)
        self.col_obs = np.tile(np.arange(cols) / max(cols - 1, 1), rows).astype(np.float32)
        self._budget_scale_A = np.where(self.limited_A, np.maximum(self.budget_A, 1), 1)
        radix = [n_cells] * self.n_agents + list(self.budget_A + 1)
        radix += [2] * (self.n_agents + self.n_resources)
        self._place = np.cumprod([1, *radix[:-1]]).astype(np.int64)
        self._radix = np.array(radix, dtype=np.int64)

    def reset(self, batch: int) -> GridState:
        n, k = self.n_agents, self.n_resources
        return GridState(
            cell_BA=np.broadcast_to(self.start_cells_A, (batch, n)).copy(),
            battery_BA=np.broadcast_to(self.budget_A, (batch, n)).copy(),
            consumed_BA=np.zeros((batch, n), dtype=bool),
            gone_BR=np.zeros((batch, k), dtype=bool),
            t_B=np.zeros(batch, dtype=np.int64),
        )

    def action_mask(self, state: GridState) -> np.ndarray:
        _batch, _n = state.cell_BA.shape
        # Once every resource is gone the episode is over: the world is absorbing.
        can_move_BA = (~self.limited_A | (state.battery_BA > 0)) & ~state.done_BA
        mask = np.repeat(can_move_BA[:, :, None], N_ACTIONS, axis=2)
        mask[:, :, LEFT] &= ~self.vertical_A
        mask[:, :, RIGHT] &= ~self.vertical_A
        mask[:, :, NOOP] = True
        return mask

    def step(self, state: GridState, actions_BA: np.ndarray) -> tuple[GridState, StepResult]:
        batch, n = state.cell_BA.shape
        assert actions_BA.shape == (batch, n), (actions_BA.shape, (batch, n))
        rows_B = np.arange(batch)
        allowed_BA = np.take_along_axis(self.action_mask(state), actions_BA[:, :, None], 2)[..., 0]
        act_BA = np.where(allowed_BA, actions_BA, NOOP)
        moving_BA = act_BA != NOOP
        battery = state.battery_BA - (moving_BA & self.limited_A)
        cell = state.cell_BA.copy()
        for i in range(n):
            target = self.next_cell[cell[:, i], act_BA[:, i]]
            aims = moving_BA[:, i] & (target >= 0)
            occupant = np.full(batch, -1)
            for j in range(n):
                if j != i:
                    occupant = np.where(cell[:, j] == target, j, occupant)
            cell[:, i] = np.where(aims & (occupant < 0), target, cell[:, i])
            pushed = np.maximum(occupant, 0)
            push = aims & (occupant >= 0) & (act_BA[rows_B, pushed] == NOOP)
            beyond = self.next_cell[np.maximum(target, 0), act_BA[:, i]]
            free = beyond >= 0
            for j in range(n):
                free &= cell[:, j] != beyond
            ok = push & free
            cell[rows_B[ok], pushed[ok]] = beyond[ok]
        res_BA = self.resource_of_cell[cell]
        on_res_BA = res_BA >= 0
        res_c = np.maximum(res_BA, 0)
        eats_BA = (
            on_res_BA
            & ~state.gone_BR[rows_B[:, None], res_c]
            & ~state.consumed_BA
            & self.may_consume_AR[np.arange(n), res_c]
        )
        gone = state.gone_BR.copy()
        b_idx, a_idx = np.nonzero(eats_BA)
        gone[b_idx, res_c[b_idx, a_idx]] = True
        unconsumed_B = (~state.gone_BR).sum(axis=1)
        penalty_BA = np.where(on_res_BA, 0.0, -PENALTY_PER_RESOURCE * unconsumed_B[:, None])
        reward = np.where(eats_BA, CONSUME_REWARD, penalty_BA)
        t = state.t_B + 1
        all_gone_B = gone.all(axis=1)
        ends_now_B = all_gone_B & ~state.gone_BR.all(axis=1)
        terminated = np.repeat(ends_now_B[:, None], n, axis=1)
        truncated = np.repeat(((t == self.max_steps) & ~all_gone_B)[:, None], n, axis=1)
        new = GridState(cell, battery, state.consumed_BA | eats_BA, gone, t)
        return new, StepResult(reward, terminated, truncated)

    def observe(self, state: GridState) -> np.ndarray:
        batch, n = state.cell_BA.shape
        vec = self._features(state)
        if self.config.clock:
            vec = np.concatenate([vec, (state.t_B / self.max_steps)[:, None]], axis=1)
        vec = vec.astype(np.float32)
        return np.ascontiguousarray(np.broadcast_to(vec[:, None, :], (batch, n, vec.shape[1])))

    def _features(self, state: GridState) -> np.ndarray:
        """Per agent: row, col, battery share left, consumed; then each resource's gone flag."""
        battery_share = np.where(self.limited_A, state.battery_BA / self._budget_scale_A, 1.0)
        per_agent = np.stack(
            [
                self.row_obs[state.cell_BA],
                self.col_obs[state.cell_BA],
                battery_share,
                state.consumed_BA,
            ],
            axis=2,
        )
        return np.concatenate([per_agent.reshape(len(per_agent), -1), state.gone_BR], axis=1)

    def global_state(self, state: GridState) -> np.ndarray:
        clock = (state.t_B / self.max_steps)[:, None]
        return np.concatenate([self._features(state), clock], axis=1).astype(np.float32)

    def encode(self, state: GridState) -> np.ndarray:
        digits = np.concatenate(
            [state.cell_BA, state.battery_BA, state.consumed_BA, state.gone_BR], axis=1
        ).astype(np.int64)
        return digits @ self._place

    def decode(self, keys: np.ndarray) -> GridState:
        keys = np.asarray(keys, dtype=np.int64)
        digits = (keys[:, None] // self._place) % self._radix
        n, k = self.n_agents, self.n_resources
        return GridState(
            cell_BA=digits[:, :n],
            battery_BA=digits[:, n : 2 * n],
            consumed_BA=digits[:, 2 * n : 3 * n].astype(bool),
            gone_BR=digits[:, 3 * n : 3 * n + k].astype(bool),
            t_B=np.zeros(len(keys), dtype=np.int64),
        )

    def reward_bounds(self) -> tuple[float, float]:
        return -PENALTY_PER_RESOURCE * self.n_resources, CONSUME_REWARD
