"""Per-agent Q networks for a whole population, as one batched matmul per layer.

Every parameter carries a leading seed dimension S (each seed its own networks) and,
unless parameters are shared, an agent dimension A: a layer's weight has shape
``(S, A, in, out)`` and the layer is a single ``torch.baddbmm`` over the S*A stacks.
So the cost of a forward pass barely depends on how many seeds or agents there are,
which is what makes a population of 10 seeds nearly as cheap as one.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
from torch import nn


def stacked_uniform(
    shape: Sequence[int], bound: float, generators: Sequence[torch.Generator]
) -> torch.Tensor:
    """``U(-bound, bound)`` of ``shape`` for each seed from its own generator, stacked (S, ...)."""
    draws = [torch.rand(tuple(shape), generator=g) for g in generators]
    return (torch.stack(draws) * 2.0 - 1.0) * bound


class StackedLinear(nn.Module):
    """S x G independent linear layers, ``x_SGNI -> y_SGNO``, in one ``baddbmm``.

    Initialised like ``torch.nn.Linear`` (uniform, bound ``1 / sqrt(fan_in)``), each
    seed from its own generator, so a seed's initial weights do not depend on which
    other seeds share the population.
    """

    def __init__(
        self, groups: int, fan_in: int, fan_out: int, generators: Sequence[torch.Generator]
    ) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(fan_in)
        self.weight = nn.Parameter(stacked_uniform((groups, fan_in, fan_out), bound, generators))
        self.bias = nn.Parameter(stacked_uniform((groups, 1, fan_out), bound, generators))

    def forward(self, x_SGNI: torch.Tensor) -> torch.Tensor:
        return stacked_linear(x_SGNI, self.weight, self.bias)


def stacked_linear(
    x_SGNI: torch.Tensor, w_SGIO: torch.Tensor, b_SG1O: torch.Tensor
) -> torch.Tensor:
    """``x @ w + b`` for every (seed, group) stack: one ``baddbmm``."""
    S, G, N, n_in = x_SGNI.shape
    n_out = w_SGIO.shape[-1]
    assert w_SGIO.shape == (S, G, n_in, n_out), (tuple(w_SGIO.shape), tuple(x_SGNI.shape))
    y = torch.baddbmm(
        b_SG1O.view(S * G, 1, n_out),
        x_SGNI.reshape(S * G, N, n_in),
        w_SGIO.view(S * G, n_in, n_out),
    )
    return y.view(S, G, N, n_out)


class AgentNetworks(nn.Module):
    """Q-value MLPs for S seeds x A agents: ``obs_SABO -> q_SABK``.

    With ``shared=True`` all agents of a seed use one network (G = 1) and a one-hot
    agent id is appended to each observation, so the agents can still act differently.
    """

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        n_actions: int,
        hidden: Sequence[int],
        generators: Sequence[torch.Generator],
        shared: bool = False,
    ) -> None:
        super().__init__()
        self.n_seeds, self.n_agents, self.obs_dim = len(generators), n_agents, obs_dim
        self.n_actions, self.shared = n_actions, shared
        groups = 1 if shared else n_agents
        widths = [obs_dim + (n_agents if shared else 0), *hidden, n_actions]
        self.layers = nn.ModuleList(
            StackedLinear(groups, i, o, generators) for i, o in itertools.pairwise(widths)
        )
        self.register_buffer("agent_id_AA", torch.eye(n_agents), persistent=False)

    def forward(self, obs_SABO: torch.Tensor) -> torch.Tensor:
        S, A, B, n_obs = obs_SABO.shape
        assert (self.n_seeds, self.n_agents, self.obs_dim) == (S, A, n_obs), (
            tuple(obs_SABO.shape),
            (self.n_seeds, self.n_agents, "B", self.obs_dim),
        )
        if self.shared:
            ids_SABA = self.agent_id_AA.view(1, A, 1, A).expand(S, A, B, A)
            x = torch.cat([obs_SABO, ids_SABA], dim=3).reshape(S, 1, A * B, n_obs + A)
        else:
            x = obs_SABO
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):  # module calls skipped: this is the hot path
            x = stacked_linear(x, layer.weight, layer.bias)
            x = x if i == last else torch.relu(x)
        return x.reshape(S, A, B, self.n_actions)

    def agent_mask(self, agents: Sequence[int]) -> torch.Tensor:
        """A bool mask, broadcastable to every parameter, selecting the given agents' slices.

        Used to freeze agents; impossible with shared parameters, where every agent's
        behaviour lives in the same weights.
        """
        if self.shared:
            raise ValueError("freezing single agents needs per-agent networks (network.shared)")
        select = torch.zeros(self.n_agents, dtype=torch.bool)
        select[list(agents)] = True
        return select.view(1, -1, 1, 1)
