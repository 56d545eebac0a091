"""Any PettingZoo ParallelEnv through the adapter: shapes, masks, finishing agents, seeding,
errors, and bit-identity with the built-in worlds' vectorised cores.

The adapter's edges, each message in full: malformed envs at construction, reset and
step (naming the env, the copy and the step), horizons found through wrapper layers,
copies that finish early, agents absent at reset, and the ``VecStep`` contract's dtypes."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv

from relnet_marl.adapter import ParallelVecEnv, env_horizon
from relnet_marl.cli import main
from relnet_marl.config import UNSET_FALLBACKS, TrainConfig
from relnet_marl.envs import ENVS, GENERIC, EnvEntry, Tuned, lookup, make_core, make_vec_env
from relnet_marl.trainer import Trainer
from relnet_marl.vec_env import EnvError
from tests.conftest import interrupted_then_resumed
from tests.odd_env import OddEnv

ODD = "tests.odd_env:parallel_env"


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err, err
    assert "Traceback" not in err
    assert err.startswith("relnet: error: ")
    return err


def _random_actions(rng: np.random.Generator, mask_SAK: np.ndarray) -> np.ndarray:
    u = np.where(mask_SAK, rng.random(mask_SAK.shape), -1.0)
    return u.argmax(2)


def test_the_adapter_shows_exactly_what_the_env_gives(tmp_path) -> None:
    """Random play through the adapter against stepping fresh copies of the env by hand."""
    S = 3
    vec = ParallelVecEnv(lambda: OddEnv(), S, name="odd")
    assert vec.agents == ("a", "b", "c")
    assert (vec.obs_dim, vec.n_actions, vec.state_dim, vec.max_steps) == (6, 5, 5, 6)
    direct = [OddEnv() for _ in range(S)]
    seeds = [11, 12, 13]
    step, live = vec.reset(seeds)
    raw = [env.reset(seed=seed) for env, seed in zip(direct, seeds, strict=True)]
    rng = np.random.default_rng(0)
    for t in range(7):  # noqa: B007 -- t is checked after the loop
        for s, (obs, infos) in enumerate(raw):
            env = direct[s]
            assert live[s].tolist() == [a in env.agents for a in "abc"]
            if "a" in obs:
                np.testing.assert_array_equal(step.obs_SAO[s, 0], obs["a"].reshape(-1))
                assert step.mask_SAK[s, 0].tolist() == [True, True, True, False, False]
            if "b" in obs:
                np.testing.assert_array_equal(step.obs_SAO[s, 1, :4], obs["b"]["observation"])
                assert not step.obs_SAO[s, 1, 4:].any()  # padding
                assert step.mask_SAK[s, 1].tolist() == obs["b"]["action_mask"].astype(bool).tolist()
            if "c" in obs:
                assert step.obs_SAO[s, 2, 0] == obs["c"][0]
                own = infos["c"].get("action_mask", np.ones(2))  # none on its last step
                expected_c = [*own.astype(bool), False, False, False]
                assert step.mask_SAK[s, 2].tolist() == expected_c
            np.testing.assert_array_equal(step.state_SD[s], env.state())
        if not live.any():
            break
        action_SA = _random_actions(rng, step.mask_SAK)
        step, reward, term, trunc = vec.step(action_SA)
        for s, env in enumerate(direct):
            if not env.agents:
                assert not reward[s].any()
                continue
            acts = {a: int(action_SA[s, i]) + (1 if a == "a" else 0) for i, a in enumerate("abc")}
            acts = {a: v for a, v in acts.items() if a in env.agents}
            obs, rew, te, tr, infos = env.step(acts)
            raw[s] = (obs, infos)
            for i, a in enumerate("abc"):
                assert reward[s, i] == pytest.approx(rew.get(a, 0.0), abs=0, rel=0)
                assert term[s, i] == te.get(a, False)
                assert trunc[s, i] == tr.get(a, False)
        live = live & ~term & ~trunc
    assert t == 6  # six steps, then everyone has finished
    assert term[:, 2].sum() == 0  # c terminated at step 3, long before
    assert trunc[:, :2].all()


def test_seeding_changes_the_episode_and_a_seed_repeats_it() -> None:
    vec = ParallelVecEnv(lambda: OddEnv(), 2, name="odd")
    first, _ = vec.reset([5, 6])
    again, _ = vec.reset([5, 6])
    np.testing.assert_array_equal(first.obs_SAO, again.obs_SAO)
    assert not np.array_equal(first.obs_SAO[0], first.obs_SAO[1])


def test_without_a_state_the_observations_are_concatenated() -> None:
    vec = ParallelVecEnv(lambda: OddEnv(with_state=False), 1, name="odd")
    step, _ = vec.reset([3])
    assert vec.state_dim == 6 + 4 + 1
    np.testing.assert_array_equal(
        step.state_SD[0],
        np.concatenate([step.obs_SAO[0, 0], step.obs_SAO[0, 1, :4], step.obs_SAO[0, 2, :1]]),
    )


def test_training_keeps_truncation_apart_from_termination() -> None:
    """c terminates at step 3 (no bootstrap); a and b are cut off at step 6 (bootstrap)."""
    config = TrainConfig()
    config.set("env.name", ODD)
    config.set("run.seeds", "0,1")
    config.set("run.episodes", 2)
    trainer = Trainer(config)
    trainer.train_episode()
    moves = trainer.collector.buffers.transitions()
    alive, next_alive = moves["alive"], moves["next_alive"]
    assert alive[:, :6, :2].all()
    assert next_alive[:, :6, :2].all()  # truncated at step 6 (index 5): still bootstraps
    assert alive[:, :3, 2].all()
    assert not alive[:, 3:, 2].any()
    assert next_alive[:, :2, 2].all()
    assert not next_alive[:, 2:, 2].any()
    assert trainer.replay.size_S.tolist() == [6, 6]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"box_actions": True}, "agent 'a' has action space Box"),
        ({"horizon": False}, "set env.max_steps"),
    ],
)
def test_unsupported_envs_are_one_line(capsys, tmp_path, kwargs, message) -> None:
    args = [f"--env-arg={k}={str(v).lower()}" for k, v in kwargs.items()]
    argv = ["train", "--env", ODD, *args, "--episodes", "2", "--out", str(tmp_path / "r")]
    assert main([*argv, "--no-progress"]) == 2
    assert message in _one_line_error(capsys)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fail_at": 4}, "copy 0, step 4: RuntimeError: the simulator exploded"),
        ({"malformed_at": 2}, "copy 0, step 2: rewards do not name every live agent"),
    ],
)
def test_an_env_failing_mid_run_is_one_line_naming_it(capsys, tmp_path, kwargs, message) -> None:
    args = [f"--env-arg={k}={v}" for k, v in kwargs.items()]
    argv = ["train", "--env", ODD, *args, "--episodes", "2", "--out", str(tmp_path / "r")]
    assert main([*argv, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    err = err.strip().splitlines()[-1]  # after the line that says what is being trained
    assert err.startswith("relnet: error: ")
    assert ODD in err
    assert message in err


def test_a_horizon_from_the_config_when_the_env_has_none(tmp_path) -> None:
    config = TrainConfig()
    config.set("env.name", ODD)
    config.set("env.kwargs.horizon", False)
    config.set("env.max_steps", 4)
    config.set("run.episodes", 1)
    trainer = Trainer(config)
    trainer.train_episode()
    assert trainer.env.max_steps == 4
    assert trainer.replay.size_S.tolist() == [4]
    assert trainer.collector.buffers.next_alive[0, 3, :2].all()  # cut off by relnet: bootstrap


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--env", "nope"], "unknown env 'nope'"),
        (["--env", "no_such_module.thing_v0"], "cannot import 'no_such_module.thing_v0'"),
        (["--env", "json:nothing"], "'json' has no callable 'nothing'"),
        (["--env", "json"], "the module has no parallel_env"),
        (["--env-arg", "n_agents"], "--env-arg expects KEY=VALUE"),
        (["--env-arg", "colour=blue"], "unexpected keyword argument 'colour'"),
        (["--env-arg", "n_agents=7"], "n_agents must be 2, 3 or 4"),
    ],
)
def test_bad_env_arguments_are_one_line(capsys, tmp_path, argv, message) -> None:
    full = ["train", *argv, "--episodes", "2", "--no-progress", "--out", str(tmp_path / "r")]
    assert main(full) == 2
    assert message in _one_line_error(capsys)
    assert not (tmp_path / "r").exists()


PAPER_SETTINGS = {  # what the generic settings replace, at the paper's values (Switch's)
    key: str(UNSET_FALLBACKS[key]).lower()
    for key in GENERIC.settings
    if key in UNSET_FALLBACKS and key != "learner.target_every"
}
NATIVE_VS_ADAPTER = [
    (
        ["--env", "switch", "--n-agents", "2", "--graph", "b"],
        [
            "--env",
            "relnet/Switch-v0",
            "--env-arg",
            "n_agents=2",
            "--env-arg",
            "full_observable=true",
            "--graph",
            "b",
        ],
    ),
    (
        ["--env", "resource_grid", "--scenario", "rc_bc", "--graph", "b", "--mixer", "qmix"],
        [
            "--env",
            "relnet/ResourceGrid-v0",
            "--env-arg",
            "scenario=rc_bc",
            "--graph",
            "b",
            "--mixer",
            "qmix",
        ],
    ),
]


@pytest.mark.parametrize(("native", "adapted"), NATIVE_VS_ADAPTER, ids=["switch", "rc_bc-qmix"])
def test_the_adapter_over_a_builtin_env_is_bit_identical_to_its_core(
    tmp_path, native, adapted
) -> None:
    """The same config through the PettingZoo env and the adapter, and through the
    vectorised core: byte-identical metrics (losses included) after 60 episodes."""
    same = ["--seeds", "0,1", "--episodes", "60", "--no-progress"]
    same += ["--set", "learner.target_every=20", "--set", "learner.lr=5e-4"]
    # the registry entries' settings, which a PettingZoo id's generic ones would replace
    same += [f"--set={key}={value}" for key, value in PAPER_SETTINGS.items()]
    assert main(["train", *native, *same, "--out", str(tmp_path / "native")]) == 0
    assert main(["train", *adapted, *same, "--out", str(tmp_path / "adapted")]) == 0
    for seed in (0, 1):
        name = f"metrics_seed{seed}.csv"
        native_bytes = (tmp_path / "native" / name).read_bytes()
        assert native_bytes == (tmp_path / "adapted" / name).read_bytes()
        losses = {row.split(",")[-1] for row in native_bytes.decode().splitlines()[1:]}
        assert len(losses) > 50  # the runs really learnt (a constant would prove nothing)


def test_an_env_plugin_is_found_through_entry_points(monkeypatch) -> None:
    from importlib import metadata

    entry = EnvEntry(make=OddEnv, tuned=(Tuned(episodes=3),), test_episodes=2)
    ep = metadata.EntryPoint("odd", "tests.marl.test_adapter:PLUGIN_ENTRY", "relnet_marl.envs")
    monkeypatch.setattr(metadata, "entry_points", lambda group: [ep] if group == ENVS.group else [])
    monkeypatch.setattr(ENVS, "_items", dict(ENVS._items))
    monkeypatch.setattr(ENVS, "_origin", dict(ENVS._origin))
    monkeypatch.setattr(ENVS, "_plugins_read", False)
    monkeypatch.setitem(globals(), "PLUGIN_ENTRY", entry)
    assert lookup("odd") is entry
    config = TrainConfig()
    config.set("env.name", "odd")
    trainer = Trainer(config)
    assert (trainer.episodes, trainer.config.run.test_episodes) == (3, 2)
    assert trainer.agents == ("a", "b", "c")


def test_a_duplicate_env_plugin_is_refused(monkeypatch) -> None:
    from importlib import metadata

    from relnet_marl.registry import RegistryError

    ep = metadata.EntryPoint("switch", "tests.odd_env:OddEnv", "relnet_marl.envs")
    monkeypatch.setattr(metadata, "entry_points", lambda group: [ep] if group == ENVS.group else [])
    monkeypatch.setattr(ENVS, "_items", dict(ENVS._items))
    monkeypatch.setattr(ENVS, "_origin", dict(ENVS._origin))
    monkeypatch.setattr(ENVS, "_plugins_read", False)
    with pytest.raises(RegistryError, match="duplicate env 'switch'"):
        ENVS.names()


def test_vec_env_of_a_builtin_is_its_core_and_of_anything_else_the_adapter() -> None:
    config = TrainConfig()
    assert type(make_vec_env(config.env, 2)).__name__ == "CoreVecEnv"
    config.set("env.name", "relnet/Switch-v0")
    assert isinstance(make_vec_env(config.env, 2), ParallelVecEnv)
    with pytest.raises(EnvError, match="no vectorised core"):
        make_core(config.env)


def test_odd_env_trains_checkpoints_resumes_bit_identically_and_evaluates(
    tmp_path, capsys, monkeypatch
) -> None:
    """Killed at episode 13 (checkpoint at 10), resumed: the uninterrupted run's bytes,
    env reset seeds and all."""
    base = ["train", "--env", ODD, "--seeds", "0,1", "--episodes", "20", "--no-progress"]
    base += ["--set", "run.checkpoint_every=5", "--set", "replay.batch_size=8"]
    base += ["--workers", "1"]  # interrupted in this process
    full, cut = tmp_path / "full", tmp_path / "cut"
    assert main([*base, "--out", str(full)]) == 0
    err = interrupted_then_resumed([*base, "--out", str(cut)], 13, monkeypatch, capsys)
    assert "from episode 10" in err
    for seed in (0, 1):
        name = f"metrics_seed{seed}.csv"
        assert (cut / name).read_bytes() == (full / name).read_bytes()
    summary = json.loads((full / "summary.json").read_text())
    assert summary["test_episodes"] == 10  # an env without a registry entry: averaged
    assert summary == json.loads((cut / "summary.json").read_text())
    assert main(["eval", str(full), "--episodes", "3"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["seed", "a", "b", "c"]
    assert [line.split()[0] for line in out[-2:]] == ["mean", "ci95"]


def test_graph_files_name_the_envs_agents(tmp_path, capsys) -> None:
    graph = tmp_path / "g.yaml"
    graph.write_text("agents: [a, b, c]\nedges: [[a, b, 1.0], [b, b, 1.0], [c, c, 0.5]]\n")
    assert main(["graphs", "show", str(graph), "--env", ODD]) == 0
    assert "fits" in capsys.readouterr().out
    wrong = tmp_path / "w.yaml"
    wrong.write_text("agents: [red, blue]\nedges: [[red, blue, 1.0]]\n")
    assert main(["graphs", "show", str(wrong), "--env", ODD]) == 2
    assert "red" in _one_line_error(capsys)
    out = tmp_path / "run"
    argv = ["train", "--env", ODD, "--graph", str(graph), "--episodes", "2", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    weights = json.loads((out / "summary.json").read_text())["weights"]
    assert weights == {"a": 0.0, "b": 2.0, "c": 0.5}  # c_j = sum_i w_ij


def test_a_graph_for_other_agents_is_refused_before_training(tmp_path, capsys) -> None:
    argv = ["train", "--env", ODD, "--graph", "b", "--episodes", "2", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "r")]) == 2
    err = _one_line_error(capsys)
    assert "red" in err
    assert "'a'" in err
    assert not (tmp_path / "r").exists()


OBS = spaces.Box(-1.0, 1.0, (2,), np.float32)
ACT = spaces.Discrete(3)


class Scripted(ParallelEnv):
    """Agents x and y, Box(2,) observations, Discrete(3) actions, a 4-step horizon;
    ``fault`` (one of the names below) misbehaves at ``fault_step`` (0: at reset)."""

    metadata = {"name": "scripted_v0", "render_modes": [], "is_parallelizable": True}  # noqa: RUF012

    def __init__(self, fault: str = "", fault_step: int = 2, **attrs: Any) -> None:
        self.possible_agents = ["x", "y"]
        self.agents: list[str] = []
        self.max_cycles = 4
        self.fault, self.fault_step, self.t = fault, fault_step, 0
        for name, value in attrs.items():
            setattr(self, name, value)

    def observation_space(self, agent: str) -> spaces.Space:
        return OBS

    def action_space(self, agent: str) -> spaces.Space:
        return ACT

    def _obs(self, agents: list[str]) -> dict[str, np.ndarray]:
        return {a: np.array([self.t, i], dtype=np.float32) for i, a in enumerate(agents)}

    def _now(self, kind: str) -> bool:
        return self.fault == kind and self.t == self.fault_step

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.t = 0
        self.agents = ["x"] if self._now("absent") else list(self.possible_agents)
        if self._now("raise"):
            raise RuntimeError("boom")
        obs = self._obs(self.agents)
        return (None if self._now("obs_not_dict") else obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self.t += 1
        if self._now("raise"):
            raise RuntimeError("boom")
        live = list(self.agents)
        obs = self._obs(live)
        rew = {a: float(actions[a]) + self.t for a in live}
        term = {a: self._now("finish") for a in live}
        trunc = {a: self.t >= self.max_cycles and not term[a] for a in live}
        self.agents = [a for a in live if not (term[a] or trunc[a])]
        infos: Any = {a: {} for a in live}
        if self._now("infos_not_dict"):
            infos = None
        if self._now("unknown_agent"):
            obs["z"] = obs["x"]
        if self._now("wrong_size"):
            obs["x"] = np.zeros(3, dtype=np.float32)
        if self._now("no_term"):
            del term["y"]
        if self._now("no_trunc"):
            del trunc["y"]
        if self._now("stays"):
            term["x"] = True
        if self._now("leaves"):
            self.agents.remove("x")
        return obs, rew, term, trunc, infos


def _vec(n_copies: int = 2, faulty_copy: int = 1, **kwargs: Any) -> ParallelVecEnv:
    """Copies 0, 1, ... in the order made; only ``faulty_copy`` gets the fault."""
    made = iter(range(n_copies))
    return ParallelVecEnv(
        lambda: Scripted(**kwargs) if next(made) == faulty_copy else Scripted(),
        n_copies,
        name="scripted",
    )


def _play(vec: ParallelVecEnv) -> None:
    """An episode of both copies to the horizon, every agent taking action 0."""
    vec.reset([0, 1])
    for _ in range(4):
        vec.step(np.zeros((2, 2), dtype=np.int64))


@pytest.mark.parametrize(
    ("fault", "fault_step", "message"),
    [
        ("raise", 0, "env 'scripted', copy 1, reset: RuntimeError: boom"),
        ("raise", 2, "env 'scripted', copy 1, step 2: RuntimeError: boom"),
        ("obs_not_dict", 0, "env 'scripted', copy 1, reset: observations are not dicts"),
        ("infos_not_dict", 2, "env 'scripted', copy 1, step 2: observations are not dicts"),
        ("unknown_agent", 3, "env 'scripted', copy 1, step 3: unknown agent 'z'"),
        (
            "wrong_size",
            1,
            "env 'scripted', copy 1, step 1: 'x' observed 3 values, its space has 2",
        ),
        (
            "no_term",
            2,
            "env 'scripted', copy 1, step 2: terminations do not name every live agent ['x', 'y']",
        ),
        (
            "no_trunc",
            2,
            "env 'scripted', copy 1, step 2: truncations do not name every live agent ['x', 'y']",
        ),
        (
            "stays",
            2,
            "env 'scripted', copy 1, step 2: agent 'x' finished but stays in env.agents",
        ),
        ("leaves", 2, "env 'scripted', copy 1, step 2: agent 'x' left unfinished"),
    ],
)
def test_a_misbehaving_copy_is_named_with_its_step(fault, fault_step, message) -> None:
    with pytest.raises(EnvError) as info:
        _play(_vec(fault=fault, fault_step=fault_step))
    assert str(info.value) == message


class NotParallel:
    """Has no ``possible_agents``."""


@pytest.mark.parametrize(
    ("make", "name", "message"),
    [
        (NotParallel, None, "env 'env' is not a PettingZoo ParallelEnv (no possible_agents)"),
        (
            lambda: Scripted(max_cycles=0),
            "s",
            "env 's' does not say its horizon (no max_cycles or max_steps):"
            " set env.max_steps (--set env.max_steps=N)",
        ),
    ],
)
def test_what_the_adapter_cannot_use_is_refused_in_full(make, name, message) -> None:
    with pytest.raises(EnvError) as info:
        ParallelVecEnv(make, 1) if name is None else ParallelVecEnv(make, 1, name=name)
    assert str(info.value) == message


@pytest.mark.parametrize(
    ("space_of", "message"),
    [
        (
            "observation_space",
            "env 's': agent 'x' observes {}; relnet trains on Box observations"
            " (or a Dict with 'observation' and 'action_mask')",
        ),
        (
            "action_space",
            "env 's': agent 'x' has action space {}; relnet trains Discrete actions only"
            " (for MPE: continuous_actions=False)",
        ),
    ],
)
def test_unsupported_spaces_name_the_agent_and_its_space(monkeypatch, space_of, message) -> None:
    odd = spaces.MultiDiscrete([2, 2])
    monkeypatch.setattr(Scripted, space_of, lambda self, agent: odd)
    with pytest.raises(EnvError) as info:
        ParallelVecEnv(Scripted, 1, name="s")
    assert str(info.value) == message.format(odd)


class Layer:
    """A wrapper that exposes what it wraps under one attribute name."""

    def __init__(self, **attrs: Any) -> None:
        for name, value in attrs.items():
            setattr(self, name, value)


@pytest.mark.parametrize("attr", ["aec_env", "env", "unwrapped", "par_env"])
def test_the_horizon_is_found_through_every_kind_of_wrapper(attr) -> None:
    assert env_horizon(Layer(**{attr: Layer(max_cycles=9)})) == 9


def test_the_horizon_search_visits_every_branch() -> None:
    """A dead-end first branch must not hide the second one."""
    outer = Layer(aec_env=Layer(), env=Layer(max_steps=7))
    assert env_horizon(outer) == 7


def test_a_zero_horizon_is_no_horizon_and_one_step_is_one() -> None:
    assert env_horizon(Layer(max_cycles=0, env=Layer(max_steps=5))) == 5
    assert env_horizon(Layer(max_cycles=True, env=Layer(max_steps=5))) == 5
    vec = ParallelVecEnv(lambda: Scripted(max_cycles=1), 1, name="s")
    assert vec.max_steps == 1
    assert ParallelVecEnv(Scripted, 1, name="s", max_steps=1).max_steps == 1


def test_a_finished_copy_idles_while_the_others_go_on() -> None:
    """Copy 0's agents all terminate at step 1; copy 1 is stepped on to its horizon."""
    vec = _vec(faulty_copy=0, fault="finish", fault_step=1)
    vec.reset([0, 1])
    step, reward, term, _ = vec.step(np.ones((2, 2), dtype=np.int64))
    assert term.tolist() == [[True, True], [False, False]]
    assert reward.tolist() == [[2.0, 2.0], [2.0, 2.0]]
    step, reward, _, _ = vec.step(np.ones((2, 2), dtype=np.int64))
    assert reward.tolist() == [[0.0, 0.0], [3.0, 3.0]]  # copy 0 idles, copy 1 steps
    assert step.obs_SAO[:, :, 0].tolist() == [[1.0, 1.0], [2.0, 2.0]]


def test_an_agent_absent_at_reset_masks_nothing_stale() -> None:
    """y is not in the episode at reset: it is not live, its mask is its default and its
    observation zero, whatever the previous episode left."""
    vec = _vec(n_copies=1, faulty_copy=0, fault="absent", fault_step=0)
    vec._mask_SAK[:] = False  # what a previous episode might have left
    vec._obs_SAO[:] = 7.0
    step, live = vec.reset([0])
    assert live.tolist() == [[True, False]]
    assert step.mask_SAK.tolist() == [[[True, True, True], [True, True, True]]]
    assert not step.obs_SAO[0, 1].any()  # nor its observation, nor its part of the state
    assert not step.state_SD[0, vec._obs_sizes[0] :].any()


def test_what_a_step_shows_has_the_documented_dtypes() -> None:
    vec = ParallelVecEnv(Scripted, 2, name="s")
    for step in (vec.reset([0, 1])[0], vec.step(np.zeros((2, 2), dtype=np.int64))[0]):
        assert (step.obs_SAO.dtype, step.mask_SAK.dtype, step.state_SD.dtype) == (
            np.float32,
            np.bool_,
            np.float32,
        )
