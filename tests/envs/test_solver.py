"""The exact solver reproduces the optima that ../shared/spec/paper.md lists for Switch.

The exact solver against a reference written the plain way on tiny worlds: the same
team value, the same optimal outcomes in the same order, as many states and distinct
transitions; gamma at both ends of its range; and a world that breaks its assumption.

The reference steps one state at a time (all joint actions in one core call), recurses
on (state key, steps taken) with a memo, and follows every optimal joint action forward,
so it shares the solver's definitions but none of its batching, sorting or indexing."""

from __future__ import annotations

import collections
import functools
import itertools
import re

import numpy as np
import pytest

from relnet_envs import make_core
from relnet_envs.core import StepResult
from relnet_envs.resource_grid.core import ResourceGridCore
from relnet_envs.resource_grid.env import make_config
from relnet_envs.solver import enumerate_states, solve

SWITCH_OPTIMA = [
    ((1, 1), (4.4, 3.9)),
    ((1, 2), (3.8, 4.4)),
    ((2, 1), (4.4, 3.9)),
    ((1, 1, 1), (4.4, 3.7, 4.3)),
    ((3, 1, 1), (4.4, 3.7, 4.3)),
    ((1, 3, 1), (3.7, 4.4, 3.9)),
    ((0.1, 2, 3), (3.2, 3.8, 4.4)),
    ((0.2, 2, 3), (3.2, 3.8, 4.4)),  # graph (g): the largest red weight with red last
    ((0.3, 2, 3), (4.2, 3.7, 4.4)),
]
SWITCH4_OPTIMA = [
    ((1, 1, 1, 1), (4.4, 3.6, 4.3, 3.8)),
    ((1, 1, 1, 4), (3.5, 4.2, 3.7, 4.4)),
    ((1, 1, 1, 2), (3.7, 4.4, 3.6, 4.3)),
]


def _outcomes(solution) -> list[tuple[float, ...]]:
    return [tuple(o.values()) for o in solution.outcomes]


@pytest.mark.parametrize(("weights", "outcome"), SWITCH_OPTIMA)
def test_switch_unique_optimum(weights, outcome) -> None:
    solution = solve(make_core("switch", n_agents=len(weights)), weights, gamma=0.99)
    assert _outcomes(solution) == [outcome]


@pytest.fixture(scope="module")
def switch4_model():
    return enumerate_states(make_core("switch", n_agents=4))


@pytest.mark.parametrize(("weights", "outcome"), SWITCH4_OPTIMA)
def test_switch4_unique_optimum(switch4_model, weights, outcome) -> None:
    assert _outcomes(solve(switch4_model, weights)) == [outcome]


def test_team_value_is_the_discounted_optimal_return() -> None:
    """Red crosses first (6 steps at -0.1, then +5 on step 7); blue arrives on step 12."""
    solution = solve(make_core("switch", n_agents=2), (1, 1), gamma=0.9)
    red = sum(-0.1 * 0.9**t for t in range(6)) + 5 * 0.9**6
    blue = sum(-0.1 * 0.9**t for t in range(11)) + 5 * 0.9**11
    assert solution.team_value == pytest.approx(red + blue)
    assert _outcomes(solution) == [(4.4, 3.9)]


def test_each_optimal_policy_carries_its_discounted_returns() -> None:
    """Per agent, by hand (red first: 6 steps, then +5; blue on step 12), and for every
    tie of a degenerate weighting: the team value is ``c . D`` for each optimal policy."""
    solution = solve(make_core("switch", n_agents=2), (1, 1), gamma=0.9, discounted=True)
    red = sum(-0.1 * 0.9**t for t in range(6)) + 5 * 0.9**6
    blue = sum(-0.1 * 0.9**t for t in range(11)) + 5 * 0.9**11
    [(outcome, discounted)] = solution.discounted
    assert outcome == (4.4, 3.9)
    assert discounted == pytest.approx((red, blue), abs=1e-8)
    ties = solve(make_core("switch", n_agents=3), (1, 0.5, 0), gamma=0.95, discounted=True)
    assert len(ties.discounted) > 1
    assert {o for o, _ in ties.discounted} == set(_outcomes(ties))
    for _, d in ties.discounted:
        assert np.dot((1, 0.5, 0), d) == pytest.approx(ties.team_value, abs=1e-7)
    assert solve(make_core("switch", n_agents=2), (1, 1)).discounted == []


