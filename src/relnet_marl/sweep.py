"""``relnet sweep``: which outcome is optimal where, over a grid of reward weights.

The team reward of RA-VDN is ``sum_j c_j r_j``: a relational graph matters only through
its reward weights ``c``. For a world with a vectorised core, the exact solver says which
outcome (every agent's undiscounted return) is optimal at each weight vector. The joint
model is enumerated once; each grid point repeats only the backward induction
(``relnet_envs.solver.solve`` on the ``JointModel``). Points with the same optimal
outcomes form a *region*; the boundaries between regions are where a graph's weights
change what the team is steered to.

Weights are given per agent: ``red=0:2:21`` sweeps red's weight over 21 evenly spaced
values from 0 to 2 (both ends included), ``blue=1.5`` fixes blue's; an agent not named
keeps its weight from ``--graph`` (default: 1, VDN's). One or two agents may be swept.

With ``--train`` every point is also trained: one population of the preset's config in
which each point's seeds carry a graph of its weights (``reward.seed_graphs``), resumed
where it stopped, split over workers or a Ray cluster; each point records how many of its
seeds end at the solver's optimum there: the map of where a weighting holds, with the
evidence of training.

An env without a core (LBF, MPE, your own) has no solver map: ``--train`` is then the
whole sweep, and each point records its seeds' final greedy returns (mean, 95% CI, per
seed) instead of a share at an optimum.
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from relnet_envs.solver import JointModel, solve
from relnet_marl.config import TrainConfig
from relnet_marl.figures import pyplot, save_figure
from relnet_marl.graphs import graph_with_weights
from relnet_marl.merge import member_seeds
from relnet_marl.run.directory import json_bytes, write_atomic
from relnet_marl.run.summary import final_stats
from relnet_marl.stats import is_one_of

MAX_AXES = 2
MAX_POINTS = 100_000


class SweepError(ValueError):
    """A bad weight specification; the message names it."""


@dataclass(frozen=True)
class Axis:
    """One swept agent's weights."""

    agent: str
    values: tuple[float, ...]


