"""Every setting a user gives explicitly survives resolution, falsy values included (0,
0.0, false, an empty tuple), into the trained config and config.json, and changes what
the run does.

``relnet_marl.envs.resolve_config`` fills only what is *unset* (None) from the env's entry,
the network and the fallbacks; a truthiness test there (``if not value``) would silently
replace an explicit 0 or false by a measured default. ``run.workers`` is the one key that
is cleared by design: how many processes train a run does not change what it computes.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest
import torch

from relnet_marl.config import ConfigError, ResolvedConfig, TrainConfig, validate, yaml_scalar
from relnet_marl.envs import resolve_config
from relnet_marl.run.session import new_run
from relnet_marl.trainer import Trainer

EXPLICIT = {  # every key but run.workers: a value other than its default, falsy where allowed
    "env.name": "switch",  # the default's name, but kwargs below differ from its entry's
    "env.kwargs": {"n_agents": 3, "full_observable": False, "clock": False},
    "env.max_steps": 7,
    "reward.aggregator": "sum",
    "reward.graph": "e",
    "reward.seed_graphs": {
        "5": {"agents": ["red", "blue", "green"], "edges": [["red", "red", 0.5]]}
    },
    "mixer.name": "qmix",
    "mixer.embed_dim": 8,
    "mixer.hypernet_dim": 16,
    "network.kind": "gru",
    "network.hidden": (8, 8),
    "network.shared": True,
    "replay.capacity": 64,
    "replay.batch_size": 4,
    "learner.lr": 0.25,
    "learner.gamma": 0.0,
    "learner.grad_steps": 0,
    "learner.target_every": 1,
    "learner.target_tau": 0.5,
    "learner.grad_clip": 0.5,
    "learner.reward_scale": True,
    "learner.reward_center": True,
    "learner.double_q": True,
    "learner.n_step": 4,
    "learner.truncation_terminal": True,
    "exploration.kind": "boltzmann",
    "exploration.eps_start": 0.0,
    "exploration.eps_end": 0.0,
    "exploration.anneal_fraction": 1.0,
    "exploration.restart_at_freeze": True,
    "exploration.frozen_greedy": True,
    "run.episodes": 3,
    "run.seeds": (5,),
    "run.stream_seeds": {"5": 0},
    "run.test_every": 1,
    "run.test_episodes": 2,
    "run.checkpoint_every": 1,
    "run.freeze": (),
    "run.threads": 2,
    "run.tensorboard": False,
    "run.numerics": "portable",
}
NOT_KEPT = {"run.workers"}  # cleared by design (see the module docstring)
FALSY_OVER_TRUTHY = (  # falsy values where the entry, the network or a fallback has another
    "env.kwargs",  # full_observable false under Switch's entry's true
    "learner.gamma",
    "learner.grad_steps",  # 0 under the network's 10 (mlp) or 1 (gru)
    "exploration.eps_start",
    "exploration.eps_end",
    "run.tensorboard",
)


def _keys() -> set[str]:
    return {f"{s}.{k}" for s, values in TrainConfig().to_dict().items() for k in values}


def _get(config: TrainConfig, key: str):
    section, _, name = key.partition(".")
    return getattr(getattr(config, section), name)


def _explicit() -> TrainConfig:
    config = TrainConfig()
    for key, value in EXPLICIT.items():
        config.set(key, value)
    return config


def test_the_table_covers_every_config_key_with_a_value_of_its_own() -> None:
    assert set(EXPLICIT) | NOT_KEPT == _keys()
    default = TrainConfig()
    for key, value in EXPLICIT.items():
        if key not in ("env.name", "run.freeze"):  # the default name; an explicit empty tuple
            assert _get(default, key) != value, key


def test_explicit_values_survive_resolution() -> None:
    resolved = resolve_config(_explicit())
    for key, value in EXPLICIT.items():
        assert _get(resolved, key) == value, key
    assert resolved.run.workers is None


@pytest.fixture
def torch_threads():
    """The process's torch thread count put back after the test (a Trainer sets it)."""
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_explicit_falsy_values_reach_config_json_and_change_the_run(
    tmp_path: Path, torch_threads
) -> None:
    config = _explicit()
    trainer = Trainer(config)
    # run.threads 2 reached torch; then one thread, as two spin against the other test
    # worker's core (13 s against 3 s for these three episodes)
    assert torch.get_num_threads() == 2
    torch.set_num_threads(1)
    initial = trainer.learner.net.flat_P.detach().clone()
    obs_dim = trainer.env.obs_dim
    new_run(trainer, tmp_path).train()
    saved = TrainConfig.from_dict(json.loads((tmp_path / "config.json").read_text()))
    for key, value in EXPLICIT.items():
        assert _get(saved, key) == value, key
    assert dataclasses.asdict(saved) == dataclasses.asdict(resolve_config(config))
    # grad_steps 0: the weights are their initial values after training
    assert torch.equal(trainer.learner.net.flat_P, initial)
    # eps_start = eps_end = 0: every training episode is greedy
    rows = list(csv.DictReader((tmp_path / "metrics_seed5.csv").open()))
    assert [float(r["epsilon"]) for r in rows] == [0.0] * 3
    # full_observable false: each agent sees its own position (2) and an id, not all of them
    full = TrainConfig()
    full.set("env.kwargs", {"n_agents": 3})
    assert obs_dim < Trainer(full).env.obs_dim
    # tensorboard false: no event files
    assert not list(tmp_path.rglob("events.out.tfevents*"))
    # truncation_terminal: the last episode ran into env.max_steps (7) with agents still
    # acting, and none of them bootstraps from there
    buffers = trainer.collector.buffers
    assert buffers.alive[:, 6].any()
    assert not buffers.next_alive[:, 6].any()


