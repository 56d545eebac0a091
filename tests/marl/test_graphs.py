"""Relational graphs: presets, files, validation, and the optima the presets imply.

Relational graphs at their edges: every refusal in full (a graph's message is all a user
sees), the weights at the ends of [0, 1], names that survive reordering and the file
format, and graph files found by suffix even when they are missing."""

from __future__ import annotations

import json
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from relnet_envs.solver import solve
from relnet_envs.switch import SwitchConfig, SwitchCore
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
from tests.conftest import built_or_one_line_error


@pytest.mark.parametrize(
    ("name", "weights"),
    [
        ("a", [1, 1]),
        ("b", [1, 2]),
        ("c", [2, 1]),
        ("d", [1, 1, 1]),
        ("e", [3, 1, 1]),
        ("f", [1, 3, 1]),
        ("g", [0.2, 2, 3]),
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


_NAMES = st.sampled_from(["red", "blue", "green", "", "red "])
_SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-2, 3), st.floats(allow_nan=True), st.text(max_size=3)
)
_JSON = st.recursive(_SCALARS | _NAMES, lambda c: st.lists(c, max_size=4), max_leaves=12)
_EDGE = st.one_of(
    st.tuples(_NAMES, _NAMES, st.one_of(st.floats(-0.5, 1.5), _SCALARS)).map(list),
    st.lists(_JSON, max_size=4),
    _SCALARS,
)
_DOCS = st.one_of(
    st.fixed_dictionaries(
        {"agents": st.one_of(st.lists(_NAMES, max_size=4), _JSON), "edges": st.lists(_EDGE)},
        optional={"name": st.one_of(st.text(max_size=4), _SCALARS)},
    ),
    st.dictionaries(st.sampled_from(["agents", "edges", "x"]), _JSON, max_size=3),
    _JSON,
)


def _check(parse) -> None:
    """A graph that round-trips with weights in [0, 1], or one GraphError line."""
    graph = built_or_one_line_error(parse, GraphError)
    if graph is None:
        return
    w = graph.matrix()
    assert ((w >= 0) & (w <= 1)).all()
    assert RelationalGraph.from_dict(graph.to_dict()) == graph


@settings(max_examples=300, deadline=None)
@given(doc=_DOCS)
def test_graph_parser_fuzz(doc) -> None:
    _check(lambda: RelationalGraph.from_dict(doc))


@settings(max_examples=200, deadline=None)
@given(
    text=st.one_of(
        st.text(max_size=60),
        _DOCS.map(lambda d: json.dumps(d, default=str)),
        st.text(alphabet="{}[]:,-'\"ab01. \n", max_size=40),
    ),
    suffix=st.sampled_from([".json", ".yaml"]),
)
def test_graph_file_fuzz(text: str, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"g{suffix}"
        path.write_text(text)
        _check(lambda: load_graph(path))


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


def test_a_file_without_a_suffix_is_read_as_a_graph_file(tmp_path) -> None:
    """Not a registered name, and a file: a graph file, whatever its name."""
    path = tmp_path / "care"
    path.write_text('{"agents": ["red", "blue"], "edges": [["red", "blue", 0.5]]}')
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
