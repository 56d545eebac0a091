"""A plain PettingZoo loop over both worlds: random play, then the solver's optimum.

python examples/pettingzoo_loop.py
"""

from __future__ import annotations

import numpy as np
import pettingzoo

import relnet_envs  # noqa: F401 -- importing registers relnet/Switch-v0 and relnet/ResourceGrid-v0
from relnet_envs import make_core
from relnet_envs.solver import solve


def random_episode(env, seed: int) -> dict[str, float]:
    """One episode of uniformly random allowed actions; returns each agent's total reward."""
    rng = np.random.default_rng(seed)
    _, infos = env.reset(seed=seed)
    totals = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        actions = {}
        for agent in env.agents:
            mask = infos[agent].get("action_mask", np.ones(5, dtype=np.int8))
            actions[agent] = int(rng.choice(np.flatnonzero(mask)))
        _, rewards, _, _, infos = env.step(actions)
        for agent, r in rewards.items():
            totals[agent] += r
    return {a: round(v, 2) for a, v in totals.items()}


def main() -> None:
    switch = pettingzoo.make("parallel", "relnet/Switch-v0", n_agents=2)
    grid = pettingzoo.make("parallel", "relnet/ResourceGrid-v0", scenario="rc", render_mode="ansi")
    print("Switch, random play:", random_episode(switch, seed=0))
    print("ResourceGrid rc, random play:", random_episode(grid, seed=0))
    grid.reset()
    print(grid.render())
    best = solve(make_core("switch", n_agents=2), weights=(1, 1))
    print("Switch optimum under VDN's plain sum:", best.outcomes)


if __name__ == "__main__":
    main()
