"""Gymnasium multi-agent envs (EPyMARL's ``gymma`` convention) as PettingZoo ParallelEnvs.

Level-Based Foraging (``lbforaging``), the multi-robot warehouse (``rware``) and many
others register Gymnasium ids whose observation and action spaces are ``Tuple``s with
one entry per agent; ``step`` takes a sequence of actions and returns a sequence of
rewards. ``GymmaParallelEnv`` shows such an env as a PettingZoo ``ParallelEnv`` (agents
``agent_0``, ``agent_1``, ...), so it drops into the trainer (``relnet train --env
lbforaging:Foraging-8x8-2p-2f-coop-v3``) and into any PettingZoo workflow.

How the episode ends, which these packages report loosely:

- ``terminated`` and ``truncated`` may be one flag for the team or one per agent.
- Both ``lbforaging`` 2.0.0 and ``rware`` 2.0.0 report their step limit as
  ``terminated`` (with ``truncated`` always false). A ``terminated`` that arrives at the
  env's own step limit (``horizon``) is therefore read as a truncation: the learner then
  bootstraps there instead of treating the time limit as the end of the world (pymarl's
  rule for envs that flag ``episode_limit``; EPyMARL's Gymnasium wrapper does not flag
  it, so EPyMARL's LBF and RWARE runs treat the limit as terminal). Its one cost: LBF's
  last food loaded at exactly the last step also counts as a truncation.
- An agent that finishes before the others leaves ``agents``; the underlying env still
  takes an action for it (0) until the episode ends.

``reset(seed=s)`` builds the underlying env afresh, so that an episode is a function of
its seed alone: lbforaging 2.0.0's reset places each player while the others still stand
where the last episode left them, so the same seed gave another start after another
history (and a resumed run, whose envs are new, other numbers). Building costs about two
steps (0.8 ms for LBF, 1.6 ms for RWARE, measured); an env whose class says
``resets_afresh`` (relnet's lean LBF, ``relnet_envs.foraging``) is reset in place.

lbforaging 2.0.0 resolves the players' loads in the order it pops them from a ``set`` of
``Player`` objects, which is the order of their memory addresses: when a loading player
stands beside two foods and another loading player beside one of them, whether the food
is loaded depends on where the players were allocated, so the same state and actions gave
a reward in one process and none in another (and within one process, from one env to the
next). The wrapper gives each player its index as its hash, so the loads resolve in player
order, one of the orders lbforaging itself can take, in every process.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from pettingzoo import ParallelEnv

_HORIZON_ATTRS = ("_max_episode_steps", "max_episode_steps", "max_steps", "max_cycles")


def _horizon(env: gymnasium.Env) -> int | None:
    """The env's step limit: its TimeLimit wrapper's, its own attribute's or its spec's."""
    layer: Any = env
    while layer is not None:
        for attr in _HORIZON_ATTRS:
            value = getattr(layer, attr, None)
            if isinstance(value, int | np.integer) and not isinstance(value, bool) and value > 0:
                return int(value)
        layer = getattr(layer, "env", None)
    spec = getattr(env, "spec", None)
    limit = getattr(spec, "max_episode_steps", None)
    return int(limit) if limit else None


@functools.cache
def _hashed_by_index(cls: type) -> type:
    """``cls`` with its instances hashed by their index among the env's players."""
    attrs = {"__hash__": lambda self: self.relnet_index, "__module__": cls.__module__}
    return type(cls.__name__, (cls,), attrs)


def _loads_in_player_order(env: gymnasium.Env) -> None:
    """Make lbforaging's sets of players iterate in player order (module docstring)."""
    base = env.unwrapped
    if not type(base).__module__.startswith("lbforaging."):
        return
    for i, player in enumerate(base.players):
        player.__class__ = _hashed_by_index(type(player))
        player.relnet_index = i


LEAN_FORAGING_RELEASE = "2.0.0"
"""The lbforaging release ``relnet_envs.foraging.Foraging`` is tested against, step for step."""


LEAN_WAREHOUSE_RELEASE = "2.0.0"
"""The rware release ``relnet_envs.warehouse.Warehouse`` is tested against."""


_LEAN: dict[str, tuple[str, str, str]] = {
    "lbforaging.foraging:ForagingEnv": (
        "lbforaging",
        LEAN_FORAGING_RELEASE,
        "relnet_envs.foraging:Foraging",
    ),
    "rware.warehouse:Warehouse": (
        "rware",
        LEAN_WAREHOUSE_RELEASE,
        "relnet_envs.warehouse:Warehouse",
    ),
}
"""A package's env class -> (the package, the release relnet's lean copy reproduces, that
copy as ``module:Class``)."""


