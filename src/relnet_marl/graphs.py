"""Relational networks: who cares about whose reward, and by how much.

A graph has agents and directed edges ``i -> j`` with weight ``w_ij`` in [0, 1]
("i cares about j's outcome"; self-loops are usual). The team reward it defines is
``r_team = sum_i sum_j w_ij r_j``, so agent j's reward counts with weight
``c_j = sum_i w_ij`` (``RelationalGraph.weights()``).

Graphs come from a file (JSON or YAML: ``{"agents": [...], "edges": [[i, j, w], ...]}``)
or by name from ``GRAPHS``: the paper's presets ``a`` ... ``i`` below, plus any a plugin
registers (entry-point group ``relnet_marl.graphs``; the entry point names a callable
with no arguments that returns a ``RelationalGraph``).

The paper's figure of its graphs is lost; the presets' weights are ours, chosen so
that the exact optimum of the team reward on Switch is the behaviour the paper
reports (``tests/marl/test_graphs.py`` checks each with the exact solver).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from relnet_marl.registry import Registry

Edge = tuple[str, str, float]


class GraphError(ValueError):
    """A malformed graph, or one that does not fit the env; the message is for the user."""


@dataclass(frozen=True)
class RelationalGraph:
    """Agents and weighted directed edges ``(i, j, w_ij)``; validated on construction."""

    agents: tuple[str, ...]
    edges: tuple[Edge, ...]
    name: str = ""

    def __post_init__(self) -> None:
        label = f"graph {self.name!r}" if self.name else "graph"
        if not self.agents:
            raise GraphError(f"{label} has no agents")
        if len(set(self.agents)) != len(self.agents):
            raise GraphError(f"{label} lists an agent twice: {list(self.agents)}")
        seen: set[tuple[str, str]] = set()
        for edge in self.edges:
            src, dst, w = edge
            for agent in (src, dst):
                if agent not in self.agents:
                    raise GraphError(
                        f"{label}: edge {list(edge)} names agent {agent!r}, "
                        f"not one of {list(self.agents)}"
                    )
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not 0.0 <= w <= 1.0:
                raise GraphError(f"{label}: edge {src} -> {dst} has weight {w!r}, not in [0, 1]")
            if (src, dst) in seen:
                raise GraphError(f"{label}: edge {src} -> {dst} is given twice")
            seen.add((src, dst))

    def matrix(self) -> np.ndarray:
        """``W[i, j] = w_ij`` (float64, agents in ``self.agents`` order; 0 without an edge)."""
        index = {a: k for k, a in enumerate(self.agents)}
        w = np.zeros((len(self.agents), len(self.agents)))
        for src, dst, weight in self.edges:
            w[index[src], index[dst]] = weight
        return w

    def weights(self) -> np.ndarray:
        """Each agent's reward weight in the team reward, ``c_j = sum_i w_ij``."""
        return self.matrix().sum(axis=0)

    def for_agents(self, agents: Sequence[str]) -> RelationalGraph:
        """This graph with its agents in the env's order; they must be the env's agents."""
        if set(agents) != set(self.agents):
            label = self.name or "the graph"
            raise GraphError(
                f"{label} has agents {list(self.agents)} but the env has {list(agents)}"
            )
        return RelationalGraph(tuple(agents), self.edges, self.name)

    def to_dict(self) -> dict:
        """The file format (``load_graph`` reads it back)."""
        data = {"agents": list(self.agents), "edges": [list(e) for e in self.edges]}
        return data | ({"name": self.name} if self.name else {})

    @classmethod
    def from_dict(cls, data: object, name: str = "") -> RelationalGraph:
        """Parse the file format, with a readable error for anything malformed."""
        label = name or "graph"
        if not isinstance(data, dict) or not {"agents", "edges"} <= set(data):
            raise GraphError(f"{label}: expected a mapping with 'agents' and 'edges'")
        agents, edges = data["agents"], data["edges"]
        if not isinstance(agents, list) or not all(isinstance(a, str) for a in agents):
            raise GraphError(f"{label}: 'agents' must be a list of names")
        if not isinstance(edges, list):
            raise GraphError(f"{label}: 'edges' must be a list of [from, to, weight]")
        parsed = []
        for edge in edges:
            if not (isinstance(edge, list | tuple) and len(edge) == 3):
                raise GraphError(f"{label}: edge {edge!r} is not [from, to, weight]")
            parsed.append((str(edge[0]), str(edge[1]), edge[2]))
        return cls(tuple(agents), tuple(parsed), str(data.get("name", name)))


def self_loops(agents: Iterable[str], name: str = "") -> RelationalGraph:
    """Every agent cares about itself with weight 1: the relational network of VDN."""
    agents = tuple(agents)
    return RelationalGraph(agents, tuple((a, a, 1.0) for a in agents), name)


