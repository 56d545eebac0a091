"""Gymnasium multi-agent envs (``Tuple`` spaces over agents: LBF, RWARE) as they are."""

from __future__ import annotations

import json
from importlib.util import find_spec

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test, parallel_seed_test

from relnet_envs import gymma
from relnet_envs.gymma import GymmaParallelEnv
from relnet_marl.cli import main
from relnet_marl.config import EnvConfig
from relnet_marl.envs import lookup, make_vec_env
from relnet_marl.vec_env import EnvError
from tests.conftest import interrupted_then_resumed

PACKAGES = find_spec("lbforaging") is not None and find_spec("rware") is not None
needs_packages = pytest.mark.skipif(not PACKAGES, reason="lbforaging and rware: the test extra")
"""On the tests that step LBF or RWARE themselves; the toy envs' tests (termination,
truncation, the agents' order) run without them."""
if PACKAGES:
    import lbforaging  # noqa: F401  (registers LBF's ids with gymnasium)
    import rware  # noqa: F401  (registers RWARE's ids)
LBF, RWARE = "Foraging-8x8-2p-2f-coop-v3", "rware-tiny-2ag-v2"


class ToyTeam(gymnasium.Env):
    """Two agents, ``Tuple`` spaces, a step limit of 5 it reports as ``terminated`` (as
    lbforaging and rware do). Agent 1 ends the episode for itself by playing 1 (per-agent
    flags), agent 0 too with ``first_out``; both playing 2 ends it for the team (one
    flag)."""

    def __init__(self, per_agent: bool = True, first_out: bool = False) -> None:
        self.observation_space = spaces.Tuple([spaces.Box(0.0, 9.0, (2,), np.float32)] * 2)
        self.action_space = spaces.Tuple([spaces.Discrete(3)] * 2)
        self.max_steps, self.per_agent, self.first_out = 5, per_agent, first_out

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.out = 0, [False, False]
        self.offset = float(self.np_random.integers(4))
        return self._obs(), {}

    def _obs(self):
        return tuple(np.array([self.t, self.offset + i], np.float32) for i in range(2))

    def step(self, actions):
        self.t += 1
        team_end = list(actions) == [2, 2]
        self.out[1] = self.out[1] or actions[1] == 1
        self.out[0] = self.out[0] or (self.first_out and actions[0] == 1)
        done = team_end or self.t >= self.max_steps
        term = [done or self.out[0], done or self.out[1]] if self.per_agent else done
        return self._obs(), [float(a) for a in actions], term, False, {}


gymnasium.register("ToyTeam-v0", entry_point=ToyTeam)


@pytest.mark.parametrize(
    "env_id",
    [
        pytest.param(LBF, marks=needs_packages),
        pytest.param(RWARE, marks=needs_packages),
        "ToyTeam-v0",
    ],
)
def test_pettingzoo_api_and_seed_tests(env_id) -> None:
    parallel_api_test(GymmaParallelEnv(env_id), num_cycles=100)
    parallel_seed_test(lambda: GymmaParallelEnv(env_id))


@needs_packages
@pytest.mark.parametrize(("env_id", "limit"), [(LBF, 50), (RWARE, 500)])
def test_the_packages_step_limit_is_a_truncation_not_a_termination(env_id, limit) -> None:
    """lbforaging and rware report their step limit as ``terminated``: standing still
    until then must read as truncated, so the learner bootstraps there."""
    env = GymmaParallelEnv(env_id)
    env.reset(seed=1)
    assert env.max_steps == limit
    for t in range(1, limit + 1):
        _, rew, term, trunc, _ = env.step({a: 0 for a in env.agents})
        assert not any(term.values())
        assert all(trunc.values()) == (t == limit), t
        assert not any(rew.values())  # standing still never loads or delivers
    assert env.agents == []


