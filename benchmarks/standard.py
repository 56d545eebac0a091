"""The field's standard cooperative benchmarks: IQL, VDN and QMIX on LBF, RWARE and MPE.

Each (task, algorithm) is a population of seeds trained with relnet's defaults (what
``relnet train --env SPEC --set mixer.name=M`` does: no settings of this script's own),
into ``--out/<task>-<algo>``; a finished run there is reused, a partial one resumed.
``--set run.workers=N`` splits each population's seeds over N processes, as ``relnet
train --workers N`` does: the same numbers, in about a seed group's time.
From every seed's greedy test curve (the trainer's in-training tests, team return = the
sum of the agents' env rewards) it reports EPyMARL's two metrics (Papoudakis et al.,
NeurIPS 2021 Datasets and Benchmarks, arXiv 2006.07869):

* maximum return: the test at which the mean over seeds is highest, its mean and 95%
  interval over seeds;
* average return: each seed's mean over all its tests, then the mean and interval;

and, after training, E greedy evaluation episodes per seed against uniformly random
play (``benchmarks/third_party.py``'s players). Figures: the team test return over
training, mean and 95% band over seeds, per task.

    python benchmarks/standard.py --tasks lbf-5x5 --algos vdn --seeds 3 --episodes 200 \\
        --out /tmp/std --results /tmp/std
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from relnet_marl.envs import resolve_config
from relnet_marl.figures import pyplot, save_figure
from relnet_marl.run.directory import RunDir
from relnet_marl.run.metrics import read_metrics
from relnet_marl.run.session import load_trainers
from relnet_marl.stats import mean_ci95
from third_party import (
    Bench,
    Method,
    _pm,
    checkpoint_cost,
    compare,
    evaluated,
    random_returns,
    train,
    train_config,
)

ROOT = Path(__file__).resolve().parent.parent


EPYMARL = ROOT / "results" / "standard" / "epymarl_learning.json"
"""EPyMARL's own learning curves on this machine (``benchmarks/epymarl_learning.py``)."""

HOW_RUN = ("run.workers=",)
"""Overrides that change how a run is run, not what it computes: not shown as settings."""


@dataclass(frozen=True)
class Task:
    """A benchmark task, its budget here, and the EPyMARL paper's figures for it."""

    env: str
    episodes: int
    paper: dict[str, tuple[str, str]] = field(default_factory=dict)
    """Algorithm -> the paper's (maximum, average) return with parameter sharing, as
    printed in arXiv 2006.07869v4, Tables 3 and 6 (5 seeds, 95% CI; 2M environment steps
    on LBF and MPE, 4M on RWARE)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """The env's keyword arguments (``--env-arg``)."""


PAPER_10X10 = {
    "iql": ("0.93 ± 0.02", "0.54 ± 0.02"),
    "vdn": ("0.84 ± 0.08", "0.40 ± 0.05"),
    "qmix": ("0.84 ± 0.08", "0.32 ± 0.07"),
}
TASKS: dict[str, Task] = {
    "lbf-5x5": Task("lbforaging:Foraging-5x5-2p-1f-v3", 1000),
    "lbf-8x8-coop": Task(
        "lbforaging:Foraging-8x8-2p-2f-coop-v3",
        4000,
        {
            "iql": ("1.00 ± 0.00", "0.75 ± 0.04"),
            "vdn": ("1.00 ± 0.00", "0.64 ± 0.09"),
            "qmix": ("0.96 ± 0.07", "0.39 ± 0.10"),
        },
    ),
    "lbf-10x10-3p-3f": Task(
        "lbforaging:Foraging-10x10-3p-3f-v3",
        4000,
        PAPER_10X10,
    ),
    # The same task with lbforaging 1.x's food levels, the paper's (relnet_envs.foraging):
    # 2.0.0 draws a quarter of its foods at a level only all three players can load.
    "lbf-10x10-3p-3f-1x": Task(
        "lbforaging:Foraging-10x10-3p-3f-v3",
        4000,
        PAPER_10X10,
        kwargs={"food_levels": "1.x"},
    ),
    "rware-tiny-2ag": Task(
        "rware:rware-tiny-2ag-v2",
        1000,
        {
            "iql": ("0.28 ± 0.38", "0.04 ± 0.03"),
            "vdn": ("0.12 ± 0.07", "0.03 ± 0.01"),
            "qmix": ("0.14 ± 0.19", "0.03 ± 0.03"),
        },
    ),
    # The paper's Spread is MPE's original particle env with its own reward scale
    # (-131.03 for VDN): not comparable with mpe2's simple_spread_v4, so not quoted.
    "mpe-spread": Task("mpe2.simple_spread_v4", 2000),
}
ALGOS: dict[str, dict[str, Any]] = {
    # EPyMARL's IQL learns on the common reward (its default common_reward: True), every
    # agent on the team's sum; relnet's own-reward IQL is reward.aggregator=sum.
    "iql": {"mixer.name": "none", "reward.aggregator": "team"},
    "vdn": {"mixer.name": "vdn"},
    "qmix": {"mixer.name": "qmix"},
}


