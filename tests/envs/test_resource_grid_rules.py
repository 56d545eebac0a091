"""ResourceGrid's rules, one scenario each, on small hand-made layouts.

ResourceGrid's push, battery, mobility and reward rules on hand-made layouts, in both the
vectorised core and the PettingZoo env, against outcomes worked out by hand.

A case is a layout, a list of joint actions (one letter per agent in the order red, blue,
green, yellow: ``D``own, ``L``eft, ``U``p, ``R``ight, ``N``OOP) and, after each step, the
expected grid picture (agents as their capital letters over the layout, consumed
resources as ``.``), rewards and end flags, and where it matters batteries and masks.
The core steps the case in a batch beside an idle copy (rows must not mix); the env
steps it alone; both must give the hand-derived result."""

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


def test_an_explicit_empty_constraint_lifts_the_scenarios() -> None:
    """``vertical_only=()`` and ``battery={}`` are overrides like any other (docs/envs.md:
    every argument given overrides the scenario's), not "unset"; one agent's name alone is
    one agent."""
    free = resource_grid_v0.parallel_env(scenario="rc_rm", vertical_only=())
    assert free.config.vertical_only == (False, False)
    free.reset()
    assert free.core.action_mask(free.core_state()).all()
    assert resource_grid_v0.parallel_env(scenario="rc_bc", battery={}).config.battery == (
        None,
        None,
    )
    one = resource_grid_v0.parallel_env(layout=["R.*", "B.."], vertical_only="red")
    assert one.config.vertical_only == (True, False)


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


LETTER = {"D": DOWN, "L": LEFT, "U": UP, "R": RIGHT, "N": NOOP}
ACTION_LETTERS = "DLURN"  # in action order
INITIAL = {"red": "R", "blue": "B", "green": "G", "yellow": "Y"}

