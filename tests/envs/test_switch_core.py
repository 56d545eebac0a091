"""The Switch core's edges: what its config refuses (in full), the sizes and dtypes it
declares against what it returns, the clock in the global state, and reward bounds
that are attained, not merely respected."""

from __future__ import annotations

import re

import numpy as np
import pytest

from relnet_envs import make_core, switch_v0
from relnet_envs.switch.core import CELL_OBS, SwitchConfig, SwitchCore


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_agents": 1}, "n_agents must be 2, 3 or 4 (Switch has four start cells), got 1"),
        ({"n_agents": 5}, "n_agents must be 2, 3 or 4 (Switch has four start cells), got 5"),
        ({"n_agents": 3.0}, "n_agents must be 2, 3 or 4 (Switch has four start cells), got 3.0"),
        ({"max_steps": 0}, "max_steps must be a positive integer, got 0"),
        ({"max_steps": 1.5}, "max_steps must be a positive integer, got 1.5"),
    ],
)
def test_a_bad_config_is_refused_in_full(kwargs, message) -> None:
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        SwitchConfig(**kwargs)


def test_a_one_step_horizon_truncates_at_the_first_step() -> None:
    core = SwitchCore(SwitchConfig(max_steps=1))
    _, result = core.step(core.reset(3), np.zeros((3, 2), dtype=np.int64))
    assert result.truncated_BA.all()


CONFIGS = [
    SwitchConfig(n_agents=n, full_observable=full, clock=clock)
    for n in (2, 3, 4)
    for full in (False, True)
    for clock in (False, True)
]


@pytest.mark.parametrize("config", CONFIGS, ids=repr)
def test_declared_sizes_and_dtypes_are_what_the_core_returns(config) -> None:
    core = SwitchCore(config)
    rng = np.random.default_rng(0)
    state = core.reset(4)
    for _ in range(3):
        obs, mask, gstate = core.observe(state), core.action_mask(state), core.global_state(state)
        assert obs.shape == (4, config.n_agents, core.obs_dim)
        assert obs.dtype == np.float32
        assert mask.shape == (4, config.n_agents, core.n_actions)
        assert mask.dtype == np.bool_
        assert mask.all()
        assert gstate.shape == (4, core.state_dim)
        assert gstate.dtype == np.float32
        state, _ = core.step(state, rng.integers(0, core.n_actions, (4, config.n_agents)))
    assert state.t_B.dtype == np.int64
    back = core.decode(core.encode(state))  # what the solver steps from
    np.testing.assert_array_equal(back.cell_BA, state.cell_BA)
    np.testing.assert_array_equal(back.done_BA, state.done_BA)
    assert back.t_B.dtype == np.int64


def test_the_global_state_is_every_position_and_the_clock() -> None:
    core = SwitchCore(SwitchConfig(n_agents=3, max_steps=10))
    state = core.reset(2)
    for _ in range(3):
        state, _ = core.step(state, np.array([[1, 2, 3], [4, 0, 1]]))
    gstate = core.global_state(state)
    positions = CELL_OBS[state.cell_BA].reshape(2, 6)
    np.testing.assert_array_equal(gstate[:, :6], positions)
    np.testing.assert_array_equal(gstate[:, 6], np.float32(0.3))


@pytest.mark.parametrize(
    ("step_cost", "goal_reward"), [(-0.1, 5.0), (-0.1, 0.5), (0.2, 0.5), (-2.0, -1.0)]
)
def test_the_reward_bounds_are_attained(step_cost, goal_reward) -> None:
    """Random play on Switch-2 gives the step cost, the goal reward and the 0 of a finished
    agent: the bounds are exactly the lowest and highest of these."""
    core = SwitchCore(SwitchConfig(step_cost=step_cost, goal_reward=goal_reward, max_steps=200))
    rng = np.random.default_rng(1)
    state, seen = core.reset(256), set()
    for _ in range(200):
        state, result = core.step(state, rng.integers(0, core.n_actions, (256, 2)))
        seen |= set(np.unique(result.reward_BA).tolist())
    assert seen == {step_cost, goal_reward, 0.0}
    assert core.reward_bounds() == (min(seen), max(seen))


def test_the_rewards_given_are_the_ones_the_env_and_its_core_pay() -> None:
    """Non-default ``goal_reward`` and ``step_cost`` reach both the env and the core (the
    trainer's and the solver's world): blue walks home in 7 moves, red waits."""
    kwargs = {"goal_reward": 1.0, "step_cost": -0.5}
    env, core = switch_v0.parallel_env(**kwargs), make_core("switch", **kwargs)
    env.reset()
    state = core.reset(1)
    paid_env, paid_core = [], []
    for a in (0, 1, 1, 1, 1, 1, 2):  # blue: down, left x5 along the bridge, up onto (0, 0)
        _, rewards, *_ = env.step({"red": 4, "blue": a})
        paid_env.append([rewards["red"], rewards["blue"]])
        state, result = core.step(state, np.array([[4, a]]))
        paid_core.append(result.reward_BA[0].tolist())
    assert paid_env == paid_core
    assert paid_env == [[-0.5, -0.5]] * 6 + [[-0.5, 1.0]]
