"""A relnet plugin: a relational graph, a value mixer and an env, registered by entry points.

Nothing here is imported by relnet itself; installing this package makes the names
available to ``relnet train`` (see this package's ``pyproject.toml``).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from relnet_envs.resource_grid.env import ResourceGridEnv
from relnet_marl.envs import EnvEntry
from relnet_marl.graphs import RelationalGraph
from relnet_marl.mixers import MixerSpec, TeamMixer


def half_blue() -> RelationalGraph:
    """Red cares half as much about blue as about itself: c = (1, 1.5)."""
    return RelationalGraph(
        agents=("red", "blue"),
        edges=(("red", "red", 1.0), ("blue", "blue", 1.0), ("red", "blue", 0.5)),
        name="half_blue",
    )


class WeightedVDN(TeamMixer):
    """``Q_tot = sum_i softplus(v_i) Q_i``: VDN with a learned positive weight per agent.

    Parameters carry the population's seed dimension (S, A) like every relnet
    mixer; each seed starts at weight 1 (``softplus(v) = 1``).
    """

    def __init__(self, spec: MixerSpec) -> None:
        super().__init__()
        start = math.log(math.e - 1.0)
        self.v_SA = nn.Parameter(torch.full((spec.n_seeds, spec.n_agents), start))

    def forward(
        self, q_SBA: torch.Tensor, alive_SBA: torch.Tensor, state_SBD: torch.Tensor
    ) -> torch.Tensor:
        weight_S1A = nn.functional.softplus(self.v_SA).unsqueeze(1)
        return (torch.where(alive_SBA, q_SBA, 0.0) * weight_S1A).sum(-1, keepdim=True)


# An env entry: a ResourceGrid layout of its own, with its measured budget. It reuses the
# world's vectorised core, so it trains on the fast path and ``relnet solve`` can read it.
NARROW_LAYOUT = ["R.r..", "##.##", "B.b.."]


def _narrow(**kwargs: object) -> ResourceGridEnv:
    return ResourceGridEnv(**{"layout": NARROW_LAYOUT, **kwargs})


narrow_grid = EnvEntry(
    make=_narrow,
    core=lambda **kwargs: _narrow(**kwargs).core,
    episodes=lambda kwargs: 600,  # measured: 4 seeds of 4 at the optimum from episode 250 on
    test_episodes=1,  # deterministic
)