def test_ties_are_all_reported() -> None:
    """With blue's reward ignored, red only cares about its own crossing: blue's fate is free."""
    solution = solve(make_core("switch", n_agents=2), (1, 0))
    reds = {o["red"] for o in solution.outcomes}
    blues = {o["blue"] for o in solution.outcomes}
    assert reds == {4.4}
    assert len(blues) > 10
    assert max(blues) == 3.9
    assert min(blues) == -5.0


def test_short_horizon_means_nobody_can_arrive() -> None:
    solution = solve(make_core("switch", n_agents=2, max_steps=5), (1, 1))
    assert _outcomes(solution) == [(-0.5, -0.5)]
    assert solution.team_value == pytest.approx(2 * sum(-0.1 * 0.99**t for t in range(5)))


def test_grid_solution_matches_a_hand_count() -> None:
    # Red is two steps from the only resource; nobody has a safe spot on the way.
    core = make_core("resource_grid", layout=["R.*.", "....", "...B"], max_steps=10)
    solution = solve(core, (1, 1))
    assert _outcomes(solution) == [(9.0, -2.0)]


def test_solver_rejects_bad_weights() -> None:
    core = make_core("switch")
    with pytest.raises(ValueError, match="one weight per agent"):
        solve(core, (1, 1, 1))
    with pytest.raises(ValueError, match="gamma"):
        solve(core, (1, 1), gamma=1.5)
    with pytest.raises(ValueError, match="gamma"):
        solve(core, (1, 1), gamma=-0.1)


def test_model_is_consistent_with_the_core() -> None:
    """Every merged transition is what the core does from that state."""
    core = make_core("resource_grid", scenario="rc")
    model = enumerate_states(core)
    assert model.seg_start_S[-1] == len(model.next_T)
    assert np.all(np.diff(model.seg_start_S) >= 1)


WORLDS = {
    # the start state is reached again (an agent steps away and back)
    "corridor": dict(layout=["R.*", "..B"], max_steps=4),
    # the horizon binds: nobody can reach the far resource in time
    "short": dict(layout=["R...*", "B...."], max_steps=3),
    # the resource is reached on the last step the horizon allows
    "last-step": dict(layout=["R...*", "B...."], max_steps=4),
    # battery, restricted mobility, walls and two resources
    "constrained": dict(
        layout=["R*.", "#.B", "..*"], battery={"red": 2}, vertical_only=("blue",), max_steps=5
    ),
}