def _lean_spec(env_id: str) -> str | EnvSpec:
    """``env_id``'s spec with relnet's lean copy in place of the package's env class under
    the release it reproduces (``relnet_envs.foraging.Foraging`` for lbforaging's
    ``ForagingEnv``, ``relnet_envs.warehouse.Warehouse`` for rware's: the same episodes,
    a lean step and observation); else ``env_id``. (lbforaging 2.0.0 cannot build its grid
    observation at all: its Box is given the wrong shape, so the vector one is the only
    one there.)"""
    spec = gymnasium.spec(env_id)
    lean = _LEAN.get(spec.entry_point) if isinstance(spec.entry_point, str) else None
    if lean is None or importlib.metadata.version(lean[0]) != lean[1]:
        return env_id
    module, _, cls = lean[2].partition(":")
    copy = getattr(importlib.import_module(module), cls)  # here: it imports the package
    return dataclasses.replace(spec, entry_point=copy)


def _per_agent(value: Any, n: int, what: str, env_id: str) -> list:
    """A team-wide flag or value broadcast to ``n`` agents, or the env's own per-agent list."""
    if isinstance(value, Sequence | np.ndarray) and not isinstance(value, str):
        if len(value) != n:
            raise ValueError(f"{env_id}: step returned {len(value)} {what} for {n} agents")
        return list(value)
    return [value] * n


class GymmaParallelEnv(ParallelEnv):
    """A Gymnasium env with ``Tuple`` spaces over agents, as a PettingZoo ParallelEnv."""

    metadata = {  # noqa: RUF012 -- PettingZoo's convention is a plain class-level dict
        "name": "gymma",
        "render_modes": ["human", "rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(self, env_id: str, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None:
            kwargs["render_mode"] = render_mode
        self.env_id, self._kwargs = env_id, kwargs
        self.env = self._make()
        obs_space, act_space = self.env.observation_space, self.env.action_space
        if not isinstance(obs_space, spaces.Tuple) or not isinstance(act_space, spaces.Tuple):
            raise ValueError(
                f"{env_id} is not a multi-agent env: its spaces are {type(obs_space).__name__}"
                f" and {type(act_space).__name__}, not Tuples over agents"
            )
        if len(obs_space) != len(act_space):
            raise ValueError(
                f"{env_id}: {len(obs_space)} observation spaces but {len(act_space)} action spaces"
            )
        self.possible_agents = [f"agent_{i}" for i in range(len(obs_space))]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._obs_spaces = dict(zip(self.possible_agents, obs_space.spaces, strict=True))
        self._act_spaces = dict(zip(self.possible_agents, act_space.spaces, strict=True))
        self.render_mode = render_mode
        self.max_steps = _horizon(self.env)
        """The env's own step limit (None if it states none)."""
        modes = list(self.env.metadata.get("render_modes", []))
        self.metadata = {**self.metadata, "name": env_id, "render_modes": modes}
        self._t = 0

    def _make(self) -> gymnasium.Env:
        env = gymnasium.make(_lean_spec(self.env_id), disable_env_checker=True, **self._kwargs)
        _loads_in_player_order(env)
        return env

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, dict]]:
        fresh = getattr(self.env.unwrapped, "resets_afresh", False)
        if seed is not None and not fresh:  # a new env: the episode depends on the seed alone
            self.env.close()
            self.env = self._make()
        obs, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._t = 0
        return self._dict(obs), {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError(f"{self.env_id}: step after the episode ended; call reset")
        self._t += 1
        joint = [actions.get(a, 0) if a in self.agents else 0 for a in self.possible_agents]
        obs, reward, terminated, truncated, info = self.env.step(joint)
        n = len(self.possible_agents)
        reward_A = _per_agent(reward, n, "rewards", self.env_id)
        term_A = [bool(t) for t in _per_agent(terminated, n, "terminations", self.env_id)]
        trunc_A = [bool(t) for t in _per_agent(truncated, n, "truncations", self.env_id)]
        if self.max_steps is not None and self._t >= self.max_steps:
            # The step limit reported as an end (lbforaging, rware): a truncation.
            trunc_A = [a or b for a, b in zip(term_A, trunc_A, strict=True)]
            term_A = [False] * n
        live, index = self.agents, self._index  # agents keeps possible_agents' order
        out_obs = {a: o for a, o in self._dict(obs).items() if a in live}
        rewards = {a: float(reward_A[index[a]]) for a in live}
        terms = {a: term_A[index[a]] for a in live}
        truncs = {a: trunc_A[index[a]] for a in live}
        infos = {a: dict(info) for a in live}
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        return out_obs, rewards, terms, truncs, infos

    def _dict(self, obs: Sequence[Any]) -> dict[str, Any]:
        if len(obs) != len(self.possible_agents):
            raise ValueError(
                f"{self.env_id}: {len(obs)} observations for {len(self.possible_agents)} agents"
            )
        return dict(zip(self.possible_agents, obs, strict=True))

    def render(self) -> Any:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def is_gymma_id(env_id: str) -> bool:
    """Whether Gymnasium's registry holds ``env_id`` (after its module's import)."""
    return env_id in gymnasium.registry
