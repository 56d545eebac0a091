"""Acting and collecting: whole episodes of every seed, acting through an exploration
strategy (``relnet_marl.exploration``).

This is the controller half of the trainer (learning is ``learner.py``): all seeds'
env copies step in lock step through one ``VecEnv``, act through one batched forward
pass of the agent networks, and write into preallocated episode buffers, from which
the replay memory takes each seed's transitions. Copies that finish early idle until
the slowest is done; their idle steps are never stored.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from relnet_marl.exploration import Exploration, epsilon_greedy
from relnet_marl.networks import PopulationNetwork
from relnet_marl.returns import windows
from relnet_marl.streams import reset_seeds
from relnet_marl.vec_env import VecEnv


@dataclass
class EpisodeBuffers:
    """One episode of all seeds, preallocated: ``(S, T + 1, ...)``.

    Index t holds what the agents see before step t (``obs``, ``mask``, ``state``, and
    ``alive``: still acting) and what step t did (``action``, ``reward``, and
    ``next_alive``: not terminated by it). ``next_alive`` is its own buffer because a
    truncated agent stops acting but is not finished: its transition bootstraps (unless
    truncations are stored as finishes, ``learner.truncation_terminal``).
    """

    obs: torch.Tensor
    mask: torch.Tensor
    alive: torch.Tensor
    next_alive: torch.Tensor
    state: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor

    @classmethod
    def allocate(cls, S: int, T: int, A: int, n_obs: int, K: int, D: int) -> EpisodeBuffers:
        return cls(
            obs=torch.zeros(S, T + 1, A, n_obs),
            mask=torch.zeros(S, T + 1, A, K, dtype=torch.bool),
            alive=torch.zeros(S, T + 1, A, dtype=torch.bool),
            next_alive=torch.zeros(S, T + 1, A, dtype=torch.bool),
            state=torch.zeros(S, T + 1, D),
            action=torch.zeros(S, T + 1, A, dtype=torch.long),
            reward=torch.zeros(S, T + 1, A),
        )

    def episode(self) -> dict[str, torch.Tensor]:
        """The whole episode, fields ``(S, T + 1, ...)`` (what a recurrent learner replays)."""
        names = ("obs", "mask", "alive", "next_alive", "state", "action", "reward")
        return {name: getattr(self, name) for name in names}

    def transitions(
        self, n_step: int = 1, length_S: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Replay fields ``(S, T, ...)``; step t's transition is index t -> t + 1, or with
        ``n_step`` > 1 from t to the end of its window (``relnet_marl.returns``): ``reward``
        is then the window's rewards ``(S, T, n, A)``, ``steps`` its length, and the
        ``next_`` fields are what follows its last step. ``length_S`` (needed then) is each
        seed's episode length: the steps after it hold an earlier episode's data."""
        if n_step > 1:
            return self._windows(n_step, length_S)
        return {
            "obs": self.obs[:, :-1],
            "next_obs": self.obs[:, 1:],
            "next_mask": self.mask[:, 1:],
            "alive": self.alive[:, :-1],
            "next_alive": self.next_alive[:, :-1],
            "state": self.state[:, :-1],
            "next_state": self.state[:, 1:],
            "action": self.action[:, :-1],
            "reward": self.reward[:, :-1],
        }

    def _windows(self, n: int, length_S: torch.Tensor | None) -> dict[str, torch.Tensor]:
        assert length_S is not None, "n-step transitions need each seed's episode length"
        now = {name: getattr(self, name)[:, :-1] for name in ("obs", "alive", "state", "action")}
        return now | windows(self.episode(), length_S, n, seen=("obs", "mask", "state"))


