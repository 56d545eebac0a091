"""``relnet_envs.warehouse.Warehouse`` plays rware 2.0.0's episodes number for number.

The reference is rware's own ``Warehouse``; both get the same seeds and the same uniformly
random actions (so robots turn, collide, pick shelves up, carry them under others and put
them down), over layouts with two and four robots, a wider sensor range and normalised
coordinates. Every observation, reward and flag must be equal, dtype included, and the
features that only some states show (a carried shelf, a requested one in sight, another
robot in sight) must have occurred, so that the comparison covers them, and so must the
steps the lean env hands to rware's own (robots in each other's way) and those it does not.
"""

from __future__ import annotations

import importlib.metadata
from importlib.util import find_spec

import numpy as np
import pytest

from relnet_envs.gymma import LEAN_WAREHOUSE_RELEASE


def _release() -> str | None:
    return importlib.metadata.version("rware") if find_spec("rware") else None


pytestmark = pytest.mark.skipif(
    _release() != LEAN_WAREHOUSE_RELEASE,
    reason=f"the lean observation reproduces rware {LEAN_WAREHOUSE_RELEASE}, the one it is for",
)

LAYOUTS = [  # (id, extra kwargs)
    ("rware-tiny-2ag-v2", {}),
    ("rware-small-4ag-v2", {"max_steps": 200}),
    ("rware-tiny-4ag-hard-v2", {"sensor_range": 2, "max_steps": 200}),
    ("rware-tiny-2ag-v2", {"normalised_coordinates": True, "max_steps": 200}),
]