@pytest.mark.parametrize("key", FALSY_OVER_TRUTHY)
def test_a_falsy_value_is_not_replaced_by_a_measured_default(key: str) -> None:
    """One key at a time, so a truthiness bug in any one fill-in is named."""
    config = TrainConfig()
    config.set(key, EXPLICIT[key])
    assert _get(resolve_config(config), key) == EXPLICIT[key]


def test_a_resolved_config_is_resolved_once_and_copied_after() -> None:
    config = _explicit()
    resolved = resolve_config(config)
    assert isinstance(resolved, ResolvedConfig)
    assert not isinstance(config, ResolvedConfig)
    again = resolve_config(resolved)
    assert again == resolved
    assert again is not resolved
    again.learner.lr = 0.5  # the copy is the caller's own
    assert resolved.learner.lr != 0.5
    # a config read back is unresolved, and never equal to its resolved self
    read_back = ResolvedConfig.from_dict(resolved.to_dict())
    assert type(read_back) is TrainConfig
    assert read_back != resolved
    assert resolve_config(read_back) == resolved


def test_an_old_config_keeps_its_explicit_false() -> None:
    """A config.json from before ``env.kwargs`` held the world's options at the top of
    its env section: read back, an explicit ``full_observable: false`` stays false (the
    Switch entry's own default is true)."""
    old = {"env": {"name": "switch", "n_agents": 2, "full_observable": False, "clock": None}}
    config = resolve_config(TrainConfig.from_dict(old))
    assert config.env.kwargs["full_observable"] is False
    assert "clock" not in TrainConfig.from_dict(old).env.kwargs  # None: unset, not a value


def _setting(config: TrainConfig, key: str, value: object) -> TrainConfig:
    section, _, name = key.partition(".")
    setattr(getattr(config, section), name, value)
    return config


