"""Tables and figures from finished runs: ``results.json``, ``results.md`` and one PNG each.

The exact solver is the referee: every experiment's final greedy outcome is set
beside the optimum its graph implies and the paper's number, and a seed counts
as a success when its outcome is an optimal one (for VDN, when its collective
reward is the optimal collective reward).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from relnet_envs.solver import JointModel, enumerate_states, solve
from relnet_marl.envs import make_core, resolve_config
from relnet_marl.experiments import EXPERIMENTS, Experiment
from relnet_marl.graphs import resolve_graph
from relnet_marl.rundir import write_atomic

AGENT_COLOURS = {"red": "#d62728", "blue": "#1f77b4", "green": "#2ca02c", "yellow": "#e6be00"}
_TOL = 1e-6


class ReportError(ValueError):
    """A run directory that cannot be reported on; the message names it."""


def load_summary(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "summary.json"
    try:
        return json.loads(path.read_text())
    except OSError:
        raise ReportError(f"{str(run_dir)!r} has no summary.json (unfinished run?)") from None
    except json.JSONDecodeError as exc:
        raise ReportError(f"{str(path)!r} is malformed: {exc.msg}") from None


def optimal_outcomes(
    exp: Experiment, cache: dict[tuple, JointModel] | None = None
) -> list[dict[str, float]]:
    """Every optimal outcome of the experiment's world under its graph's weights."""
    config = resolve_config(exp.config(seeds=(0,)))
    key = (config.env.name, json.dumps(config.env.kwargs, sort_keys=True))
    cache = {} if cache is None else cache
    if key not in cache:
        cache[key] = enumerate_states(make_core(config.env))
    model = cache[key]
    weights = resolve_graph(exp.graph).for_agents(model.core.agents).weights()
    return solve(model, weights, gamma=config.learner.gamma).outcomes


def success_rate(
    exp: Experiment, final: dict[str, dict[str, Any]], optima: Sequence[dict[str, float]]
) -> float:
    """Share of seeds whose final greedy outcome is optimal (VDN: optimal collective reward)."""
    agents = list(final)
    per_seed = np.array(  # (S, A); a failed seed (None) is never a success
        [[np.nan if v is None else v for v in final[a]["per_seed"]] for a in agents], dtype=float
    ).T
    targets = np.array([[o[a] for a in agents] for o in optima])
    if exp.is_vdn:
        hits = np.abs(per_seed.sum(1)[:, None] - targets.sum(1)[None, :]) < _TOL
    else:
        hits = (np.abs(per_seed[:, None, :] - targets[None, :, :]) < _TOL).all(axis=2)
    return float(hits.any(axis=1).mean())


def experiment_result(exp: Experiment, summary: dict[str, Any], cache: dict) -> dict[str, Any]:
    optima = optimal_outcomes(exp, cache)
    return {
        "id": exp.id,
        "table": exp.table,
        "env": summary["env"],
        "scenario": exp.scenario,
        "n_agents": summary["n_agents"],
        "graph": exp.graph,
        "mixer": summary["mixer"],
        "freeze": list(exp.freeze),
        "episodes": summary["episodes"],
        "seeds": summary["seeds"],
        "final": summary["final"],
        "optimal": optima[0],
        "optimal_all": optima,
        "success_rate": success_rate(exp, summary["final"], optima),
        "paper": {a: list(v) for a, v in exp.paper.items()},
    }


def _cell(result: dict[str, Any], agent: str) -> str:
    ours = result["final"].get(agent)
    paper = result["paper"].get(agent)
    if ours is None:
        return ""
    text = "failed" if ours["mean"] is None else f"{ours['mean']:.2f} ± {ours['ci95']:.2f}"
    if paper is not None:
        text += f" ({paper[0]:.2f} ± {paper[1]:.2f})"
    return text


def _optimum(result: dict[str, Any]) -> str:
    return " / ".join(f"{v:g}" for v in result["optimal"].values())


def markdown(results: Iterable[dict[str, Any]]) -> str:
    """Tables I and II in the paper's layout: "ours mean ± ci (paper mean ± ci)"."""
    results = list(results)
    lines = ["# RA-VDN reproduction", ""]
    lines += ["Each cell: our final greedy reward, mean ± 95% CI over seeds (the paper's).", ""]
    grid = [r for r in results if r["table"] == "I"]
    switch = [r for r in results if r["table"] == "II"]
    if grid:
        lines += ["## Table I: grid world", ""]
        lines += ["| scenario | graph | red | blue | optimum (red / blue) | success |"]
        lines += ["|---|---|---|---|---|---|"]
        for r in grid:
            graph = "(a) = VDN" if r["id"].endswith("-vdn") else f"({r['graph']})"
            lines.append(
                f"| {r['scenario'].upper().replace('_', '-')} | {graph} | {_cell(r, 'red')} | "
                f"{_cell(r, 'blue')} | {_optimum(r)} | {r['success_rate']:.0%} |"
            )
        lines.append("")
    if switch:
        lines += ["## Table II: Switch", ""]
        lines += ["| agents | method, graph | red | blue | green | yellow | optimum | success |"]
        lines += ["|---|---|---|---|---|---|---|---|"]
        for r in switch:
            if r["id"].endswith("-vdn"):
                method = "VDN"
            else:
                method = f"{'frozen ' if r['freeze'] else ''}RA-VDN ({r['graph']})"
            cells = " | ".join(_cell(r, a) for a in ("red", "blue", "green", "yellow"))
            rate = f"{r['success_rate']:.0%}"
            lines.append(f"| {r['n_agents']} | {method} | {cells} | {_optimum(r)} | {rate} |")
        lines.append("")
    lines += [
        "*optimum*: the exact solver's outcome under the experiment's graph (gamma 0.99);",
        "*success*: share of seeds whose final outcome is optimal (VDN rows: whose collective",
        "reward is the optimal collective reward).",
        "",
    ]
    return "\n".join(lines)


