"""The trainer's way to the worlds: the vectorised core (and the env) of an ``EnvConfig``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from relnet_envs import make_core as make_env_core
from relnet_envs.core import VectorCore
from relnet_envs.registration import ENV_CLASSES
from relnet_marl.config import EnvConfig

# Which EnvConfig fields each world takes (the same keywords as its parallel_env).
_OPTIONS: dict[str, Callable[[EnvConfig], dict[str, Any]]] = {
    "switch": lambda c: {
        "n_agents": c.n_agents,
        "full_observable": c.full_observable,
        "clock": c.clock,
    },
    "resource_grid": lambda c: {"scenario": c.scenario or "rc", "clock": c.clock},
}

# Training budgets (episodes per seed) used when the run does not name one. Measured:
# RC converges in every seed by ~800 episodes with the defaults. Switch-2 (full
# observability, target copies every 20 episodes): who crosses first is settled in every
# seed by ~2700 episodes, but the second agent's exact timing (graph c: blue 3.9, not
# 3.8) only by ~4000 (10 seeds, 6000 episodes: exact in all from episode 4000 on; with
# 3000 episodes, in 5 of 10). The other grid budgets are the paper's; Switch-3/4 are the
# paper's frozen-RA-VDN length.
SWITCH_EPISODES = {2: 6000, 3: 10000, 4: 10000}
GRID_EPISODES = {"rc": 1500, "rc_rm": 25000, "drc_rm": 40000, "rc_bc": 10000}


def env_options(config: EnvConfig) -> dict[str, Any]:
    """The keyword arguments of the configured world's ``parallel_env`` and core."""
    if config.name not in _OPTIONS:
        raise ValueError(f"unknown env {config.name!r} (known: {', '.join(_OPTIONS)})")
    return _OPTIONS[config.name](config)


def make_core(config: EnvConfig) -> VectorCore:
    """The batched core of the configured world; ``ValueError`` for a bad configuration."""
    return make_env_core(config.name, **env_options(config))


def make_env(config: EnvConfig, render_mode: str | None = None) -> Any:
    """The configured world as a PettingZoo ParallelEnv (used for rendering)."""
    return ENV_CLASSES[config.name](**env_options(config), render_mode=render_mode)


def default_episodes(config: EnvConfig) -> int:
    """The episode budget of a run that does not set ``run.episodes``."""
    if config.name == "switch":
        return SWITCH_EPISODES[config.n_agents]
    return GRID_EPISODES.get(config.scenario or "rc", 10000)
