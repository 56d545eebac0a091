"""Is a trained team's greedy joint policy person-by-person optimal?

For each agent, with the other agents fixed to their greedy policies, the agent's own MDP
is solved exactly (every time-free state reachable from the start, backward induction
over the horizon, the member's team reward ``sum_j c_j r_j``), and its best response is
set against its greedy policy. A seed where no agent gains is at an equilibrium of the
team game: decentralised greedy agents (VDN's per-agent argmax) can settle there even
when its team value is below the joint optimum (``relnet solve``), and no amount of one
agent's learning moves them off it. ``relnet eval RUN --best-response`` prints it;
``relnet design --verify`` records it for every seed it trains.

Worlds with a vectorised core and feed-forward agents without the clock only: the greedy
policies must be functions of the state.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from relnet_envs.core import VectorCore
from relnet_envs.solver import JointModel, solve
from relnet_marl.envs import make_core
from relnet_marl.run.directory import RunDir
from relnet_marl.run.session import load_trainers
from relnet_marl.trainer import Trainer

Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Observations ``obs_BAO`` and action masks ``mask_BAK`` of a batch of states -> every
agent's action ``act_BA``."""

TOLERANCE = 1e-6
"""A gain in team value at or below this is no gain (the values are sums of rounded
rewards)."""


class UnsupportedRunError(ValueError):
    """A run whose policies are not functions of the state, or whose world has no core
    (its message says which): best responses cannot be computed for it. Apart from other
    ``ValueError``s so that callers refuse such a run in one line without hiding a
    solver's error the same way."""


@dataclass(frozen=True)
class Response:
    """One member's greedy joint policy against each agent's best response."""

    seed: int
    team_value: float
    """The greedy joint policy's discounted team value from the start, under the member's
    own graph's weights (``member_weights``)."""
    gains: dict[str, float]
    """Per agent: its best response's team value minus the greedy policy's."""
    models: tuple[tuple[JointModel, JointModel], ...] = field(repr=False, compare=False, default=())
    """Per agent, its ``agent_models``: what the gains were solved on, for other weights."""

    @property
    def equilibrium(self) -> bool:
        """No agent alone can raise the team value."""
        return all(g <= TOLERANCE for g in self.gains.values())


def unsupported(trainer: Trainer) -> str | None:
    """Why best responses cannot be computed for this run (None: they can)."""
    if trainer.learner.net.hidden_dim > 0:
        return "a recurrent policy depends on its history, not on the state"
    if trainer.config.env.kwargs.get("clock"):
        return "a run with the clock has time-dependent policies"
    try:
        make_core(trainer.config.env)
    except ValueError as exc:  # an env without a vectorised core
        return str(exc)
    return None


def responses(trainer: Trainer) -> list[Response]:
    """Every member's ``Response``, in the population's order (``unsupported`` first)."""
    core = make_core(trainer.config.env)
    gamma = trainer.config.learner.gamma
    out = []
    for s, seed in enumerate(trainer.seeds):
        c_A = member_weights(trainer, seed)
        policy = functools.partial(greedy_BA, trainer, s)
        models = tuple(agent_models(core, policy, a) for a in range(core.n_agents))
        values = _solved(models, c_A, gamma)
        gains = {a: best - greedy for a, (best, greedy) in zip(trainer.agents, values, strict=True)}
        team = values[0][1]
        out.append(Response(seed, team, gains, models))
    return out


def of_trainers(trainers: Sequence[Trainer]) -> list[Response]:
    """Every seed's ``Response`` over a run's trainers (its parts, when it was split), in
    their order; ``UnsupportedRunError`` naming why before anything is solved."""
    for trainer in trainers:
        if (why := unsupported(trainer)) is not None:
            raise UnsupportedRunError(why)
    return [r for trainer in trainers for r in responses(trainer)]


def member_weights(trainer: Trainer, seed: int) -> np.ndarray:
    """The team reward weights ``c_j`` seed ``seed`` trained with: its own graph in a
    population whose members carry different graphs (a merged reproduction, a sweep)."""
    graph = trainer.seed_graphs.get(seed, trainer.graph)
    return np.asarray(graph.matrix(), dtype=float).sum(axis=0)


def greedy_BA(trainer: Trainer, member: int, obs_BAO: np.ndarray, mask_BAK: np.ndarray):
    """Member ``member``'s greedy allowed action of every agent in every state of the batch."""
    x_SABO = (
        torch.from_numpy(obs_BAO).float().transpose(0, 1).expand(len(trainer.seeds), -1, -1, -1)
    )
    with torch.inference_mode():
        q_ABK = trainer.learner.net(x_SABO.contiguous())[member].numpy()
    return np.where(mask_BAK, q_ABK.transpose(1, 0, 2), -np.inf).argmax(2)


def start_values(
    core: VectorCore, policy: Policy, agent: int, c_A: np.ndarray, gamma: float
) -> tuple[float, float]:
    """``(best response, greedy)`` team values from the start for ``agent``, the others
    following ``policy``."""
    [values] = _solved([agent_models(core, policy, agent)], c_A, gamma)
    return values


