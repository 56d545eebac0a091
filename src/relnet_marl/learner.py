"""The learner: TD targets, target networks, and one Adam step for the whole population.

The loss of the population is the sum over seeds of each seed's mean squared TD error.
Seeds share no parameters, so each seed's gradient is exactly its own loss's gradient;
and Adam is elementwise, so one ``torch.optim.Adam`` over the stacked ``(S, ...)``
parameters is exactly S independent Adam optimisers (each seed its own moments).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from relnet_marl.aggregators import Aggregator
from relnet_marl.config import LearnerConfig
from relnet_marl.networks import AgentNetworks

Batch = Mapping[str, torch.Tensor]
"""Replay fields, each ``(S, B, ...)``: ``obs`` (S,B,A,O), ``action`` (S,B,A), ``reward``
(S,B,A), ``alive`` (S,B,A), ``next_obs``, ``next_alive``, ``next_mask`` (S,B,A,K),
``state`` (S,B,D), ``next_state``. ``alive`` means not finished before the step;
``next_alive`` not finished after it (a time-limit truncation is not a finish)."""


def chosen_q(net: AgentNetworks, obs_SBAO: torch.Tensor, action_SBA: torch.Tensor) -> torch.Tensor:
    """``q_SBA``: each agent's Q-value of the action it took."""
    q_SABK = net(obs_SBAO.transpose(1, 2))
    return q_SABK.gather(3, action_SBA.transpose(1, 2).unsqueeze(3)).squeeze(3).transpose(1, 2)


def greedy_q(net: AgentNetworks, obs_SBAO: torch.Tensor, mask_SBAK: torch.Tensor) -> torch.Tensor:
    """``q_SBA``: each agent's highest Q-value over its allowed actions."""
    q_SABK = net(obs_SBAO.transpose(1, 2))
    q_SABK = q_SABK.masked_fill(~mask_SBAK.transpose(1, 2), -torch.inf)
    return q_SABK.amax(3).transpose(1, 2)


class Learner:
    """Online and target networks (agents and mixer) and their optimiser."""

    def __init__(
        self, net: AgentNetworks, mixer: nn.Module, aggregator: Aggregator, config: LearnerConfig
    ) -> None:
        self.net, self.mixer, self.aggregator, self.config = net, mixer, aggregator, config
        self.target_net = copy.deepcopy(net)
        self.target_mixer = copy.deepcopy(mixer)
        for p in (*self.target_net.parameters(), *self.target_mixer.parameters()):
            p.requires_grad_(False)
        self.params = [*net.parameters(), *mixer.parameters()]
        self.optimizer = torch.optim.Adam(self.params, lr=config.lr, fused=True)
        self.frozen_agents: list[int] = []
        self._frozen: tuple[torch.Tensor, list[torch.Tensor]] | None = None

    def td_target(self, batch: Batch) -> torch.Tensor:
        """``y_SBH = r_H + gamma * alive'_H * Q_tot^target(s', argmax)``: the one TD target.

        ``r_H`` is the aggregated (e.g. relational) reward reduced to the mixer's heads;
        agents finished after the step contribute neither Q-value nor bootstrap.
        """
        with torch.no_grad():
            alive_next = batch["next_alive"]
            q_next_SBA = greedy_q(self.target_net, batch["next_obs"], batch["next_mask"])
            q_next_SBA = torch.where(alive_next, q_next_SBA, 0.0)
            q_tot_next_SBH = self.target_mixer(q_next_SBA, alive_next, batch["next_state"])
            reward_SBH, alive_SBH = self.mixer.reduce(self.aggregator(batch["reward"]), alive_next)
            return reward_SBH + self.config.gamma * alive_SBH * q_tot_next_SBH

    def loss(self, batch: Batch) -> torch.Tensor:
        """Each seed's mean squared TD error, ``loss_S``."""
        q_SBA = chosen_q(self.net, batch["obs"], batch["action"])
        q_tot_SBH = self.mixer(q_SBA, batch["alive"], batch["state"])
        target_SBH = self.td_target(batch)
        assert q_tot_SBH.shape == target_SBH.shape, (q_tot_SBH.shape, target_SBH.shape)
        return (q_tot_SBH - target_SBH).square().mean(dim=(1, 2))

    def update(self, batch: Batch) -> torch.Tensor:
        """One gradient step for every seed; returns the detached ``loss_S``."""
        loss_S = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss_S.sum().backward()
        self.optimizer.step()
        if self._frozen is not None:
            mask, snapshot = self._frozen
            with torch.no_grad():
                for p, old in zip(self.net.parameters(), snapshot, strict=True):
                    p.copy_(torch.where(mask, old, p))
        return loss_S.detach()

    def sync_target(self) -> None:
        """Copy the online networks into the target networks."""
        self.target_net.load_state_dict(self.net.state_dict())
        self.target_mixer.load_state_dict(self.mixer.state_dict())

    def freeze(self, agents: Sequence[int]) -> None:
        """Stop updating these agents' networks from now on (the paper's frozen RA-VDN).

        Adam keeps moving a parameter whose gradient is zero (its momentum), so frozen
        slices are instead restored after every step from a snapshot taken now.
        """
        self.frozen_agents = sorted({*self.frozen_agents, *agents})
        mask = self.net.agent_mask(self.frozen_agents)
        self._frozen = (mask, [p.detach().clone() for p in self.net.parameters()])

    def state_dict(self) -> dict[str, Any]:
        return {
            "net": self.net.state_dict(),
            "mixer": self.mixer.state_dict(),
            "target_net": self.target_net.state_dict(),
            "target_mixer": self.target_mixer.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "frozen_agents": self.frozen_agents,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.net.load_state_dict(state["net"])
        self.mixer.load_state_dict(state["mixer"])
        self.target_net.load_state_dict(state["target_net"])
        self.target_mixer.load_state_dict(state["target_mixer"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.frozen_agents = []
        self._frozen = None
        if state["frozen_agents"]:
            self.freeze(state["frozen_agents"])