# key, the first value refused, the message (whole), the edge value still accepted
CHECKS = [
    ("run.episodes", 0, "run.episodes must be positive, got 0", 1),
    ("run.seeds", (), "run.seeds must name at least one seed", (3,)),
    ("run.seeds", (1, 2, 1), "run.seeds has duplicates: [1, 2, 1]", (1, 2)),
    ("run.threads", 0, "run.threads must be positive, got 0", 1),
    ("run.numerics", "fast", "run.numerics must be one of portable, native, got 'fast'", "native"),
    ("run.test_every", 0, "run.test_every must be positive, got 0", 1),
    ("run.checkpoint_every", 0, "run.checkpoint_every must be positive, got 0", 1),
    ("replay.capacity", 0, "replay.capacity and replay.batch_size must be positive", 1),
    ("replay.batch_size", 0, "replay.capacity and replay.batch_size must be positive", 1),
    (
        "run.stream_seeds",
        {"0": 4, "7": 1, "5": 2},
        "run.stream_seeds names seeds not in run.seeds: 5, 7",
        {"0": 0},
    ),
    (
        "run.stream_seeds",
        {"0": -1},
        "run.stream_seeds: every value must be a seed (a non-negative integer), got {'0': -1}",
        {"0": 0},
    ),
    (
        "reward.seed_graphs",
        {"9": "b", "8": "c"},
        "reward.seed_graphs names seeds not in run.seeds: 8, 9",
        {},
    ),
    ("learner.grad_steps", -1, "learner.grad_steps must be >= 0, got -1", 0),
    ("learner.target_every", 0, "learner.target_every must be positive, got 0", 1),
    ("learner.lr", 0.0, "learner.lr must be positive, got 0.0", 1e-9),
    ("learner.n_step", 0, "learner.n_step must be a positive integer, got 0", 1),
    ("learner.target_tau", 0.0, "learner.target_tau must be in (0, 1] or none, got 0.0", 1.0),
    ("learner.target_tau", 1.01, "learner.target_tau must be in (0, 1] or none, got 1.01", 1e-9),
    ("learner.grad_clip", 0.0, "learner.grad_clip must be positive or none, got 0.0", 1e-9),
    ("learner.gamma", -0.01, "learner.gamma must be in [0, 1], got -0.01", 0.0),
    ("learner.gamma", 1.01, "learner.gamma must be in [0, 1], got 1.01", 1.0),
    ("exploration.eps_end", -0.01, "epsilons must be in [0, 1]", 0.0),
    ("exploration.eps_end", 1.01, "epsilons must be in [0, 1]", 1.0),
    ("exploration.eps_start", -0.01, "epsilons must be in [0, 1]", 0.0),
    ("exploration.eps_start", 1.01, "epsilons must be in [0, 1]", 1.0),
    ("exploration.anneal_fraction", 0.0, "exploration.anneal_fraction must be in (0, 1]", 1.0),
    ("exploration.anneal_fraction", 1.01, "exploration.anneal_fraction must be in (0, 1]", 1e-9),
    ("run.test_episodes", 0, "run.test_episodes must be positive, got 0", 1),
    ("env.max_steps", 0, "env.max_steps must be positive, got 0", 1),
    ("network.hidden", (16, 0), "network.hidden widths must be positive", (1, 1)),
]


@pytest.mark.parametrize(("key", "bad", "message", "edge"), CHECKS)
def test_each_check_refuses_at_its_boundary_and_names_the_setting(
    key: str, bad: object, message: str, edge: object
) -> None:
    """The first value past each bound is refused with the whole message; the bound
    itself is a run (``validate`` on a resolved config, as the trainer calls it)."""
    validate(_setting(resolve_config(TrainConfig()), key, edge))
    with pytest.raises(ConfigError) as refused:
        validate(_setting(resolve_config(TrainConfig()), key, bad))
    assert str(refused.value) == message


@pytest.mark.parametrize(
    ("key", "text", "message"),
    [
        ("run.tensorboard", "maybe", "run.tensorboard: expected true or false, got 'maybe'"),
        ("run.seeds", 5, "run.seeds: expected a comma-separated list, got 5"),
        ("run.seeds", "1,x", "run.seeds: expected int, got 'x'"),
        ("run.episodes", 2.5, "run.episodes: expected int, got 2.5"),
        ("learner.lr", True, "learner.lr: expected float, got True"),
        ("env.name", 3, "env.name: expected text, got 3"),
        (
            "run.stream_seeds",
            ["0"],
            "run.stream_seeds: expected a mapping of names to values, got ['0']",
        ),
    ],
)
def test_a_value_of_the_wrong_type_is_refused_naming_the_key(
    key: str, text: object, message: str
) -> None:
    with pytest.raises(ConfigError) as refused:
        TrainConfig().set(key, text)
    assert str(refused.value) == message


