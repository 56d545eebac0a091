"""The multi-robot warehouse at the speed of its rules: rware 2.0.0's ``Warehouse`` with a
lean step and observation, the same episodes number for number.

rware spends about 360 microseconds of Python on a step of tiny-2ag (measured 2026-12-24,
CPU time, random play), most of it outside its rules: it resolves the robots' moves by
building a networkx graph of them, copying each of its components and searching each for
a cycle or a longest path; and it builds each robot's flattened observation cell by cell,
a few small writes per sensed cell, after asking Gymnasium for the space's flat size. In
a relnet run of RWARE tiny-2ag rware's step was 52-65% of a worker's CPU time (py-spy),
against 10-15% for the agents' networks and 5-9% for learning. ``Warehouse`` subclasses
rware's (its constructor, spaces, seeding, resets and rendering are rware's own):

- **Moves.** When no two robots ask for the same cell and none asks for a cell a robot
  stands in, every robot's action stands (rware's graph has a path or a self-loop per
  robot, each committed whole), and the step goes on directly; otherwise (robots in each
  other's way: a swap, a chain, two into one cell) rware's own step runs, graph and all.
  The rest of the step (moves, turns, loads, unloads, deliveries and the next request,
  drawn from the env's own random stream, the counters) is rware's rules, written out.
- **Observations.** Every cell's sensed features (a robot there and its direction
  one-hot, ``[1, 0, 0, 0]`` for none; a shelf there, requested) are looked up from two
  tables built once a step, when the first robot's observation is asked for (as rware
  does for its image observations); the same values, float32, the map padded with empty
  cells. The image, image-and-dict and dictionary observations and robots with message
  bits take rware's own code (message bits: rware's step too).

Measured 2026-12-24 (CPU time a step, random play): tiny-2ag 360 -> 101 microseconds,
small-4ag 830 -> 170. ``relnet_envs.gymma`` builds it in place of rware's ``Warehouse``
for every registered ``rware-*`` id, only under rware 2.0.0 (the release it is tested
against, step for step: ``tests/envs/test_warehouse.py``, four layouts of random play,
placed deliveries under each reward type and placed robots in each other's way).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rware.warehouse import _LAYER_AGENTS, _LAYER_SHELFS, Action, RewardType
from rware.warehouse import Warehouse as RwareWarehouse


class Warehouse(RwareWarehouse):
    """rware's ``Warehouse`` with a lean step and vector observation (module docstring)."""

    def _lean(self) -> bool:
        """Whether rware would build the flattened vector this class reproduces (rware's
        ``fast_obs``: flattened observations; without message bits)."""
        return bool(self.fast_obs) and not self.msg_bits

    def step(self, actions: Any) -> tuple:
        if self.msg_bits:
            return super().step(actions)
        plans = [
            self._plan(agent, Action(a)) for agent, a in zip(self.agents, actions, strict=True)
        ]
        targets = [target for _, target in plans]
        moving = {t for t, a in zip(targets, self.agents, strict=True) if t != (a.x, a.y)}
        if len(set(targets)) < len(targets) or moving & {(a.x, a.y) for a in self.agents}:
            return super().step(actions)  # robots in each other's way: rware's resolution
        for agent, (action, _) in zip(self.agents, plans, strict=True):
            agent.req_action = action
        return self._apply_moves()

    def _plan(self, agent: Any, action: Action) -> tuple[Action, tuple[int, int]]:
        """The action rware keeps and the cell it asks for: the cell ahead (clamped to the
        map) for a move forward, else its own; a move with a shelf into a standing shelf
        is cancelled (a no-op), as rware cancels it."""
        start = agent.x, agent.y
        if action != Action.FORWARD:
            return action, start
        (H, W), (x, y) = self.grid_size, start
        target = [
            (x, max(0, y - 1)),
            (x, min(H - 1, y + 1)),
            (max(0, x - 1), y),
            (min(W - 1, x + 1), y),
        ][agent.dir.value]
        if (
            agent.carrying_shelf
            and target != start
            and self.grid[_LAYER_SHELFS, target[1], target[0]]
        ):
            other = self.grid[_LAYER_AGENTS, target[1], target[0]]
            if not (other and self.agents[other - 1].carrying_shelf):
                return Action.NOOP, start
        return action, target

    def _apply_moves(self) -> tuple:
        """The rest of rware's step once every robot's action stands (none is in another's
        way): moves, turns, loads and unloads, deliveries and new requests (from the env's
        own random stream, as rware draws them), the step counters and observations."""
        rewards = np.zeros(self.n_agents)
        for agent in self.agents:
            agent.prev_x, agent.prev_y = agent.x, agent.y
            if agent.req_action == Action.FORWARD:
                agent.x, agent.y = agent.req_location(self.grid_size)
                if agent.carrying_shelf:
                    agent.carrying_shelf.x, agent.carrying_shelf.y = agent.x, agent.y
            elif agent.req_action in (Action.LEFT, Action.RIGHT):
                agent.dir = agent.req_direction()
            elif agent.req_action == Action.TOGGLE_LOAD and not agent.carrying_shelf:
                shelf_id = self.grid[_LAYER_SHELFS, agent.y, agent.x]
                if shelf_id:
                    agent.carrying_shelf = self.shelfs[shelf_id - 1]
            elif agent.req_action == Action.TOGGLE_LOAD and not self._is_highway(agent.x, agent.y):
                agent.carrying_shelf = None
                if agent.has_delivered and self.reward_type == RewardType.TWO_STAGE:
                    rewards[agent.id - 1] += 0.5
                agent.has_delivered = False
        self._recalc_grid()
        delivered = False
        for y, x in self.goals:
            shelf_id = self.grid[_LAYER_SHELFS, x, y]
            if not shelf_id or self.shelfs[shelf_id - 1] not in self.request_queue:
                continue
            shelf, delivered = self.shelfs[shelf_id - 1], True
            candidates = [s for s in self.shelfs if s not in self.request_queue]
            self.request_queue[self.request_queue.index(shelf)] = self.np_random.choice(candidates)
            agent_id = self.grid[_LAYER_AGENTS, x, y]
            if self.reward_type == RewardType.GLOBAL:
                rewards += 1
            elif self.reward_type == RewardType.INDIVIDUAL:
                rewards[agent_id - 1] += 1
            elif self.reward_type == RewardType.TWO_STAGE:
                self.agents[agent_id - 1].has_delivered = True
                rewards[agent_id - 1] += 0.5
        self._cur_inactive_steps = 0 if delivered else self._cur_inactive_steps + 1
        self._cur_steps += 1
        inactive = (
            self.max_inactivity_steps and self._cur_inactive_steps >= self.max_inactivity_steps
        )
        done = bool(inactive or (self.max_steps and self._cur_steps >= self.max_steps))
        obs = tuple([self._make_obs(agent) for agent in self.agents])
        return obs, list(rewards), done, False, self._get_info()

    def _make_obs(self, agent: Any) -> Any:
        if not self._lean():
            return super()._make_obs(agent)
        if agent is self.agents[0]:  # rware asks for the robots' observations in order
            self._tables()
        r = self.sensor_range
        agent_N = self._ids_2HW[0, agent.y : agent.y + 2 * r + 1, agent.x : agent.x + 2 * r + 1]
        shelf_N = self._ids_2HW[1, agent.y : agent.y + 2 * r + 1, agent.x : agent.x + 2 * r + 1]
        cells_NC = np.concatenate(
            [self._robot_table[agent_N.ravel()], self._shelf_table[shelf_N.ravel()]], axis=1
        )
        if self.normalised_coordinates:
            x, y = agent.x / (self.grid_size[1] - 1), agent.y / (self.grid_size[0] - 1)
        else:
            x, y = agent.x, agent.y
        own = np.zeros(8, dtype=np.float32)
        own[:3] = x, y, agent.carrying_shelf is not None
        own[3 + agent.dir.value] = 1.0
        own[7] = self._is_highway(agent.x, agent.y)
        return np.concatenate([own, cells_NC.ravel()])

    def _tables(self) -> None:
        """This step's lookups: the agent and shelf ids of every cell, the map padded by
        the sensor range with empty cells (``_ids_2HW``); what a cell shows of the robot
        with each id (has-agent, direction one-hot; id 0, none: ``[0, 1, 0, 0, 0]``) and of
        the shelf with each id (has-shelf, requested)."""
        r, (H, W) = self.sensor_range, self.grid_size
        if getattr(self, "_ids_2HW", None) is None:  # the map's size is the env's for good
            self._ids_2HW = np.zeros((2, H + 2 * r, W + 2 * r), dtype=self.grid.dtype)
        self._ids_2HW[:, r : r + H, r : r + W] = self.grid[[_LAYER_AGENTS, _LAYER_SHELFS]]
        robots = np.zeros((len(self.agents) + 1, 5), dtype=np.float32)
        robots[0, 1] = 1.0
        robots[1:, 0] = 1.0
        robots[np.arange(1, len(self.agents) + 1), [1 + a.dir.value for a in self.agents]] = 1.0
        shelves = np.zeros((len(self.shelfs) + 1, 2), dtype=np.float32)
        shelves[1:, 0] = 1.0
        shelves[[s.id for s in self.request_queue], 1] = 1.0
        self._robot_table, self._shelf_table = robots, shelves