def maximum_and_average(curve_ST: np.ndarray) -> tuple[int, dict[str, float], dict[str, float]]:
    """EPyMARL's two metrics of the seeds' test curves ``(S, T)``: the test at which the
    mean over seeds is highest (its index, mean and 95% interval), and each seed's mean
    over its tests (their mean and interval)."""
    best = int(curve_ST.mean(0).argmax())
    at_best, at_best_ci = mean_ci95(curve_ST[:, best].tolist())
    average, average_ci = mean_ci95(curve_ST.mean(1).tolist())
    maximum = {"mean": round(at_best, 4), "ci95": round(at_best_ci, 4)}
    return best, maximum, {"mean": round(average, 4), "ci95": round(average_ci, 4)}


def curve_metrics(run_dir: Path, agents: Sequence[str], until: int | None = None) -> dict[str, Any]:
    """EPyMARL's maximum and average returns from the seeds' greedy test curves (their
    tests up to episode ``until``: a run still training, at its last checkpoint)."""
    tests, curves_ST = None, []
    for part in RunDir(run_dir).trained_dirs():
        for path in part.metrics_paths():
            metrics = read_metrics(path, agents)
            kept_T = metrics.test_episodes_T <= (until or metrics.test_episodes_T.max())
            tests = metrics.test_episodes_T[kept_T]
            curves_ST.append(metrics.test_TA[kept_T].sum(1))
    curve_ST = np.array(curves_ST)
    best, maximum, average = maximum_and_average(curve_ST)
    means = [mean_ci95(curve_ST[:, t].tolist()) for t in range(curve_ST.shape[1])]
    return {
        "maximum": maximum,
        "maximum_at_episode": int(tests[best]),
        "average": average,
        "curve": {
            "episode": [int(e) for e in tests],
            "mean": [round(m, 4) for m, _ in means],
            "ci95": [round(h, 4) for _, h in means],
            "per_seed": curve_ST.round(4).tolist(),
        },
    }


LEGEND_TERMS: dict[str, Callable[[str], str | None]] = {
    "exploration.eps_end": lambda v: f", floor {v}",
    "exploration.kind": lambda v: f", {v}",
    "replay.batch_size": lambda v: ", EPyMARL's updates",
    "learner.reward_center": lambda v: ", centred" if v == "true" else None,
    "learner.truncation_terminal": lambda v: ", limit terminal" if v == "true" else None,
    "network.hidden": lambda v: f", MLP {v}",
    "learner.grad_clip": lambda v: f", gradients clipped at {v}",
    "learner.reward_scale": lambda v: ", rewards unscaled" if v == "false" else None,
}
"""How an override reads in a figure's legend (None: not worth a word)."""


def _legend_terms(run: dict[str, Any]) -> str:
    """The run's overrides, and an algorithm's older definition, in legend words."""
    said = dict(o.partition("=")[::2] for o in run["overrides"])
    if "replay.batch_size" in said:  # EPyMARL's updates clip at 10: said once
        said.pop("learner.grad_clip", None)
    terms = [term(said[key]) for key, term in LEGEND_TERMS.items() if key in said]
    if "reward.aggregator=relational" in _unlike_now(run):
        terms.append(", own rewards")
    return "".join(t for t in terms if t)