class Collector:
    """Runs episodes of every seed's env copy with the seeds' current agent networks."""

    def __init__(
        self,
        env: VecEnv,
        net: PopulationNetwork,
        n_seeds: int,
        explore: Exploration = epsilon_greedy,
        truncation_terminal: bool = False,
    ) -> None:
        self.env, self.net, self.n_seeds, self.explore = env, net, n_seeds, explore
        self.truncation_terminal = truncation_terminal
        """Store a truncation (the env's or the horizon's) as a finish: it never bootstraps
        (``learner.truncation_terminal``)."""
        A = len(env.agents)
        self.buffers = EpisodeBuffers.allocate(
            n_seeds, env.max_steps, A, env.obs_dim, env.n_actions, env.state_dim
        )
        b = self.buffers
        self._np = [t.numpy() for t in (b.obs, b.mask, b.alive, b.next_alive, b.state)]
        self._np += [b.action.numpy(), b.reward.numpy()]
        # Step t's network input, a view made once: indexing a tensor costs more than a step's
        # elementwise work.
        self._obs_t = [b.obs[:, t].unsqueeze(2) for t in range(env.max_steps + 1)]

    def rollout(
        self,
        reset_seeds_S: Sequence[int],
        level: float,
        noise_STAK1: np.ndarray | None,
        greedy_agents: Sequence[int] = (),
        on_step: Callable[[np.ndarray], None] | None = None,
    ) -> tuple[np.ndarray, torch.Tensor]:
        """One episode of every seed into the buffers (copy s reset with ``reset_seeds_S[s]``).

        Returns per-agent undiscounted returns ``(S, A)`` and ``length_S``, each seed's
        number of steps before all its agents finished or time ran out.
        ``level`` is the exploration level (epsilon, or a temperature: the strategy's);
        ``noise_STAK1`` None means greedy actions (a test episode). The loop works on
        numpy views of the buffers: no tensors are made per step but activations.
        The network's hidden state (none for a feed-forward one) starts at zero and is
        carried step to step. ``on_step(acted_SA)``, if given, is called after the
        reset and after every step with the agents that acted in it (rendering).
        """
        env, T = self.env, self.env.max_steps
        obs, mask, alive, next_alive, gstate, action, reward = self._np
        step, live_SA = env.reset(reset_seeds_S)
        returns_SA = np.zeros(live_SA.shape)
        h_SA1H = self.net.initial_hidden(1)
        if on_step is not None:
            on_step(live_SA)
        t = 0
        with torch.inference_mode():
            while True:
                obs[:, t], mask[:, t], gstate[:, t] = step.obs_SAO, step.mask_SAK, step.state_SD
                alive[:, t] = live_SA
                if t == T or not live_SA.any():
                    break
                q_SA1K, h_SA1H = self.net.step(self._obs_t[t], h_SA1H)
                q_SAK = q_SA1K.numpy()[:, :, 0]
                u_SAK1 = None if noise_STAK1 is None else noise_STAK1[:, t]
                action_SA = self.explore(q_SAK, mask[:, t], u_SAK1, level, greedy_agents)
                action[:, t] = action_SA
                step, reward_SA, terminated_SA, truncated_SA = env.step(action_SA)
                reward[:, t] = reward_SA
                returns_SA += reward_SA
                ended_SA = terminated_SA
                if self.truncation_terminal:
                    ended_SA = ended_SA | truncated_SA | (t + 1 == T)
                next_alive[:, t] = live_SA & ~ended_SA
                if on_step is not None:
                    on_step(live_SA)
                live_SA = live_SA & ~terminated_SA & ~truncated_SA
                h_SA1H = self.net.forget(h_SA1H, live_SA)
                t += 1
        # Past step t the buffers held an earlier episode's steps (often a greedy test's):
        # cleared, so that what is stored, and checkpointed, is this episode alone, as in a
        # trainer restored from a checkpoint, whose buffers start at zero.
        for buffer in (obs, mask, alive, gstate):
            buffer[:, t + 1 :] = 0
        for buffer in (action, reward, next_alive):
            buffer[:, t:] = 0
        length_S = torch.from_numpy(alive[:, :t].any(axis=2).sum(axis=1))
        return returns_SA, length_S

    def greedy_returns(self, rngs: Sequence[np.random.Generator], episodes: int) -> np.ndarray:
        """Greedy returns ``(S, A)`` averaged over ``episodes`` episodes, each copy reset
        with a seed from its run seed's stream in ``rngs`` (a test, or an evaluation)."""
        total_SA = np.zeros((self.n_seeds, len(self.env.agents)))
        for _ in range(episodes):
            returns_SA, _ = self.rollout(reset_seeds(rngs), 0.0, None)
            total_SA += returns_SA
        return total_SA / episodes
