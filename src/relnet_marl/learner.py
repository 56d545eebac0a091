"""The learner: TD targets, target networks, and one Adam step for the whole population.

The loss of the population is the sum over seeds of each seed's mean squared TD error.
Seeds share no parameters, so each seed's gradient is exactly its own loss's gradient;
and Adam is elementwise, so one ``torch.optim.Adam`` over the stacked ``(S, ...)``
parameters (the agent networks' flat buffer and the mixer's) is exactly S independent
Adam optimisers (each seed its own moments).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from relnet_marl.aggregators import Aggregator
from relnet_marl.config import UNSET_FALLBACKS, LearnerConfig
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


def allowed_q(net: AgentNetworks, obs_SBAO: torch.Tensor, mask_SBAK: torch.Tensor) -> torch.Tensor:
    """``q_SABK`` with the actions an agent may not take at ``-inf``."""
    return net(obs_SBAO.transpose(1, 2)).masked_fill(~mask_SBAK.transpose(1, 2), -torch.inf)


def greedy_q(net: AgentNetworks, obs_SBAO: torch.Tensor, mask_SBAK: torch.Tensor) -> torch.Tensor:
    """``q_SBA``: each agent's highest Q-value over its allowed actions."""
    return allowed_q(net, obs_SBAO, mask_SBAK).amax(3).transpose(1, 2)


def double_q(
    net: AgentNetworks, target: AgentNetworks, obs_SBAO: torch.Tensor, mask_SBAK: torch.Tensor
) -> torch.Tensor:
    """``q_SBA``: the target network's Q-value of the online network's best allowed action."""
    best_SBA = allowed_q(net, obs_SBAO, mask_SBAK).argmax(3).transpose(1, 2)
    return chosen_q(target, obs_SBAO, best_SBA)