@pytest.mark.parametrize(
    ("key", "text", "value"),
    [
        ("run.tensorboard", "no", False),
        ("run.tensorboard", "false", False),
        ("learner.lr", "null", None),
        ("learner.lr", "None", None),
        ("run.freeze", "red@1, blue@2", ("red@1", "blue@2")),
        ("run.tensorboard", "YES", True),
        ("run.tensorboard", "0", False),
        ("run.tensorboard", "1", True),
        ("run.tensorboard", "True", True),
        ("learner.lr", "none", None),
        ("learner.lr", "", None),
        ("learner.lr", "3e-4", 3e-4),
        ("run.seeds", "4, 2,9", (4, 2, 9)),
        ("network.hidden", [8, 4], (8, 4)),
        ("run.freeze", "", ()),  # --set run.freeze= clears a preset's freeze
        ("run.freeze", [], ()),
    ],
)
def test_command_line_text_becomes_the_fields_type(key: str, text: object, value: object) -> None:
    config = TrainConfig()
    config.set(key, text)
    assert _get(config, key) == value
    assert type(_get(config, key)) is type(value)


@pytest.mark.parametrize(
    ("env", "kwargs", "episodes", "expected"),
    [
        (
            "switch",
            {},
            None,
            {"run.episodes": 6000, "learner.target_every": 20, "learner.lr": 1e-3},
        ),
        (
            "switch",
            {"n_agents": 3},
            None,
            {"run.episodes": 10000, "learner.lr": 5e-4, "exploration.anneal_fraction": 0.04},
        ),
        (
            "switch",
            {"n_agents": 4},
            800,
            {"run.episodes": 800, "learner.lr": 5e-4, "exploration.anneal_fraction": 0.5},
        ),
        ("switch", {"n_agents": 4}, 200, {"exploration.anneal_fraction": 1.0}),
        ("resource_grid", {}, None, {"run.episodes": 1500, "learner.lr": 1e-3}),
        ("resource_grid", {"scenario": "rc_rm"}, None, {"run.episodes": 25000}),
        ("resource_grid", {"scenario": "drc_rm"}, None, {"run.episodes": 40000}),
        (
            "resource_grid",
            {"scenario": "rc_bc"},
            None,
            {"run.episodes": 10000, "learner.lr": 5e-4, "learner.target_every": 200},
        ),
        # an env without an entry: 60% of the budget, at most 2000 episodes
        (
            "tests.odd_env:OddEnv",
            {},
            None,
            {"run.episodes": 1000, "exploration.anneal_fraction": 0.6},
        ),
        ("tests.odd_env:OddEnv", {}, 3000, {"exploration.anneal_fraction": 0.6}),
        ("tests.odd_env:OddEnv", {}, 5000, {"exploration.anneal_fraction": 0.4}),
        ("tests.odd_env:OddEnv", {}, 40000, {"exploration.anneal_fraction": 0.05}),
    ],
)
def test_an_entrys_rows_apply_where_they_say_the_later_row_winning(
    env: str, kwargs: dict, episodes: int | None, expected: dict
) -> None:
    """The registry's measured rows, as docs/training.md states them: Switch-2 trains
    6000 episodes, Switch-3/4 anneal over their first 400 (the whole run when the
    budget is shorter), ResourceGrid's scenarios their paper budgets, an env without an
    entry over 60% of its budget up to 2000 episodes."""
    config = TrainConfig()
    config.set("env.name", env)
    config.set("env.kwargs", kwargs)
    if episodes is not None:
        config.set("run.episodes", episodes)
    resolved = resolve_config(config)
    assert {key: _get(resolved, key) for key in expected} == pytest.approx(expected)


def test_the_special_key_forms_set_what_they_name() -> None:
    """``env.kwargs.NAME`` (text read as YAML), relnet 0.1's ``env.n_agents``,
    ``reward.seed_graphs.SEED`` (the seed normalised)."""
    config = TrainConfig()
    config.set("env.kwargs.n_agents", "3")
    config.set("env.kwargs.layout", ["..", ".."])
    config.set("env.clock", "true")  # a legacy key: into kwargs
    config.set("reward.seed_graphs.07", "b")
    assert config.env.kwargs == {"n_agents": 3, "layout": ["..", ".."], "clock": True}
    assert config.reward.seed_graphs == {"7": "b"}


