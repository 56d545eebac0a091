"""``relnet design``: the reward weights that make a wanted outcome the team's optimum.

A relational graph steers a team only through its reward weights ``c`` (the team reward
is ``sum_j c_j r_j``). For a fixed joint policy the team value is linear in ``c``: it is
``c . D``, with ``D`` the policy's discounted per-agent returns. So the weights under
which a wanted policy beats a set of alternatives form a convex cone, and the point of
that cone farthest from its boundaries (its Chebyshev centre, a linear programme) is
the most robust choice: the weights a learner's small errors are least likely to push
across a boundary.

The alternatives are not known in advance. They come from the exact solver, by
constraint generation: solve at a grid of weights to collect optimal policies, put the
wanted ones against the others in the programme, then ask the solver at its centre and
at points around it (at 0.9 of the radius) whether anything unwanted is optimal there.
Anything found is added and the programme solved again, until the solver agrees
everywhere it is asked. Weights live on the simplex ``c >= 0, sum c = A`` (VDN is all
ones); distances are measured in that plane.

A want is a list of conditions on the outcome the solver reports (each agent's
undiscounted return): ``red=4.4``, ``blue>0``, ``green>=3.5``, and an order (the agents'
returns strictly descending: on Switch, the order of arrival).

Ranked (``ranked=True``, ``relnet design --ranked``): the weights are also kept in the
want's order, an agent wanted to get more weighted more, as far from a tie as from the
region's boundaries (the tie planes ``c_i = c_j`` join the programme). Why: a VDN team
tends to learn its agents' priorities in the order of their weights, whatever the optimum
says (read from the trained seeds of Switch-4's designs: the README, "The graph for a
behaviour").
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from relnet_envs.solver import JointModel, solve
from relnet_marl.graphs import RelationalGraph, graph_with_weights
from relnet_marl.run.directory import json_bytes, write_atomic
from relnet_marl.stats import OUTCOME_TOL

if TYPE_CHECKING:
    from relnet_marl.best_response import Trap

TOL = OUTCOME_TOL
"""Returns within this of a wanted value count as equal."""

_OPS: dict[str, Callable[[float, float], bool]] = {
    ">=": lambda a, b: a >= b - TOL,
    "<=": lambda a, b: a <= b + TOL,
    "=": lambda a, b: abs(a - b) <= TOL,
    ">": lambda a, b: a > b + TOL,
    "<": lambda a, b: a < b - TOL,
}
_CONDITION = re.compile(r"^\s*([A-Za-z_][\w-]*)\s*(>=|<=|=|>|<)\s*(-?[0-9.eE+-]+)\s*$")


GRID_STEPS = {2: 40, 3: 16, 4: 6}
"""Grid steps per simplex edge where the search starts, by number of agents."""
FINEST = {2: 640, 3: 64, 4: 24}
"""The finest grid searched for a first wanted policy before ``design`` gives up."""


class DesignError(ValueError):
    """A want that cannot be read, or that no weights make the optimum; one line for the user."""


@dataclass(frozen=True)
class Condition:
    agent: str
    op: str
    value: float

    def holds(self, outcome: Mapping[str, float]) -> bool:
        return _OPS[self.op](outcome[self.agent], self.value)

    def violation(self, outcome: Mapping[str, float]) -> float:
        """How far the outcome is from meeting this condition (0: it meets it)."""
        gap = outcome[self.agent] - self.value
        return 0.0 if self.holds(outcome) else abs(gap)

    def __str__(self) -> str:
        return f"{self.agent}{self.op}{self.value:g}"


@dataclass(frozen=True)
class Want:
    """Conditions on the solver's outcome: returns, and an order of the agents' returns."""

    conditions: tuple[Condition, ...] = ()
    order: tuple[str, ...] = ()
    """These agents' returns strictly descending, first to last (Switch: arrival order)."""

    def holds(self, outcome: Mapping[str, float]) -> bool:
        return self.violation(outcome) == 0.0

    def violation(self, outcome: Mapping[str, float]) -> float:
        """The summed shortfall over every condition and every adjacent pair of the order."""
        total = sum(c.violation(outcome) for c in self.conditions)
        for first, then in itertools.pairwise(self.order):
            if not outcome[first] > outcome[then] + TOL:
                total += outcome[then] - outcome[first] + 0.1
        return total

    def ranking(self, agents: Sequence[str]) -> tuple[tuple[int, int], ...]:
        """Pairs ``(i, j)`` of agent indices the want puts ``i`` above ``j``: adjacent in
        its order, else every pair of adjacent groups of its exact returns (``=``),
        descending (agents wanted at the same return are not ranked)."""
        index = {a: k for k, a in enumerate(agents)}
        if self.order:
            groups = [[a] for a in self.order]
        else:
            exact = {c.agent: c.value for c in self.conditions if c.op == "="}
            groups = []
            for a in sorted(exact, key=lambda a: -exact[a]):
                if groups and exact[groups[-1][0]] - exact[a] <= TOL:
                    groups[-1].append(a)
                else:
                    groups.append([a])
        return tuple(
            (index[hi], index[lo])
            for above, below in itertools.pairwise(groups)
            for hi in above
            for lo in below
        )

    def __str__(self) -> str:
        parts = [str(c) for c in self.conditions]
        if self.order:
            parts.append("order " + " > ".join(self.order))
        return ", ".join(parts)