def graph_with_weights(agents: Sequence[str], c_A: Sequence[float], name: str) -> RelationalGraph:
    """A graph whose reward weights ``c_j`` are ``c_A`` (each between 0 and the number of
    agents, the most a column of edges of at most 1 can add up to): every agent's
    self-loop first, then edges from the others in the given order."""
    edges = []
    for j, target in enumerate(agents):
        if not 0.0 <= c_A[j] <= len(agents) + 1e-9:
            raise GraphError(
                f"{target}'s weight {c_A[j]:g} is not a relational graph's: each of its"
                f" {len(agents)} incoming edges is at most 1"
            )
        left = float(c_A[j])
        for source in [target, *(a for a in agents if a != target)]:
            w = round(min(1.0, left), 6)
            if w > 0:
                edges.append((source, target, w))
            left -= w
    return RelationalGraph(tuple(agents), tuple(edges), name)


def _with_loops(agents: Sequence[str], extra: Sequence[Edge], name: str, loop: dict | None = None):
    loop = loop or {}
    loops = tuple((a, a, loop.get(a, 1.0)) for a in agents)
    return RelationalGraph(tuple(agents), loops + tuple(extra), name)


_TWO, _THREE, _FOUR = ("red", "blue"), ("red", "blue", "green"), ("red", "blue", "green", "yellow")

PRESETS: dict[str, RelationalGraph] = {
    # 2 agents. (a) = VDN; (b) red cares about blue, c = (1, 2); (c) blue about red, c = (2, 1).
    "a": self_loops(_TWO, "a"),
    "b": _with_loops(_TWO, [("red", "blue", 1.0)], "b"),
    "c": _with_loops(_TWO, [("blue", "red", 1.0)], "c"),
    # 3 agents. (d) = VDN; (e) red most significant, c = (3, 1, 1);
    # (f) red and green prioritise blue, c = (1, 3, 1).
    "d": self_loops(_THREE, "d"),
    "e": _with_loops(_THREE, [("blue", "red", 1.0), ("green", "red", 1.0)], "e"),
    "f": _with_loops(_THREE, [("red", "blue", 1.0), ("green", "blue", 1.0)], "f"),
    # (g) crossing order green, blue, red: red defers to both others (its own
    # self-loop only 0.2) and blue to green, c = (0.2, 2, 3). The solver gives that
    # order for a red self-loop up to 0.2 (0.3 lets red go second); the largest one
    # is used, as red's incentive to cross last is this weight times its goal reward.
    "g": _with_loops(
        _THREE,
        [("red", "blue", 1.0), ("red", "green", 1.0), ("blue", "green", 1.0)],
        "g",
        loop={"red": 0.2},
    ),
    # 4 agents. (h) = VDN; (i) every agent gives importance to yellow, c = (1, 1, 1, 4).
    "h": self_loops(_FOUR, "h"),
    "i": _with_loops(
        _FOUR, [("red", "yellow", 1.0), ("blue", "yellow", 1.0), ("green", "yellow", 1.0)], "i"
    ),
}

GRAPHS: Registry[Callable[[], RelationalGraph]] = Registry("graph", "relnet_marl.graphs")
for _name, _graph in PRESETS.items():
    GRAPHS.register(_name, lambda g=_graph: g)


def load_graph(path: str | Path) -> RelationalGraph:
    """Read a graph file (``.json``, or ``.yaml``/``.yml``)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise GraphError(f"cannot read graph file {str(path)!r}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text) if path.suffix in (".yaml", ".yml") else json.loads(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        first = str(exc).splitlines()[0]
        raise GraphError(f"graph file {str(path)!r} is malformed: {first}") from None
    return RelationalGraph.from_dict(data, name=path.stem)


def resolve_graph(spec: str) -> RelationalGraph:
    """A registered graph name, or else the path of a graph file."""
    if spec in GRAPHS.names():
        graph = GRAPHS.get(spec)()
        if not isinstance(graph, RelationalGraph):
            raise GraphError(f"graph {spec!r} did not construct a RelationalGraph")
        return graph
    if Path(spec).suffix in (".json", ".yaml", ".yml") or Path(spec).exists():
        return load_graph(spec)
    raise GraphError(f"unknown graph {spec!r} (known: {', '.join(GRAPHS.names())}; or a file)")


def graph_for(spec: str | None, agents: Sequence[str]) -> RelationalGraph:
    """The graph a run's ``reward.graph`` names (a preset, a plugin or a file), over the
    env's agents; unset: self-loops on whatever agents the env has (plain VDN)."""
    graph = resolve_graph(spec) if spec else self_loops(agents, "self-loops")
    return graph.for_agents(agents)
