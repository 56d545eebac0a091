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


def _pair(env_id: str, kwargs: dict):
    import gymnasium
    import lbforaging  # noqa: F401  (registers the ids)

    from relnet_envs.foraging import Foraging
    from relnet_envs.gymma import _lean_spec, _loads_in_player_order

    reference = gymnasium.make(env_id, disable_env_checker=True, **kwargs)
    _loads_in_player_order(reference)
    lean = gymnasium.make(_lean_spec(env_id), disable_env_checker=True, **kwargs)
    assert type(lean.unwrapped) is Foraging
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
