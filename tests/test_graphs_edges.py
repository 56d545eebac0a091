"""Relational graphs at their edges: every refusal in full (a graph's message is all a user
sees), the weights at the ends of [0, 1], names that survive reordering and the file
format, and graph files found by suffix even when they are missing."""

from __future__ import annotations

import json
import re

import pytest

from relnet_marl import graphs as graphs_module
from relnet_marl.graphs import (
    GRAPHS,
    PRESETS,
    GraphError,
    RelationalGraph,
    load_graph,
    resolve_graph,
    self_loops,
)
from relnet_marl.registry import Registry


def _refused(message: str):
    return pytest.raises(GraphError, match=f"^{re.escape(message)}$")


@pytest.mark.parametrize(
    ("agents", "edges", "name", "message"),
    [
        ((), (), "", "graph has no agents"),
        ((), (), "z", "graph 'z' has no agents"),
        (
            ("red", "blue"),
            (("red", "blue", True),),
            "",
            "graph: edge red -> blue has weight True, not in [0, 1]",
        ),
        (
            ("red",),
            (("red", "red", "1"),),
            "",
            "graph: edge red -> red has weight '1', not in [0, 1]",
        ),
        (
            ("red",),
            (("red", "red", 1.5),),
            "q",
            "graph 'q': edge red -> red has weight 1.5, not in [0, 1]",
        ),
        (
            ("red",),
            (("red", "red", -0.1),),
            "",
            "graph: edge red -> red has weight -0.1, not in [0, 1]",
        ),
    ],
)
def test_a_bad_graph_is_refused_in_full(agents, edges, name, message) -> None:
    with _refused(message):
        RelationalGraph(agents, edges, name)


def test_weights_may_be_zero_or_one_as_int_or_float() -> None:
    graph = RelationalGraph(
        ("red", "blue"), (("red", "red", 0), ("red", "blue", 0.0), ("blue", "blue", 1))
    )
    assert graph.weights().tolist() == [0.0, 1.0]


@pytest.mark.parametrize(
    ("data", "name", "message"),
    [
        ({"agents": "red", "edges": []}, "", "graph: 'agents' must be a list of names"),
        (
            {"agents": ["red"], "edges": {}},
            "mine",
            "mine: 'edges' must be a list of [from, to, weight]",
        ),
        ({"agents": ["red"]}, "", "graph: expected a mapping with 'agents' and 'edges'"),
        (
            {"agents": ["red"], "edges": [["red", "red"]]},
            "",
            "graph: edge ['red', 'red'] is not [from, to, weight]",
        ),
    ],
)
def test_a_malformed_file_format_is_refused_in_full(data, name, message) -> None:
    with _refused(message):
        RelationalGraph.from_dict(data, name=name)


def test_names_survive_reordering_self_loops_and_the_file_format(tmp_path) -> None:
    reordered = PRESETS["b"].for_agents(["blue", "red"])
    assert reordered.name == "b"
    assert reordered.weights().tolist() == [2.0, 1.0]
    assert self_loops(["x", "y"], "vdn").name == "vdn"
    assert self_loops(["x", "y"]).name == ""
    unnamed = RelationalGraph(("red",), (("red", "red", 1.0),))
    assert "name" not in unnamed.to_dict()
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(PRESETS["g"].to_dict()))
    assert load_graph(path) == PRESETS["g"]


def test_the_wrong_agents_name_the_graph_or_say_the_graph() -> None:
    with _refused("b has agents ['red', 'blue'] but the env has ['red']"):
        PRESETS["b"].for_agents(["red"])
    with _refused("the graph has agents ['red'] but the env has ['blue']"):
        RelationalGraph(("red",), ()).for_agents(["blue"])


def test_a_yml_file_is_read_as_yaml(tmp_path) -> None:
    path = tmp_path / "care.yml"
    path.write_text("agents: [red, blue]\nedges:\n  - [red, blue, 0.5]\n")  # not JSON
    graph = resolve_graph(str(path))
    assert graph == RelationalGraph(("red", "blue"), (("red", "blue", 0.5),), "care")


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".yml"])
def test_a_missing_graph_file_is_named_with_the_reason(tmp_path, suffix) -> None:
    path = str(tmp_path / f"missing{suffix}")
    with _refused(f"cannot read graph file {path!r}: No such file or directory"):
        resolve_graph(path)


@pytest.mark.parametrize(
    ("suffix", "text", "first_line"),
    [
        (
            ".json",
            "{",
            "Expecting property name enclosed in double quotes: line 1 column 2 (char 1)",
        ),
        (".yml", "agents: [red\n", "while parsing a flow sequence"),
    ],
)
def test_a_malformed_graph_file_is_named_with_its_first_error_line(
    tmp_path, suffix, text, first_line
) -> None:
    path = tmp_path / f"bad{suffix}"
    path.write_text(text)
    with _refused(f"graph file {str(path)!r} is malformed: {first_line}"):
        load_graph(path)


def test_an_unknown_graph_lists_the_known_ones() -> None:
    known = ", ".join(GRAPHS.names())
    with _refused(f"unknown graph 'nope' (known: {known}; or a file)"):
        resolve_graph("nope")


def test_a_plugin_that_returns_no_graph_is_named(monkeypatch) -> None:
    registry: Registry = Registry("graph", "relnet_marl.graphs.none")
    registry.register("broken", lambda: {"agents": ["red"]})
    monkeypatch.setattr(graphs_module, "GRAPHS", registry)
    with _refused("graph 'broken' did not construct a RelationalGraph"):
        resolve_graph("broken")
