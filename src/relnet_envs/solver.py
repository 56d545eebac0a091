"""Exact solver: the optimal team value and every optimal outcome of a small world.

Both worlds are deterministic and tiny, so the joint MDP can be solved exactly:
enumerate every state reachable from the start (breadth-first, stepping the
vectorised core on all joint actions at once), then run backward induction over
the finite horizon ``max_steps`` with the team reward ``sum_j c_j r_j``.
Following *every* optimal joint action forward (all ties) gives the set of
individual undiscounted return vectors an optimal team can end with: the ground
truth that trained agents are checked against.

The solution is the joint (centralised) optimum; decentralised greedy agents can
match it here because the worlds are deterministic.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from relnet_envs.core import VectorCore

_CHUNK = 1 << 20  # transitions stepped per core call while enumerating
_DECIMALS = 6  # returns are compared after rounding to this many decimals


@dataclass(frozen=True)
class Solution:
    team_value: float
    """Optimal discounted team return from the start state."""
    outcomes: list[dict[str, float]]
    """Undiscounted per-agent returns of every optimal joint policy (ties included), in
    descending lexicographic order of the return vectors (agents in ``core.agents`` order)."""
    n_states: int
    """Reachable (time-free) states enumerated."""
    discounted: list[tuple[tuple[float, ...], tuple[float, ...]]] = field(default_factory=list)
    """With ``solve(..., discounted=True)``: every distinct pair (undiscounted, discounted
    per-agent returns) an optimal joint policy ends with, agents in ``core.agents`` order.
    For a fixed policy the team value is linear in its discounted returns, ``sum_j c_j
    D_j``: what ``relnet design`` solves over."""


@dataclass(frozen=True)
class JointModel:
    """Every reachable time-free state of a world and its distinct transitions.

    Joint actions that lead from a state to the same successor are merged: both
    worlds' rewards depend only on (state, successor), so nothing is lost, and
    Switch with 4 agents shrinks from 625 joint actions per state to a few dozen
    transitions. Build once with ``enumerate_states``; ``solve`` it for any
    weights and gamma.
    """

    core: VectorCore
    n_states: int
    start: int
    seg_start_S: np.ndarray
    """Transitions of state s are ``seg_start_S[s]`` up to ``seg_start_S[s + 1]``."""
    next_T: np.ndarray
    """Successor state index of each transition (0 where the episode ends)."""
    live_T: np.ndarray
    """The episode goes on after this transition."""
    reward_TA: np.ndarray
    keys_S: np.ndarray | None = None
    """Each state's ``core.encode`` key, in index order (breadth-first from the start);
    ``solve`` does not need it."""


def _joint_actions(n_agents: int, n_actions: int) -> np.ndarray:
    return np.array(list(itertools.product(range(n_actions), repeat=n_agents)), dtype=np.int64)


def _distinct_transitions(core: VectorCore, keys: np.ndarray, joint_JA: np.ndarray):
    """Step every state in ``keys`` under every joint action; keep distinct successors.

    Returns, per kept transition: the index of its state within ``keys``, the
    successor key, whether the episode goes on, and the rewards.
    """
    n_joint, n = len(joint_JA), core.n_agents
    out = []
    per_chunk = max(1, _CHUNK // n_joint)
    for lo in range(0, len(keys), per_chunk):
        chunk = keys[lo : lo + per_chunk]
        nxt, result = core.step(
            core.decode(np.repeat(chunk, n_joint)), np.tile(joint_JA, (len(chunk), 1))
        )
        live_FJ = ~nxt.done_BA.all(axis=1).reshape(-1, n_joint)
        code_FJ = core.encode(nxt).reshape(-1, n_joint) * 2 + live_FJ
        reward_FJA = result.reward_BA.reshape(-1, n_joint, n)
        order = np.argsort(code_FJ, axis=1, kind="stable")
        code_FJ = np.take_along_axis(code_FJ, order, axis=1)
        reward_FJA = np.take_along_axis(reward_FJA, order[:, :, None], axis=1)
        first_FJ = np.ones(code_FJ.shape, dtype=bool)
        first_FJ[:, 1:] = code_FJ[:, 1:] != code_FJ[:, :-1]
        same = ~first_FJ[:, 1:]
        if not (reward_FJA[:, 1:][same] == reward_FJA[:, :-1][same]).all():
            raise AssertionError("rewards must depend only on (state, successor) for the solver")
        rows, cols = np.nonzero(first_FJ)
        out.append(
            (
                rows + lo,
                code_FJ[rows, cols] // 2,
                code_FJ[rows, cols] % 2 == 1,
                reward_FJA[rows, cols],
            )
        )
    return tuple(np.concatenate(parts) for parts in zip(*out, strict=False))


def enumerate_states(core: VectorCore) -> JointModel:
    """Breadth-first enumeration of the states reachable from the start."""
    joint_JA = _joint_actions(core.n_agents, core.n_actions)
    start_key = core.encode(core.reset(1))
    known = start_key.copy()
    frontier = start_key
    blocks, level_keys, offset = [], [], 0
    while len(frontier):
        state, nxt, live, rew = _distinct_transitions(core, frontier, joint_JA)
        blocks.append((state + offset, nxt, live, rew))
        level_keys.append(frontier)
        offset += len(frontier)
        fresh = np.unique(nxt[live])
        fresh = fresh[~np.isin(fresh, known, assume_unique=True)]
        known = np.union1d(known, fresh)
        frontier = fresh
    keys_S = np.concatenate(level_keys)  # index order: breadth-first
    by_key = np.argsort(keys_S)
    state_T, next_key_T, live_T, reward_TA = (np.concatenate(p) for p in zip(*blocks, strict=False))
    pos = np.searchsorted(keys_S, next_key_T, sorter=by_key).clip(max=len(keys_S) - 1)
    next_T = np.where(live_T, by_key[pos], 0)
    return JointModel(
        core=core,
        n_states=len(keys_S),
        start=0,
        seg_start_S=np.searchsorted(state_T, np.arange(len(keys_S) + 1)),
        next_T=next_T,
        live_T=live_T,
        reward_TA=reward_TA,
        keys_S=keys_S,
    )


def _optimal_ends(
    model: JointModel,
    team_T: np.ndarray,
    discount_T: np.ndarray,
    values: np.ndarray,
    gamma: float,
    discounted: bool,
) -> set[tuple[tuple[float, ...], tuple[float, ...]]]:
    """Follow every optimal transition forward from the start: the distinct return
    vectors an optimal team ends with, each with its discounted counterpart (ties in team
    value may time rewards differently; ``()`` unless ``discounted``)."""
    n, horizon, next_T = model.core.n_agents, model.core.max_steps, model.next_T
    tol = 1e-9 * max(1.0, float(np.abs(values).max()))
    layer = {(model.start, (0.0,) * n, (0.0,) * n if discounted else ())}
    ends: set[tuple[tuple[float, ...], tuple[float, ...]]] = set()
    for t in range(horizon):
        nxt_layer = set()
        for s, ret, dret in layer:
            lo, hi = model.seg_start_S[s], model.seg_start_S[s + 1]
            q = team_T[lo:hi] + discount_T[lo:hi] * values[t + 1][next_T[lo:hi]]
            for k in lo + np.nonzero(q >= values[t][s] - tol)[0]:
                r_A = model.reward_TA[k].tolist()
                new_ret = tuple(round(x + r, _DECIMALS) for x, r in zip(ret, r_A, strict=True))
                new_dret = (
                    tuple(
                        round(x + gamma**t * r, _DECIMALS + 3)
                        for x, r in zip(dret, r_A, strict=True)
                    )
                    if discounted
                    else dret
                )
                if model.live_T[k] and t + 1 < horizon:
                    nxt_layer.add((int(next_T[k]), new_ret, new_dret))
                else:
                    ends.add((new_ret, new_dret))
        layer = nxt_layer
    return ends


def solve(
    world: VectorCore | JointModel,
    weights: Sequence[float],
    gamma: float = 0.99,
    discounted: bool = False,
) -> Solution:
    """Solve the joint MDP of ``world`` under team reward ``sum_j weights[j] * r_j``;
    ``discounted``: also each optimal policy's discounted returns (``Solution.discounted``,
    off by default: tracking them slows tie-rich solves by up to half, and only
    ``relnet design`` reads them)."""
    model = world if isinstance(world, JointModel) else enumerate_states(world)
    core = model.core
    n = core.n_agents
    c_A = np.asarray(weights, dtype=np.float64)
    if c_A.shape != (n,):
        raise ValueError(f"need one weight per agent ({n}), got {c_A.size}")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}")
    team_T = model.reward_TA @ c_A
    next_T, seg_S = model.next_T, model.seg_start_S[:-1]
    discount_T = gamma * model.live_T

    # Backward induction over the horizon: values[t] is the value with t steps taken.
    horizon = core.max_steps
    values = np.zeros((horizon + 1, model.n_states))
    q_T = np.empty(team_T.shape)
    for t in range(horizon - 1, -1, -1):
        np.take(values[t + 1], next_T, out=q_T)
        q_T *= discount_T
        q_T += team_T
        values[t] = np.maximum.reduceat(q_T, seg_S)

    ends = _optimal_ends(model, team_T, discount_T, values, gamma, discounted)
    outcomes = sorted({ret for ret, _ in ends}, reverse=True)
    return Solution(
        team_value=float(values[0][model.start]),
        outcomes=[dict(zip(core.agents, o, strict=True)) for o in outcomes],
        n_states=model.n_states,
        discounted=sorted(ends, reverse=True) if discounted else [],
    )