@pytest.mark.parametrize(
    ("key", "message"),
    [
        (
            "env.kwargs.not-a-name",
            "env.kwargs.not-a-name: 'not-a-name' is not a keyword argument name",
        ),
        (
            "reward.seed_graphs.x",
            "reward.seed_graphs.x: 'x' is not a seed (a non-negative integer)",
        ),
        ("learner.nope", "unknown config key 'learner.nope' (see `relnet train --help`)"),
        ("nope.lr", "unknown config key 'nope.lr' (see `relnet train --help`)"),
        ("to_dict.x", "unknown config key 'to_dict.x' (see `relnet train --help`)"),
    ],
)
def test_a_key_that_names_nothing_is_refused_in_one_line(key: str, message: str) -> None:
    with pytest.raises(ConfigError) as refused:
        TrainConfig().set(key, "1")
    assert str(refused.value) == message


def test_a_config_that_is_not_sections_is_refused() -> None:
    for data, message in [
        ([1], "a config must be a mapping of sections"),
        ({"learner": 3}, "config section 'learner' must be a mapping"),
    ]:
        with pytest.raises(ConfigError) as refused:
            TrainConfig().update(data)
        assert str(refused.value) == message


def test_an_old_env_section_moves_only_its_worlds_own_options_into_kwargs() -> None:
    """relnet 0.1's ``env`` fields become ``env.kwargs``, each only where that world took
    it (the default world without a name); kwargs given as well are kept over them."""
    grid = TrainConfig.from_dict(
        {
            "env": {
                "name": "resource_grid",
                "n_agents": 2,
                "scenario": "rc",
                "clock": False,
                "kwargs": {"scenario": "rc_bc"},
            }
        }
    )
    assert (grid.env.name, grid.env.kwargs) == (
        "resource_grid",
        {"scenario": "rc_bc", "clock": False},
    )
    switch = TrainConfig.from_dict({"env": {"n_agents": 3, "scenario": "rc", "max_steps": 9}})
    assert (switch.env.kwargs, switch.env.max_steps) == ({"n_agents": 3}, 9)


def test_empty_command_line_text_stays_empty() -> None:
    assert yaml_scalar("") == ""
    assert yaml_scalar("  ") == ""
    assert yaml_scalar("[1, 2]") == [1, 2]


def test_explicit_sizes_are_what_the_trainer_allocates_draws_and_mixes_with() -> None:
    """Each size set explicitly shapes the run: replay picks (grad steps x batch), the
    replay ring, QMIX's hyper-network widths."""
    config = TrainConfig()
    settings = {"run.seeds": "0,1", "network.hidden": "8", "run.tensorboard": False}
    settings |= {"replay.batch_size": 4, "learner.grad_steps": 3, "replay.capacity": 64}
    settings |= {"mixer.name": "qmix", "mixer.embed_dim": 8, "mixer.hypernet_dim": 16}
    for key, value in settings.items():
        config.set(key, value)
    trainer = Trainer(config)
    assert tuple(trainer._draw()[1].shape) == (3, 2, 4)
    assert {v.shape[:2] for v in trainer.replay.data.values()} == {(2, 64)}
    A, E, H, D = 2, 8, 16, trainer.env.state_dim
    per_seed = D * (2 * H + 2 * E) + 2 * H + 2 * E + H * A * E + A * E + H * E + E + E + 1
    assert sum(p.numel() for p in trainer.learner.mixer.parameters()) == 2 * per_seed


def test_reward_centring_alone_is_kept() -> None:
    """``learner.reward_center`` without scaling: statistics are kept, and they centre."""
    config = TrainConfig()
    for key, value in {"learner.reward_center": True, "learner.reward_scale": False}.items():
        config.set(key, value)
    config.set("network.hidden", "8")
    stats = Trainer(config).learner.reward_scale
    assert stats is not None
    assert (stats.center, stats.scale) == (True, False)


def test_a_networks_defaults_come_under_an_unregistered_envs_measured_settings() -> None:
    """A GRU on an env without a registry entry: the generic settings' gradient steps
    (20), the network's own widths."""
    config = TrainConfig()
    config.set("env.name", "tests.odd_env:OddEnv")
    config.set("network.kind", "gru")
    resolved = resolve_config(config)
    assert resolved.learner.grad_steps == 20
    assert resolved.network.hidden == (64, 64)
