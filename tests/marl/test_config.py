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

from relnet_marl.config import ResolvedConfig, TrainConfig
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
    "learner.double_q": True,
    "learner.n_step": 4,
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