def _read_metrics(path: Path, agents: Sequence[str]):
    """``(episodes, train_EA, test_episodes, test_TA)`` of one seed's metrics CSV."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    episodes = np.array([int(r["episode"]) for r in rows])
    train = np.array([[float(r[f"train_{a}"]) for a in agents] for r in rows])
    tested = [r for r in rows if r[f"test_{agents[0]}"] != ""]
    test_eps = np.array([int(r["episode"]) for r in tested])
    test = np.array([[float(r[f"test_{a}"]) for a in agents] for r in tested])
    return episodes, train, test_eps, test


def curves(run_dir: Path, result: dict[str, Any]) -> dict[str, Any]:
    """The figure's data, from the seeds' metrics: per agent, the training reward's
    50-episode moving average as mean and 95% half-width over seeds (at most ~500
    points), and the greedy test reward's mean over seeds.

    Written to ``curves.json`` beside the metrics, so a run directory keeps its figure
    when the (large) metrics files are not kept -- as in the committed results. It also
    keeps each seed's SHA-256 of its metrics file, which a rerun of the experiment (the
    same seeds) must reproduce exactly.
    """
    path = run_dir / "curves.json"
    agents, seeds = list(result["final"]), result["seeds"]
    metrics = [run_dir / f"metrics_seed{s}.csv" for s in seeds]
    if not all(p.exists() for p in metrics):
        try:
            return json.loads(path.read_text())
        except OSError:
            raise ReportError(f"{str(run_dir)!r} has neither metrics nor curves.json") from None
    series = [_read_metrics(p, agents) for p in metrics]
    episodes, train_SEA = series[0][0], np.stack([s[1] for s in series])
    window = max(1, min(50, len(episodes) // 20))
    kernel = np.ones(window) / window
    smooth_SEA = np.apply_along_axis(lambda x: np.convolve(x, kernel, mode="valid"), 1, train_SEA)
    keep = slice(None, None, max(1, smooth_SEA.shape[1] // 500))
    n = len(seeds)
    data: dict[str, Any] = {
        "episodes": episodes[window - 1 :][keep].tolist(),
        "test_episodes": series[0][2].tolist(),
        "metrics_sha256": {
            str(seed): hashlib.sha256(p.read_bytes()).hexdigest()
            for seed, p in zip(seeds, metrics, strict=True)
        },
        "train_mean": {},
        "train_ci95": {},
        "test_mean": {},
    }
    for i, agent in enumerate(agents):
        smooth = smooth_SEA[:, keep, i]
        half = 1.96 * smooth.std(0, ddof=1) / math.sqrt(n) if n > 1 else 0 * smooth[0]
        data["train_mean"][agent] = np.round(smooth.mean(0), 4).tolist()
        data["train_ci95"][agent] = np.round(half, 4).tolist()
        data["test_mean"][agent] = np.round(np.stack([s[3][:, i] for s in series]).mean(0), 4)
        data["test_mean"][agent] = data["test_mean"][agent].tolist()
    write_atomic(path, (json.dumps(data) + "\n").encode())
    return data


def figure(data: dict[str, Any], result: dict[str, Any], path: Path) -> None:
    """The paper's figure style: per agent, the training reward over episodes as a band over
    seeds (mean ± 95% CI of a 50-episode moving average) and the greedy test reward as a line."""
    import matplotlib  # plotting is only needed for reports

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = list(result["final"])
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for agent in agents:
        colour = AGENT_COLOURS.get(agent)
        mean, half = np.array(data["train_mean"][agent]), np.array(data["train_ci95"][agent])
        ax.fill_between(data["episodes"], mean - half, mean + half, color=colour, alpha=0.25, lw=0)
        ax.plot(
            data["test_episodes"],
            data["test_mean"][agent],
            color=colour,
            lw=1.6,
            marker=".",
            label=agent,
        )
    ax.set_xlabel("episode")
    ax.set_ylabel("individual reward")
    ax.set_title(f"{result['id']}: bands = training reward, lines = greedy test reward")
    ax.legend(loc="lower right", ncols=len(agents), fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)


def build_report(
    out_dir: Path, ids: Sequence[str] | None = None, errors: dict[str, str] | None = None
) -> list[dict[str, Any]]:
    """Write ``results.json``, ``results.md`` and ``figures/ID.png`` from ``out_dir/runs``.

    ``ids`` limits the report to those experiments (default: every run in the
    directory); ``errors`` gives the reason for experiments known to have failed.
    """
    errors = errors or {}
    runs = out_dir / "runs"
    if not ids:  # everything the directory holds, and what failed
        ids = {p.name for p in runs.glob("*") if p.name in EXPERIMENTS} | set(errors)
    unknown = [i for i in ids if i not in EXPERIMENTS]
    if unknown:
        raise ReportError(f"unknown experiment id(s) {unknown}; known: {', '.join(EXPERIMENTS)}")
    ordered = [i for i in EXPERIMENTS if i in ids]
    cache: dict = {}
    results, failures = [], []
    for exp_id in ordered:
        run_dir = runs / exp_id
        try:
            summary = load_summary(run_dir)
        except ReportError as exc:
            failures.append({"id": exp_id, "error": errors.get(exp_id, str(exc))})
            continue
        result = experiment_result(EXPERIMENTS[exp_id], summary, cache)
        figure(curves(run_dir, result), result, out_dir / "figures" / f"{exp_id}.png")
        results.append(result)
    payload = {"experiments": results, "failed": failures}
    write_atomic(out_dir / "results.json", (json.dumps(payload, indent=2) + "\n").encode())
    text = markdown(results)
    if failures:
        text += "\n## Not reported\n\n" + "\n".join(f"- {f['id']}: {f['error']}" for f in failures)
        text += "\n"
    write_atomic(out_dir / "results.md", text.encode())
    return results
