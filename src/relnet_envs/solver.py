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
from dataclasses import dataclass

import numpy as np

from relnet_envs.core import VectorCore

_CHUNK = 1 << 20  # transitions stepped per core call while enumerating
_DECIMALS = 6  # returns are compared after rounding to this many decimals


@dataclass(frozen=True)
class Solution:
    team_value: float
    """Optimal discounted team return from the start state."""
    outcomes: list[dict[str, float]]
    """Undiscounted per-agent returns of every optimal joint policy (ties included)."""
    n_states: int
    """Reachable (time-free) states enumerated."""


def _joint_actions(n_agents: int, n_actions: int) -> np.ndarray:
    return np.array(list(itertools.product(range(n_actions), repeat=n_agents)), dtype=np.int64)


def _expand(core: VectorCore, keys: np.ndarray, joint_JA: np.ndarray):
    """Step every state in ``keys`` under every joint action (row-major: state, action)."""
    n_joint = len(joint_JA)
    next_keys, rewards, ends = [], [], []
    per_chunk = max(1, _CHUNK // n_joint)
    for lo in range(0, len(keys), per_chunk):
        chunk = keys[lo : lo + per_chunk]
        state = core.decode(np.repeat(chunk, n_joint))
        actions = np.tile(joint_JA, (len(chunk), 1))
        nxt, result = core.step(state, actions)
        next_keys.append(core.encode(nxt))
        rewards.append(result.reward_BA)
        ends.append(nxt.done_BA.all(axis=1))
    return np.concatenate(next_keys), np.concatenate(rewards), np.concatenate(ends)


def solve(core: VectorCore, weights: Sequence[float], gamma: float = 0.99) -> Solution:
    """Solve the joint MDP of ``core`` under team reward ``sum_j weights[j] * r_j``."""
    n = core.n_agents
    c_A = np.asarray(weights, dtype=np.float64)
    if c_A.shape != (n,):
        raise ValueError(f"need one weight per agent ({n}), got {len(c_A)}")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}")
    joint_JA = _joint_actions(n, core.n_actions)
    n_joint = len(joint_JA)

    # 1. Enumerate the reachable states level by level.
    start_key = core.encode(core.reset(1))
    known = start_key.copy()
    frontier = start_key
    blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    while len(frontier):
        nxt, rew, end = _expand(core, frontier, joint_JA)
        blocks.append((frontier, nxt, rew @ c_A, end))
        fresh = np.unique(nxt[~end])
        fresh = fresh[~np.isin(fresh, known, assume_unique=True)]
        known = np.union1d(known, fresh)
        frontier = fresh
    keys = np.concatenate([b[0] for b in blocks])
    order = np.argsort(keys)
    keys = keys[order]
    n_states = len(keys)
    team_SJ = np.concatenate([b[2] for b in blocks]).reshape(-1, n_joint)[order]
    end_SJ = np.concatenate([b[3] for b in blocks]).reshape(-1, n_joint)[order]
    next_keys_SJ = np.concatenate([b[1] for b in blocks]).reshape(-1, n_joint)[order]
    del blocks
    # Episode-ending successors need no index (their value is 0); point them at 0.
    next_SJ = np.where(end_SJ, 0, np.searchsorted(keys, next_keys_SJ).clip(max=n_states - 1))
    del next_keys_SJ
    live_SJ = ~end_SJ

    # 2. Backward induction over the horizon: V[t] is the value with t steps taken.
    horizon = core.max_steps
    values = np.zeros((horizon + 1, n_states))
    for t in range(horizon - 1, -1, -1):
        q_SJ = team_SJ + gamma * values[t + 1][next_SJ] * live_SJ
        values[t] = q_SJ.max(axis=1)

    # 3. Follow every optimal joint action forward, keeping distinct return vectors.
    scale = max(1.0, float(np.abs(values).max()))
    tol = 1e-9 * scale
    start = int(np.searchsorted(keys, start_key[0]))
    layer = {(start, (0.0,) * n)}
    outcomes: set[tuple[float, ...]] = set()
    for t in range(horizon):
        grouped: dict[int, list[tuple[float, ...]]] = {}
        for s, ret in layer:
            grouped.setdefault(s, []).append(ret)
        nxt_layer = set()
        for s, rets in grouped.items():
            q_J = team_SJ[s] + gamma * values[t + 1][next_SJ[s]] * live_SJ[s]
            best = np.nonzero(q_J >= q_J.max() - tol)[0]
            state = core.decode(np.repeat(keys[s], len(best)))
            after, result = core.step(state, joint_JA[best])
            after_keys = core.encode(after)
            ends = after.done_BA.all(axis=1) | (t + 1 >= horizon)
            for b in range(len(best)):
                rew = result.reward_BA[b]
                for ret in rets:
                    new_ret = tuple(round(x + float(r), _DECIMALS) for x, r in zip(ret, rew))
                    if ends[b]:
                        outcomes.add(new_ret)
                    else:
                        nxt_layer.add((int(np.searchsorted(keys, after_keys[b])), new_ret))
        layer = nxt_layer
    agents = core.agents
    return Solution(
        team_value=float(values[0][start]),
        outcomes=[dict(zip(agents, o)) for o in sorted(outcomes, reverse=True)],
        n_states=n_states,
    )
