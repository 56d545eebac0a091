"""A small PettingZoo ParallelEnv with every oddity the adapter must handle (for tests).

- ``a``: Box observation of shape (2, 3), ``Discrete(3, start=1)`` actions.
- ``b``: Dict observation (``observation`` Box(4,), ``action_mask``), ``Discrete(5)``;
  allowed actions change every step.
- ``c``: Box(1,) observation, ``Discrete(2)`` with its mask in ``infos``; it terminates
  after step 3.
- Everyone left is truncated after ``max_cycles`` steps. Rewards depend on the actions,
  the step and a random number drawn from ``reset(seed=...)``, so seeding matters.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class OddEnv(ParallelEnv):
    metadata = {"name": "odd_v0", "render_modes": [], "is_parallelizable": True}  # noqa: RUF012

    def __init__(
        self,
        max_cycles: int = 6,
        with_state: bool = True,
        fail_at: int | None = None,
        malformed_at: int | None = None,
        box_actions: bool = False,
        horizon: bool = True,
    ) -> None:
        self.possible_agents = ["a", "b", "c"]
        self.agents: list[str] = []
        if horizon:
            self.max_cycles = max_cycles
        self._limit = max_cycles
        self.with_state, self.fail_at, self.malformed_at = with_state, fail_at, malformed_at
        self._obs = {
            "a": spaces.Box(-10.0, 10.0, (2, 3), np.float32),
            "b": spaces.Dict(
                {
                    "observation": spaces.Box(-10.0, 10.0, (4,), np.float32),
                    "action_mask": spaces.MultiBinary(5),
                }
            ),
            "c": spaces.Box(-10.0, 10.0, (1,), np.float32),
        }
        self._act = {
            "a": spaces.Box(-1.0, 1.0, (2,)) if box_actions else spaces.Discrete(3, start=1),
            "b": spaces.Discrete(5),
            "c": spaces.Discrete(2),
        }
        self._t, self._noise, self._total = 0, 0.0, np.zeros(3)

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act[agent]

    def _b_mask(self) -> np.ndarray:
        mask = np.array([(self._t + k) % 2 == 0 for k in range(5)], dtype=np.int8)
        mask[4] = 1
        return mask

    def _observe(self) -> dict[str, Any]:
        t, n = float(self._t), self._noise
        obs = {
            "a": np.arange(6, dtype=np.float32).reshape(2, 3) * n + t,
            "b": {
                "observation": np.array([t, n, *self._total[:2]], dtype=np.float32),
                "action_mask": self._b_mask(),
            },
            "c": np.array([t - n], dtype=np.float32),
        }
        return {a: obs[a] for a in self.agents}

    def _infos(self) -> dict[str, dict]:
        infos: dict[str, dict] = {a: {} for a in self.agents}
        if "c" in infos:
            infos["c"]["action_mask"] = np.array([1, self._t % 2], dtype=np.int8)
        return infos

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self._noise = float(np.random.default_rng(seed).random())
        self._t, self._total = 0, np.zeros(3)
        self.agents = list(self.possible_agents)
        return self._observe(), self._infos()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self._t += 1
        if self.fail_at == self._t:
            raise RuntimeError("the simulator exploded")
        if set(actions) != set(self.agents):
            raise ValueError(f"actions for {sorted(actions)}, live {self.agents}")
        if "b" in actions and not self._b_mask_at(self._t - 1)[actions["b"]]:
            raise ValueError(f"b took masked action {actions['b']}")
        rewards = {}
        for i, agent in enumerate(self.possible_agents):
            if agent in actions:
                rewards[agent] = (
                    float(actions[agent]) * (i + 1) * 0.1 + self._noise - 0.01 * self._t
                )
                self._total[i] += rewards[agent]
        term = {a: a == "c" and self._t >= 3 for a in self.agents}
        trunc = {a: self._t >= self._limit and not term[a] for a in self.agents}
        live = list(self.agents)
        self.agents = [a for a in live if not (term[a] or trunc[a])]
        obs = self._observe_all(live)
        if self.malformed_at == self._t:
            rewards.pop("a")
        return obs, rewards, term, trunc, {a: {} for a in live} | self._infos()

    def _b_mask_at(self, t: int) -> np.ndarray:
        saved, self._t = self._t, t
        try:
            return self._b_mask()
        finally:
            self._t = saved

    def _observe_all(self, agents: list[str]) -> dict[str, Any]:
        saved, self.agents = self.agents, agents
        try:
            return self._observe()
        finally:
            self.agents = saved

    def state(self) -> np.ndarray:
        if not self.with_state:
            raise NotImplementedError
        return np.array([self._t, self._noise, *self._total], dtype=np.float32)


def parallel_env(**kwargs: Any) -> OddEnv:
    return OddEnv(**kwargs)