class Learner:
    """Online and target networks (agents and mixer) and their optimiser.

    The agent networks' gradient is computed by hand (``AgentNetworks.backward``) into
    one flat buffer; autograd only runs through the mixer and the loss, from the chosen
    Q-values ``q_SBA`` on, so any ``nn.Module`` mixer keeps working unchanged. One fused
    ``torch.optim.Adam`` step then updates the flat agent parameters and the mixer's.
    """

    def __init__(
        self, net: AgentNetworks, mixer: nn.Module, aggregator: Aggregator, config: LearnerConfig
    ) -> None:
        self.net, self.mixer, self.aggregator, self.config = net, mixer, aggregator, config
        self.target_net = net.clone()
        self.target_mixer = copy.deepcopy(mixer)
        for p in self.target_mixer.parameters():
            p.requires_grad_(False)
        self.mixer_params = list(mixer.parameters())
        self.net.flat_P.grad = torch.zeros_like(self.net.flat_P)
        self.optimizer = torch.optim.Adam(
            [self.net.flat_P, *self.mixer_params],
            lr=UNSET_FALLBACKS["learner.lr"] if config.lr is None else config.lr,
            fused=True,
        )
        self.frozen_agents: list[int] = []
        self._frozen: tuple[torch.Tensor, torch.Tensor] | None = None

    def td_target(self, batch: Batch) -> torch.Tensor:
        """``y_SBH = r_H + gamma * alive'_H * Q_tot^target(s', argmax)``: the one TD target.

        ``r_H`` is the aggregated (e.g. relational) reward reduced to the mixer's heads;
        agents finished after the step contribute neither Q-value nor bootstrap.
        """
        with torch.no_grad():
            alive_next = batch["next_alive"]
            if self.config.double_q:
                q_next_SBA = double_q(
                    self.net, self.target_net, batch["next_obs"], batch["next_mask"]
                )
            else:
                q_next_SBA = greedy_q(self.target_net, batch["next_obs"], batch["next_mask"])
            q_next_SBA = torch.where(alive_next, q_next_SBA, 0.0)
            q_tot_next_SBH = self.target_mixer(q_next_SBA, alive_next, batch["next_state"])
            reward_SBH, alive_SBH = self.mixer.reduce(self.aggregator(batch["reward"]), alive_next)
            return reward_SBH + self.config.gamma * alive_SBH * q_tot_next_SBH

    def _mixed_loss(self, q_SBA: torch.Tensor, batch: Batch) -> torch.Tensor:
        """``loss_S`` from the chosen Q-values (through the mixer, with autograd if needed)."""
        q_tot_SBH = self.mixer(q_SBA, batch["alive"], batch["state"])
        target_SBH = self.td_target(batch)
        assert q_tot_SBH.shape == target_SBH.shape, (q_tot_SBH.shape, target_SBH.shape)
        return (q_tot_SBH - target_SBH).square().mean(dim=(1, 2))

    def loss(self, batch: Batch) -> torch.Tensor:
        """Each seed's mean squared TD error, ``loss_S``."""
        return self._mixed_loss(chosen_q(self.net, batch["obs"], batch["action"]), batch)

    def update(self, batch: Batch) -> torch.Tensor:
        """One gradient step for every seed; returns the detached ``loss_S``.

        The population loss is ``loss_S.sum()``: seed s's parameters get exactly the
        gradient of its own ``loss_S[s]``.
        """
        action_SAB1 = batch["action"].transpose(1, 2).unsqueeze(3)
        q_SABK, inputs = self.net.forward_with_inputs(batch["obs"].transpose(1, 2))
        q_SBA = q_SABK.gather(3, action_SAB1).squeeze(3).transpose(1, 2).requires_grad_()
        with torch.enable_grad():
            loss_S = self._mixed_loss(q_SBA, batch)
            dq_SBA, *mixer_grads = torch.autograd.grad(loss_S.sum(), [q_SBA, *self.mixer_params])
        dq_SABK = torch.zeros_like(q_SABK).scatter_(
            3, action_SAB1, dq_SBA.transpose(1, 2)[..., None]
        )
        self.net.backward(inputs, dq_SABK, self.net.flat_P.grad)
        if self.config.grad_clip is not None:
            self._clip_per_seed(mixer_grads, self.config.grad_clip)
        for p, g in zip(self.mixer_params, mixer_grads, strict=True):
            p.grad = g
        self.optimizer.step()
        if self._frozen is not None:
            mask_P, snapshot_P = self._frozen
            torch.where(mask_P, snapshot_P, self.net.flat_P, out=self.net.flat_P)
        return loss_S.detach()

    def _clip_per_seed(self, mixer_grads: list[torch.Tensor], max_norm: float) -> None:
        """Scale each seed's gradient (agent networks' and mixer's, in place) so that its
        L2 norm is at most ``max_norm``, like ``clip_grad_norm_`` but seed by seed.
        Frozen agents' gradients are never applied, so they do not count."""
        S = self.net.n_seeds
        if self._frozen is not None:
            self.net.flat_P.grad.masked_fill_(self._frozen[0], 0.0)
        agent_grads = [g.view(S, -1) for g in self.net.views(self.net.flat_P.grad)]
        for g in mixer_grads:
            assert g.shape[0] == S, ("mixer parameters need a leading seed dim", tuple(g.shape))
        sq_S = sum(g.reshape(S, -1).square().sum(1) for g in [*agent_grads, *mixer_grads])
        scale_S = (max_norm / (sq_S.sqrt() + 1e-6)).clamp(max=1.0)
        for g in agent_grads:
            g.mul_(scale_S.view(S, 1))
        for g in mixer_grads:
            g.mul_(scale_S.view(S, *[1] * (g.dim() - 1)))

    def sync_target(self) -> None:
        """Copy the online networks into the target networks."""
        self.target_net.flat_P.copy_(self.net.flat_P)
        self.target_mixer.load_state_dict(self.mixer.state_dict())

    def freeze(self, agents: Sequence[int]) -> None:
        """Stop updating these agents' networks from now on (the paper's frozen RA-VDN).

        Adam keeps moving a parameter whose gradient is zero (its momentum), so frozen
        slices are instead restored after every step from a snapshot taken now.
        """
        self.frozen_agents = sorted({*self.frozen_agents, *agents})
        self._frozen = (self.net.agent_mask(self.frozen_agents), self.net.flat_P.clone())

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
