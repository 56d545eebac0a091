"""Relational graphs: presets, files, validation, and the optima the presets imply."""

from __future__ import annotations

import json

import numpy as np
import pytest

from relnet_envs.solver import solve
from relnet_envs.switch import SwitchConfig, SwitchCore
from relnet_marl.graphs import (
    GRAPHS,
    PRESETS,
    GraphError,
    RelationalGraph,
    load_graph,
    resolve_graph,
    self_loops,
)


@pytest.mark.parametrize(
    ("name", "weights"),
    [
        ("a", [1, 1]),
        ("b", [1, 2]),
        ("c", [2, 1]),
        ("d", [1, 1, 1]),
        ("e", [3, 1, 1]),
        ("f", [1, 3, 1]),
        ("g", [0.1, 2, 3]),
        ("h", [1, 1, 1, 1]),
        ("i", [1, 1, 1, 4]),
    ],
)
def test_preset_weights_are_column_sums(name: str, weights: list[float]) -> None:
    graph = resolve_graph(name)
    np.testing.assert_allclose(graph.weights(), weights)
    np.testing.assert_allclose(graph.weights(), graph.matrix().sum(axis=0))
    assert all(0.0 <= w <= 1.0 for _, _, w in graph.edges)


# The behaviour the paper reports for each preset, as exact Switch optima (paper.md).
SWITCH_OPTIMA = {
    "a": (4.4, 3.9),
    "b": (3.8, 4.4),
    "c": (4.4, 3.9),
    "d": (4.4, 3.7, 4.3),
    "e": (4.4, 3.7, 4.3),
    "f": (3.7, 4.4, 3.9),
    "g": (3.2, 3.8, 4.4),
}


@pytest.mark.parametrize(("name", "optimum"), SWITCH_OPTIMA.items())
def test_preset_implies_the_papers_switch_behaviour(name: str, optimum: tuple) -> None:
    graph = PRESETS[name]
    core = SwitchCore(SwitchConfig(n_agents=len(graph.agents)))
    solution = solve(core, graph.for_agents(core.agents).weights())
    assert len(solution.outcomes) == 1, solution.outcomes
    got = [solution.outcomes[0][a] for a in core.agents]
    np.testing.assert_allclose(got, optimum, atol=1e-6)


def test_vdn_graphs_are_self_loops() -> None:
    for name in ("a", "d", "h"):
        graph = PRESETS[name]
        np.testing.assert_array_equal(graph.matrix(), np.eye(len(graph.agents)))
    assert self_loops(["x", "y"]).edges == (("x", "x", 1.0), ("y", "y", 1.0))


def test_json_and_yaml_files_load_the_same_graph(tmp_path) -> None:
    data = {"agents": ["red", "blue"], "edges": [["red", "red", 1.0], ["red", "blue", 0.5]]}
    (tmp_path / "g.json").write_text(json.dumps(data))
    (tmp_path / "g.yaml").write_text(
        "agents: [red, blue]\nedges:\n  - [red, red, 1.0]\n  - [red, blue, 0.5]\n"
    )
    for path in (tmp_path / "g.json", tmp_path / "g.yaml"):
        graph = resolve_graph(str(path))
        np.testing.assert_allclose(graph.weights(), [1.0, 0.5])
        assert graph.name == "g"
    assert RelationalGraph.from_dict(load_graph(tmp_path / "g.json").to_dict()).edges == (
        ("red", "red", 1.0),
        ("red", "blue", 0.5),
    )


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"agents": ["red"], "edges": [["red", "red", 1.5]]}, "not in [0, 1]"),
        ({"agents": ["red"], "edges": [["red", "red", -0.1]]}, "not in [0, 1]"),
        ({"agents": ["red"], "edges": [["red", "blue", 1.0]]}, "'blue'"),
        ({"agents": ["red"], "edges": [["red", "red"]]}, "not [from, to, weight]"),
        ({"agents": ["red", "red"], "edges": []}, "twice"),
        ({"agents": ["red"], "edges": [["red", "red", 1], ["red", "red", 1]]}, "given twice"),
        ({"edges": []}, "'agents' and 'edges'"),
        ([1, 2], "'agents' and 'edges'"),
    ],
)
def test_bad_graphs_are_rejected_with_a_reason(data: object, message: str) -> None:
    with pytest.raises(GraphError, match=message.replace("[", r"\[").replace("]", r"\]")):
        RelationalGraph.from_dict(data)


def test_unreadable_malformed_and_unknown(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(GraphError, match="malformed"):
        resolve_graph(str(bad))
    with pytest.raises(GraphError, match="cannot read"):
        resolve_graph(str(tmp_path / "missing.yaml"))
    with pytest.raises(GraphError, match="unknown graph 'zz'"):
        resolve_graph("zz")


def test_for_agents_reorders_and_checks_the_env() -> None:
    graph = RelationalGraph(("blue", "red"), (("blue", "red", 1.0), ("red", "red", 1.0)))
    ordered = graph.for_agents(("red", "blue"))
    np.testing.assert_allclose(ordered.weights(), [2.0, 0.0])
    with pytest.raises(GraphError, match="env has"):
        PRESETS["b"].for_agents(("red", "blue", "green"))


def test_registry_holds_the_presets() -> None:
    assert set("abcdefghi") <= set(GRAPHS.names())
    assert GRAPHS.get("b")() is PRESETS["b"]
