"""Level-Based Foraging at the speed of its rules: lbforaging 2.0.0's ``ForagingEnv`` with
a lean step and observation, the same episodes number for number.

lbforaging spends about 250 microseconds of Python on a step of a two-player task, most of
it outside the rules: an observation namedtuple per player, lists of ``Action`` enums for
the valid moves, and a ``Box.contains`` check of every observation it has just built. In a
relnet run of LBF that was 40% of the CPU time. ``Foraging`` subclasses ``ForagingEnv``
(its constructor, spaces, seeding, resets and rendering are lbforaging's own) and replaces
``step``, the valid moves and the vector observation with direct code over the same
state, so everything that reads the env (``players``, ``field``, ``render``) still works.

What it does exactly as lbforaging does, quirks included: an invalid action becomes
``NONE``; players aiming at the same cell all stay; two players may swap cells; ``LOAD``
is valid beside any food (lbforaging's clamped neighbourhood) and picks the food north,
south, west, east in that order; a food is loaded when the levels of the loading players
beside it add up to its level, each then rewarded ``level * food`` (over ``levels *
food spawned`` when normalised), each failed loader penalised; the episode ends when no
food is left or at ``max_episode_steps``. Loads resolve in player order, where lbforaging
resolves them in the order of a ``set`` of players (their memory addresses; see
``relnet_envs.gymma``), so a run is a function of its seeds.

``relnet_envs.gymma`` builds it in place of ``ForagingEnv`` for every registered
``Foraging-*`` id, only under lbforaging 2.0.0 (the release it is tested against, step for
step: ``tests/envs/test_foraging.py``; its grid observation cannot be built there at all,
so only the vector one is reproduced).

**The EPyMARL paper's food levels** (``food_levels="1.x"``, ``--env-arg food_levels=1.x``).
Every lbforaging 1.x release, the paper's (arXiv 2006.07869, 2021) included, drew a food's
level with ``randint(1, sum)``: below the sum of the (three lowest) players' levels.
lbforaging 2.0.0 draws it up to that sum itself (commit 01ddb39, 2023-11-08), so in
10x10-3p-3f a quarter of the foods need all three players loading at once, where 1.x
had one in forty (players of level 1 or 2 in both). Coop tasks are unchanged (every food
at the sum in both), and so is everything else here; 1.0.15 also never placed a player in
the last row or column, which 1.0.16 changed and this does not reproduce.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from lbforaging.foraging.environment import ForagingEnv

NONE, NORTH, SOUTH, WEST, EAST, LOAD = range(6)
_MOVES = {NORTH: (-1, 0), SOUTH: (1, 0), WEST: (0, -1), EAST: (0, 1)}


FOOD_LEVELS = ("2.0", "1.x")
"""How a food's level is drawn: lbforaging 2.0.0's rule, or every 1.x release's (above)."""