def parse_want(conditions: Sequence[str], order: str | None, agents: Sequence[str]) -> Want:
    """``--want`` items (``AGENT OP VALUE``, OP one of = >= <= > <) and ``--order A,B,C``."""
    parsed = []
    for text in conditions:
        for item in filter(None, (t.strip() for t in text.split(","))):
            match = _CONDITION.match(item)
            if match is None:
                raise DesignError(f"--want {item!r}: expected AGENT=VALUE, AGENT>VALUE, ...")
            agent, op, value = match.groups()
            try:
                number = float(value)
            except ValueError:
                raise DesignError(f"--want {item!r}: {value!r} is not a number") from None
            parsed.append(Condition(agent, op, number))
    ordered = tuple(a.strip() for a in order.split(",")) if order else ()
    if order is not None and len(ordered) < 2:
        raise DesignError(f"--order {order!r}: name at least two agents, first to last")
    if len(set(ordered)) != len(ordered):
        raise DesignError(f"--order {order!r} names an agent twice")
    for agent in [c.agent for c in parsed] + list(ordered):
        if agent not in agents:
            raise DesignError(f"no agent {agent!r} in this world (agents: {', '.join(agents)})")
    if not parsed and not ordered:
        raise DesignError("say what is wanted: --want AGENT=VALUE ... and/or --order A,B,...")
    return Want(tuple(parsed), ordered)


def exactly(outcome: Mapping[str, float]) -> Want:
    """The want "this outcome, every agent's return exactly"."""
    return Want(tuple(Condition(a, "=", v) for a, v in outcome.items()))