def _number(text: str, spec: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise SweepError(f"--weight {spec!r}: {text!r} is not a number") from None


def parse_weight(spec: str, agents: Sequence[str]) -> tuple[str, float | Axis]:
    """``AGENT=VALUE`` (a fixed weight) or ``AGENT=START:STOP:N`` (N values, ends included)."""
    agent, sep, value = spec.partition("=")
    agent = agent.strip()
    if not sep:
        raise SweepError(f"--weight {spec!r}: expected AGENT=VALUE or AGENT=START:STOP:N")
    if agent not in agents:
        raise SweepError(f"--weight {spec!r}: no agent {agent!r} (agents: {', '.join(agents)})")
    parts = value.split(":")
    if len(parts) == 1:
        return agent, _number(parts[0], spec)
    if len(parts) != 3 or not parts[2].strip().isdigit() or int(parts[2]) < 2:
        raise SweepError(f"--weight {spec!r}: a range is START:STOP:N with N >= 2 points")
    start, stop = _number(parts[0], spec), _number(parts[1], spec)
    values = np.linspace(start, stop, int(parts[2]))
    return agent, Axis(agent, tuple(round(float(v), 12) for v in values))


def weight_grid(
    agents: Sequence[str], base: Mapping[str, float], specs: Sequence[str]
) -> tuple[list[Axis], list[dict[str, float]]]:
    """The swept axes and every grid point's weights (agents in the env's order; the
    last axis varies fastest)."""
    fixed, axes, named = dict(base), [], set()
    for spec in specs:
        agent, value = parse_weight(spec, agents)
        if agent in named:
            raise SweepError(f"--weight: {agent!r} is given twice")
        named.add(agent)
        if isinstance(value, Axis):
            axes.append(value)
            fixed.pop(agent, None)
        else:
            fixed[agent] = value
    if not 1 <= len(axes) <= MAX_AXES:
        raise SweepError(f"sweep one or two agents' weights (AGENT=START:STOP:N), got {len(axes)}")
    n_points = int(np.prod([len(a.values) for a in axes]))
    if n_points > MAX_POINTS:
        raise SweepError(f"{n_points} grid points; at most {MAX_POINTS}")
    points = []
    for combo in itertools.product(*(a.values for a in axes)):
        point = {**fixed, **{a.agent: v for a, v in zip(axes, combo, strict=True)}}
        points.append({agent: float(point.get(agent, 1.0)) for agent in agents})
    return axes, points


def _outcome_key(outcomes: Sequence[Mapping[str, float]]) -> tuple:
    return tuple(tuple(round(v, 6) for v in o.values()) for o in outcomes)


def sweep(model: JointModel, points: Sequence[Mapping[str, float]], gamma: float) -> dict:
    """The solver at every point: team value, optimal outcomes and region (points with
    the same set of optimal outcomes share one), and the solving rate."""
    agents = list(model.core.agents)
    regions: dict[tuple, int] = {}
    rows = []
    start = time.perf_counter()
    for point in points:
        solution = solve(model, [point[a] for a in agents], gamma=gamma)
        key = _outcome_key(solution.outcomes)
        region = regions.setdefault(key, len(regions))
        rows.append(
            {
                "weights": dict(point),
                "team_value": round(solution.team_value, 9),
                "outcomes": solution.outcomes,
                "region": region,
            }
        )
    seconds = time.perf_counter() - start
    described = [
        {"region": r, "outcomes": [dict(zip(agents, o, strict=True)) for o in key]}
        for key, r in regions.items()
    ]
    return {
        "agents": agents,
        "gamma": gamma,
        "n_states": model.n_states,
        "points": rows,
        "regions": described,
        "points_per_second": round(len(rows) / seconds, 1) if seconds > 0 else None,
    }


def unsolved(agents: Sequence[str], points: Sequence[Mapping[str, float]], gamma: float) -> dict:
    """A sweep of an env without a core: the grid alone, for training to fill in."""
    return {
        "agents": list(agents),
        "gamma": gamma,
        "solved": False,
        "points": [{"weights": dict(point)} for point in points],
        "regions": [],
    }


def final_returns(
    summary: Mapping[str, Any], agents: Sequence[str], seeds: Sequence[int]
) -> dict[str, Any]:
    """These seeds' final greedy returns per agent: mean, 95% CI and the seeds' own, over
    the seeds that did not fail (a failed seed's returns are None, as in its summary)."""
    rows = [summary["seeds"].index(seed) for seed in seeds]
    per_seed_SA = [[summary["final"][a]["per_seed"][i] for a in agents] for i in rows]
    failed = sum(all(v is None for v in row) for row in per_seed_SA)
    return {"seeds": len(rows), "failed": failed, "returns": final_stats(per_seed_SA, agents)}


def at_optimum(
    summary: Mapping[str, Any],
    outcomes: Sequence[Mapping[str, float]],
    agents: Sequence[str],
    seeds: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Which seeds of a trained run (default all; else these, in this order) end at one
    of the solver's optimal outcomes."""
    rows = [summary["seeds"].index(seed) for seed in (summary["seeds"] if seeds is None else seeds)]
    finals = {a: [summary["final"][a]["per_seed"][i] for i in rows] for a in agents}
    holds = is_one_of(finals, outcomes).tolist()
    return {"seeds": len(holds), "at_optimum": sum(holds), "per_seed": holds}


def trained_points(axes: Sequence[Axis], every: int) -> list[int]:
    """The indices of the grid points ``--train-every K`` trains: every K-th value along
    each swept axis, starting at its first (its last too when K divides N - 1), so a
    fine solver map carries a coarser trained grid."""
    if every < 1:
        raise SweepError(f"--train-every must be at least 1, got {every}")
    shape = [len(a.values) for a in axes]
    kept = [range(0, n, every) for n in shape]
    return [int(np.ravel_multi_index(ix, shape)) for ix in itertools.product(*kept)]


def train_points(
    result: dict[str, Any],
    base: TrainConfig,
    out_dir: Path,
    train: Callable[[TrainConfig, Path], Mapping[str, Any]],
    points: Sequence[int] | None = None,
) -> None:
    """Train the grid points ``points`` (default every one; indices into
    ``result["points"]``) in one population, ``out_dir/population``: each point's seeds
    (``member_seeds``, in the order given) carry a graph of its weights
    (``reward.seed_graphs``), so the points train in one batched computation, split over
    workers or a Ray cluster like any population, each member's numbers those of its seed
    and graph alone. A finished population is kept, a partial one resumed by ``train``.
    Each trained point records how many of its seeds end at the solver's optimum there
    (without a solver: their final returns); ``out_dir/graphs/pointK.json`` is point K's
    graph, for ``--graph``."""
    agents = result["agents"]
    ks = list(range(len(result["points"])) if points is None else points)
    rows = [result["points"][k] for k in ks]
    graphs = [  # all of them first: a weight no graph can carry is refused before training
        graph_with_weights(agents, [row["weights"][a] for a in agents], f"point {k}")
        for k, row in zip(ks, rows, strict=True)
    ]
    (out_dir / "graphs").mkdir(parents=True, exist_ok=True)
    members = member_seeds(base.run.seeds, len(graphs))
    config = copy.deepcopy(base)
    config.run.seeds = tuple(seed for seeds in members for seed in seeds)
    config.reward.seed_graphs = {}
    for k, seeds, graph in zip(ks, members, graphs, strict=True):
        write_atomic(out_dir / "graphs" / f"point{k}.json", json_bytes(graph.to_dict()))
        config.reward.seed_graphs |= {str(seed): graph.to_dict() for seed in seeds}
    summary = train(config, out_dir / "population")
    for row, seeds in zip(rows, members, strict=True):
        if "outcomes" in row:
            row["trained"] = at_optimum(summary, row["outcomes"], agents, seeds)
        else:
            row["trained"] = final_returns(summary, agents, seeds)
        row["trained"]["seed_ids"] = seeds


def _trained(result: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The points that were trained (all, some, or none)."""
    return [row for row in result["points"] if "trained" in row]


def _label(region: Mapping[str, Any]) -> str:
    texts = [" ".join(f"{a} {v:g}" for a, v in o.items()) for o in region["outcomes"]]
    return " | ".join(texts) if len(texts) < 3 else f"{texts[0]} | ... ({len(texts)} optima)"


def _solved(result: Mapping[str, Any]) -> bool:
    return result.get("solved", True)


def _g(value: float | None) -> str:
    """A CSV cell: the number, or empty where every seed of a point failed."""
    return "" if value is None else f"{value:.6g}"


def _unsolved_csv_bytes(result: Mapping[str, Any]) -> bytes:
    agents = result["agents"]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    header = [f"c_{a}" for a in agents] + ["trained_seeds"]
    w.writerow(header + [f"{k}_{a}" for a in agents for k in ("return", "ci95")])
    for row in result["points"]:
        t = row["trained"]
        cells = [f"{row['weights'][a]:g}" for a in agents] + [t["seeds"]]
        for a in agents:
            cells += [_g(t["returns"][a]["mean"]), _g(t["returns"][a]["ci95"])]
        w.writerow(cells)
    return out.getvalue().encode()


def _csv_bytes(result: Mapping[str, Any]) -> bytes:
    if not _solved(result):
        return _unsolved_csv_bytes(result)
    agents = result["agents"]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    trained = bool(_trained(result))
    header = [*(f"c_{a}" for a in agents), "team_value", "region", "optima"]
    header += [f"return_{a}" for a in agents]
    w.writerow(header + (["trained_seeds", "trained_at_optimum"] if trained else []))
    for row in result["points"]:
        first = row["outcomes"][0]
        weights = [f"{row['weights'][a]:g}" for a in agents]
        value, n_optima = f"{row['team_value']:.9g}", len(row["outcomes"])
        cells = [*weights, value, row["region"], n_optima, *(f"{first[a]:g}" for a in agents)]
        if trained:
            t = row.get("trained", {})
            cells += [t.get("seeds", ""), t.get("at_optimum", "")]
        w.writerow(cells)
    return out.getvalue().encode()


def _extent(axes: Sequence[Axis]) -> tuple[float, float, float, float]:
    """A 2-D map's extent, its cells centred on the grid's values."""
    a0, a1 = axes[0].values, axes[1].values
    d0, d1 = (a0[1] - a0[0]) / 2, (a1[1] - a1[0]) / 2
    return (a1[0] - d1, a1[-1] + d1, a0[0] - d0, a0[-1] + d0)


def _point_text(ax: Any, row: Mapping[str, Any], axes: Sequence[Axis], text: str) -> None:
    """``text`` boxed at a point of a 2-D map."""
    ax.text(
        row["weights"][axes[1].agent],
        row["weights"][axes[0].agent],
        text,
        ha="center",
        va="center",
        fontsize=9,
        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.85},
    )


def _nan(value: float | None) -> float:
    """A plotted number: NaN (not drawn) where every seed of a point failed."""
    return math.nan if value is None else value


def _unsolved_figure(result: Mapping[str, Any], axes: Sequence[Axis], path: Path) -> None:
    """Trained returns over the swept weights: per agent along one axis (95% CI bars), the
    team's (the agents' returns summed) as a map over two."""
    plt = pyplot()
    agents, rows = result["agents"], result["points"]
    fig, ax = plt.subplots(figsize=(7.5, 4.2 if len(axes) == 1 else 6.5))
    if len(axes) == 1:
        x = [row["weights"][axes[0].agent] for row in rows]
        for agent in agents:
            means = [_nan(row["trained"]["returns"][agent]["mean"]) for row in rows]
            cis = [_nan(row["trained"]["returns"][agent]["ci95"]) for row in rows]
            ax.errorbar(x, means, yerr=cis, marker=".", capsize=3, label=agent)
        ax.set_ylabel("final greedy return (mean, 95% CI)")
        ax.legend(fontsize=8)
    else:
        team = [sum(_nan(row["trained"]["returns"][a]["mean"]) for a in agents) for row in rows]
        grid = np.array(team).reshape(len(axes[0].values), len(axes[1].values))
        image = ax.imshow(grid, origin="lower", aspect="auto", extent=_extent(axes))
        fig.colorbar(image, ax=ax, label="team's final greedy return (agents summed)")
        for row, value in zip(rows, team, strict=True):
            _point_text(ax, row, axes, f"{value:.3g}")
        ax.set_ylabel(f"c_{axes[0].agent}")
    ax.set_xlabel(f"c_{axes[-1].agent}")
    seeds = rows[0]["trained"]["seeds"]
    ax.set_title(f"trained, {seeds} seeds per point (no exact solver for this env)", fontsize=9)
    save_figure(fig, path)


def figure(result: Mapping[str, Any], axes: Sequence[Axis], path: Path) -> None:
    """The regions over the swept weights: bands along one axis, a map over two (without
    a solver: the trained returns)."""
    if not _solved(result):
        _unsolved_figure(result, axes, path)
        return
    plt = pyplot()
    regions = result["regions"]
    ids = np.array([row["region"] for row in result["points"]])
    cmap = plt.get_cmap("tab10" if len(regions) <= 10 else "tab20")
    fig, ax = plt.subplots(figsize=(7.5, 4.2 if len(axes) == 1 else 6.5))
    if len(axes) == 1:
        x = np.array(axes[0].values)
        for i, r in enumerate(ids):
            lo = x[i] - (x[1] - x[0]) / 2
            ax.axvspan(lo, lo + (x[1] - x[0]), color=cmap(r % cmap.N), alpha=0.5, lw=0)
        for agent in result["agents"]:
            ys = [row["outcomes"][0][agent] for row in result["points"]]
            ax.plot(x, ys, marker=".", label=agent)
        ax.set_ylabel("optimal return (first optimum)")
        ax.legend(loc="lower right", fontsize=8)
        if trained := _trained(result):
            xs = [r["weights"][axes[0].agent] for r in trained]
            share = [r["trained"]["at_optimum"] / r["trained"]["seeds"] for r in trained]
            twin = ax.twinx()
            twin.plot(xs, share, "ks--", ms=4, label="trained: share of seeds at the optimum")
            twin.set(ylim=(-0.05, 1.05), ylabel="share of seeds at the optimum")
            twin.legend(loc="lower left", fontsize=8)
    else:
        grid = ids.reshape(len(axes[0].values), len(axes[1].values))
        ax.imshow(
            grid,
            origin="lower",
            aspect="auto",
            cmap=cmap,
            vmin=0,
            vmax=cmap.N - 1,
            extent=_extent(axes),
            interpolation="nearest",
        )
        ax.set_ylabel(f"c_{axes[0].agent}")
        _label_trained(ax, result, axes)
    ax.set_xlabel(f"c_{axes[-1].agent}")
    handles = [
        plt.Rectangle((0, 0), 1, 1, color=cmap(r["region"] % cmap.N), alpha=0.7) for r in regions
    ]
    labels = [_label(r) for r in regions]
    fig.legend(handles, labels, loc="upper center", fontsize=8, ncol=1, frameon=False)
    fig.subplots_adjust(top=1 - 0.032 * min(len(regions), 8) - 0.06)
    save_figure(fig, path)


def _label_trained(ax: Any, result: Mapping[str, Any], axes: Sequence[Axis]) -> None:
    """On a 2-D map, each trained point's seeds at the solver's optimum, e.g. ``9/10``."""
    for row in _trained(result):
        t = row["trained"]
        _point_text(ax, row, axes, f"{t['at_optimum']}/{t['seeds']}")
    if _trained(result):
        ax.set_title("trained: seeds at the solver's optimum there", fontsize=9)


def write(out_dir: Path, result: Mapping[str, Any], axes: Sequence[Axis]) -> None:
    """``sweep.json``, ``sweep.csv`` and ``sweep.png`` in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / "sweep.json", json_bytes(result))
    write_atomic(out_dir / "sweep.csv", _csv_bytes(result))
    figure(result, axes, out_dir / "sweep.png")


def summary_lines(result: Mapping[str, Any]) -> list[str]:
    """What the command prints: one line per region, with how many points it holds
    (without a solver: each point's trained returns)."""
    if not _solved(result):
        agents, rows = result["agents"], result["points"]
        lines = [f"{len(rows)} points trained (no exact solver for this env): final returns"]
        for row in rows:
            weights = " ".join(f"{a}={c:g}" for a, c in row["weights"].items())
            returns, failed = row["trained"]["returns"], row["trained"]["failed"]
            text = ", ".join(
                f"{a} failed"
                if returns[a]["mean"] is None
                else f"{a} {returns[a]['mean']:.3g} ±{returns[a]['ci95']:.2g}"
                for a in agents
            )
            note = f" ({failed} of {row['trained']['seeds']} seeds failed)" if failed else ""
            lines.append(f"  {weights}: {text}{note}")
        return lines
    counts = np.bincount([row["region"] for row in result["points"]])
    lines = [
        f"{len(result['points'])} points, {len(result['regions'])} region(s),"
        f" {result['points_per_second']} points/s ({result['n_states']} states)"
    ]
    for region, n in zip(result["regions"], counts, strict=True):
        lines.append(f"  region {region['region']} ({n} points): {_label(region)}")
    if trained := _trained(result):
        lines.append("trained: seeds at the solver's optimum, per point")
        for row in trained:
            weights = " ".join(f"{a}={c:g}" for a, c in row["weights"].items())
            t = row["trained"]
            lines.append(f"  {weights}: {t['at_optimum']} of {t['seeds']}")
    return lines
