"""Tables and figures from finished runs: ``results.json``, ``results.md``, one PNG each
and the comparisons' PNGs (``experiments.COMPARISONS``).

The exact solver is the referee: every experiment's final greedy outcome is set
beside the optimum its graph implies and the paper's number, and a seed counts
as a success when its outcome is an optimal one (for VDN, when its collective
reward is the optimal collective reward).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from relnet_envs.solver import JointModel, enumerate_states, solve
from relnet_marl.envs import make_core, resolve_config
from relnet_marl.experiments import COMPARISONS, EXPERIMENTS, Comparison, Experiment
from relnet_marl.figures import pyplot, save_figure
from relnet_marl.graphs import resolve_graph
from relnet_marl.run.directory import RunDir, write_atomic
from relnet_marl.run.metrics import read_metrics
from relnet_marl.stats import is_one_of, still_rising

AGENT_COLOURS = {"red": "#d62728", "blue": "#1f77b4", "green": "#2ca02c", "yellow": "#e6be00"}


class ReportError(ValueError):
    """A run directory that cannot be reported on; the message names it."""


def load_summary(run_dir: Path) -> dict[str, Any]:
    path = run_dir / RunDir.SUMMARY
    try:
        return RunDir(run_dir).read_summary()
    except OSError:
        raise ReportError(f"{str(run_dir)!r} has no {RunDir.SUMMARY} (unfinished run?)") from None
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


def at_optimum(
    exp: Experiment, returns: dict[str, Any], optima: Sequence[dict[str, float]]
) -> np.ndarray:
    """Whether each greedy outcome is optimal: ``returns`` maps every agent to its returns,
    an array of any shape (one entry per seed, or per seed and test); the result has that
    shape. An outcome is optimal when it is one of ``optima`` (VDN: when its collective
    reward is the optimal collective reward); a missing return (None or NaN: a failed
    seed) never is."""
    return is_one_of(returns, optima, collective=exp.is_vdn)


def success_rate(
    exp: Experiment, final: dict[str, dict[str, Any]], optima: Sequence[dict[str, float]]
) -> float:
    """Share of seeds whose final greedy outcome is optimal (VDN: optimal collective reward)."""
    return float(at_optimum(exp, {a: v["per_seed"] for a, v in final.items()}, optima).mean())


def share_at_optimum(
    exp: Experiment, data: dict[str, Any], optima: Sequence[dict[str, float]]
) -> list[float] | None:
    """Per greedy test of ``curves.json``'s ``data`` (at ``data["test_episodes"]``), the
    share of seeds whose outcome is optimal, as in ``success_rate``; None if the data has
    no per-seed test returns (curves written before they were kept)."""
    per_seed = data.get("test_per_seed")
    if not per_seed:
        return None
    agents = list(next(iter(per_seed.values())))
    returns = {a: [seed[a] for seed in per_seed.values()] for a in agents}  # (S, T) each
    return at_optimum(exp, returns, optima).mean(axis=0).tolist()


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
            cells = " | ".join(_cell(r, a) for a in ("red", "blue", "green", "yellow"))
            rate = f"{r['success_rate']:.0%}"
            lines.append(f"| {r['n_agents']} | {method(r)} | {cells} | {_optimum(r)} | {rate} |")
        lines.append("")
    lines += [
        "*optimum*: the exact solver's outcome under the experiment's graph (gamma 0.99);",
        "*success*: share of seeds whose final outcome is optimal (VDN rows: whose collective",
        "reward is the optimal collective reward).",
        "",
    ]
    return "\n".join(lines)


def rising_at_end(run_dir: Path, agents: Sequence[str]) -> str | None:
    """A warning a user can act on when the run's greedy team return (summed over agents)
    was still rising at its end (``stats.still_rising``), else None."""
    curves_ST = [
        read_metrics(path, agents).test_TA.sum(1).tolist()
        for path in RunDir(run_dir).metrics_paths()
    ]
    rising = still_rising(curves_ST) if curves_ST else None
    if rising is None:
        return None
    before, last = rising
    return (
        f"the greedy team return was still rising at the end ({before:.3g} over the"
        f" second-last fifth of the tests, {last:.3g} over the last): a longer run"
        " (--episodes N) may learn more"
    )


def _compact(values: np.ndarray) -> list[float | int | None]:
    """Greedy returns for ``curves.json``: to 4 decimals (the worlds' rewards are whole or
    tenths), whole numbers as ints, a failed seed's (NaN) as None."""
    return [
        None if not math.isfinite(v) else int(v) if v.is_integer() else v
        for v in np.round(values, 4).tolist()
    ]


