"""Bad input: one clear ValueError naming the problem."""

from __future__ import annotations

import numpy as np
import pytest

from relnet_envs import resource_grid_v0, switch_v0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_agents": 1}, "n_agents must be 2, 3 or 4"),
        ({"n_agents": 5}, "n_agents must be 2, 3 or 4"),
        ({"max_steps": 0}, "max_steps must be a positive integer"),
        ({"max_steps": 5, "max_cycles": 6}, "disagree"),
        ({"render_mode": "window"}, "render_mode must be one of"),
    ],
)
def test_switch_constructor_errors(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        switch_v0.parallel_env(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"scenario": "maze"}, "unknown scenario 'maze'"),
        ({"layout": ["R..", "B."]}, "same non-zero length"),
        ({"layout": "R.*B"}, "list of strings"),
        ({"layout": ["R.x", "B.*"]}, "unknown layout character 'x' at row 0, column 2"),
        ({"layout": ["...", "..*"]}, "no agent"),
        ({"layout": ["R..", "B.."]}, "no resource"),
        ({"layout": ["RR.", "B.*"]}, "appears more than once"),
        ({"layout": ["R.g", "B.*"]}, "dedicated to 'green', who is not in the layout"),
        ({"layout": ["R.*", "B.."], "battery": {"green": 3}}, "battery names agent 'green'"),
        ({"layout": ["R.*", "B.."], "battery": {"red": -1}}, "non-negative integer"),
        ({"layout": ["R.*", "B.."], "vertical_only": ("yellow",)}, "vertical_only names agent"),
        ({"scenario": "rc", "max_steps": -3}, "max_steps must be a positive integer"),
    ],
)
def test_resource_grid_constructor_errors(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        resource_grid_v0.parallel_env(**kwargs)


@pytest.mark.parametrize("mod", [switch_v0, resource_grid_v0])
def test_step_errors(mod) -> None:
    env = mod.parallel_env()
    with pytest.raises(ValueError, match="before reset"):
        env.step({"red": 0, "blue": 0})
    env.reset()
    with pytest.raises(ValueError, match="outside Discrete"):
        env.step({"red": 5, "blue": 0})
    with pytest.raises(ValueError, match="not an integer"):
        env.step({"red": "left", "blue": 0})
    with pytest.raises(ValueError, match="unknown agent 'purple'"):
        env.step({"red": 0, "blue": 0, "purple": 1})
    with pytest.raises(ValueError, match="no action given for live agent"):
        env.step({"red": 0})
    with pytest.raises(ValueError, match="must be a dict"):
        env.step([0, 0])
    env.step({"red": np.int64(4), "blue": np.array(4)})  # numpy integers are fine
    with pytest.raises(ValueError, match="outside Discrete"):
        env.step({"red": 1.5, "blue": 0})  # not played as LEFT


@pytest.mark.parametrize("mod", [switch_v0, resource_grid_v0])
def test_max_steps_and_max_cycles_that_agree_are_one_limit(mod) -> None:
    """Both may be given (relnet gives ``max_steps`` beside a user's ``max_cycles``) if
    they agree."""
    assert mod.parallel_env(max_steps=7, max_cycles=7).max_steps == 7


def test_action_for_finished_agent_is_rejected() -> None:
    env = switch_v0.parallel_env()
    env.reset()
    for a in (0, 1, 1, 1, 1, 1, 2):  # blue: down, left x5 along the bridge, up onto (0, 0)
        env.step({"red": 4, "blue": a})
    assert env.agents == ["red"]
    with pytest.raises(ValueError, match="'blue', which is not live"):
        env.step({"red": 4, "blue": 4})


def test_step_after_episode_end() -> None:
    env = switch_v0.parallel_env(max_steps=1)
    env.reset()
    env.step({"red": 4, "blue": 4})
    assert env.step({}) == ({}, {}, {}, {}, {})  # the no-op SuperSuit's black_death relies on
    with pytest.raises(ValueError, match="after the episode ended"):
        env.step({"red": 4})