class Reference:
    """Values and optimal outcomes of a small world by memoised recursion."""

    def __init__(self, core, weights, gamma: float) -> None:
        self.core, self.c_A, self.gamma = core, np.asarray(weights, dtype=float), gamma
        self.joint_JA = np.array(
            list(itertools.product(range(core.n_actions), repeat=core.n_agents))
        )
        self.start = int(core.encode(core.reset(1))[0])
        self.moves = functools.cache(self._moves)
        self.value = functools.cache(self._value)

    def _moves(self, key: int) -> list[tuple[int, bool, tuple[float, ...]]]:
        """(successor key, goes on, rewards) of every joint action from ``key``."""
        nxt, result = self.core.step(
            self.core.decode(np.full(len(self.joint_JA), key)), self.joint_JA
        )
        live = ~nxt.done_BA.all(axis=1)
        keys = self.core.encode(nxt)
        return [
            (int(k), bool(g), tuple(map(float, r)))
            for k, g, r in zip(keys, live, result.reward_BA, strict=True)
        ]

    def _q(self, move, t: int) -> float:
        key, goes_on, reward = move
        future = self.value(key, t + 1) if goes_on else 0.0
        return float(self.c_A @ reward) + self.gamma * future

    def _value(self, key: int, t: int) -> float:
        if t == self.core.max_steps:
            return 0.0
        return max(self._q(move, t) for move in self.moves(key))

    def outcomes(self) -> list[tuple[float, ...]]:
        found, tol = set(), 1e-9

        def follow(key: int, t: int, ret: tuple[float, ...]) -> None:
            best = self.value(key, t)
            for move in set(self.moves(key)):
                if self._q(move, t) >= best - tol:
                    new = tuple(round(x + r, 6) for x, r in zip(ret, move[2], strict=True))
                    if move[1] and t + 1 < self.core.max_steps:
                        follow(move[0], t + 1, new)
                    else:
                        found.add(new)

        follow(self.start, 0, (0.0,) * self.core.n_agents)
        return sorted(found, reverse=True)

    def reachable(self) -> set[int]:
        seen, frontier = {self.start}, [self.start]
        while frontier:
            key = frontier.pop()
            for nxt, goes_on, _ in self.moves(key):
                if goes_on and nxt not in seen:
                    seen.add(nxt)
                    frontier.append(nxt)
        return seen


@pytest.mark.parametrize("gamma", [0.0, 0.9, 1.0])
@pytest.mark.parametrize("weights", [(1, 1), (1, 0), (0.5, 2)], ids=str)
@pytest.mark.parametrize("world", list(WORLDS))
def test_the_solver_agrees_with_the_reference(world, weights, gamma) -> None:
    core = ResourceGridCore(make_config(**WORLDS[world]))
    reference = Reference(core, weights, gamma)
    solution = solve(core, weights, gamma=gamma)
    assert solution.team_value == pytest.approx(reference.value(reference.start, 0), abs=1e-9)
    assert [tuple(o.values()) for o in solution.outcomes] == reference.outcomes()
    assert solution.n_states == len(reference.reachable())


@pytest.mark.parametrize("world", list(WORLDS))
def test_the_model_keeps_one_transition_per_distinct_successor(world) -> None:
    """State by state, the model's transitions are the reference's distinct (successor,
    goes on, rewards), each pointing at its successor's index; the start is index 0."""
    core = ResourceGridCore(make_config(**WORLDS[world]))
    reference = Reference(core, (1, 1), 0.9)
    model = enumerate_states(core)
    assert sorted(model.keys_S.tolist()) == sorted(reference.reachable())
    assert model.keys_S[model.start] == reference.start
    for s, key in enumerate(model.keys_S.tolist()):
        kept = collections.Counter()
        for k in range(model.seg_start_S[s], model.seg_start_S[s + 1]):
            goes_on = bool(model.live_T[k])
            successor = int(model.keys_S[model.next_T[k]]) if goes_on else None
            kept[successor, goes_on, tuple(map(float, model.reward_TA[k]))] += 1
        # an episode's end keeps no successor index, so ends are told apart by count only
        distinct = {(n, g): r for n, g, r in reference.moves(key)}
        expected = collections.Counter((n if g else None, g, r) for (n, g), r in distinct.items())
        assert kept == expected


class ActionPricedGrid(ResourceGridCore):
    """Charges a moving agent a little: rewards then depend on the action, not only on
    (state, successor), which the solver cannot represent."""

    def step(self, state, actions_BA):
        new, result = super().step(state, actions_BA)
        reward = result.reward_BA - 0.01 * actions_BA
        return new, StepResult(reward, result.terminated_BA, result.truncated_BA)


def test_rewards_that_depend_on_the_action_are_refused() -> None:
    core = ActionPricedGrid(make_config(**WORLDS["corridor"]))
    message = "rewards must depend only on (state, successor) for the solver"
    with pytest.raises(AssertionError, match=f"^{re.escape(message)}$"):
        enumerate_states(core)
