"""The trainer's way to the worlds: a vectorised core from an ``EnvConfig``."""

from __future__ import annotations

from relnet_envs.core import VectorCore
from relnet_envs.switch import SwitchConfig, SwitchCore
from relnet_marl.config import EnvConfig

# Training budgets (episodes per seed) used when the run does not name one: enough for
# the trainer's defaults to converge on Switch; the paper's budgets for the grid.
SWITCH_EPISODES = {2: 1500, 3: 4000, 4: 10000}
GRID_EPISODES = {"rc": 2000, "rc_rm": 25000, "drc_rm": 40000, "rc_bc": 10000}


def make_core(config: EnvConfig) -> VectorCore:
    """The batched core of the configured world; ``ValueError`` for a bad configuration."""
    if config.name == "switch":
        return SwitchCore(SwitchConfig(n_agents=config.n_agents))
    raise ValueError(f"unknown env {config.name!r} (known: switch)")


def default_episodes(config: EnvConfig) -> int:
    """The episode budget of a run that does not set ``run.episodes``."""
    if config.name == "switch":
        return SWITCH_EPISODES[config.n_agents]
    return GRID_EPISODES.get(config.scenario or "", 10000)