def test_termination_before_the_limit_and_agents_that_finish_early() -> None:
    env = GymmaParallelEnv("ToyTeam-v0")
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"agent_0", "agent_1"}
    _, rew, term, trunc, _ = env.step({"agent_0": 0, "agent_1": 1})
    assert rew == {"agent_0": 0.0, "agent_1": 1.0}
    assert term == {"agent_0": False, "agent_1": True}
    assert not any(trunc.values())
    assert env.agents == ["agent_0"]
    obs, rew, term, _, _ = env.step({"agent_0": 2})  # agent_1 is stepped with 0
    assert list(obs) == list(rew) == list(term) == ["agent_0"]
    team = GymmaParallelEnv("ToyTeam-v0", per_agent=False)
    team.reset(seed=0)
    _, _, term, trunc, _ = team.step({"agent_0": 2, "agent_1": 2})  # a team flag, at t=1 < 5
    assert term == {"agent_0": True, "agent_1": True}
    assert not any(trunc.values())


def test_an_agent_left_after_the_first_finished_gets_its_own_reward_and_flags() -> None:
    """Agent 0 out first: agent 1, alone, is read from its own index, not from the
    first place of the agents left."""
    env = GymmaParallelEnv("ToyTeam-v0", first_out=True)
    env.reset(seed=0)
    _, rew, term, _, _ = env.step({"agent_0": 1, "agent_1": 0})
    assert (rew, term) == ({"agent_0": 1.0, "agent_1": 0.0}, {"agent_0": True, "agent_1": False})
    assert env.agents == ["agent_1"]
    _, rew, term, trunc, _ = env.step({"agent_1": 2})  # agent 0 is stepped with 0
    assert (rew, term, trunc) == ({"agent_1": 2.0}, {"agent_1": False}, {"agent_1": False})


def test_the_trainer_bootstraps_at_the_limit_and_not_after_a_termination() -> None:
    vec = make_vec_env(EnvConfig(name="tests.envs.test_gymma:ToyTeam-v0"), 2)
    assert (vec.agents, vec.max_steps, vec.obs_dim, vec.n_actions) == (
        ("agent_0", "agent_1"),
        5,
        2,
        3,
    )
    vec.reset([0, 1])
    ends = [vec.step(np.array([[0, 0], [0, 1]])) for _ in range(5)]
    _, _, term, trunc = ends[-1]
    assert trunc[0].all()
    assert not term[0].any()
    assert ends[0][2][1].tolist() == [False, True]  # copy 1's agent_1 terminated at step 1