def figure(
    task: str, runs: list[dict[str, Any]], path: Path, epymarl: dict[str, Any] | None = None
) -> None:
    """The task's greedy test curves, with EPyMARL's own (``epymarl``: its runs per
    algorithm, from ``epymarl_learning.py``) in black."""
    fig, ax = pyplot().subplots(figsize=(9, 3.6))
    from matplotlib.ticker import MaxNLocator  # after pyplot() has chosen the backend

    for run in runs:
        c = run["curve"]
        mean, half = np.array(c["mean"]), np.array(c["ci95"])
        seeds = f"{len(run['seeds'])} seeds{_legend_terms(run)}"
        label = f"{run['algo'].upper()}, {_episodes(run)} episodes ({seeds})"
        (line,) = ax.plot(c["episode"], mean, label=label)
        if "per_seed" in c:  # each seed thin: with few seeds a 95% band says little
            for curve in c["per_seed"]:
                ax.plot(c["episode"], curve, color=line.get_color(), lw=0.5, alpha=0.35)
        else:
            ax.fill_between(c["episode"], mean - half, mean + half, alpha=0.2)
    for algo, theirs in (epymarl or {}).items():
        T = min(len(r["return"]) for r in theirs["runs"])  # the mean: tests every seed has
        episode_ST = np.array([r["episode"][:T] for r in theirs["runs"]], dtype=float)
        return_ST = np.array([r["return"][:T] for r in theirs["runs"]])
        label = f"EPyMARL {algo.upper()}, its defaults ({len(theirs['runs'])} seeds, this"
        label += f" machine; mean to {theirs['steps'] / 1e6:.2g}M steps)"
        ax.plot(episode_ST.mean(0), return_ST.mean(0), color="black", ls="-.", label=label)
        for run in theirs["runs"]:  # each seed thin, to its own end
            ax.plot(run["episode"], run["return"], color="black", lw=0.5, alpha=0.35)
    ax.axhline(runs[0]["random"]["mean"], color="grey", ls="--", label="random")
    ax.set(xlabel="training episode", ylabel="greedy team return", title=task)
    ax.xaxis.set_major_locator(MaxNLocator(nbins=6))  # 40,000-episode axes too
    # Beside the axes, not over the curves: a task compared under many settings has many.
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def markdown(results: dict[str, Any], epymarl: dict[str, Any] | None = None) -> str:
    rows = [
        "# Standard cooperative benchmarks: IQL, VDN and QMIX with relnet's defaults",
        "",
        "Generated by `python benchmarks/standard.py`."
        " Team return = sum over agents of the env's rewards per episode; maximum = the"
        " greedy test with the highest mean over seeds, average = mean over all tests"
        " (EPyMARL's metrics), mean ± 95% CI over seeds; final = "
        f"{results['eval_episodes']} greedy evaluation episodes per seed after training."
        " Paper: EPyMARL's (Papoudakis et al., arXiv 2006.07869v4, Tables 3 and 6,"
        " parameter sharing, 5 seeds) after 2M environment steps on LBF, 4M on RWARE;"
        " env steps per seed = relnet's training steps (tests not counted), the mean over"
        " seeds.",
        "",
        "| task | algo | episodes | env steps per seed | seeds | settings | maximum (at episode)"
        " | average | final | random | seeds above random | paper max | paper average"
        " | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results["runs"]:
        paper = TASKS[r["task"]].paper.get(r["algo"], ("-", "-"))
        rows.append(
            f"| {r['task']} | {r['algo']} | {_episodes(r)} | {_steps(r.get('env_steps'))}"
            f" | {len(r['seeds'])}"
            f" | {_settings(r)} | {_pm(r['maximum'])}"
            f" ({r['maximum_at_episode']}) | {_pm(r['average'])} | {_pm(r['trained'])}"
            f" | {_pm(r['random'])} | {r['seeds_above_random']}/{len(r['seeds'])}"
            f" | {' | '.join(paper)} | {r['train_wall_s']:.0f} |"
        )
    if epymarl:
        rows += [
            "",
            "EPyMARL itself on this machine (`benchmarks/epymarl_learning.py`: its"
            " `--config=ALGO --env-config=gymma` defaults; the paper's hyperparameters were"
            " tuned per task and are not in its repository):",
            "",
            "| task | algo | env steps per seed | seeds | greedy tests | maximum (at step)"
            " | average |",
            "|---|---|---|---|---|---|---|",
        ]
        for env, algos in epymarl.items():
            for algo, r in algos.items():
                seeds = ", ".join(str(run["seed"]) for run in r["runs"])
                rows.append(
                    f"| {env} | {algo} | {r['steps'] / 1e6:.2f}M | {seeds}"
                    f" | {r['test_episodes']} episodes every {r['test_every']:,} steps"
                    f" | {_pm(r['maximum'])}"
                    f" ({r['maximum_at_step']}) | {_pm(r['average'])} |"
                )
    return "\n".join(rows) + "\n"


NOT_COMPARED = {"run": {"seeds", "workers", "threads", "tensorboard", "checkpoint_every"}}
"""Config fields that say how a row was run, not what it computed."""


def _unlike_now(run: dict[str, Any]) -> list[str]:
    """Where the row's resolved config differs from what its task, algorithm, budget and
    overrides resolve to today, as the row's ``key=value``: a row from before a default
    or an algorithm's definition changed (IQL on each agent's own reward; the generic
    anneal before its cap). Fields the row's relnet did not have yet are not compared."""
    config = json.dumps(run["config"])
    return list(_unlike(run["task"], run["algo"], run["episodes"], tuple(run["overrides"]), config))


@functools.cache
def _unlike(task: str, algo: str, episodes: int, overrides: tuple, config: str) -> tuple:
    """``_unlike_now`` of one row, resolved once (the key, the table and the legend ask)."""
    bench = Bench(TASKS[task].env, TASKS[task].kwargs, settings=ALGOS[algo])
    now = resolve_config(train_config(bench, Method(algo), [0], episodes, list(overrides)))
    now = now.to_dict()
    unlike = []
    for section, fields in json.loads(config).items():
        for name, have in fields.items():
            if name in NOT_COMPARED.get(section, ()) or name not in now.get(section, {}):
                continue
            if now[section][name] != have:
                text = json.dumps(have) if not isinstance(have, str) else have
                unlike.append(f"{section}.{name}={text}")
    return tuple(unlike)


def _settings(run: dict[str, Any]) -> str:
    """The run's overrides and how it differs from what they give today."""
    return ", ".join(f"`{o}`" for o in run["overrides"] + _unlike_now(run)) or "defaults"


def _episodes(run: dict[str, Any]) -> str:
    """The row's budget, and how far a run still training had got (``--interim``)."""
    if "reached" in run:
        return f"{run['reached']} of {run['episodes']}"
    return str(run["episodes"])


def _steps(env_steps_S: Sequence[int | None] | None) -> str:
    """The seeds' mean training steps in millions ("-": a run from before they were
    counted), the unit of the paper's budget."""
    if not env_steps_S or None in env_steps_S:
        return "-"
    return f"{np.mean(env_steps_S) / 1e6:.2f}M"


def merged(path: Path, runs: list[dict[str, Any]], eval_episodes: int) -> dict[str, Any]:
    """The results file's runs with these in place of any of the same task, algorithm,
    budget and settings (so one task can be rerun, run longer or with other settings
    without rerunning the others)."""

    def key(run: dict[str, Any]) -> tuple:
        return (
            run["task"],
            run["algo"],
            run["episodes"],
            tuple(run["overrides"] + _unlike_now(run)),
        )

    keep = []
    if path.exists():
        new = {key(r) for r in runs}
        keep = [r for r in json.loads(path.read_text())["runs"] if key(r) not in new]
    order = list(TASKS)
    ranked = sorted(keep + runs, key=lambda r: (order.index(r["task"]), r["episodes"], r["algo"]))
    return {"eval_episodes": eval_episodes, "runs": ranked}


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=",".join(TASKS), help=f"comma list of {list(TASKS)}")
    parser.add_argument("--algos", default="vdn,qmix,iql", help=f"comma list of {list(ALGOS)}")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (default 5)")
    parser.add_argument("--episodes", type=int, help="training episodes (default: per task)")
    parser.add_argument("--eval-episodes", type=int, default=20, help="E per seed (default 20)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="config override"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results/standard/runs")
    parser.add_argument("--results", type=Path, default=ROOT / "results/standard")
    parser.add_argument(
        "--merge",
        type=Path,
        action="append",
        default=[],
        metavar="RESULTS_JSON",
        help="train nothing: merge these results files into --results and redraw its"
        " table and figures (runs made elsewhere, or side by side)",
    )
    parser.add_argument(
        "--interim",
        action="store_true",
        help="train nothing: report the runs in --out as at their last checkpoints (runs"
        " still training, or stopped; rerunning without it resumes them)",
    )
    args = parser.parse_args(argv)
    if args.merge:
        runs = [r for path in args.merge for r in json.loads(path.read_text())["runs"]]
        results = merged(args.results / "results.json", runs, args.eval_episodes)
        return write(args.results, results, TASKS)
    tasks, algos = args.tasks.split(","), args.algos.split(",")
    unknown = [t for t in tasks if t not in TASKS] + [a for a in algos if a not in ALGOS]
    if unknown:
        parser.error(f"unknown tasks or algos {unknown}; known: {list(TASKS)}, {list(ALGOS)}")
    seeds = list(range(args.seeds))
    runs = []
    for name in tasks:
        task, random_ESA = TASKS[name], None
        for algo in algos:
            bench = Bench(task.env, task.kwargs, settings=ALGOS[algo])
            episodes = args.episodes or task.episodes
            config = train_config(bench, Method(algo), seeds, episodes, args.set)
            run_dir = args.out / f"{name}-{algo}"
            print(f"{name}/{algo}:", file=sys.stderr)
            wall = checkpoint_cost(run_dir)[0] if args.interim else train(config, run_dir)
            trainers = load_trainers(run_dir)
            trainer, trained_ESA = trainers[0], evaluated(trainers, args.eval_episodes)
            reached = min(t.episode for t in trainers)
            if random_ESA is None:
                random_ESA = random_returns(trainer.config.env, seeds, args.eval_episodes)
            run = {
                "task": name,
                "env": task.env,
                "algo": algo,
                "episodes": trainer.episodes,
                **({"reached": reached} if reached < trainer.episodes else {}),
                "env_steps": [n for t in trainers for n in t.env_steps_S],
                "seeds": seeds,
                "paper": task.paper.get(algo),
                "overrides": [o for o in args.set if not o.startswith(HOW_RUN)],
                "train_wall_s": round(wall, 1),
                **compare(trained_ESA, random_ESA, trainer.agents),
                **curve_metrics(run_dir, trainer.agents, until=reached),
                "config": resolve_config(config).to_dict(),
            }
            print(
                f"{name}/{algo}: maximum {_pm(run['maximum'])}, average {_pm(run['average'])},"
                f" final {_pm(run['trained'])}, random {_pm(run['random'])} ({wall:.0f} s)",
                file=sys.stderr,
            )
            runs.append(run)
    return write(
        args.results, merged(args.results / "results.json", runs, args.eval_episodes), tasks
    )


def write(out: Path, results: dict[str, Any], tasks: Sequence[str]) -> dict[str, Any]:
    """The results file, its table, and the figure of every task of ``tasks`` it has runs of."""
    out.mkdir(parents=True, exist_ok=True)
    epymarl = json.loads(EPYMARL.read_text())["tasks"] if EPYMARL.exists() else {}
    for name in tasks:
        if task_runs := [r for r in results["runs"] if r["task"] == name]:
            theirs = None if TASKS[name].kwargs else epymarl.get(TASKS[name].env)
            figure(name, task_runs, out / f"{name}.png", theirs)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    table = markdown(results, epymarl)
    (out / "results.md").write_text(table)
    print(table)
    return results


if __name__ == "__main__":
    main()
