"""``summary.json``'s schema: what a finished run reports, and one for a split population.

``final[agent]`` holds the greedy test return's mean and 95% half-width over the seeds
that did not fail, and every seed's value (None for a failed seed), in the config's
seed order; ``failed`` names the failed seeds, with why, in seed order. ``env_steps``
is every seed's number of training steps (test episodes not counted; None for a run
resumed from a checkpoint older than the count), the budget's unit of EPyMARL's tables.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from relnet_marl import numerics
from relnet_marl.config import ResolvedConfig
from relnet_marl.graphs import RelationalGraph
from relnet_marl.stats import mean_ci95


def final_stats(per_seed_SA: Sequence[Sequence[float | None]], agents: Sequence[str]) -> dict:
    """Per agent: the mean and 95% CI of the seeds that did not fail (None: every one
    failed) and every seed's value (None for a failed seed)."""
    final = {}
    for i, agent in enumerate(agents):
        per_seed = [None if row[i] is None else round(float(row[i]), 6) for row in per_seed_SA]
        kept = [v for v in per_seed if v is not None]
        mean, half = (round(v, 6) for v in mean_ci95(kept)) if kept else (None, None)
        final[agent] = {"mean": mean, "ci95": half, "per_seed": per_seed}
    return final


def _failed(failed: Mapping[int | str, str]) -> dict[str, str]:
    return {str(seed): why for seed, why in sorted(failed.items(), key=lambda kv: int(kv[0]))}


def summarise(
    config: ResolvedConfig,
    graph: RelationalGraph,
    episodes: int,
    test_SA: np.ndarray,
    env_steps_S: Sequence[int | None],
    failed: Mapping[int, str],
    seed_graphs: Mapping[int, RelationalGraph] | None = None,
) -> dict[str, Any]:
    """The summary of a population (``config.run.seeds``) from its final greedy test
    returns ``(S, A)`` over the graph's agents, after ``episodes`` episodes of
    ``env_steps_S`` training steps per seed; seeds with graphs of their own
    (``seed_graphs``) have their weights listed."""
    agents, seeds = graph.agents, list(config.run.seeds)
    assert test_SA.shape == (len(seeds), len(agents)), test_SA.shape
    assert len(env_steps_S) == len(seeds), (len(env_steps_S), len(seeds))
    rows = [[None] * len(agents) if seed in failed else test_SA[s] for s, seed in enumerate(seeds)]
    own = {"seed_weights": _seed_weights(seed_graphs, seeds, agents)} if seed_graphs else {}
    return {
        "env": config.env.name,
        "env_kwargs": config.env.kwargs,
        "n_agents": len(agents),
        "graph": graph.name,
        "weights": dict(zip(agents, graph.weights().tolist(), strict=True)),
        **own,
        "mixer": config.mixer.name,
        "aggregator": config.reward.aggregator,
        "seeds": seeds,
        "episodes": episodes,
        "env_steps": [None if n is None else int(n) for n in env_steps_S],
        "test_episodes": config.run.test_episodes,
        "final": final_stats(rows, agents),
        "failed": _failed(failed),
        "numerics": numerics.record(config.run.numerics),
    }


def _seed_weights(
    seed_graphs: Mapping[int, RelationalGraph], seeds: Sequence[int], agents: Sequence[str]
) -> dict[str, dict[str, float]]:
    """Each seed's reward weights ``c``, for the seeds (in order) that have a graph."""
    return {
        str(seed): dict(zip(agents, seed_graphs[seed].weights().tolist(), strict=True))
        for seed in seeds
        if seed in seed_graphs
    }


def merge(summaries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One summary for the whole population from its groups' (in seed order): byte for
    byte what one process training every seed writes."""
    own = {k: v for s in summaries for k, v in s.get("seed_weights", {}).items()}
    merged: dict[str, Any] = {}
    for key, value in summaries[0].items():
        if key != "seed_weights":
            merged[key] = value
        if key == "weights" and own:  # where one process puts it
            merged["seed_weights"] = own
    merged["seeds"] = [seed for s in summaries for seed in s["seeds"]]
    merged["env_steps"] = [n for s in summaries for n in s["env_steps"]]
    merged["failed"] = _failed({k: v for s in summaries for k, v in s["failed"].items()})
    agents = list(summaries[0]["final"])
    columns = [[v for s in summaries for v in s["final"][a]["per_seed"]] for a in agents]
    merged["final"] = final_stats(list(zip(*columns, strict=True)), agents)
    return merged