@dataclass
class Policies:
    """Every optimal policy the solver has reported, by its discounted returns."""

    agents: tuple[str, ...]
    want: Want
    ranked: bool = False
    """Keep the weights in the want's ranking (``Want.ranking``): its tie planes count as
    boundaries, in ``radius`` and in ``design``'s programme."""
    found: dict[tuple[float, ...], tuple[tuple[float, ...], np.ndarray]] = field(
        default_factory=dict
    )
    """Discounted returns -> (undiscounted outcome, weights where the solver found it)."""
    solves: int = 0

    def add(self, model: JointModel, c_A: np.ndarray, gamma: float) -> list[dict[str, float]]:
        """Solve at ``c_A``; record its optimal policies; return its outcomes."""
        solution = solve(model, c_A.tolist(), gamma=gamma, discounted=True)
        self.solves += 1
        for outcome, discounted in solution.discounted:
            self.found.setdefault(discounted, (outcome, c_A))
        return solution.outcomes

    def outcome(self, discounted: tuple[float, ...]) -> dict[str, float]:
        return dict(zip(self.agents, self.found[discounted][0], strict=True))

    def split(self) -> tuple[np.ndarray, np.ndarray]:
        """The discounted return vectors ``(K, A)`` of the wanted and of the other
        policies, the dominated ones left out."""
        wanted = [self.want.holds(self.outcome(d)) for d in self.found]
        found_KA = np.array(list(self.found)).reshape(len(wanted), len(self.agents))
        mask_K = np.array(wanted, dtype=bool)
        return undominated(found_KA[mask_K]), undominated(found_KA[~mask_K])

    def boundary_distance(self, c_A: np.ndarray) -> float:
        """How far ``c_A`` is, in the plane ``sum c = A``, from the nearest weights where
        an unwanted policy found so far becomes optimal (negative: one is, at ``c_A``)."""
        good, bad = self.split()
        best = -math.inf
        for good_A in good:
            n_KA = good_A - bad
            plane_K = np.linalg.norm(n_KA - n_KA.mean(1, keepdims=True), axis=1)
            value_K = n_KA @ c_A
            if (value_K[plane_K < 1e-12] <= 1e-9).any():
                continue
            moving = plane_K >= 1e-12
            best = max(best, float(np.min(value_K[moving] / plane_K[moving], initial=math.inf)))
        return best

    @property
    def ranks(self) -> tuple[tuple[int, int], ...]:
        """The pairs ``(i, j)`` whose weights must keep ``c_i > c_j`` (none unless ranked)."""
        return self.want.ranking(self.agents) if self.ranked else ()

    def radius(self, c_A: np.ndarray) -> float:
        """The largest ball around ``c_A`` (in the plane) inside both the simplex and the
        weights where a wanted policy stays optimal (ranked: and the want's ranking
        holds): what ``design`` maximises. A face ``c_j = 0`` counts: there agent j's
        reward no longer counts, and ties abound."""
        face = math.sqrt(1.0 - 1.0 / c_A.size)
        ties = [(c_A[i] - c_A[j]) / math.sqrt(2.0) for i, j in self.ranks]
        return min(self.boundary_distance(c_A), float(c_A.min()) / face, *ties)

    def value_margin(self, c_A: np.ndarray) -> float:
        """The best wanted policy's team value at ``c_A`` minus the best unwanted one's."""
        good, bad = self.split()
        if not len(good) or not len(bad):
            return math.nan
        return float((good @ c_A).max() - (bad @ c_A).max())


def simplex_grid(n_agents: int, steps: int) -> list[np.ndarray]:
    """Weights ``c > 0`` with ``sum c = n_agents`` on a regular grid of ``steps`` per edge,
    the faces left out (an agent whose reward counts for nothing ties everything it does)."""
    points = []
    for combo in itertools.product(range(1, steps), repeat=n_agents - 1):
        if sum(combo) < steps:
            parts = (*combo, steps - sum(combo))
            points.append(np.array(parts, dtype=float) * n_agents / steps)
    return points


def undominated(vectors_KA: np.ndarray) -> np.ndarray:
    """The rows no other row is at least as large as in every entry (and larger in one).

    For weights ``c >= 0`` a dominated policy never has the larger team value, so among
    the wanted ones it adds no region, and among the others it draws no boundary.
    """
    keep = np.ones(len(vectors_KA), dtype=bool)
    for k, v_A in enumerate(vectors_KA):
        if keep[k]:
            ge_K = (vectors_KA >= v_A - 1e-12).all(1) & (vectors_KA > v_A + 1e-12).any(1)
            keep[k] = not ge_K.any()
    return vectors_KA[keep]


