"""``relnet_envs.foraging.Foraging`` plays lbforaging 2.0.0's episodes number for number.

The reference is lbforaging's own ``ForagingEnv`` with its players hashed by index (the
wrapper's fix, so its loads resolve in player order too); both get the same seeds and the
same actions: each player walks to the nearest food and loads beside it, or (one time in
four) plays any action, invalid ones included, so that loads, shared loads, failed loads,
penalties and finished episodes all happen. The reference is built anew for each episode
(as the wrapper builds lbforaging's own); the lean env is reset episode after episode.
"""

from __future__ import annotations

import importlib.metadata
from importlib.util import find_spec

import numpy as np
import pytest

from relnet_envs.gymma import LEAN_FORAGING_RELEASE


def _release() -> str | None:
    return importlib.metadata.version("lbforaging") if find_spec("lbforaging") else None


pytestmark = pytest.mark.skipif(
    _release() != LEAN_FORAGING_RELEASE,
    reason=f"the lean LBF reproduces lbforaging {LEAN_FORAGING_RELEASE}, the one it is built for",
)

TASKS = [  # (id, extra kwargs): sight within the field, three and four players, coop, penalty
    ("Foraging-5x5-2p-1f-v3", {}),
    ("Foraging-8x8-2p-2f-coop-v3", {}),
    ("Foraging-2s-8x8-3p-3f-v3", {"penalty": 0.25}),
    ("Foraging-10x10-3p-3f-v3", {}),
    ("Foraging-2s-6x6-4p-4f-v3", {"normalize_reward": False}),
    ("Foraging-6x6-4p-2f-coop-v3", {"observe_agent_levels": False}),
]


def _lean(env_id: str, kwargs: dict):
    import gymnasium
    import lbforaging  # noqa: F401  (registers the ids)

    from relnet_envs.foraging import Foraging
    from relnet_envs.gymma import _lean_spec

    lean = gymnasium.make(_lean_spec(env_id), disable_env_checker=True, **kwargs)
    assert type(lean.unwrapped) is Foraging
    return lean


def _pair(env_id: str, kwargs: dict):
    import gymnasium

    from relnet_envs.foraging import Foraging
    from relnet_envs.gymma import _loads_in_player_order

    lean = _lean(env_id, kwargs)
    reference = gymnasium.make(env_id, disable_env_checker=True, **kwargs)
    _loads_in_player_order(reference)
    assert type(reference.unwrapped) is not Foraging
    return reference, lean


def _walker(env, rng: np.random.Generator) -> list[int]:
    """To the nearest food and load there; one action in four at random."""
    field, actions = env.unwrapped.field, []
    foods = np.argwhere(field > 0)
    for p in env.unwrapped.players:
        r, c = p.position
        if rng.random() < 0.25 or not len(foods):
            actions.append(int(rng.integers(6)))
            continue
        if env.unwrapped.adjacent_food(r, c) > 0:
            actions.append(5)
            continue
        fr, fc = foods[np.abs(foods - (r, c)).sum(axis=1).argmin()]
        if abs(fr - r) > abs(fc - c):
            actions.append(1 if fr < r else 2)
        else:
            actions.append(3 if fc < c else 4)
    return actions


def _same(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(("env_id", "kwargs"), TASKS, ids=[t[0] for t in TASKS])
def test_the_lean_env_plays_lbforagings_episodes(env_id: str, kwargs: dict) -> None:
    reference, lean = _pair(env_id, kwargs)
    assert lean.observation_space == reference.observation_space
    assert lean.action_space == reference.action_space
    rng = np.random.default_rng(7)
    events = {"rewarded": 0, "penalised": 0, "ended early": 0}
    for seed in range(40):
        reference, _ = _pair(env_id, kwargs)  # newly built, as the wrapper builds it
        obs_ref, _ = reference.reset(seed=seed)
        obs_lean, _ = lean.reset(seed=seed)  # the same env episode after episode
        _same(obs_ref, obs_lean)
        done = False
        while not done:
            actions = _walker(reference, rng)
            *step_ref, _ = reference.step(actions)
            *step_lean, _ = lean.step(actions)
            _same(step_ref[0], step_lean[0])
            assert step_lean[1:] == step_ref[1:]  # rewards, terminated, truncated
            done = step_ref[2]
            events["rewarded"] += any(r > 0 for r in step_ref[1])
            events["penalised"] += any(r < 0 for r in step_ref[1])
        events["ended early"] += reference.unwrapped.current_step < 50
        assert [p.score for p in lean.unwrapped.players] == [
            p.score for p in reference.unwrapped.players
        ]
    assert events["rewarded"] >= 20, events
    assert events["ended early"] >= 5, events
    assert events["penalised"] >= 5 or not kwargs.get("penalty"), events


def _food_levels_against_the_sum(env_id: str, **kwargs) -> set[int]:
    """Each spawned food's level minus the sum of the players' three lowest levels, over
    seeded resets (0: the food needs every one of them at that level sum)."""
    env = _lean(env_id, kwargs).unwrapped
    seen = set()
    for seed in range(300):
        env.reset(seed=seed)
        bound = sum(sorted(p.level for p in env.players)[:3])
        seen |= {int(level) - bound for level in env.field[env.field > 0]}
    return seen


@pytest.mark.parametrize("env_id", ["Foraging-10x10-3p-3f-v3", "Foraging-5x5-2p-1f-v3"])
def test_the_papers_food_levels_stay_below_the_players_sum(env_id: str) -> None:
    """``food_levels="1.x"``: lbforaging 1.x's randint(1, sum), one level below 2.0.0's
    bound and nothing else (the levels just below it still drawn)."""
    assert max(_food_levels_against_the_sum(env_id)) == 0
    assert max(_food_levels_against_the_sum(env_id, food_levels=2.0)) == 0  # as --env-arg
    assert max(_food_levels_against_the_sum(env_id, food_levels="1.x")) == -1


def test_the_papers_food_levels_leave_coop_tasks_and_the_rest_as_they_are() -> None:
    """In a coop task every food is at the players' sum under either rule: the same
    episodes, number for number."""
    default = _lean("Foraging-8x8-2p-2f-coop-v3", {})
    paper = _lean("Foraging-8x8-2p-2f-coop-v3", {"food_levels": "1.x"})
    rng = np.random.default_rng(3)
    for seed in range(20):
        _same(default.reset(seed=seed)[0], paper.reset(seed=seed)[0])
        for _ in range(10):
            actions = _walker(default, rng)
            step_default, step_paper = default.step(actions), paper.step(actions)
            _same(step_default[0], step_paper[0])
            assert step_default[1:4] == step_paper[1:4]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"food_levels": "1.0"}, "food_levels='1.0': one of 2.0, 1.x"),
        ({"food_levels": "1.x", "max_food_level": 2}, "lbforaging 1.x had no max_food_level"),
    ],
)
def test_food_levels_it_cannot_draw_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _lean("Foraging-10x10-3p-3f-v3", kwargs)
