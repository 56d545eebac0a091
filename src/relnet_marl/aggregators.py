"""Reward aggregators: from the env's per-agent rewards to the rewards the learner uses.

An aggregator maps ``reward_SBA`` (agent j's own reward r_j) to ``reward_SBA`` where
entry i is what agent i values, ``r'_i = sum_j w_ij r_j``. A team mixer sums these,
which gives the paper's team reward ``r_team = sum_i sum_j w_ij r_j``; an independent
learner (mixer ``none``) learns on its own ``r'_i``.

Registered in ``AGGREGATORS``; constructor signature ``(graph: RelationalGraph) ->
Aggregator``, where the graph's agents are in the env's order (plugins: entry-point
group ``relnet_marl.aggregators``).
"""

from __future__ import annotations

from typing import Protocol

import torch

from relnet_marl.graphs import RelationalGraph
from relnet_marl.registry import Registry


class Aggregator(Protocol):
    def __call__(self, reward_SBA: torch.Tensor) -> torch.Tensor:
        """Each agent's valued reward ``r'_SBA``, same shape as the input."""
        ...


AGGREGATORS: Registry = Registry("aggregator", "relnet_marl.aggregators")


@AGGREGATORS("relational")
class RelationalAggregator:
    """``r'_i = sum_j w_ij r_j`` from the graph's weight matrix (the RA-VDN reward)."""

    def __init__(self, graph: RelationalGraph) -> None:
        self.w_AA = torch.as_tensor(graph.matrix(), dtype=torch.float32)

    def __call__(self, reward_SBA: torch.Tensor) -> torch.Tensor:
        assert reward_SBA.shape[-1] == self.w_AA.shape[0], (reward_SBA.shape, self.w_AA.shape)
        return reward_SBA @ self.w_AA.T


@AGGREGATORS("sum")
class SumAggregator:
    """Every agent values its own reward only, so a team mixer sees the plain sum (VDN)."""

    def __init__(self, graph: RelationalGraph) -> None:
        self.n_agents = len(graph.agents)

    def __call__(self, reward_SBA: torch.Tensor) -> torch.Tensor:
        assert reward_SBA.shape[-1] == self.n_agents, (reward_SBA.shape, self.n_agents)
        return reward_SBA