# (id, layout, env kwargs, [(joint action, expected after the step), ...])
CASES = [
    # --- pushes ---
    (
        "push-an-idle-agent-pusher-stays",
        ["RB..*"],
        {},
        [
            ("RN", {"grid": ["R.B.*"], "reward": (-1, -1)}),
            ("RN", {"grid": [".RB.*"], "reward": (-1, -1)}),  # now the cell is free
        ],
    ),
    ("push-into-a-wall", ["RB#*"], {}, [("RN", {"grid": ["RB#*"], "reward": (-1, -1)})]),
    ("push-into-the-first-cell", [".BR*"], {}, [("LN", {"grid": ["B.R*"], "reward": (-1, -1)})]),
    ("push-into-an-agent", ["RBG*"], {}, [("RNN", {"grid": ["RBG*"], "reward": (-1, -1, -1)})]),
    ("push-off-the-grid", ["*RB"], {}, [("RN", {"grid": ["*RB"], "reward": (-1, -1)})]),
    (
        "moving-into-a-moving-agent-is-a-bump",
        ["RB.*", "...."],
        {},
        [("RD", {"grid": ["R..*", ".B.."], "reward": (-1, -1)})],
    ),
    (
        "a-later-agent-pushes-an-earlier-one",
        ["BR.*"],
        {},
        [("NR", {"grid": ["B.R*"], "reward": (-1, -1)})],
    ),
    (
        "pushed-onto-a-resource-consumes-it",
        ["RB*", "..."],
        {},
        [("RN", {"grid": ["R.B", "..."], "reward": (-1, 10), "end": "terminated"})],
    ),
    (
        "an-agent-whose-move-is-refused-is-pushed",
        ["RB..", "...*"],
        {"battery": {"blue": 0}},
        [("RR", {"grid": ["R.B.", "...*"], "reward": (-1, -1), "battery": (0, 0)})],
    ),
    (
        "a-vertical-only-agent-is-pushed-sideways",
        ["BR*"],
        {"vertical_only": ("red",)},
        [("NR", {"grid": ["B.R"], "reward": (10, -1), "end": "terminated"})],
    ),
    (
        "push-blocked-by-an-agent-that-moved-there-this-step",
        ["..R", "GB.", "..*"],
        {},
        [("DNR", {"grid": ["...", "GBR", "..*"], "reward": (-1, -1, -1)})],
    ),
    # --- mobility ---
    (
        "walls-and-edges-stop-a-move",
        ["R#*", "B.."],
        {},
        [
            ("RL", {"grid": ["R#*", "B.."], "reward": (-1, -1)}),
            ("UD", {"grid": ["R#*", "B.."], "reward": (-1, -1)}),
            ("DR", {"grid": ["R#*", ".B."], "reward": (-1, -1)}),  # blue was moving: a bump
        ],
    ),
    (
        "an-earlier-agent-vacates-for-a-later-one",
        [".BR.*"],
        {},
        [("RR", {"grid": ["..BR*"], "reward": (-1, -1)})],
    ),
    (
        "a-later-agent-cannot-enter-a-cell-just-taken",
        ["R.B*"],
        {},
        [("RL", {"grid": [".RB*"], "reward": (-1, -1)})],
    ),
    ("agents-cannot-swap", ["RB*"], {}, [("RL", {"grid": ["RB*"], "reward": (-1, -1)})]),
    (
        "vertical-only-moves-up-and-down",
        ["R.", "..", "B*"],
        {"vertical_only": ("red",)},
        [
            ("RN", {"grid": ["R.", "..", "B*"], "mask": ("DUN", "DLURN")}),
            ("DN", {"grid": ["..", "R.", "B*"], "mask": ("DUN", "DLURN")}),
            ("LN", {"grid": ["..", "R.", "B*"]}),
            ("UN", {"grid": ["R.", "..", "B*"]}),
        ],
    ),
    # --- battery ---
    (
        "every-allowed-move-spends-one-even-a-bump",
        ["R..", "B.*"],
        {"battery": {"red": 2}},
        [
            ("NN", {"grid": ["R..", "B.*"], "battery": (2, 0), "mask": ("DLURN", "DLURN")}),
            ("RN", {"grid": [".R.", "B.*"], "battery": (1, 0)}),
            ("UR", {"grid": [".R.", ".B*"], "battery": (0, 0), "mask": ("N", "DLURN")}),
            ("DN", {"grid": [".R.", ".B*"], "battery": (0, 0), "mask": ("N", "DLURN")}),
        ],
    ),
    (
        "being-pushed-costs-nothing",
        ["RB..", "...*"],
        {"battery": {"red": 3, "blue": 2}},
        [("RN", {"grid": ["R.B.", "...*"], "battery": (2, 2)})],
    ),
    (
        "a-refused-move-costs-nothing",
        ["R.", "B*"],
        {"battery": {"red": 1}, "vertical_only": ("red",)},
        [
            ("RN", {"grid": ["R.", "B*"], "battery": (1, 0), "mask": ("DUN", "DLURN")}),
            ("DN", {"grid": ["R.", "B*"], "battery": (0, 0), "mask": ("N", "DLURN")}),
        ],
    ),
    # --- rewards and ends ---
    (
        "the-penalty-counts-resources-left-before-the-step",
        ["R**", "B.."],
        {},
        [
            ("RN", {"grid": [".R*", "B.."], "reward": (10, -2)}),
            ("RN", {"grid": ["..R", "B.."], "reward": (0, -1)}),  # one per agent; safe spot
            ("NR", {"grid": ["..R", ".B."], "reward": (0, -1)}),
            ("LN", {"grid": [".R*", ".B."], "reward": (0, -1)}),  # a consumed one: still safe
            ("LN", {"grid": ["R.*", ".B."], "reward": (-1, -1)}),
        ],
    ),
    (
        "two-resources-consumed-in-one-step-end-the-episode",
        ["R*", "B*"],
        {},
        [("RR", {"grid": [".R", ".B"], "reward": (10, 10), "end": "terminated"})],
    ),
    (
        "a-dedicated-resource-only-for-its-agent",
        ["Rb", "B."],
        {},
        [
            ("RN", {"grid": [".R", "B."], "reward": (0, -1)}),
            ("LR", {"grid": ["Rb", ".B"], "reward": (-1, -1)}),
            ("NU", {"grid": ["RB", ".."], "reward": (-1, 10), "end": "terminated"}),
        ],
    ),
    (
        "the-time-limit-truncates",
        ["R.*", "B.."],
        {"max_steps": 2},
        [
            ("NN", {"grid": ["R.*", "B.."], "reward": (-1, -1)}),
            ("RN", {"grid": [".R*", "B.."], "reward": (-1, -1), "end": "truncated"}),
        ],
    ),
    (
        "finishing-on-the-last-step-is-a-termination",
        ["R*", "B."],
        {"max_steps": 1},
        [("RN", {"grid": [".R", "B."], "reward": (10, -1), "end": "terminated"})],
    ),
]


def _picture(env_config, cells: list[int], gone: list[bool]) -> list[str]:
    rows = [list(row) for row in env_config.layout]
    for ch_row in rows:
        for c, ch in enumerate(ch_row):
            if ch in INITIAL.values():
                ch_row[c] = "."
    for res, is_gone in zip(env_config.resources, gone, strict=True):
        if is_gone:
            rows[res.cell[0]][res.cell[1]] = "."
    for name, cell in zip(env_config.agents, cells, strict=True):
        r, c = divmod(int(cell), env_config.cols)
        rows[r][c] = INITIAL[name]
    return ["".join(row) for row in rows]


