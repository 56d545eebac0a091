"""ResourceGrid's rules, one scenario each, on small hand-made layouts."""

from __future__ import annotations

import numpy as np
import pytest

from relnet_envs import resource_grid_v0
from relnet_envs.core import DOWN, LEFT, NOOP, RIGHT, UP


def _env(layout, **kwargs):
    env = resource_grid_v0.parallel_env(layout=layout, **kwargs)
    env.reset(seed=0)
    return env


def _cells(env) -> dict[str, tuple[int, int]]:
    return {
        a: divmod(c, env.config.cols) for a, c in zip(env.possible_agents, env._cells, strict=False)
    }


def test_push_moves_idle_agent_and_pusher_stays() -> None:
    env = _env(["RB..*"])
    _, rew, *_ = env.step({"red": RIGHT, "blue": NOOP})
    assert _cells(env) == {"red": (0, 0), "blue": (0, 2)}
    assert rew == {"red": -1.0, "blue": -1.0}


def test_push_blocked_by_wall_or_agent_leaves_everyone_in_place() -> None:
    env = _env(["RB#*"])
    env.step({"red": RIGHT, "blue": NOOP})
    assert _cells(env) == {"red": (0, 0), "blue": (0, 1)}
    env = _env(["RBG*"])
    env.step({"red": RIGHT, "blue": NOOP, "green": NOOP})
    assert _cells(env) == {"red": (0, 0), "blue": (0, 1), "green": (0, 2)}


def test_moving_into_a_non_idle_agent_is_a_bump() -> None:
    env = _env(["RB.*", "...."])
    env.step({"red": RIGHT, "blue": DOWN})  # red resolves first: blue still stands there
    assert _cells(env) == {"red": (0, 0), "blue": (1, 1)}


def test_earlier_agent_vacates_for_a_later_one() -> None:
    env = _env([".BR*"])  # red resolves first and leaves (0, 2); blue follows in the same step
    env.step({"red": RIGHT, "blue": RIGHT})
    assert _cells(env) == {"red": (0, 3), "blue": (0, 2)}


def test_vertical_only_agent_can_be_pushed_sideways() -> None:
    env = _env(["BR*"], vertical_only=("red",))
    _, rew, term, *_ = env.step({"blue": RIGHT, "red": NOOP})
    assert _cells(env)["red"] == (0, 2)
    assert rew["red"] == 10.0
    assert all(term.values())


def test_disallowed_actions_are_noops_and_cost_nothing() -> None:
    env = _env(["R.", "..", "B*"], battery={"red": 1}, vertical_only=("red",))
    _, _, _, _, info = env.step({"red": RIGHT, "blue": NOOP})  # sideways: refused
    assert _cells(env)["red"] == (0, 0)
    assert env._battery[0] == 1
    np.testing.assert_array_equal(info["red"]["action_mask"], [1, 0, 1, 0, 1])
    _, _, _, _, info = env.step({"red": UP, "blue": NOOP})  # a bump off the grid still spends
    assert env._battery[0] == 0
    np.testing.assert_array_equal(info["red"]["action_mask"], [0, 0, 0, 0, 1])
    env.step({"red": DOWN, "blue": NOOP})  # empty battery: refused
    assert _cells(env)["red"] == (0, 0)


def test_safe_spot_penalty_and_one_resource_per_agent() -> None:
    env = _env(["R**", "B.."])
    _, rew, term, *_ = env.step({"red": RIGHT, "blue": NOOP})
    assert rew == {"red": 10.0, "blue": -2.0}
    assert not any(term.values())
    # Red may not consume a second resource, but the cell is a safe spot.
    _, rew, term, *_ = env.step({"red": RIGHT, "blue": NOOP})
    assert rew == {"red": 0.0, "blue": -1.0}
    assert env._gone == [True, False]
    # Standing on the consumed resource is safe too.
    env.step({"red": LEFT, "blue": NOOP})
    _, rew, *_ = env.step({"red": NOOP, "blue": UP})
    assert rew == {"red": 0.0, "blue": -1.0}


def test_dedicated_resource_only_for_its_agent() -> None:
    env = _env(["Rb", "B."])
    _, rew, term, *_ = env.step({"red": RIGHT, "blue": NOOP})
    assert rew == {"red": 0.0, "blue": -1.0}
    assert not any(term.values())
    env.step({"red": LEFT, "blue": RIGHT})
    assert _cells(env) == {"red": (0, 0), "blue": (1, 1)}
    _, rew, term, *_ = env.step({"red": NOOP, "blue": UP})
    assert rew == {"red": -1.0, "blue": 10.0}
    assert all(term.values())
    assert env.agents == []


def test_time_limit_truncates_everyone() -> None:
    env = _env(["R.*", "B.."], max_steps=3)
    for t in range(3):
        _, _, term, trunc, _ = env.step({"red": NOOP, "blue": NOOP})
        assert not any(term.values())
        assert all(trunc.values()) == (t == 2)
    assert env.agents == []


def test_scenario_defaults_and_explicit_overrides() -> None:
    env = resource_grid_v0.parallel_env(scenario="rc", max_steps=7, battery={"red": 3})
    assert env.config.max_steps == 7
    assert env.config.battery == (3, None)
    assert resource_grid_v0.parallel_env().config.layout == env.config.layout


@pytest.mark.parametrize("clock", [False, True])
def test_observation_vector_layout(clock: bool) -> None:
    env = resource_grid_v0.parallel_env(
        layout=["R..", "..b", "B.*"], battery={"blue": 4}, clock=clock
    )
    obs, _ = env.reset()
    env.step({"red": RIGHT, "blue": UP})
    obs, *_ = env.step({"red": NOOP, "blue": NOOP})
    expected = [0.0, 0.5, 1.0, 0.0, 0.5, 0.0, 0.75, 0.0, 0.0, 0.0] + ([2 / 20] if clock else [])
    np.testing.assert_allclose(obs["red"], expected, atol=1e-6)
    np.testing.assert_array_equal(obs["red"], obs["blue"])
    assert env.observation_space("red").contains(obs["red"])
