"""Property tests: random worlds and random play never break the invariants."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from relnet_envs import resource_grid_v0, switch_v0
from relnet_envs.core import LEFT, NOOP, RIGHT
from relnet_envs.resource_grid.layout import AGENT_CHARS


@st.composite
def worlds(draw):
    """A valid random layout (2-4 agents, 1-4 resources), with random constraints."""
    rows = draw(st.integers(2, 5))
    cols = draw(st.integers(2, 5))
    n_cells = rows * cols
    agent_chars = draw(st.lists(st.sampled_from("RBGY"), min_size=1, max_size=4, unique=True))
    names = [AGENT_CHARS[c] for c in agent_chars]
    res_chars = draw(
        st.lists(st.sampled_from(["*"] + [c.lower() for c in agent_chars]), min_size=1, max_size=4)
    )
    n_special = len(agent_chars) + len(res_chars)
    if n_special > n_cells:
        res_chars = res_chars[: n_cells - len(agent_chars)] or ["*"]
        agent_chars = agent_chars[: n_cells - len(res_chars)]
        names = [AGENT_CHARS[c] for c in agent_chars]
    cells = draw(st.permutations(range(n_cells)))
    grid = [draw(st.sampled_from("..#")) for _ in range(n_cells)]
    for ch, cell in zip(agent_chars + res_chars, cells, strict=False):
        grid[cell] = ch
    layout = ["".join(grid[r * cols : (r + 1) * cols]) for r in range(rows)]
    battery = {n: draw(st.integers(0, 6)) for n in names if draw(st.booleans())}
    vertical = tuple(n for n in names if draw(st.booleans()))
    return {"layout": layout, "battery": battery, "vertical_only": vertical, "max_steps": 15}


@settings(max_examples=60, deadline=None)
@given(world=worlds(), seed=st.integers(0, 2**16))
def test_resource_grid_invariants(world, seed) -> None:
    env = resource_grid_v0.parallel_env(**world)
    cfg = env.config
    rng = np.random.default_rng(seed)
    _, infos = env.reset(seed=seed)
    low, high = env.core.reward_bounds()
    consumed_before = [False] * len(cfg.agents)
    while env.agents:
        actions = {a: int(rng.integers(0, 5)) for a in env.agents}
        _, rew, term, _trunc, infos = env.step(actions)
        cells = [divmod(c, cfg.cols) for c in env._cells]
        assert len(set(cells)) == len(cells), "agents overlap"
        assert not set(cells) & cfg.walls, "an agent stands in a wall"
        assert all(0 <= r < cfg.rows and 0 <= c < cfg.cols for r, c in cells)
        assert all(b >= 0 for b in env._battery), "battery below zero"
        assert all(low <= r <= high for r in rew.values())
        assert sum(env._consumed) == sum(env._gone), "one resource per consumer"
        assert all(c or not b for b, c in zip(consumed_before, env._consumed, strict=False)), (
            "un-consumed"
        )
        consumed_before = list(env._consumed)
        assert all(term.values()) == all(env._gone)
        for i, agent in enumerate(cfg.agents):
            mask = infos[agent]["action_mask"]
            empty = cfg.battery[i] is not None and env._battery[i] == 0
            assert mask[NOOP] == 1
            assert mask.sum() == (1 if empty else 3 if cfg.vertical_only[i] else 5)
            if cfg.vertical_only[i]:
                assert mask[LEFT] == mask[RIGHT] == 0


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 4), seed=st.integers(0, 2**16))
def test_switch_invariants(n, seed) -> None:
    env = switch_v0.parallel_env(n_agents=n)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    total = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        _, rew, term, _, _ = env.step({a: int(rng.integers(0, 5)) for a in env.agents})
        assert len(set(env._cells)) == n
        assert all(
            divmod(c, 7) not in {(0, 2), (0, 3), (0, 4), (2, 2), (2, 3), (2, 4)} for c in env._cells
        )
        for agent, r in rew.items():
            assert r == (5.0 if term[agent] else -0.1)
            total[agent] += r
    assert all(-5.0 - 1e-9 <= v <= 5.0 for v in total.values())