def _solved(
    models: Sequence[tuple[JointModel, JointModel]], c_A: np.ndarray, gamma: float
) -> list[tuple[float, float]]:
    """``(best response, greedy)`` team values of each pair of ``agent_models``."""
    return [
        (solve(best, c_A, gamma).team_value, solve(greedy, c_A, gamma).team_value)
        for best, greedy in models
    ]


def agent_models(core: VectorCore, policy: Policy, agent: int) -> tuple[JointModel, JointModel]:
    """``agent``'s own MDP, the others following ``policy``: with every action it is
    allowed (its best response's), and with its greedy action alone. Neither depends on
    the reward weights, so one pair serves every ``solve`` over them."""
    K = core.n_actions
    frontier = core.encode(core.reset(1))
    index = {int(frontier[0]): 0}
    rows = []  # per transition: state, next key, live, rewards, allowed, greedy
    while len(frontier):
        state = core.decode(frontier)
        mask_BAK = core.action_mask(state)
        act_BA = policy(core.observe(state), mask_BAK)
        joint = np.repeat(act_BA, K, axis=0)
        joint[:, agent] = np.tile(np.arange(K), len(frontier))
        nxt, result = core.step(core.decode(np.repeat(frontier, K)), joint)
        live = ~nxt.done_BA.all(axis=1)
        code = core.encode(nxt)
        own_BK = mask_BAK[:, agent]
        allowed = (own_BK | ~own_BK.any(axis=1, keepdims=True)).reshape(-1)  # finished: ignored
        greedy = joint[:, agent] == np.repeat(act_BA[:, agent], K)
        fresh = []
        for j, key in enumerate(code.tolist()):
            if live[j] and key not in index:
                index[key] = len(index)
                fresh.append(key)
            src = index[int(frontier[j // K])]
            rows.append((src, key, live[j], result.reward_BA[j], allowed[j], greedy[j]))
        frontier = np.array(fresh, dtype=code.dtype)
    src_T = np.array([r[0] for r in rows])  # non-decreasing: states expand in index order
    next_T = np.array([index[r[1]] if r[2] else 0 for r in rows])
    live_T, reward_TA, allowed_T, greedy_T = (np.array([r[i] for r in rows]) for i in range(2, 6))
    n, keys_S = len(index), np.array(list(index))  # a dict keeps insertion (index) order
    assert (np.diff(src_T) >= 0).all(), "transitions must be grouped by state for the solver"

    def model(keep_T: np.ndarray) -> JointModel:
        """The transitions kept (>= 1 per state) as a model the solver reads."""
        return JointModel(
            core=core,
            n_states=n,
            start=0,
            seg_start_S=np.searchsorted(src_T[keep_T], np.arange(n + 1)),
            next_T=next_T[keep_T],
            live_T=live_T[keep_T],
            reward_TA=reward_TA[keep_T],
            keys_S=keys_S,
        )

    return model(allowed_T), model(greedy_T)


@dataclass(frozen=True)
class Trap:
    """A trained policy that misses a want at an equilibrium of its team game, as its
    agents' own MDPs (``agent_models``): how much it can be escaped under other weights."""

    seed: int
    models: tuple[tuple[JointModel, JointModel], ...]

    def escape(self, c_A: np.ndarray, gamma: float) -> float:
        """The largest gain in team value one agent's best response finds under ``c_A``
        (<= ``TOLERANCE``: the policy is an equilibrium there too)."""
        return max(best - greedy for best, greedy in _solved(self.models, c_A, gamma))


def traps(run_dir: Path, misses: Callable[[dict[str, float]], bool]) -> list[Trap]:
    """The members of a finished run whose final greedy outcome ``misses`` and that are at
    an equilibrium under their own weights; ``UnsupportedRunError`` naming why, where best
    responses cannot be computed."""
    summary = RunDir(run_dir).read_summary()
    trainers = load_trainers(run_dir)
    found = []
    for response in of_trainers(trainers):
        i = list(summary["seeds"]).index(response.seed)
        outcome = {a: summary["final"][a]["per_seed"][i] for a in response.gains}
        if None not in outcome.values() and misses(outcome) and response.equilibrium:
            found.append(Trap(response.seed, response.models))
    return found


def lines(found: list[Response], agents: tuple[str, ...]) -> list[str]:
    """What ``relnet eval --best-response`` prints: a row per seed."""
    width = max(8, *(len(a) for a in agents))
    rows = [
        f"{'seed':>6} {'team value':>10} "
        + " ".join(f"{a:>{width}}" for a in agents)
        + "  equilibrium"
    ]
    for r in found:
        gains = " ".join(f"{r.gains[a]:>+{width}.4f}" for a in agents)
        verdict = "yes" if r.equilibrium else "no"
        rows.append(f"{r.seed:>6} {r.team_value:>10.4f} {gains}  {verdict}")
    return rows