def _chebyshev(
    good_A: np.ndarray, bad_KA: np.ndarray, ranks: Sequence[tuple[int, int]] = ()
) -> tuple[np.ndarray, float]:
    """The centre and radius of the largest ball (in the plane ``sum c = A``) inside the
    simplex where ``good`` beats every ``bad`` policy and ``c_i > c_j`` for each pair of
    ``ranks``; radius <= 0: nowhere."""
    from scipy.optimize import linprog  # only design needs an LP solver

    A = good_A.size
    n_KA = good_A - bad_KA  # good wins where n . c > 0
    plane_K = np.linalg.norm(n_KA - n_KA.mean(1, keepdims=True), axis=1)
    flat_K = plane_K < 1e-12  # the same value everywhere on the simplex
    if (n_KA[flat_K].sum(1) <= 1e-9).any():
        return np.full(A, 1.0), -math.inf
    face = math.sqrt(1.0 - 1.0 / A)  # the distance to the face c_j = 0 is c_j / face
    tie_RA = np.zeros((len(ranks), A))  # c_i - c_j, whose in-plane norm is sqrt(2)
    for r, (i, j) in enumerate(ranks):
        tie_RA[r, i], tie_RA[r, j] = 1.0, -1.0
    rows = np.block(
        [
            [-n_KA[~flat_K], plane_K[~flat_K, None]],
            [-np.eye(A), np.full((A, 1), face)],
            [-tie_RA, np.full((len(ranks), 1), math.sqrt(2.0))],
        ]
    )
    result = linprog(
        c=[0.0] * A + [-1.0],
        A_ub=rows,
        b_ub=np.zeros(len(rows)),
        A_eq=np.array([[1.0] * A + [0.0]]),
        b_eq=[float(A)],
        bounds=[(0.0, None)] * A + [(None, None)],
        method="highs",
    )
    if result.status != 0:
        return np.full(A, 1.0), -math.inf
    return np.asarray(result.x[:A]), float(result.x[A])


def _probes(c_A: np.ndarray, radius: float) -> list[np.ndarray]:
    """Points around ``c_A`` in the simplex's plane, at 0.9 of ``radius``."""
    A = c_A.size
    points = []
    for j in range(A):
        u_A = np.eye(A)[j] - 1.0 / A
        u_A /= np.linalg.norm(u_A)
        points += [c_A + 0.9 * radius * u_A, c_A - 0.9 * radius * u_A]
    return [np.clip(p, 0.0, None) for p in points]


@dataclass(frozen=True)
class Design:
    """The weights found for a want, and how firmly the solver backs them."""

    agents: tuple[str, ...]
    want: str
    weights: dict[str, float]
    """Each agent's reward weight, ``sum = A`` (those of ``graph``)."""
    outcomes: list[dict[str, float]]
    """The solver's optimal outcomes at ``weights`` (each meets the want)."""
    radius: float
    """The largest ball around ``weights`` (in the plane ``sum c = A``) inside the simplex
    and the region where the want stays optimal (``Policies.radius``)."""
    boundary: float
    """Distance from ``weights`` to the nearest weights where an unwanted policy the
    solver found becomes optimal (the simplex's faces not counted)."""
    value_margin: float
    """Team value of the designed policy minus the best unwanted policy found, at ``weights``
    (policies dominated by another, never optimal for positive weights, left out)."""
    alternatives: int
    """Unwanted policies the solver found optimal somewhere, undominated (the programme's
    constraints)."""
    solves: int
    gamma: float
    graph: RelationalGraph
    traps: int = 0
    """Trained policies that miss the want at an equilibrium of their team game, whose
    escape the weights were chosen for (``away_from``; 0: not asked)."""
    escaped: int = 0
    """Of ``traps``, those one agent's best response leaves under these weights."""
    ranked: bool = False
    """The weights were kept in the want's ranking (``Policies.ranked``)."""

    def to_dict(self) -> dict:
        avoided = {"traps": self.traps, "escaped": self.escaped} if self.traps else {}
        avoided |= {"ranked": True} if self.ranked else {}
        return {
            "agents": list(self.agents),
            "want": self.want,
            "weights": self.weights,
            "outcomes": self.outcomes,
            "radius": _finite(self.radius),
            "boundary": _finite(self.boundary),
            "value_margin": _finite(self.value_margin),
            "alternatives": self.alternatives,
            "solves": self.solves,
            "gamma": self.gamma,
            "graph": self.graph.to_dict(),
        } | avoided


def _finite(x: float) -> float | None:
    """JSON has no infinity or NaN: None (no unwanted policy found) instead."""
    return round(x, 6) if math.isfinite(x) else None


