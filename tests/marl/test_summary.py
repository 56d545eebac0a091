"""``summary.json``'s schema, key by key (``relnet_marl.run.summary``): what ``relnet
report``, ``relnet eval``, ``relnet reproduce --check`` and a user's own scripts read.
The split-run tests compare a merged summary with one process's, so a key renamed in
both would pass them; this pins the schema itself."""

from __future__ import annotations

import numpy as np

from relnet_marl import numerics
from relnet_marl.config import TrainConfig
from relnet_marl.envs import resolve_config
from relnet_marl.graphs import RelationalGraph, graph_for
from relnet_marl.run.summary import merge, summarise

AGENTS = ("red", "blue")


def _config(seeds: tuple[int, ...]):
    config = TrainConfig()
    config.set("run.seeds", seeds)
    config.set("run.numerics", "portable")
    return resolve_config(config)


def test_a_summary_holds_every_key_in_the_schema_with_its_value() -> None:
    config = _config((3, 11, 5))
    graph = graph_for("b", AGENTS)
    own = RelationalGraph.from_dict(
        {"agents": list(AGENTS), "edges": [["red", "blue", 0.25]]}, "own"
    ).for_agents(AGENTS)
    test_SA = np.array([[1 / 3, 4.4], [9.0, 9.0], [2 / 3, 4.0]])
    summary = summarise(
        config, graph, 6000, test_SA, [70, 12, 301], {11: "non-finite loss at episode 4"}, {5: own}
    )
    mean_red, mean_blue = (1 / 3 + 2 / 3) / 2, (4.4 + 4.0) / 2
    assert list(summary) == [
        "env",
        "env_kwargs",
        "n_agents",
        "graph",
        "weights",
        "seed_weights",
        "mixer",
        "aggregator",
        "seeds",
        "episodes",
        "env_steps",
        "test_episodes",
        "final",
        "failed",
        "numerics",
    ]
    assert summary["env"] == "switch"
    assert summary["env_kwargs"] == config.env.kwargs
    assert summary["n_agents"] == 2
    assert summary["graph"] == "b"
    assert summary["weights"] == dict(zip(AGENTS, graph.weights().tolist(), strict=True))
    assert summary["seed_weights"] == {"5": dict(zip(AGENTS, own.weights().tolist(), strict=True))}
    assert (summary["mixer"], summary["aggregator"]) == ("vdn", "relational")
    assert (summary["seeds"], summary["episodes"]) == ([3, 11, 5], 6000)
    assert summary["env_steps"] == [70, 12, 301]  # in seed order, a failed seed's too
    assert summary["test_episodes"] == config.run.test_episodes
    assert summary["final"]["red"]["per_seed"] == [0.333333, None, 0.666667]  # 6 digits
    assert summary["final"]["blue"]["per_seed"] == [4.4, None, 4.0]
    assert summary["final"]["red"]["mean"] == round(mean_red, 6)
    assert summary["final"]["blue"]["mean"] == round(mean_blue, 6)
    assert summary["final"]["blue"]["ci95"] > 0
    assert summary["failed"] == {"11": "non-finite loss at episode 4"}
    assert summary["numerics"] == numerics.record("portable")
    assert summary["numerics"]["mode"] == "portable"


def test_a_population_without_own_graphs_lists_no_seed_weights() -> None:
    summary = summarise(_config((0,)), graph_for("b", AGENTS), 10, np.ones((1, 2)), [5], {})
    assert "seed_weights" not in summary


def test_every_seed_failed_gives_no_mean_and_no_interval() -> None:
    config = _config((0, 1))
    failed = {1: "non-finite loss at episode 2", 0: "non-finite loss at episode 3"}
    summary = summarise(config, graph_for("b", AGENTS), 10, np.zeros((2, 2)), [1, 2], failed)
    assert summary["final"]["red"] == {"mean": None, "ci95": None, "per_seed": [None, None]}
    assert list(summary["failed"]) == ["0", "1"]
    parts = [
        summarise(_config((s,)), graph_for("b", AGENTS), 10, np.zeros((1, 2)), [9 - s], {s: "x"})
        for s in (0, 1)
    ]
    assert merge(parts)["final"]["blue"] == {"mean": None, "ci95": None, "per_seed": [None, None]}
    assert merge(parts)["env_steps"] == [9, 8]  # each part's, in the parts' order


def test_a_seed_whose_step_count_is_unknown_says_so() -> None:
    """A run resumed from a checkpoint of before 2026-12-23 does not know its seeds' steps:
    None, beside the counted ones."""
    config = _config((3, 11))
    test_SA = np.array([[1.0, 2.0], [3.0, 4.0]])
    summary = summarise(config, graph_for("b", AGENTS), 10, test_SA, [None, 12], {})
    assert summary["env_steps"] == [None, 12]
