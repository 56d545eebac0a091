"""Behaviour policies: how an agent acts from its Q-values while it trains.

An exploration strategy maps one step's Q-values ``(S, A, K)``, the allowed actions and
``K + 1`` uniforms per agent (``u_SAK1``, from each seed's own stream) to actions, at an
exploration level the schedule anneals (``exploration.eps_start`` to ``eps_end``). Each
strategy reads that level in its own way:

- ``epsilon_greedy``: the level is the probability of a uniformly random allowed action.
- ``boltzmann``: the level is a temperature; the action is a sample of softmax(Q / level)
  over the allowed actions (Gumbel-max on the same uniforms). Where an agent's Q-values
  are nearly equal it acts at random, where they differ it is greedy: the case of LBF's
  second food, where greedy agents with flat Q-values repeat one action for ever.

A plugin adds one under the entry-point group ``relnet_marl.explorations``: a callable
``(q_SAK, mask_SAK, u_SAK1, level, greedy_agents) -> action_SA``. ``u_SAK1`` None means
greedy (a test episode), and ``greedy_agents`` (frozen agents) never explore.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from relnet_marl.registry import Registry


class Exploration(Protocol):
    def __call__(
        self,
        q_SAK: np.ndarray,
        mask_SAK: np.ndarray,
        u_SAK1: np.ndarray | None,
        level: float,
        greedy_agents: Sequence[int] = (),
    ) -> np.ndarray: ...


EXPLORATIONS: Registry[Exploration] = Registry("exploration", "relnet_marl.explorations")


def greedy(q_SAK: np.ndarray, mask_SAK: np.ndarray) -> np.ndarray:
    """``action_SA``: the best allowed action (the first of equals)."""
    return np.where(mask_SAK, q_SAK, -np.inf).argmax(2)


def _except_greedy(explore_SA: np.ndarray, greedy_agents: Sequence[int]) -> np.ndarray:
    """``explore_SA`` with the greedy agents' (frozen ones') entries False."""
    if len(greedy_agents):
        explore_SA[:, list(greedy_agents)] = False
    return explore_SA


@EXPLORATIONS("epsilon_greedy")
def epsilon_greedy(
    q_SAK: np.ndarray,
    mask_SAK: np.ndarray,
    u_SAK1: np.ndarray | None,
    level: float,
    greedy_agents: Sequence[int] = (),
) -> np.ndarray:
    """The best allowed action, or with probability ``level`` a uniformly random allowed
    one: ``u_SAK1[..., 0]`` decides whether to explore, ``[..., 1:]`` pick the random
    action (the largest allowed one wins)."""
    action_SA = greedy(q_SAK, mask_SAK)
    if u_SAK1 is None:
        return action_SA
    random_SA = np.where(mask_SAK, u_SAK1[..., 1:], -1.0).argmax(2)
    explore_SA = _except_greedy(u_SAK1[..., 0] < level, greedy_agents)
    return np.where(explore_SA, random_SA, action_SA)


@EXPLORATIONS("boltzmann")
def boltzmann(
    q_SAK: np.ndarray,
    mask_SAK: np.ndarray,
    u_SAK1: np.ndarray | None,
    level: float,
    greedy_agents: Sequence[int] = (),
) -> np.ndarray:
    """A sample of softmax(Q / ``level``) over the allowed actions: the argmax of
    ``Q / level + Gumbel noise`` made from ``u_SAK1[..., 1:]``; greedy at level 0."""
    action_SA = greedy(q_SAK, mask_SAK)
    if u_SAK1 is None or level <= 0.0:
        return action_SA
    with np.errstate(divide="ignore"):  # a uniform of exactly 0 is noise -inf: never picked
        gumbel_SAK = -np.log(-np.log(u_SAK1[..., 1:]))
    sampled_SA = np.where(mask_SAK, q_SAK / level + gumbel_SAK, -np.inf).argmax(2)
    explore_SA = _except_greedy(np.ones(action_SA.shape, dtype=bool), greedy_agents)
    return np.where(explore_SA, sampled_SA, action_SA)