def design(
    model: JointModel,
    want: Want,
    gamma: float,
    grid_steps: int | None = None,
    max_rounds: int = 40,
    name: str = "designed",
    policies: Policies | None = None,
) -> Design:
    """The weights with the largest margin that make ``want`` the solver's unique optimum
    (every optimal outcome meets it); ``DesignError`` when no weights do. ``policies``
    collects what the solver reported (pass one to assess other weights against it)."""
    agents = tuple(model.core.agents)
    A = len(agents)
    policies = policies if policies is not None else Policies(agents, want)
    ranks = policies.ranks
    if policies.ranked and not ranks:
        raise DesignError(f"ranked: {want} ranks no agents (give an order, or exact returns)")
    steps = grid_steps or GRID_STEPS.get(A, 4)
    for c_A in simplex_grid(A, steps):
        policies.add(model, c_A, gamma)
    while not len(policies.split()[0]) and steps < FINEST.get(A, 8):
        steps *= 2  # a thin region: look closer before saying no weights do it
        for c_A in simplex_grid(A, steps):
            policies.add(model, c_A, gamma)
    for _ in range(max_rounds):
        good, bad = policies.split()
        if not len(good):
            raise DesignError(
                f"no weights make {want} optimal (none found on a weight grid of step"
                f" {A / steps:.2g}): {_nearest(policies)}"
            )
        c_A, radius = max((_chebyshev(g, bad, ranks) for g in good), key=lambda cr: cr[1])
        if radius <= 1e-9:
            where = " among the weights in its ranking" if ranks else ""
            raise DesignError(
                f"no weights{where} make {want} the unique optimum (every wanted policy the"
                f" solver found is beaten or tied by another everywhere): {_nearest(policies)}"
            )
        found = _confirmed(model, policies, c_A, radius, gamma, name)
        if found is not None:
            return found
    raise DesignError(f"no stable design for {want} after {max_rounds} rounds of the solver")


def _confirmed(
    model: JointModel,
    policies: Policies,
    c_A: np.ndarray,
    radius: float,
    gamma: float,
    name: str,
    **fields: int,
) -> Design | None:
    """The design at ``c_A`` if the solver finds only wanted outcomes there and around it
    (at 0.9 of ``radius``), else None; what it finds joins ``policies`` either way."""
    agents, want = policies.agents, policies.want
    graph = graph_with_weights(agents, c_A, name)
    c_A = graph.weights()  # the weights as the graph file will carry them
    outcomes = policies.add(model, c_A, gamma)
    around = [o for p in _probes(c_A, radius) for o in policies.add(model, p, gamma)]
    if not all(want.holds(o) for o in [*outcomes, *around]):
        return None
    return Design(
        agents=agents,
        want=str(want),
        weights={a: round(float(c), 6) for a, c in zip(agents, c_A, strict=True)},
        outcomes=outcomes,
        radius=policies.radius(c_A),
        boundary=policies.boundary_distance(c_A),
        value_margin=policies.value_margin(c_A),
        alternatives=len(policies.split()[1]),
        solves=policies.solves,
        gamma=gamma,
        graph=graph,
        ranked=policies.ranked,
        **fields,
    )


def away_from(
    model: JointModel,
    result: Design,
    policies: Policies,
    traps: Sequence[Trap],
    grid_steps: int | None = None,
) -> Design:
    """Weights for ``result``'s want that leave the fewest ``traps`` inescapable.

    A trained team that misses the want at an equilibrium of its team game has nothing to
    climb there: no agent alone gains (``best_response``). Which policies are equilibria
    depends on the weights, so among the weights where the want stays the solver's unique
    optimum with at least half ``result``'s radius (a grid twice as fine as design's
    first), this takes those where one agent's best response leaves the most traps, then
    the largest smallest escape, then the largest radius; confirmed by the solver as
    ``design``'s centre is."""
    from relnet_marl.best_response import TOLERANCE  # only trained policies need torch

    A, gamma = len(result.agents), result.gamma
    centre = np.array(list(result.weights.values()))
    steps = grid_steps or 2 * GRID_STEPS.get(A, 4)
    candidates = [centre] + [
        c for c in simplex_grid(A, steps) if policies.radius(c) >= 0.5 * result.radius
    ]

    def score(c_A: np.ndarray) -> tuple[int, float, float]:
        escapes = [trap.escape(c_A, gamma) for trap in traps]
        return sum(e > TOLERANCE for e in escapes), min(escapes), policies.radius(c_A)

    # best first; of equals, the earlier candidate (the centre comes first)
    scored = sorted(((score(c), -k) for k, c in enumerate(candidates)), reverse=True)
    name = result.graph.name
    for (escaped, _, radius), minus_k in scored:
        fields = {"traps": len(traps), "escaped": escaped}
        found = _confirmed(model, policies, candidates[-minus_k], radius, gamma, name, **fields)
        if found is not None:
            return found
    raise DesignError(f"no weights confirmed for {result.want} away from its traps")