@pytest.mark.parametrize(("env_id", "kwargs"), LAYOUTS, ids=lambda v: str(v))
def test_the_lean_warehouse_plays_rwares_own_episodes(
    env_id: str, kwargs: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    import gymnasium
    import rware  # noqa: F401  (registers the ids)
    from rware.warehouse import Warehouse as RwareWarehouse

    from relnet_envs.gymma import _lean_spec
    from relnet_envs.warehouse import Warehouse

    rware_steps = {"lean": 0, "reference": 0}  # how often each env ran rware's own step
    rware_step = RwareWarehouse.step

    def counted(self, actions):
        rware_steps["lean" if isinstance(self, Warehouse) else "reference"] += 1
        return rware_step(self, actions)

    monkeypatch.setattr(RwareWarehouse, "step", counted)

    lean = gymnasium.make(_lean_spec(env_id), disable_env_checker=True, **kwargs)
    reference = gymnasium.make(env_id, disable_env_checker=True, **kwargs)
    assert type(lean.unwrapped) is Warehouse
    assert type(reference.unwrapped) is not Warehouse
    rng, seen = np.random.default_rng(0), {"carrying": 0, "requested": 0, "robot": 0}
    r = reference.unwrapped.sensor_range
    for episode in range(3):
        obs = [env.reset(seed=episode)[0] for env in (reference, lean)]
        done = False
        while not done:
            for theirs, ours in zip(*obs, strict=True):
                assert ours.dtype == theirs.dtype == np.float32
                np.testing.assert_array_equal(ours, theirs)
                cells = ours[8:].reshape((2 * r + 1) ** 2, 7)
                seen["carrying"] += int(ours[2])
                seen["requested"] += int(cells[:, 6].sum())
                seen["robot"] += int(cells[:, 0].sum() > 1)  # another robot than itself
            actions = rng.integers(5, size=len(obs[0])).tolist()
            steps = [env.step(actions) for env in (reference, lean)]
            assert steps[0][1:4] == steps[1][1:4]  # rewards, terminated, truncated
            obs = [step[0] for step in steps]
            done = bool(steps[0][2])
    assert all(seen.values()), seen
    # robots in each other's way, and not: both of the lean step's paths were taken
    assert 0 < rware_steps["lean"] < rware_steps["reference"] / 2, rware_steps


def _about_to_deliver(env) -> tuple[int, int]:
    """Robot 1 above the first goal, facing it, carrying the first requested shelf; the
    shelf's own cell (off the highways, empty now)."""
    from rware.warehouse import Direction

    base = env.unwrapped
    x, y = base.goals[0]
    robot, shelf = base.agents[0], base.request_queue[0]
    for other in base.agents[1:]:  # out of the way
        if (other.x, other.y) in ((x, y), (x, y - 1)):
            other.x, other.y = 0, 0
    home = shelf.x, shelf.y
    robot.x, robot.y, robot.dir = x, y - 1, Direction.DOWN
    robot.carrying_shelf, shelf.x, shelf.y = shelf, x, y - 1
    base._recalc_grid()
    return home


def _carried_home(env, home: tuple[int, int]) -> None:
    """Robot 1 and the shelf it carries back on the shelf's own cell."""
    base = env.unwrapped
    robot = base.agents[0]
    robot.x, robot.y = home
    robot.carrying_shelf.x, robot.carrying_shelf.y = home
    base._recalc_grid()


@pytest.mark.parametrize("reward_type", ["GLOBAL", "INDIVIDUAL", "TWO_STAGE"])
def test_a_delivery_pays_and_draws_the_next_request_as_rware_does(reward_type: str) -> None:
    """Random play almost never delivers: a robot placed to deliver at the next step, in
    both envs alike, is paid as rware pays it, the next request is drawn from the same
    stream, the inactivity count starts again; carried back to the shelf's cell and put
    down, it is paid the second stage (two-stage rewards), once; the episodes go on the
    same."""
    import gymnasium
    import rware  # noqa: F401  (registers the ids)
    from rware.warehouse import RewardType

    from relnet_envs.gymma import _lean_spec
    from relnet_envs.warehouse import Warehouse

    kwargs = {"reward_type": RewardType[reward_type], "max_inactivity_steps": 40}
    envs = [
        gymnasium.make(spec, disable_env_checker=True, **kwargs)
        for spec in ("rware-tiny-2ag-v2", _lean_spec("rware-tiny-2ag-v2"))
    ]
    assert type(envs[1].unwrapped) is Warehouse
    rng = np.random.default_rng(1)
    for env in envs:
        env.reset(seed=3)
        for _ in range(5):
            env.step([0, 0])
        home = _about_to_deliver(env)
    queues = [[s.id for s in env.unwrapped.request_queue] for env in envs]
    steps = [env.step([1, 0]) for env in envs]  # forward onto the goal
    assert sum(steps[0][1]) > 0
    for t in range(60):
        if t == 1:  # the shelf put down where it stood: paid under two-stage rewards
            assert envs[0].unwrapped.agents[0].carrying_shelf is None
            assert (sum(steps[0][1]) > 0) == (reward_type == "TWO_STAGE")
        if t == 3:  # picked up and put down again: the second stage is paid once
            assert envs[0].unwrapped.agents[0].carrying_shelf is None
            assert sum(steps[0][1]) == 0
        assert steps[0][1:4] == steps[1][1:4], t
        for theirs, ours in zip(steps[0][0], steps[1][0], strict=True):
            np.testing.assert_array_equal(ours, theirs)
        inactive = [env.unwrapped._cur_inactive_steps for env in envs]
        assert inactive[0] == inactive[1] == t, t
        now = [[s.id for s in env.unwrapped.request_queue] for env in envs]
        assert now[0] == now[1] != queues[0]
        if steps[0][2]:
            break
        actions = rng.integers(5, size=2).tolist()
        if t == 0:
            for env in envs:
                _carried_home(env, home)
        if t < 3:  # put down, picked up, put down
            actions = [4, 0]
        steps = [env.step(actions) for env in envs]


SITUATIONS = {  # robots' (x, y, direction[, "carrying"]) on a highway row, and their actions
    "head-on swap": ([(3, 0, "RIGHT"), (4, 0, "LEFT")], [1, 1]),
    # rware lets a robot with a shelf into a cell with a shelf only behind another carrier
    "a carrier following a carrier": (
        [(3, 0, "RIGHT", "carrying"), (7, 0, "UP"), (4, 0, "RIGHT", "carrying")],
        [1, 0, 1],
    ),
    "a carrier into a resting carrier": (
        [(3, 0, "RIGHT", "carrying"), (4, 0, "UP", "carrying")],
        [1, 0],
    ),
    "a chain": ([(3, 0, "RIGHT"), (4, 0, "RIGHT")], [1, 1]),
    "a chain behind a robot at rest": ([(3, 0, "RIGHT"), (4, 0, "RIGHT"), (5, 0, "UP")], [1, 1, 0]),
    "two into one cell": ([(3, 0, "RIGHT"), (5, 0, "LEFT")], [1, 1]),
    "into a resting robot": ([(3, 0, "RIGHT"), (4, 0, "UP")], [1, 0]),
}


@pytest.mark.parametrize("situation", SITUATIONS)
def test_robots_in_each_others_way_move_as_in_rware(situation: str) -> None:
    """The moves random play seldom makes: robots placed alike in both envs, then one step."""
    import gymnasium
    import rware  # noqa: F401  (registers the ids)
    from rware.warehouse import Direction

    from relnet_envs.gymma import _lean_spec

    robots, actions = SITUATIONS[situation]
    env_id = "rware-tiny-4ag-v2"
    envs = [gymnasium.make(spec, disable_env_checker=True) for spec in (env_id, _lean_spec(env_id))]
    for env in envs:
        env.reset(seed=0)
        base = env.unwrapped
        for k, (robot, (x, y, facing, *carrying)) in enumerate(
            zip(base.agents, robots, strict=False)
        ):
            robot.x, robot.y, robot.dir = x, y, Direction[facing]
            if carrying:
                robot.carrying_shelf = shelf = base.shelfs[k]
                shelf.x, shelf.y = x, y
        for k, robot in enumerate(base.agents[len(robots) :]):  # the rest out of the way
            robot.x, robot.y = 9, 10 - k
        base._recalc_grid()
    padded = actions + [0] * (4 - len(actions))
    steps = [env.step(padded) for env in envs]
    assert steps[0][1:4] == steps[1][1:4]
    for theirs, ours in zip(steps[0][0], steps[1][0], strict=True):
        np.testing.assert_array_equal(ours, theirs)
    places = [[(a.x, a.y) for a in env.unwrapped.agents] for env in envs]
    assert places[0] == places[1]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"msg_bits": 1},
        {"observation": "DICT"},
        {"observation": "IMAGE"},
        {"observation": "IMAGE_DICT"},
    ],
    ids=lambda kwargs: str(kwargs),
)
def test_other_observations_and_messages_are_rwares_own(kwargs: dict) -> None:
    """What the lean code does not reproduce (dictionary and image observations, robots
    with message bits) is rware's own code, step for step."""
    import gymnasium
    import rware  # noqa: F401  (registers the ids)
    from rware.warehouse import ObservationType

    from relnet_envs.gymma import _lean_spec

    if "observation" in kwargs:
        kwargs = {"observation_type": ObservationType[kwargs["observation"]], "max_steps": 100}
    else:
        kwargs = {**kwargs, "max_steps": 100}
    env_id = "rware-tiny-4ag-v2"
    envs = [
        gymnasium.make(spec, disable_env_checker=True, **kwargs)
        for spec in (env_id, _lean_spec(env_id))
    ]
    obs = [env.reset(seed=2)[0] for env in envs]
    envs[0].action_space.seed(0)
    for _ in range(100):
        np.testing.assert_equal(obs[1], obs[0])
        actions = envs[0].action_space.sample()
        steps = [env.step(actions) for env in envs]
        assert steps[0][1:4] == steps[1][1:4]
        obs = [step[0] for step in steps]
