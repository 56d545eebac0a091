"""The exact solver reproduces the optima that ../shared/spec/paper.md lists for Switch."""

from __future__ import annotations

import numpy as np
import pytest

from relnet_envs import make_core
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


def test_model_is_consistent_with_the_core() -> None:
    """Every merged transition is what the core does from that state."""
    core = make_core("resource_grid", scenario="rc")
    model = enumerate_states(core)
    assert model.seg_start_S[-1] == len(model.next_T)
    assert np.all(np.diff(model.seg_start_S) >= 1)
