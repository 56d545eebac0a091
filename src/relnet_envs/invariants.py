"""Invariants of both worlds, checked after every step by the tests and the stress script.

Shipped with the package (as PettingZoo ships its API tests) so that users who
wrap or extend the envs can check them too.
"""

from __future__ import annotations

import numpy as np

from relnet_envs.core import LEFT, NOOP, RIGHT
from relnet_envs.resource_grid.env import ResourceGridEnv
from relnet_envs.resource_grid.scenarios import SCENARIOS
from relnet_envs.switch.core import COLS as SWITCH_COLS
from relnet_envs.switch.core import WALLS as SWITCH_WALLS
from relnet_envs.switch.env import SwitchEnv


def check_step(
    env: SwitchEnv | ResourceGridEnv, rewards: dict, terminations: dict, infos: dict
) -> None:
    """Raise ``AssertionError`` naming the broken invariant after one ``env.step``."""
    low, high = env.core.reward_bounds()
    for agent, r in rewards.items():
        assert low <= r <= high, f"reward {r} of {agent} outside [{low}, {high}]"
    if isinstance(env, SwitchEnv):
        cells = [divmod(c, SWITCH_COLS) for c in env._cells]
        assert len(set(cells)) == len(cells), f"agents overlap: {cells}"
        assert not set(cells) & SWITCH_WALLS, f"an agent stands in a wall: {cells}"
        for agent, r in rewards.items():
            expected = env.config.goal_reward if terminations[agent] else env.config.step_cost
            assert r == expected, f"{agent} got {r}, expected {expected}"
        return
    cfg = env.config
    cells = [divmod(c, cfg.cols) for c in env._cells]
    assert len(set(cells)) == len(cells), f"agents overlap: {cells}"
    assert not set(cells) & cfg.walls, f"an agent stands in a wall: {cells}"
    assert all(0 <= r < cfg.rows and 0 <= c < cfg.cols for r, c in cells), f"off grid: {cells}"
    assert all(b >= 0 for b in env._battery), f"battery below zero: {env._battery}"
    assert sum(env._consumed) == sum(env._gone), "a resource gone without one consumer"
    assert all(terminations.values()) == all(env._gone), "termination iff all resources gone"
    for i, agent in enumerate(cfg.agents):
        if agent not in infos:
            continue
        mask = infos[agent]["action_mask"]
        empty = cfg.battery[i] is not None and env._battery[i] == 0
        assert mask[NOOP] == 1, f"{agent} may not idle"
        allowed = 1 if empty else 3 if cfg.vertical_only[i] else 5
        assert mask.sum() == allowed, f"{agent}'s mask {mask} does not match its constraints"
        if cfg.vertical_only[i]:
            assert mask[LEFT] == mask[RIGHT] == 0, f"vertical-only {agent} may move sideways"


def stress(seed: int, steps_per_env: int) -> int:
    """Random play on every Switch size and scenario, checking every step; returns steps run."""
    rng = np.random.default_rng(seed)
    envs: list[SwitchEnv | ResourceGridEnv] = [SwitchEnv(n_agents=n) for n in (2, 3, 4)]
    envs += [ResourceGridEnv(scenario=s) for s in SCENARIOS]
    total = 0
    for env in envs:
        env.reset(seed=seed)
        for _ in range(steps_per_env):
            if not env.agents:
                env.reset()
            actions = {a: int(rng.integers(0, 5)) for a in env.agents}
            _, rew, term, _, infos = env.step(actions)
            check_step(env, rew, term, infos)
            total += 1
    return total