def _nearest(policies: Policies) -> str:
    """The optimal outcome found nearest to the want, and weights where it is optimal."""
    agents = policies.agents
    best, c_A = min(
        policies.found.values(),
        key=lambda oc: policies.want.violation(dict(zip(agents, oc[0], strict=True))),
    )
    text = " ".join(f"{a}={v:g}" for a, v in zip(agents, best, strict=True))
    where = ",".join(f"{c:.3g}" for c in c_A)
    return f"the nearest optimal outcome found is {text} (optimal at weights {where})"


def summary_lines(result: Design) -> list[str]:
    """What ``relnet design`` prints."""
    weights = ", ".join(f"{a}={c:g}" for a, c in result.weights.items())
    nearest = "it or a zero weight"
    if result.ranked:
        nearest = "it, a zero weight or a tie of the ranking"
    lines = [
        f"want: {result.want}",
        f"weights: {weights} (gamma {result.gamma:g})",
        f"margin: {result.value_margin:.4g} in team value over the best unwanted policy found;"
        f" {result.boundary:.4g} to the nearest region boundary, {result.radius:.4g} to"
        f" {nearest} (weights summing to {len(result.agents)})",
        f"solver: {result.solves} solves, {result.alternatives} unwanted optimal policies found",
    ]
    if result.traps:
        lines.append(
            f"traps: {result.escaped} of the {result.traps} trained policies that miss the want"
            " at an equilibrium can be left by one agent's best response at these weights"
        )
    lines.append("optimal outcome(s) at these weights:")
    lines += ["  " + " ".join(f"{a}={v:g}" for a, v in o.items()) for o in result.outcomes]
    return lines


def write_graph(path: Path, result: Design) -> Path:
    """The designed graph as a file ``--graph`` reads."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json_bytes(result.graph.to_dict()))
    return path


def verified(result: Design, want: Want, summary: Mapping[str, Any]) -> dict[str, Any]:
    """How many seeds of a training run's summary end at the wanted outcome."""
    agents = list(result.agents)
    per_seed = zip(*(summary["final"][a]["per_seed"] for a in agents), strict=True)
    holds = [
        None not in values and want.holds(dict(zip(agents, values, strict=True)))
        for values in per_seed
    ]
    return {"seeds": len(holds), "holds": sum(holds), "holds_per_seed": holds}


def verified_lines(share: Mapping[str, Any]) -> list[str]:
    """What ``relnet design --verify`` prints of ``verified``'s share, and of the seeds
    that miss, how many are at an equilibrium of the team game (``best_response``):
    there no agent's learning alone moves the team to the want."""
    lines = [f"verified: {share['holds']} of {share['seeds']} seeds end at the wanted outcome"]
    if misses := misses_at_equilibrium(share):
        verb = "is" if sum(misses) == 1 else "are"
        lines.append(
            f"of the {len(misses)} that miss, {sum(misses)} {verb} at an equilibrium of the"
            " team game (no agent's best response to the others gains)"
        )
    return lines


def misses_at_equilibrium(share: Mapping[str, Any]) -> list[bool]:
    """Of the seeds that miss the want, in order, whether each is at an equilibrium of its
    team game (empty when none miss, or no equilibria were recorded)."""
    if "equilibrium_per_seed" not in share:
        return []
    pairs = zip(share["holds_per_seed"], share["equilibrium_per_seed"], strict=True)
    return [at for holds, at in pairs if not holds]


def write_result(path: Path, result: Design, share: Mapping[str, Any] | None = None) -> None:
    """``design.json``: the design, and the trained share when it was verified."""
    data = result.to_dict() | ({"verified": dict(share)} if share is not None else {})
    write_atomic(path, json_bytes(data))