@needs_packages
@pytest.mark.parametrize("spec", [f"lbforaging:{LBF}", f"rware:{RWARE}"])
def test_module_and_id_train_resume_and_evaluate(tmp_path, capsys, monkeypatch, spec) -> None:
    """``--env module:EnvId`` with no wrapper: a run, its resumed twin's bytes, eval."""
    base = ["train", "--env", spec, "--seeds", "0,1", "--no-progress", "--workers", "1"]
    base += ["--set", "run.checkpoint_every=2", "--set", "run.test_episodes=1"]
    base += ["--set", "replay.batch_size=8", "--set", "env.max_steps=30"]
    full, cut = tmp_path / "full", tmp_path / "cut"
    assert main([*base, "--episodes", "4", "--out", str(full)]) == 0
    summary = json.loads((full / "summary.json").read_text())
    assert list(summary["final"]) == ["agent_0", "agent_1"]
    argv = [*base, "--episodes", "4", "--out", str(cut)]
    assert "from episode 2" in interrupted_then_resumed(argv, 3, monkeypatch, capsys)
    for seed in (0, 1):
        name = f"metrics_seed{seed}.csv"
        assert (full / name).read_bytes() == (cut / name).read_bytes()
    capsys.readouterr()
    assert main(["eval", str(full), "--episodes", "1"]) == 0
    assert capsys.readouterr().out.splitlines()[0].split() == ["seed", "agent_0", "agent_1"]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("CartPole-v1", "CartPole-v1 is not a multi-agent env: its spaces are Box and Discrete"),
        pytest.param(
            "lbforaging:Nope-v0",
            "'lbforaging' has no callable 'Nope-v0' and registers no",
            marks=needs_packages,
        ),
    ],
)
def test_what_is_not_a_multi_agent_gymnasium_env_is_named(tmp_path, capsys, spec, message) -> None:
    argv = ["train", "--env", spec, "--episodes", "2", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert message in err


@needs_packages
def test_a_registered_id_is_found_without_its_module() -> None:
    assert lookup(LBF).make().possible_agents == ["agent_0", "agent_1"]
    with pytest.raises(EnvError, match="unknown env"):
        lookup("Foraging-no-such-task-v3")


@needs_packages
@pytest.mark.parametrize("release", [gymma.LEAN_FORAGING_RELEASE, "none"], ids=["lean", "own"])
def test_a_seeded_reset_does_not_depend_on_the_episodes_before(monkeypatch, release) -> None:
    """lbforaging places players beside where the last episode left the others: the
    wrapper's seeded reset must give the same start whatever came before, in relnet's lean
    LBF (reset in place) and in lbforaging's own (built anew)."""
    monkeypatch.setattr(gymma, "LEAN_FORAGING_RELEASE", release)
    fresh = {seed: GymmaParallelEnv(LBF).reset(seed=seed)[0] for seed in range(40)}
    env = GymmaParallelEnv(LBF)
    rng = np.random.default_rng(0)
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        for agent in env.possible_agents:
            np.testing.assert_array_equal(obs[agent], fresh[seed][agent])
        while env.agents:
            env.step({a: int(rng.integers(6)) for a in env.agents})


@needs_packages
@pytest.mark.parametrize("release", [gymma.LEAN_FORAGING_RELEASE, "none"], ids=["lean", "own"])
def test_a_load_does_not_depend_on_where_the_players_were_allocated(monkeypatch, release) -> None:
    """Player 0 stands between two foods, player 1 beside the southern one; both load.

    lbforaging resolves loads in the order of a set of players (their addresses): player 1
    first loads the southern food with player 0's help, player 0 first tries the northern
    one alone and nobody loads. In player order (the wrapper's rule) it is never loaded,
    whatever else was allocated before the env: in the lean env (``relnet_envs.foraging``)
    and in lbforaging's own, which the wrapper builds under another lbforaging release."""
    monkeypatch.setattr(gymma, "LEAN_FORAGING_RELEASE", release)
    rewards = set()
    for pad in range(24):
        padding = [object() for _ in range(pad)]  # moves the players' addresses
        env = GymmaParallelEnv(LBF)
        env.reset(seed=0)
        base = env.env.unwrapped
        first, second = base.players
        base.field[:] = 0
        base.field[2, 3] = base.field[4, 3] = first.level + second.level  # coop: both needed
        first.position, second.position = (3, 3), (5, 3)
        base._gen_valid_moves()
        load = 5  # lbforaging's Action.LOAD
        _, reward, *_ = env.step(dict.fromkeys(env.possible_agents, load))
        rewards.add(tuple(reward.values()))
        del padding
    assert rewards == {(0.0, 0.0)}


class ManyAgents(ToyTeam):
    """Eleven agents: ``agent_10`` sorts before ``agent_2`` as text."""

    def __init__(self) -> None:
        super().__init__(per_agent=False)
        self.observation_space = spaces.Tuple([spaces.Box(0.0, 9.0, (2,), np.float32)] * 11)
        self.action_space = spaces.Tuple([spaces.Discrete(3)] * 11)

    def _obs(self):
        return tuple(np.array([self.t, self.offset + i], np.float32) for i in range(11))


gymnasium.register("ManyAgents-v0", entry_point=ManyAgents)


def test_eleven_agents_keep_the_envs_order_everywhere(tmp_path, capsys) -> None:
    """Summary, metrics columns and eval's table list agents in the env's order, not by
    name (``agent_10`` would come before ``agent_2``); a split run's merged summary too
    (``test_workers``: the merge keeps its parts' agent order)."""
    agents = [f"agent_{i}" for i in range(11)]
    out = tmp_path / "run"
    argv = ["train", "--env", "tests.envs.test_gymma:ManyAgents-v0", "--seeds", "2", "--episodes"]
    assert main([*argv, "2", "--no-progress", "--workers", "1", "--out", str(out)]) == 0
    assert list(json.loads((out / "summary.json").read_text())["final"]) == agents
    header = (out / "metrics_seed1.csv").read_text().splitlines()[0].split(",")
    assert header[1:12] == [f"train_{a}" for a in agents]
    assert header[12:23] == [f"test_{a}" for a in agents]
    capsys.readouterr()
    assert main(["eval", str(out), "--episodes", "1"]) == 0
    assert capsys.readouterr().out.splitlines()[0].split() == ["seed", *agents]