class Foraging(ForagingEnv):
    """lbforaging's ``ForagingEnv`` (vector observations) with a lean step."""

    def __init__(self, *args: Any, food_levels: str = "2.0", **kwargs: Any) -> None:
        food_levels = str(food_levels)  # --env-arg food_levels=2.0 arrives as a number
        if food_levels not in FOOD_LEVELS:
            raise ValueError(f"food_levels={food_levels!r}: one of {', '.join(FOOD_LEVELS)}")
        super().__init__(*args, **kwargs)
        if food_levels == "1.x" and self.max_food_level is not None:
            raise ValueError(
                "food_levels='1.x' draws below the players' sum; lbforaging 1.x had no"
                " max_food_level"
            )
        self._below_sum = food_levels == "1.x"
        self._valid: list[list[bool]] = []
        self._per = 3 if self._observe_agent_levels else 2  # a player's row, level or not
        unseen = [-1.0, -1.0, 0.0]  # a food's or a player's row when it is out of sight
        self._blank = unseen * self.max_num_food + unseen[: self._per] * len(self.players)
        assert len(self._blank) == self.observation_space[0].shape[0]

    resets_afresh = True
    """A seeded reset starts the episode a newly built env would (``relnet_envs.gymma``
    then need not build one per episode, 0.8 ms each): lbforaging's own places each player
    while the others still stand where the last episode left them."""

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[tuple, dict]:
        if seed is not None:
            for player in self.players:
                player.position = None
        return super().reset(seed=seed, options=options)

    def spawn_food(self, max_num_food: int, min_levels: Any, max_levels: Any) -> None:
        if self._below_sum and not self.force_coop:  # coop: every food at the sum in 1.x too
            # 1.x's randint(min, sum): one below 2.0.0's bound, where that leaves a range
            max_levels = np.where(max_levels > min_levels, max_levels - 1, max_levels)
        super().spawn_food(max_num_food, min_levels, max_levels)

    def _gen_valid_moves(self) -> None:
        rows, cols = self.field.shape
        grid = self.field.tolist()
        self._valid = []
        for player in self.players:
            r, c = player.position
            beside = (  # lbforaging's adjacent_food: clamped at the border
                grid[max(r - 1, 0)][c]
                + grid[min(r + 1, rows - 1)][c]
                + grid[r][max(c - 1, 0)]
                + grid[r][min(c + 1, cols - 1)]
            )
            self._valid.append(
                [
                    True,
                    r > 0 and grid[r - 1][c] == 0,
                    r < rows - 1 and grid[r + 1][c] == 0,
                    c > 0 and grid[r][c - 1] == 0,
                    c < cols - 1 and grid[r][c + 1] == 0,
                    beside > 0,
                ]
            )

    def step(self, actions: Any) -> tuple[tuple[np.ndarray, ...], list[float], bool, bool, dict]:
        self.current_step += 1
        players = self.players
        for p in players:
            p.reward = 0
        chosen = [int(a) if self._valid[i][int(a)] else NONE for i, a in enumerate(actions)]
        targets: dict[tuple[int, int], list[int]] = {}
        for i, (p, a) in enumerate(zip(players, chosen, strict=True)):
            dr, dc = _MOVES.get(a, (0, 0))
            targets.setdefault((p.position[0] + dr, p.position[1] + dc), []).append(i)
        for cell, movers in targets.items():
            if len(movers) == 1:
                players[movers[0]].position = cell
        loading = [i for i, a in enumerate(chosen) if a == LOAD]
        while loading:
            first = loading[0]  # player order (lbforaging: a set's, by address)
            frow, fcol = self.adjacent_food_location(*players[first].position)
            food = self.field[frow, fcol]
            near = {id(p) for p in self.adjacent_players(frow, fcol)}
            group = [i for i in loading if id(players[i]) in near or i == first]
            loading = [i for i in loading if i not in group]
            level = sum(players[i].level for i in group)
            if level < food:
                for i in group:
                    players[i].reward -= self.penalty
                continue
            for i in group:
                reward = float(players[i].level * food)
                if self._normalize_reward:
                    reward = reward / float(level * self._food_spawned)
                players[i].reward = reward
            self.field[frow, fcol] = 0
        self._game_over = self.field.sum() == 0 or self._max_episode_steps <= self.current_step
        self._gen_valid_moves()
        for p in players:
            p.score += p.reward
        return self._make_gym_obs(), [p.reward for p in players], self._game_over, False, {}

    def _make_gym_obs(self) -> tuple[np.ndarray, ...]:
        sight, nf, per = self.sight, self.max_num_food, self._per
        rows, cols = self.field.shape
        grid = self.field.tolist()
        foods = [(y, x, v) for y, row in enumerate(grid) for x, v in enumerate(row) if v]
        out = []
        for me in self.players:
            r, c = me.position
            values = list(self._blank)
            top, left = max(r - sight, 0), max(c - sight, 0)
            bottom, right = min(r + sight + 1, rows), min(c + sight + 1, cols)
            slot = 0
            for y, x, v in foods:  # row by row, as numpy's nonzero lists them
                if top <= y < bottom and left <= x < right:
                    values[slot : slot + 3] = (y - top, x - left, v)
                    slot += 3
            dr, dc = min(sight, r) - r, min(sight, c) - c
            slot = 3 * nf
            for p in [me, *(p for p in self.players if p is not me)]:
                y, x = p.position[0] + dr, p.position[1] + dc
                if min(y, x) < 0 or max(y, x) > 2 * sight:
                    continue
                values[slot : slot + per] = (y, x, p.level)[:per]
                slot += per
            out.append(np.array(values, dtype=np.float32))
        return tuple(out)
