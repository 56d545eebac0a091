"""Both worlds as SuperSuit vector envs (the pipeline Stable-Baselines3-style trainers use).

``black_death_v3`` keeps finished agents in the batch with zero observations,
``pettingzoo_env_to_vec_env_v1`` turns agents into vector slots, and
``concat_vec_envs_v1`` stacks several copies.

    python examples/supersuit_vector.py
"""

from __future__ import annotations

import numpy as np
import supersuit as ss

from relnet_envs import resource_grid_v0, switch_v0


def vector_env(parallel_env, copies: int):
    env = ss.black_death_v3(parallel_env)
    env = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(env, copies, num_cpus=0, base_class="gymnasium")


def main(steps: int = 200) -> None:
    rng = np.random.default_rng(0)
    for name, par in (
        ("switch (3 agents)", switch_v0.parallel_env(n_agents=3)),
        ("resource_grid rc_bc", resource_grid_v0.parallel_env(scenario="rc_bc")),
    ):
        vec = vector_env(par, copies=4)
        obs, _ = vec.reset(seed=0)
        episodes_ended = 0
        for _ in range(steps):
            obs, _, terminations, truncations, _ = vec.step(rng.integers(0, 5, size=vec.num_envs))
            episodes_ended += int((terminations | truncations).sum())
        vec.close()
        print(f"{name}: {vec.num_envs} slots, obs {obs.shape}, agent-episode ends {episodes_ended}")


if __name__ == "__main__":
    main()