def curves(run_dir: Path, result: dict[str, Any]) -> dict[str, Any]:
    """The figures' data, from the seeds' metrics: per agent, the training reward's
    50-episode moving average as mean and 95% half-width over seeds (at most ~500
    points), the greedy test reward's mean over seeds, and each seed's greedy test
    returns (``test_per_seed``: seed -> agent -> one per test episode; None once the
    seed has failed), from which the share of seeds at the optimum follows at every test.

    Written to ``curves.json`` beside the metrics, so a run directory keeps its figure
    when the (large) metrics files are not kept -- as in the committed results. It also
    keeps each seed's SHA-256 of its metrics file, which a rerun of the experiment (the
    same seeds) must reproduce exactly. Without the metrics, the ``curves.json`` there is
    read as it is (one written before ``test_per_seed`` was kept has no such field).
    """
    path = run_dir / "curves.json"
    agents, seeds = list(result["final"]), result["seeds"]
    metrics = [RunDir(run_dir).metrics_path(s) for s in seeds]
    if not all(p.exists() for p in metrics):
        try:
            return json.loads(path.read_text())
        except OSError:
            raise ReportError(f"{str(run_dir)!r} has neither metrics nor curves.json") from None
    series = [read_metrics(p, agents) for p in metrics]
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
        "test_per_seed": {  # a failed seed's tests as None: never at the optimum
            str(seed): {
                a: _compact(np.where(s[4], np.nan, s[3][:, i])) for i, a in enumerate(agents)
            }
            for seed, s in zip(seeds, series, strict=True)
        },
    }
    for i, agent in enumerate(agents):
        smooth = smooth_SEA[:, keep, i]
        half = 1.96 * smooth.std(0, ddof=1) / math.sqrt(n) if n > 1 else 0 * smooth[0]
        data["train_mean"][agent] = np.round(smooth.mean(0), 4).tolist()
        data["train_ci95"][agent] = np.round(half, 4).tolist()
        data["test_mean"][agent] = np.round(np.stack([s[3][:, i] for s in series]).mean(0), 4)
        data["test_mean"][agent] = data["test_mean"][agent].tolist()
    write_atomic(path, (json.dumps(data, separators=(",", ":")) + "\n").encode())
    return data


