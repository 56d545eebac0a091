"""Runs that differ only in their graph trained as one population (``relnet_marl.merge``):
each member is its separate run, state and all, and the split run directory is the one a
separate run writes (``tests/cli/test_reproduce.py`` checks that through ``relnet
reproduce``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch

from relnet_marl import merge
from relnet_marl.config import ConfigError, TrainConfig, validate
from relnet_marl.envs import resolve_config
from relnet_marl.experiments import EXPERIMENTS
from relnet_marl.run.session import open_or_resume
from relnet_marl.trainer import Trainer


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Where two checkpoint states differ: tensors by dtype, shape and every bit."""
    if isinstance(a, torch.Tensor):
        same = isinstance(b, torch.Tensor) and (a.dtype, a.shape) == (b.dtype, b.shape)
        return [] if same and torch.equal(a, b) else [path]
    if isinstance(a, dict):
        if not isinstance(b, dict) or list(a) != list(b):
            return [f"{path} keys"]
        return [d for k in a for d in differences(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list | tuple):
        if not isinstance(b, list | tuple) or len(a) != len(b):
            return [f"{path} length"]
        return [
            d
            for i, (x, y) in enumerate(zip(a, b, strict=True))
            for d in differences(x, y, f"{path}[{i}]")
        ]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def _run(graph: str | None, **settings: Any) -> TrainConfig:
    config = TrainConfig()
    config.set("reward.graph", graph)
    config.set("run.seeds", (0, 1, 2))
    config.set("run.episodes", 12)
    config.set("network.hidden", (16,))
    config.set("run.tensorboard", False)
    for key, value in settings.items():
        config.set(key.replace("__", "."), value)
    return config


@pytest.mark.parametrize(
    "settings",
    [
        {},  # MLP agents, one network per agent
        {
            "network__kind": "gru",
            "network__shared": True,
            "learner__reward_scale": True,
            "exploration__kind": "boltzmann",
        },
    ],
    ids=["mlp", "gru-shared-scaled-boltzmann"],
)
def test_each_member_of_a_merged_population_is_its_separate_run(settings: dict) -> None:
    """After training, the members of run k hold exactly the state of run k trained alone:
    parameters, target networks, Adam's moments, replay memory, every random stream,
    reward statistics (in the checkpoint a run of run k would write)."""
    runs = [_run(None, **settings), _run("b", **settings), _run("c", **settings)]
    population = Trainer(merge.merged_config(runs))
    population.train()
    assert population.seeds == [0, 1, 2, 3, 4, 5, 6, 7, 8]
    assert population.stream_seeds == [0, 1, 2] * 3
    for k, config in enumerate(runs):
        alone = Trainer(config)
        alone.train()
        members = population.members_state([3 * k, 3 * k + 1, 3 * k + 2], config)
        assert differences(members, alone.state_dict()) == [], k
    # and the runs were long enough to move every member away from its initial state
    assert differences(population.members_state([3, 4, 5], runs[1]), Trainer(runs[1]).state_dict())


def test_only_runs_that_differ_in_their_graph_alone_are_merged() -> None:
    """The paper's presets group by world and budget; switch3-g's budget and
    switch4-i-frozen's freeze keep them apart."""
    configs = {i: e.config(tuple(range(10))) for i, e in EXPERIMENTS.items()}
    assert merge.groups(configs) == [
        ["rc-b", "rc-c"],
        ["rc_rm-c", "rc_rm-b"],
        ["drc_rm-vdn", "drc_rm-c"],
        ["rc_bc-vdn", "rc_bc-b"],
        ["switch2-vdn", "switch2-b", "switch2-c"],
        ["switch3-vdn", "switch3-e", "switch3-f"],
        ["switch3-g"],
        ["switch4-vdn", "switch4-i"],
        ["switch4-i-frozen"],
    ]
    with pytest.raises(
        ValueError, match=r"graph alone, with a mixer of \('vdn',\), train as one population$"
    ):
        merge.merged_config([configs["switch3-vdn"], configs["switch3-g"]])
    qmix = {k: _run(g, **{"mixer.name": "qmix"}) for k, g in (("q0", None), ("qb", "b"))}
    assert merge.groups({**qmix, "v0": _run(None), "vb": _run("b")}) == [
        ["v0", "vb"],
        ["q0"],
        ["qb"],
    ]
    # a run that already carries per-seed graphs, or per-seed streams, stays alone
    own_graphs, own_streams = _run(None), _run("b")
    own_graphs.set("reward.seed_graphs", {"1": "c"})
    own_streams.set("run.stream_seeds", {"2": 0})
    runs = {"g": own_graphs, "v0": _run(None), "s": own_streams, "vb": _run("b")}
    assert merge.groups(runs) == [["v0", "vb"], ["g"], ["s"]]


def test_members_of_seeds_given_as_a_list_never_collide() -> None:
    """``relnet reproduce --seeds 12,3,105``: run k's members are its seeds shifted by
    k times one more than the largest, in the seeds' order, so no two runs share one."""
    assert merge.member_seeds([12, 3, 105], 2) == [[12, 3, 105], [118, 109, 211]]
    population = merge.merged_config([_run(None, run__seeds=(0, 2)), _run("b", run__seeds=(0, 2))])
    assert population.run.seeds == (0, 2, 3, 5)
    validate(resolve_config(population))


def test_stream_seeds_must_name_members_and_seeds() -> None:
    config = _run(None)
    config.set("run.stream_seeds", {"7": 0})
    with pytest.raises(ConfigError, match=r"run\.stream_seeds names seeds not in run\.seeds: 7"):
        validate(config)
    config.set("run.stream_seeds", {"1": -2})
    with pytest.raises(ConfigError, match="every value must be a seed"):
        validate(config)
    # several named, as numbers in their order (9 before 10), then any other name
    config.set("run.stream_seeds", {"10": 0, "x": 0, "9": 1})
    with pytest.raises(ConfigError, match=r"not in run\.seeds: 9, 10, x$"):
        validate(config)


def test_a_member_that_fails_fails_its_own_run_alone(tmp_path: Path) -> None:
    """Run b's seed 1 (member 4) is poisoned: its split run names that seed as failed and
    has no final return for it; run a's summary knows of no failure."""
    runs = [_run(None), _run("b")]
    population = tmp_path / "population"
    run = open_or_resume(merge.merged_config(runs), population, "replace")
    net = run.trainer.learner.net
    net.views(net.flat_P)[2].view(6, 2, -1)[4].fill_(torch.nan)
    run.train()
    assert merge.split(population, runs, [tmp_path / "a", tmp_path / "b"]) == {}
    a, b = (json.loads((tmp_path / k / "summary.json").read_text()) for k in "ab")
    assert a["failed"] == {}
    assert b["failed"] == {"1": "non-finite loss at episode 1"}
    for summary, missing in ((a, [False] * 3), (b, [False, True, False])):
        assert [v is None for v in summary["final"]["red"]["per_seed"]] == missing