def _mask_letters(mask_K) -> str:
    return "".join(ACTION_LETTERS[k] for k in range(len(ACTION_LETTERS)) if mask_K[k])


def _observed(config, cells, gone, reward, end, battery, mask) -> dict:
    return {
        "grid": _picture(config, cells, gone),
        "reward": tuple(float(r) for r in reward),
        "end": end,
        "battery": tuple(int(b) for b in battery),
        "mask": None if mask is None else tuple(_mask_letters(m) for m in mask),
    }


def _run_core(layout, kwargs, moves) -> list[dict]:
    env = resource_grid_v0.parallel_env(layout=layout, **kwargs)
    core, config = env.core, env.config
    state = core.reset(3)  # rows 0 and 2 play the case, row 1 stays idle
    seen = []
    for joint, _ in moves:
        actions = np.array([LETTER[ch] for ch in joint])
        actions_BA = np.stack([actions, np.full_like(actions, NOOP), actions])
        state, result = core.step(state, actions_BA)
        for b in (0, 2):
            assert not (result.terminated_BA[b].any() and result.truncated_BA[b].any())
        np.testing.assert_array_equal(core.encode(state)[0], core.encode(state)[2])
        end = (
            "terminated"
            if result.terminated_BA[0].all()
            else "truncated"
            if result.truncated_BA[0].all()
            else ""
        )
        assert not (result.terminated_BA[0].any() and not result.terminated_BA[0].all())
        assert not (result.truncated_BA[0].any() and not result.truncated_BA[0].all())
        mask = core.action_mask(state)[0]
        seen.append(
            _observed(
                config,
                state.cell_BA[0],
                state.gone_BR[0],
                result.reward_BA[0],
                end,
                state.battery_BA[0],
                mask,
            )
        )
    return seen


def _run_env(layout, kwargs, moves) -> list[dict]:
    env = resource_grid_v0.parallel_env(layout=layout, **kwargs)
    env.reset(seed=0)
    config, seen = env.config, []
    for joint, _ in moves:
        live = list(env.agents)
        _, rew, term, trunc, info = env.step(
            {a: LETTER[ch] for a, ch in zip(env.possible_agents, joint, strict=True)}
        )
        end = "terminated" if all(term.values()) else "truncated" if all(trunc.values()) else ""
        assert not any(term.values()) or end == "terminated"
        assert not any(trunc.values()) or end == "truncated"
        state = env.core_state()
        mask = [info[a]["action_mask"] for a in env.possible_agents] if env.agents else None
        seen.append(
            _observed(
                config,
                state.cell_BA[0],
                state.gone_BR[0],
                [rew[a] for a in live],
                end,
                state.battery_BA[0],
                mask,
            )
        )
    return seen


def _check(seen: list[dict], moves) -> None:
    for t, (observed, (joint, expected)) in enumerate(zip(seen, moves, strict=True)):
        want = {"end": "", **expected}
        if "reward" in want:
            want["reward"] = tuple(float(r) for r in want["reward"])
        got = {key: observed[key] for key in want}
        assert got == want, f"step {t + 1} ({joint})"


@pytest.mark.parametrize(
    ("layout", "kwargs", "moves"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_vector_core_by_hand(layout, kwargs, moves) -> None:
    _check(_run_core(layout, kwargs, moves), moves)


@pytest.mark.parametrize(
    ("layout", "kwargs", "moves"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_parallel_env_by_hand(layout, kwargs, moves) -> None:
    _check(_run_env(layout, kwargs, moves), moves)


def test_a_finished_world_is_absorbing_in_the_core() -> None:
    """After the last resource: only NOOP, no reward, no end flag, nothing moves."""
    core = resource_grid_v0.parallel_env(layout=["R*", "B."], battery={"blue": 5}).core
    state, result = core.step(core.reset(1), np.array([[RIGHT, NOOP]]))
    assert result.terminated_BA.all()
    np.testing.assert_array_equal(core.action_mask(state)[0], np.eye(5, dtype=bool)[[NOOP] * 2])
    before = core.encode(state)
    state, result = core.step(state, np.array([[LEFT, RIGHT]]))
    np.testing.assert_array_equal(core.encode(state), before)
    assert (result.reward_BA == 0).all()
    assert not (result.terminated_BA | result.truncated_BA).any()