def figure(data: dict[str, Any], result: dict[str, Any], path: Path) -> None:
    """The paper's figure style: per agent, the training reward over episodes as a band over
    seeds (mean ± 95% CI of a 50-episode moving average) and the greedy test reward's mean
    over seeds as a line."""
    plt = pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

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
    styles = [
        Patch(color="grey", alpha=0.35, lw=0, label="training (mean ± 95% CI over seeds)"),
        Line2D([], [], color="grey", lw=1.6, marker=".", label="greedy test (mean over seeds)"),
    ]
    handles = ax.get_legend_handles_labels()[0] + styles
    ax.set_xlabel("episode")
    ax.set_ylabel("individual reward")
    ax.set_title(f"{result['id']}: training reward (bands) and greedy test reward (lines)")
    ax.legend(handles=handles, loc="lower right", ncols=2, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def method(result: dict[str, Any]) -> str:
    """The experiment's method as the tables name it: ``VDN``, ``RA-VDN (b)``, ``frozen ...``."""
    if result["id"].endswith("-vdn"):
        return "VDN"
    return f"{'frozen ' if result['freeze'] else ''}RA-VDN ({result['graph']})"


def comparison_series(
    comparison: Comparison,
    curves_by_id: dict[str, dict[str, Any]],
    results_by_id: dict[str, dict[str, Any]],
) -> dict[str, tuple[list[int], list[float]]] | None:
    """Per experiment of ``comparison``, its greedy tests' episodes and the share of its
    seeds at the solver's optimum at each (``share_at_optimum``); None unless every one
    of them is reported and has per-seed test returns."""
    series = {}
    for exp_id in comparison.runs:
        if exp_id not in curves_by_id or exp_id not in results_by_id:
            return None
        data = curves_by_id[exp_id]
        share = share_at_optimum(EXPERIMENTS[exp_id], data, results_by_id[exp_id]["optimal_all"])
        if share is None:
            return None
        series[exp_id] = (data["test_episodes"], share)
    return series


def comparison_figure(
    comparison: Comparison,
    series: dict[str, tuple[list[int], list[float]]],
    results_by_id: dict[str, dict[str, Any]],
    path: Path,
) -> None:
    """One line per experiment of ``comparison``: the share of its seeds at the solver's
    optimum at each greedy test over training (``comparison_series``)."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for k, (exp_id, (episodes, share)) in enumerate(series.items()):
        result = results_by_id[exp_id]
        label = f"{method(result)}: {exp_id} ({len(result['seeds'])} seeds)"
        style = {"lw": 3.2, "alpha": 0.55} if k == 0 else {"lw": 1.3}  # the baseline under
        (line,) = ax.plot(episodes, share, drawstyle="steps-post", label=label, **style)
        for entry in result["freeze"]:  # "yellow@1000": frozen after episode 1000
            agent, _, at = entry.partition("@")
            ax.axvline(int(at), color=line.get_color(), ls=":", lw=1.2)
            ax.annotate(f" {agent} frozen", (int(at), 1.0), color=line.get_color(), fontsize=8)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("episode (greedy test)")
    ax.set_ylabel("share of seeds at the optimum")
    vdn = any(EXPERIMENTS[exp_id].is_vdn for exp_id in series)
    rule = (
        "VDN: the optimal collective reward; RA-VDN: its graph's" if vdn else "each run's graph's"
    )
    ax.set_title(
        f"{comparison.title}: share of seeds whose greedy outcome is the solver's optimum\n"
        f"({rule} optimal outcome)",
        fontsize=10,
    )
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def build_report(
    out_dir: Path, ids: Sequence[str] | None = None, errors: dict[str, str] | None = None
) -> list[dict[str, Any]]:
    """Write ``results.json``, ``results.md`` and ``figures/ID.png`` from ``out_dir/runs``,
    and ``figures/compare_NAME.png`` for each of ``COMPARISONS`` whose runs all have
    per-seed test returns.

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
    curves_by_id: dict[str, dict[str, Any]] = {}
    for exp_id in ordered:
        run_dir = runs / exp_id
        try:
            summary = load_summary(run_dir)
        except ReportError as exc:
            failures.append({"id": exp_id, "error": errors.get(exp_id, str(exc))})
            continue
        result = experiment_result(EXPERIMENTS[exp_id], summary, cache)
        data = curves_by_id[exp_id] = curves(run_dir, result)
        figure(data, result, out_dir / "figures" / f"{exp_id}.png")
        results.append(result)
    by_id = {r["id"]: r for r in results}
    for comparison in COMPARISONS:
        series = comparison_series(comparison, curves_by_id, by_id)
        if series is not None:
            path = out_dir / "figures" / f"compare_{comparison.name}.png"
            comparison_figure(comparison, series, by_id, path)
    payload = {"experiments": results, "failed": failures}
    write_atomic(out_dir / "results.json", (json.dumps(payload, indent=2) + "\n").encode())
    text = markdown(results)
    if failures:
        text += "\n## Not reported\n\n" + "\n".join(f"- {f['id']}: {f['error']}" for f in failures)
        text += "\n"
    write_atomic(out_dir / "results.md", text.encode())
    return results
