"""Runs that differ only in their graph, trained as one population and split back.

The paper's experiments come in groups that share a world, a budget, the seeds and every
setting but the relational graph (Switch-2's VDN, (b) and (c); the ResourceGrid pairs).
Trained as one population -- run k's seed s as member ``k * stride + s`` with run k's
graph (``reward.seed_graphs``), drawing seed s's random streams (``run.stream_seeds``) --
they share one batched computation, which trains more seed-episodes per second than
separate populations (docs/speed.md). A member's numbers do not depend on the others in
its population (every parameter, Adam moment, replay ring and stream is its own), so
``split`` writes each run's directory with the bytes a separate run of it writes: its
config, graph, metrics and summary, and a checkpoint of its members alone
(``Trainer.members_state``) that ``relnet eval`` and ``--resume`` read like any other; it
carries no cost (``RunLogger.cost``), which is the population's.
TensorBoard logs stay in the population's directory.
"""

from __future__ import annotations

import copy
import json
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from relnet_marl.config import TrainConfig
from relnet_marl.envs import make_vec_env, resolve_config
from relnet_marl.graphs import graph_for
from relnet_marl.run.directory import RunDir, write_atomic
from relnet_marl.run.session import load_trainer
from relnet_marl.run.summary import summarise
from relnet_marl.trainer import Trainer


def member_seeds(seeds: Sequence[int], n_runs: int) -> list[list[int]]:
    """Each run's member ids in one population: run k's are its seeds shifted by
    ``k * (max(seeds) + 1)``, so no two runs share one (and run 0's are its own)."""
    stride = max(seeds) + 1
    return [[k * stride + s for s in seeds] for k in range(n_runs)]


MIXERS = ("vdn",)
"""The mixers whose members are measured to train the same bits whatever population they
share (``tests/marl/test_merge.py``). QMIX's are not: in a population of 9 its mixer's
Adam moments differ from those of the same seeds' population of 3 in the last bits (its
batched products take other kernel paths), and Switch amplifies that."""


def _key(config: TrainConfig) -> str | None:
    """What runs merged into one population must share: everything but the graph (None
    for a run that is not merged: it holds per-seed graphs or streams already, or its
    mixer is not one of ``MIXERS``)."""
    resolved = resolve_config(config).to_dict()
    if resolved["reward"]["seed_graphs"] or resolved["run"]["stream_seeds"]:
        return None
    if resolved["mixer"]["name"] not in MIXERS:
        return None
    del resolved["reward"]["graph"]
    return json.dumps(resolved, sort_keys=True)


def groups(configs: Mapping[str, TrainConfig]) -> list[list[str]]:
    """The runs (by id, in the order given) in groups that can train as one population;
    a run that can merge with none is a group of one."""
    by_key: dict[str, list[str]] = {}
    alone = []
    for run_id, config in configs.items():
        key = _key(config)
        if key is None:
            alone.append([run_id])
        else:
            by_key.setdefault(key, []).append(run_id)
    return [*by_key.values(), *alone]


def _agents(config: TrainConfig) -> tuple[str, ...]:
    return tuple(make_vec_env(resolve_config(config).env, 1).agents)


def merged_config(configs: Sequence[TrainConfig]) -> TrainConfig:
    """One population of every run's seeds (``member_seeds``), each member with its run's
    graph and its seed's streams; the runs must share everything but the graph."""
    keys = {_key(c) for c in configs}
    if len(keys) != 1 or None in keys:
        raise ValueError(
            f"only runs that differ in their graph alone, with a mixer of {MIXERS}, train as"
            " one population"
        )
    base = copy.deepcopy(configs[0])
    agents = _agents(base)
    seeds = list(base.run.seeds)
    members = member_seeds(seeds, len(configs))
    base.run.seeds = tuple(m for run in members for m in run)
    base.run.stream_seeds = {
        str(m): s for run in members for m, s in zip(run, seeds, strict=True) if m != s
    }
    base.reward.seed_graphs = {}
    for config, run in zip(configs, members, strict=True):
        graph = graph_for(config.reward.graph, agents).to_dict()
        base.reward.seed_graphs |= {str(m): graph for m in run}
    return base


def split(
    population: Path, configs: Sequence[TrainConfig], run_dirs: Sequence[Path]
) -> dict[int, str]:
    """Write each run's directory (``run_dirs[k]`` for ``configs[k]``, replacing what it
    held) from the finished population ``merged_config(configs)`` trained in
    ``population``: the files a separate run writes, the summary last. Returns the error of
    each run it could not write (by index), so one bad directory does not cost the others."""
    trainer = load_trainer(population)
    merged = RunDir(population).read_summary()
    S = len(configs[0].run.seeds)
    errors = {}
    for k, (config, path) in enumerate(zip(configs, run_dirs, strict=True)):
        try:
            rows = list(range(k * S, (k + 1) * S))
            _write_member_run(population, trainer, merged, config, path, rows)
        except OSError as exc:
            errors[k] = f"{type(exc).__name__}: {exc}"
    return errors


def _write_member_run(
    population: Path,
    trainer: Trainer,
    merged: dict,
    config: TrainConfig,
    path: Path,
    rows: list[int],
) -> None:
    """One experiment's run directory from the population's members ``rows``."""
    resolved = resolve_config(config)
    graph = graph_for(resolved.reward.graph, trainer.agents)
    shutil.rmtree(path, ignore_errors=True)
    run = RunDir(path)
    run.start(resolved, graph)
    source, lengths = RunDir(population), []
    for i in rows:
        data = source.metrics_path(trainer.seeds[i]).read_bytes()
        write_atomic(run.metrics_path(trainer.stream_seeds[i]), data)
        lengths.append(len(data))
    state = trainer.members_state(rows, config)
    run.write_checkpoint({**state, "metrics_bytes": lengths})
    final = merged["final"]
    per_seed = [[final[a]["per_seed"][i] for a in trainer.agents] for i in rows]
    test_SA = np.array(per_seed, dtype=float)  # a failed seed's None: NaN, as summarise expects
    failed = {int(seed): why for seed, why in state["failed"].items()}  # keyed as run.seeds
    summary = summarise(resolved, graph, merged["episodes"], test_SA, state["env_steps"], failed)
    run.write_summary({**summary, "numerics": merged["numerics"]})
