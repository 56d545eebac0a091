"""``relnet``: train, evaluate and inspect relationship-aware value factorisation.

Subcommands: ``train``, ``eval``, ``graphs list|show``, ``solve``, ``sweep``,
``reproduce``, ``report``. Bad input ends the
program with one line on stderr naming the problem and exit status 2 (no traceback).
"""

from __future__ import annotations

import argparse
import functools
import inspect
import json
import os
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from relnet_marl.config import (
    BACKENDS,
    ConfigError,
    EnvConfig,
    TrainConfig,
    describe_keys,
    first_line,
    load_config_file,
    plain_text,
    validate,
)
from relnet_marl.graphs import GRAPHS, RelationalGraph, resolve_graph

if TYPE_CHECKING:  # the commands import these when they run, to start fast
    from relnet_envs.core import VectorCore
    from relnet_envs.solver import JointModel
    from relnet_marl.design import Design, Policies, Want


class UsageError(Exception):
    """Bad input: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


# Flags that set one config key each: flag -> (key, help).
TRAIN_FLAGS = {
    "--env": (
        "env.name",
        "env: a registered name (switch, resource_grid, a plugin's), a PettingZoo id"
        " (relnet/Switch-v0), a module with parallel_env (mpe2.simple_spread_v4) or"
        " module:callable",
    ),
    "--n-agents": ("env.kwargs.n_agents", "Switch: number of agents (2-4)"),
    "--scenario": ("env.kwargs.scenario", "ResourceGrid scenario, e.g. rc"),
    "--graph": ("reward.graph", "relational graph: a registered name or a JSON/YAML file"),
    "--aggregator": ("reward.aggregator", "reward aggregator: relational or sum"),
    "--mixer": ("mixer.name", "value mixer: vdn, qmix, qmix_bounded or none"),
    "--episodes": ("run.episodes", "training episodes per seed (default: the env's budget)"),
    "--workers": (
        "run.workers",
        "worker processes to split the seeds over (default: one per available core, at most"
        " one per seed; every seed's numbers are the same)",
    ),
}


def _seeds(text: str) -> str:
    """``N`` means seeds 0..N-1; otherwise a comma list of seeds and ``A-B`` ranges
    (inclusive): ``7,`` is seed 7 alone, ``10-19`` ten seeds, ``0,5-7`` four."""
    text = text.strip()
    if text.isdigit():
        if int(text) < 1:
            raise UsageError(f"--seeds: expected a positive count, got {text!r}")
        return ",".join(str(s) for s in range(int(text)))
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        first, dash, last = part.partition("-")
        if not first.isdigit() or (dash and not last.isdigit()):
            raise UsageError(
                f"--seeds: expected a count, a comma list or ranges like 10-19, got {text!r}"
            )
        if dash and int(last) < int(first):
            raise UsageError(f"--seeds: empty range {part!r}")
        seeds += range(int(first), int(last if dash else first) + 1)
    if not seeds:
        raise UsageError(f"--seeds: no seeds in {text!r}")
    return ",".join(map(str, seeds))


# What each command's --help shows under "examples:" (tests/cli/test_cli.py parses
# every line; "relnet graphs" gets those of its two subcommands).
EXAMPLES = {
    "relnet": [
        (
            "the paper's Switch-2 experiment with graph (b): 10 seeds, 3-7 minutes",
            "relnet train --experiment switch2-b --seeds 10 --out runs/switch2_b",
        ),
        (
            "the exact optimum of Switch-3 under graph (g)",
            "relnet solve --env switch --n-agents 3 --graph g --json",
        ),
        ("every command's options and examples", "relnet train --help"),
    ],
    "train": [
        (
            "a paper experiment's preset (relnet reproduce --list names them), seeds 0-9",
            "relnet train --experiment switch2-b --seeds 10 --out runs/switch2_b",
        ),
        (
            "the same command again after an interruption",
            "relnet train --experiment switch2-b --seeds 10 --out runs/switch2_b --resume",
        ),
        (
            "ten more seeds of it, 10 to 19",
            "relnet train --experiment switch2-b --seeds 10-19 --out runs/switch2_b_more",
        ),
        (
            "a setting of your own: ResourceGrid rc, graph (c), 5 seeds",
            "relnet train --env resource_grid --scenario rc --graph c --seeds 5 --out runs/rc_c",
        ),
        (
            "any PettingZoo env (here MPE's, pip install mpe2), with its keyword arguments",
            "relnet train --env mpe2.simple_spread_v4 --env-arg N=3 --seeds 10 --out runs/spread",
        ),
        (
            "switch2-b's seeds over two worker processes (the same numbers, byte for byte)",
            "relnet train --experiment switch2-b --seeds 10 --workers 2 --out runs/switch2_b2",
        ),
        (
            "... or over two Ray tasks on a running cluster",
            "relnet train --experiment switch2-b --seeds 10 --workers 2 --backend ray"
            " --address HOST:6379 --out runs/switch2_b_ray",
        ),
        (
            "recurrent agents and double Q-learning, by config keys",
            "relnet train --env switch --graph b --set network.kind=gru"
            " --set learner.double_q=true --out runs/b_gru",
        ),
    ],
    "eval": [
        (
            "mean greedy return per seed over 100 episodes, with 95% CIs",
            "relnet eval runs/switch2_b --episodes 100",
        ),
        (
            "an animation of seed 0's greedy episode",
            "relnet eval runs/switch2_b --render switch2_b.gif",
        ),
        (
            "can any agent alone do better? (each one's exact best response to the others)",
            "relnet eval runs/switch2_b --best-response",
        ),
    ],
    "graphs list": [("the registered graphs and their reward weights", "relnet graphs list")],
    "graphs show": [
        (
            "graph (g)'s matrix, checked against Switch with 3 agents",
            "relnet graphs show g --env switch --env-arg n_agents=3",
        ),
        (
            "a graph file against an env's agents (in a checkout, with mpe2)",
            "relnet graphs show benchmarks/graphs/simple_spread_a0_cares_a1.json"
            " --env mpe2.simple_spread_v4",
        ),
    ],
    "solve": [
        (
            "Switch-3's optimal outcome under graph (g)",
            "relnet solve --env switch --n-agents 3 --graph g --json",
        ),
        (
            "ResourceGrid rc_bc with explicit reward weights",
            "relnet solve --env resource_grid --scenario rc_bc --weights 1,1",
        ),
    ],
    "sweep": [
        (
            "Switch-2: who crosses first as red's weight goes from 0 to 3 (blue's 1)",
            "relnet sweep --env switch --n-agents 2 --weight red=0:3:31 --out runs/sweep_red",
        ),
        (
            "Switch-3 around graph (g): red's and blue's weights on a grid, green's from (g)",
            "relnet sweep --env switch --n-agents 3 --graph g --weight red=0:1:11"
            " --weight blue=1:3:11 --out runs/sweep_g",
        ),
        (
            "and trained: switch2-b's preset at 7 weights of red, 10 seeds each, on Ray",
            "relnet sweep --experiment switch2-b --weight red=0.5:2:7 --train --seeds 10"
            " --backend ray --out runs/sweep_trained",
        ),
        (
            "an env without a solver (LBF): trained alone, each point's final returns",
            "relnet sweep --env lbforaging:Foraging-5x5-2p-1f-v3 --weight agent_0=0:2:5"
            " --train --seeds 5 --out runs/sweep_lbf",
        ),
    ],
    "design": [
        (
            "Switch-3: weights that make green, blue, red cross in that order, as a graph file",
            "relnet design --env switch --n-agents 3 --order green,blue,red --out g2.json",
        ),
        (
            "a graph with more margin for switch3-g's outcome, trained as its preset, 10 seeds",
            "relnet design --experiment switch3-g --verify --seeds 10 --out runs/design_g",
        ),
        (
            "ResourceGrid rc_bc: red gets 5 and blue 8",
            "relnet design --env resource_grid --scenario rc_bc --want red=5,blue=8",
        ),
        (
            "weights under which the seeds a run left stuck short of the want could move on",
            "relnet design --experiment switch3-f --avoid runs/switch3_f --verify --out runs/f2",
        ),
        (
            "weights kept in the wanted order of arrival, the first to cross weighted most",
            "relnet design --env switch --n-agents 3 --order green,blue,red --ranked --out g3.json",
        ),
    ],
    "reproduce": [
        ("the experiments of the paper's Tables I and II", "relnet reproduce --list"),
        (
            "your rerun beside the committed results (exit status 1 where they differ)",
            "relnet reproduce --check results/mine",
        ),
        (
            "two of them, 10 seeds each, then their tables and figures",
            "relnet reproduce switch2-b rc-c --seeds 10 --out results/mine",
        ),
        (
            "a quick preview: 2 seeds, 20 episodes",
            "relnet reproduce rc-c --seeds 2 --episodes 20 --out /tmp/preview",
        ),
    ],
    "report": [
        (
            "rebuild results.md, results.json and figures/ from the committed runs",
            "relnet report results/paper",
        ),
    ],
}


def _examples(*commands: str) -> str:
    """The "examples:" section of an epilog: each example's comment, then the command."""
    lines = ["examples:"]
    for command in commands:
        for comment, example in EXAMPLES[command]:
            lines += [f"  # {comment}", f"  {example}"]
    return "\n".join(lines)


def _description(doc: str) -> str:
    """A docstring as a --help description: plain text, each paragraph wrapped."""
    paragraphs = inspect.cleandoc(plain_text(doc)).split("\n\n")
    return "\n\n".join(textwrap.fill(" ".join(p.split()), 79) for p in paragraphs)


def _command(sub: argparse._SubParsersAction, name: str, text: str, **kwargs) -> _Parser:
    """A subcommand whose --help starts with ``text`` and ends with its examples."""
    epilog = _examples(*kwargs.pop("examples", [name]))
    if "epilog" in kwargs:
        epilog += "\n\n" + kwargs.pop("epilog")
    return sub.add_parser(
        name,
        help=text,
        description=text[0].upper() + text[1:] + ".",
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        **kwargs,
    )


def _add_train(sub: argparse._SubParsersAction) -> None:
    """``relnet train``: the flags that set config keys, then the run's own."""
    train = _command(
        sub,
        "train",
        "train a population of seeds",
        epilog="config keys for --set (and for --config files, as nested sections):\n"
        + describe_keys(),
    )
    for flag, (key, text) in TRAIN_FLAGS.items():
        train.add_argument(flag, dest=key, metavar=flag[2:].upper().replace("-", "_"), help=text)
    train.add_argument(
        "--env-arg",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a keyword argument of the env's constructor (repeatable; YAML scalar values)",
    )
    train.add_argument(
        "--experiment",
        metavar="ID",
        help="start from a paper experiment's preset (see relnet reproduce --list)",
    )
    train.add_argument(
        "--seeds", help="N (seeds 0..N-1), or a comma list of seeds and ranges: 7, / 10-19 / 0,5-7"
    )
    train.add_argument(
        "--freeze",
        action="append",
        default=[],
        metavar="AGENT@EPISODE",
        help="stop updating AGENT's network after EPISODE (repeatable)",
    )
    train.add_argument("--config", help="YAML/JSON file of config sections")
    train.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any config key (repeatable), e.g. learner.lr=5e-4",
    )
    train.add_argument("--out", default="runs/latest", help="run directory (default runs/latest)")
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint (same config required)",
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local (default): the workers are processes here; ray: each worker's seeds a"
        " Ray task (same numbers)",
    )
    train.add_argument("--address", help="ray: address of a running cluster to join")


def _add_eval(sub: argparse._SubParsersAction) -> None:
    """``relnet eval``."""
    ev = _command(sub, "eval", "greedy episodes from a run directory's checkpoint")
    ev.add_argument("run_dir")
    ev.add_argument("--episodes", type=int, default=1, help="greedy episodes per seed (default 1)")
    ev.add_argument("--render", metavar="OUT.gif", help="save an animation of seed 0's episode")
    ev.add_argument(
        "--best-response",
        action="store_true",
        help="each agent's exact best response to the others' greedy policies: is the team"
        " at an equilibrium of its team game? (worlds with a core, feed-forward agents)",
    )


def _add_graphs(sub: argparse._SubParsersAction) -> None:
    """``relnet graphs list|show``."""
    graphs = _command(
        sub, "graphs", "list or show relational graphs", examples=["graphs list", "graphs show"]
    )
    gsub = graphs.add_subparsers(dest="graphs_command", required=True, parser_class=_Parser)
    _command(gsub, "list", "registered graph names", examples=["graphs list"])
    show = _command(
        gsub,
        "show",
        "a graph's matrix and each agent's reward weight",
        examples=["graphs show"],
    )
    show.add_argument("graph", metavar="NAME|FILE")
    show.add_argument("--env", metavar="SPEC", help="check the graph against this env's agents")
    show.add_argument(
        "--env-arg", action="append", default=[], metavar="KEY=VALUE", help="env keyword argument"
    )


def _add_core_env(
    parser: argparse.ArgumentParser, env_help: str = "an env with a vectorised core"
) -> None:
    """The flags that name a world with a vectorised core (what the solver reads)."""
    parser.add_argument("--env", default="switch", help=env_help)
    parser.add_argument("--n-agents", type=int, help="Switch: number of agents (2-4)")
    parser.add_argument("--scenario", help="ResourceGrid scenario, e.g. rc")
    parser.add_argument(
        "--env-arg", action="append", default=[], metavar="KEY=VALUE", help="env keyword argument"
    )


def _add_solve(sub: argparse._SubParsersAction) -> None:
    """``relnet solve``."""
    solve = _command(sub, "solve", "exact optimum of a world under a weighted team reward")
    _add_core_env(solve)
    group = solve.add_mutually_exclusive_group()
    group.add_argument("--weights", help="comma list, one reward weight c_j per agent")
    group.add_argument("--graph", metavar="NAME|FILE", help="take the weights from a graph")
    solve.add_argument("--gamma", type=float, default=0.99)
    solve.add_argument("--json", action="store_true", help="print JSON")


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    """``relnet sweep``."""
    sweep = _command(sub, "sweep", "the solver's optimal outcome over a grid of reward weights")
    _add_core_env(sweep, "an env; one without a vectorised core (LBF, MPE, yours) with --train")
    sweep.add_argument(
        "--weight",
        action="append",
        default=[],
        metavar="AGENT=START:STOP:N",
        help="sweep AGENT's weight over N values (ends included), or fix it (AGENT=VALUE);"
        " one or two agents swept",
    )
    sweep.add_argument(
        "--graph", metavar="NAME|FILE", help="the other agents' weights (default: 1 each)"
    )
    sweep.add_argument("--gamma", type=float, help="default: the world's trained gamma")
    sweep.add_argument("--out", help="write sweep.json, sweep.csv and sweep.png here")
    _add_training_check(
        sweep, "--train", "train every point (one population, --out/population), count its seeds"
    )
    sweep.add_argument(
        "--train-every",
        type=int,
        default=1,
        metavar="K",
        help="with --train: train every K-th value of each swept axis (from its first), the"
        " solver still at every point",
    )


def _add_training_check(parser: argparse.ArgumentParser, flag: str, text: str) -> None:
    """The flags of a command that checks the solver's answer by training (``flag``)."""
    parser.add_argument(
        "--experiment", metavar="ID", help="a paper experiment's world and preset (to train)"
    )
    parser.add_argument(flag, dest="train", action="store_true", help=text)
    parser.add_argument("--seeds", type=int, default=10, help="seeds per trained run (10)")
    parser.add_argument("--episodes", type=int, help="budget (default: the preset's)")
    parser.add_argument("--backend", choices=["local", "ray"], default="local")
    parser.add_argument("--address", help="a running Ray cluster's address (--backend ray)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key of the trained runs (repeatable), e.g. run.numerics=native",
    )


def _add_design(sub: argparse._SubParsersAction) -> None:
    """``relnet design``."""
    design = _command(
        sub, "design", "the reward weights that make a wanted outcome the team's optimum"
    )
    _add_core_env(design)
    design.add_argument(
        "--want",
        action="append",
        default=[],
        metavar="AGENT=VALUE",
        help="a condition on an agent's return: =, >=, <=, > or <; comma lists and repeats",
    )
    design.add_argument(
        "--order", metavar="A,B,...", help="these agents' returns descending (Switch: arrival)"
    )
    design.add_argument("--gamma", type=float, help="default: the world's trained gamma")
    design.add_argument(
        "--ranked",
        action="store_true",
        help="keep the weights in the want's order (who should get more, weighted more)",
    )
    design.add_argument(
        "--out",
        help="write the graph here (FILE.json), or with --verify a directory (designed.json,"
        " design.json, the training run)",
    )
    design.add_argument(
        "--avoid",
        metavar="RUN_DIR",
        help="a finished run of this world: among the weights with the want optimal, prefer"
        " those where its seeds stuck short of the want at an equilibrium stop being one",
    )
    _add_training_check(design, "--verify", "train the preset with the graph, count its seeds")


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    """``relnet reproduce`` and ``relnet report``."""
    rep = _command(sub, "reproduce", "run the paper's experiments, then write the report")
    rep.add_argument("ids", nargs="*", metavar="ID", help="experiment ids (default: all)")
    rep.add_argument(
        "--seeds",
        default="10",
        help="N (seeds 0..N-1, default 10), or a comma list of seeds and ranges: 7, / 10-19",
    )
    rep.add_argument("--out", default="results/paper", help="output directory")
    rep.add_argument("--backend", default="local", help="local (default) or ray")
    rep.add_argument("--address", help="ray: address of a running cluster to join")
    rep.add_argument("--episodes", type=int, help="override every budget (previews, smoke tests)")
    rep.add_argument("--list", action="store_true", help="list the experiments and exit")
    rep.add_argument(
        "--no-merge",
        dest="merged",
        action="store_false",
        help="train each experiment as its own population (default: those that differ only"
        " in their graph train as one, each run directory the same bytes)",
    )
    rep.add_argument(
        "--check",
        metavar="DIR",
        help="compare a finished reproduction in DIR with --against (bytes where both ran"
        " portable numerics on the same torch, else statistics); exit status 1 if they differ",
    )
    rep.add_argument(
        "--against",
        default="results/paper",
        metavar="DIR",
        help="--check: the results to compare with (default results/paper, the committed ones)",
    )

    report = _command(sub, "report", "rebuild tables and figures from finished runs")
    report.add_argument("dirs", nargs="+", metavar="DIR", help="reproduce output directories")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="relnet",
        description=_description(__doc__),
        epilog=_examples("relnet"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    for add in (
        _add_train,
        _add_eval,
        _add_graphs,
        _add_solve,
        _add_sweep,
        _add_design,
        _add_reproduce,
    ):
        add(sub)
    return parser


def _train_config(args: argparse.Namespace) -> TrainConfig:
    """Defaults (or an experiment's preset), then the config file, then the flags, then
    ``--set`` (last wins)."""
    config = TrainConfig()
    if args.experiment:
        from relnet_marl.experiments import EXPERIMENTS

        if args.experiment not in EXPERIMENTS:
            raise UsageError(
                f"unknown experiment {args.experiment!r} (known: {', '.join(EXPERIMENTS)})"
            )
        config = EXPERIMENTS[args.experiment].config(seeds=(0,))
    if args.config:
        config.update(load_config_file(args.config))
    for key, _ in TRAIN_FLAGS.values():
        value = getattr(args, key)
        if value is not None:
            config.set(key, value)
    _set_env_args(config, args.env_arg)
    if args.seeds is not None:
        config.set("run.seeds", _seeds(args.seeds))
    if args.freeze:
        config.set("run.freeze", ",".join(args.freeze))
    _apply_sets(config, args.set)
    return config


def _apply_sets(config: TrainConfig, items: list[str]) -> None:
    """``--set KEY=VALUE`` overrides, in the order given."""
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--set expects KEY=VALUE, got {item!r}")
        config.set(key.strip(), value.strip())


def _format_final(summary: dict) -> str:
    lines = [f"{'agent':8} {'mean':>8} {'ci95':>7}  per seed"]
    for agent, stats in summary["final"].items():
        per_seed = " ".join("failed" if v is None else f"{v:.2f}" for v in stats["per_seed"])
        if stats["mean"] is None:  # every seed failed
            lines.append(f"{agent:8} {'-':>8} {'-':>7}  {per_seed}")
        else:
            lines.append(f"{agent:8} {stats['mean']:8.2f} {stats['ci95']:7.2f}  {per_seed}")
    return "\n".join(lines)


def _print_finished(out: Path) -> None:
    """``--resume`` of a finished run: nothing to train, its final result again."""
    from relnet_marl.run.directory import RunDir

    print(f"{out} is finished; its final greedy rewards:", file=sys.stderr)
    print(_format_final(RunDir(out).read_summary()))


def _cmd_train(args: argparse.Namespace) -> None:
    from relnet_marl.run.directory import RunDir
    from relnet_marl.run.session import open_or_resume
    from relnet_marl.workers import planned_workers, train_split

    config, out = _train_config(args), Path(args.out)
    if args.address and args.backend != "ray":
        raise UsageError("--address needs --backend ray")
    workers = planned_workers(config, out, args.resume)
    if workers > 1 or args.backend == "ray":
        if args.resume and RunDir(out).is_finished():
            _print_finished(out)
            return
        print(
            f"training {config.mixer.name} on {config.env.name}, seeds {list(config.run.seeds)}"
            f" over {workers} worker(s) ({args.backend}) -> {args.out}",
            file=sys.stderr,
        )
        log = functools.partial(print, file=sys.stderr)
        summary = train_split(
            config,
            out,
            args.resume,
            log,
            backend=args.backend,
            address=args.address,
            progress=not args.no_progress,
            workers=workers,
        )
        print(_format_final(summary))
        _print_steps(summary)
        _warn_if_rising(out, list(summary["final"]))
        return
    run = open_or_resume(config, out, "resume" if args.resume else "refuse")
    if run.finished:
        _print_finished(out)
        return
    trainer = run.trainer
    state = f"from episode {trainer.episode}" if run.resumed else f"{trainer.episodes} episodes"
    print(
        f"training {trainer.config.mixer.name} on {trainer.config.env.name} with graph "
        f"{trainer.graph.name!r} (weights {trainer.graph.weights().tolist()}), "
        + "".join(
            f"seed {seed} {g.name!r} (weights {g.weights().tolist()}), "
            for seed, g in trainer.seed_graphs.items()
        )
        + f"seeds {trainer.seeds}, {state} -> {args.out}",
        file=sys.stderr,
    )
    summary = run.train(progress=not args.no_progress)
    print(_format_final(summary))
    _print_steps(summary)
    for seed, why in summary["failed"].items():
        print(f"relnet: seed {seed} failed: {why}", file=sys.stderr)
    _warn_if_rising(out, trainer.agents)


def _print_steps(summary: dict) -> None:
    """The budget in the unit other toolkits state it in: training steps per seed."""
    steps = summary["env_steps"]
    if steps and None not in steps:
        low, high = min(steps), max(steps)
        spread = "" if low == high else f" ({low:,} to {high:,})"
        mean = sum(steps) / len(steps)
        print(
            f"{summary['episodes']:,} episodes: {mean:,.0f} training steps per seed{spread}",
            file=sys.stderr,
        )


def _warn_if_rising(out: Path, agents: Sequence[str]) -> None:
    from relnet_marl.report import rising_at_end

    warning = rising_at_end(out, agents)
    if warning is not None:
        print(f"relnet: warning: {warning}", file=sys.stderr)


def _cmd_eval(args: argparse.Namespace) -> None:
    from relnet_marl.run.session import load_trainers
    from relnet_marl.stats import mean_ci95

    if args.episodes < 1:
        raise UsageError(f"--episodes must be positive, got {args.episodes}")
    trainers = load_trainers(args.run_dir)
    trainer = trainers[0]
    found = _best_responses(trainers) if args.best_response else None
    seeds = [seed for t in trainers for seed in t.seeds]
    returns_ESA = np.concatenate([t.evaluate(args.episodes) for t in trainers], axis=1)
    per_episode = f", ±95% CI over its {args.episodes} episodes" if args.episodes > 1 else ""
    print(f"greedy returns per seed (mean{per_episode})", file=sys.stderr)
    width = max(8, *(len(a) for a in trainer.agents)) + (8 if args.episodes > 1 else 0)
    print(f"{'seed':>6} " + " ".join(f"{a:>{width}}" for a in trainer.agents))
    for s, seed in enumerate(seeds):
        cells = [mean_ci95(returns_ESA[:, s, i].tolist()) for i in range(len(trainer.agents))]
        text = [f"{m:.2f}" + (f" ±{h:.2f}" if args.episodes > 1 else "") for m, h in cells]
        print(f"{seed:>6} " + " ".join(f"{t:>{width}}" for t in text))
    over_seeds = [mean_ci95(col.tolist()) for col in returns_ESA.mean(0).T]
    print(f"{'mean':>6} " + " ".join(f"{m:>{width}.2f}" for m, _ in over_seeds))
    print(f"{'ci95':>6} " + " ".join(f"{h:>{width}.2f}" for _, h in over_seeds))
    if found is not None:
        from relnet_marl import best_response

        print(
            f"best responses (gamma {trainer.config.learner.gamma:g}): each agent's gain in"
            " team value over its greedy policy, the others' fixed",
            file=sys.stderr,
        )
        print("\n".join(best_response.lines(found, trainer.agents)))
    if args.render:
        from relnet_marl.render import render_episode

        render_episode(trainer, Path(args.render))
        print(f"wrote {args.render}", file=sys.stderr)


def _best_responses(trainers: list) -> list:
    """Every seed's ``best_response.Response``; one line naming why not, else."""
    from relnet_marl import best_response

    try:
        return best_response.of_trainers(trainers)
    except best_response.UnsupportedRunError as exc:
        raise UsageError(f"--best-response: {exc}") from None


def _graph_text(graph: RelationalGraph) -> str:
    agents = graph.agents
    width = max(8, *(len(a) + 1 for a in agents))
    lines = [f"graph {graph.name!r}: w[i -> j] (row i cares about column j)"]
    lines.append(" " * width + "".join(f"{a:>{width}}" for a in agents))
    for name, row in zip(agents, graph.matrix(), strict=True):
        lines.append(f"{name:<{width}}" + "".join(f"{v:>{width}g}" for v in row))
    lines.append("reward weight c_j = sum_i w_ij:")
    lines += [f"  {a}: {c:g}" for a, c in zip(agents, graph.weights(), strict=True)]
    return "\n".join(lines)


def _cmd_graphs(args: argparse.Namespace) -> None:
    if args.graphs_command == "list":
        for name in GRAPHS.names():
            graph = resolve_graph(name)
            weights = ", ".join(
                f"{a}={c:g}" for a, c in zip(graph.agents, graph.weights(), strict=True)
            )
            print(f"{name:10} {weights}")
    else:
        graph = resolve_graph(args.graph)
        if args.env:
            from relnet_marl.envs import make_env

            env = make_env(_env_config(args))
            graph = graph.for_agents(tuple(env.possible_agents))
            print(f"{args.graph!r} fits {args.env!r}: agents {list(env.possible_agents)}")
        print(_graph_text(graph))


def _set_env_args(config: TrainConfig, items: Sequence[str]) -> None:
    """``--env-arg KEY=VALUE`` items into ``env.kwargs``."""
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--env-arg expects KEY=VALUE, got {item!r}")
        config.set(f"env.kwargs.{key.strip()}", value.strip())


def _env_config(args: argparse.Namespace) -> EnvConfig:
    """The env that ``--env``, ``--n-agents``, ``--scenario`` and ``--env-arg`` name."""
    config = TrainConfig()
    config.set("env.name", args.env)
    for flag, key in (("n_agents", "n_agents"), ("scenario", "scenario")):
        if getattr(args, flag, None) is not None:
            config.set(f"env.kwargs.{key}", getattr(args, flag))
    _set_env_args(config, args.env_arg)
    return config.env


def _cmd_solve(args: argparse.Namespace) -> None:
    from relnet_envs.solver import solve
    from relnet_marl.envs import make_core

    core = make_core(_env_config(args))
    if args.graph:
        weights = resolve_graph(args.graph).for_agents(core.agents).weights().tolist()
    elif args.weights:
        try:
            weights = [float(w) for w in args.weights.split(",")]
        except ValueError:
            raise UsageError(
                f"--weights: expected a comma list of numbers, got {args.weights!r}"
            ) from None
    else:
        weights = [1.0] * core.n_agents
    solution = solve(core, weights, gamma=args.gamma)
    if args.json:
        print(json.dumps({"team_value": solution.team_value, "outcomes": solution.outcomes}))
        return
    print(f"team value {solution.team_value:.6g} (weights {weights}, gamma {args.gamma})")
    for outcome in solution.outcomes:
        print("  " + " ".join(f"{a}={v:.2f}" for a, v in outcome.items()))


def _cmd_sweep(args: argparse.Namespace) -> None:
    from relnet_envs.solver import enumerate_states
    from relnet_marl import sweep
    from relnet_marl.envs import lookup, make_core, make_env

    config, gamma = _checked_world(args, "--train")
    core = make_core(config.env) if lookup(config.env.name).core is not None else None
    if core is None and not args.train:
        raise UsageError(
            f"env {config.env.name!r} has no vectorised core, so no solver map: sweep it by"
            " training (--train --seeds N --out DIR)"
        )
    if core is None and args.train_every != 1:
        raise UsageError("--train-every thins a solver map's trained points; this env has no map")
    agents = core.agents if core is not None else make_env(config.env).possible_agents
    base = {}
    if args.graph:
        graph = resolve_graph(args.graph).for_agents(agents)
        base = dict(zip(agents, graph.weights().tolist(), strict=True))
    axes, points = sweep.weight_grid(agents, base, args.weight)
    trained = sweep.trained_points(axes, args.train_every)
    if core is not None:
        result = sweep.sweep(enumerate_states(core), points, gamma)
    else:
        result = sweep.unsolved(agents, points, gamma)
    if args.train:
        out = Path(args.out)
        sweep.train_points(result, config, out, lambda c, d: _train_resumable(args, c, d), trained)
    print("\n".join(sweep.summary_lines(result)))
    if args.out:
        sweep.write(Path(args.out), result, axes)
        print(f"wrote {args.out}/sweep.json, sweep.csv, sweep.png", file=sys.stderr)


def _cmd_design(args: argparse.Namespace) -> int:
    from relnet_envs.solver import enumerate_states
    from relnet_marl import design
    from relnet_marl.envs import make_core

    config, gamma = _checked_world(args, "--verify")
    core = make_core(config.env)
    if args.experiment and not args.want and args.order is None:
        want = _experiment_outcome(config, core, gamma)
    else:
        want = design.parse_want(args.want, args.order, core.agents)
    model = enumerate_states(core)
    policies = design.Policies(tuple(core.agents), want, ranked=args.ranked)
    result = design.design(model, want, gamma, policies=policies)
    if args.avoid:
        result = _away_from(Path(args.avoid), model, result, policies)
    print("\n".join(design.summary_lines(result)))
    if args.out and not args.train:
        design.write_graph(Path(args.out), result)
        print(f"wrote {args.out} (use it with --graph {args.out})", file=sys.stderr)
    if not args.train:
        return 0
    out = Path(args.out)
    config.reward.graph = str(design.write_graph(out / "designed.json", result))
    summary = _train_resumable(args, config, out / "run")
    share = design.verified(result, want, summary)
    share |= _equilibria(out / "run")
    design.write_result(out / "design.json", result, share)
    print("\n".join(design.verified_lines(share)))
    return 0


def _away_from(run_dir: Path, model: JointModel, result: Design, policies: Policies) -> Design:
    """``design.away_from`` the traps of ``run_dir`` (unchanged if it has none)."""
    from relnet_marl import best_response, design
    from relnet_marl.envs import make_core
    from relnet_marl.run.directory import RunDir

    run = RunDir(run_dir)
    if not run.is_finished():
        raise UsageError(f"--avoid {run_dir}: not a finished run (no {RunDir.SUMMARY})")
    try:
        core = make_core(run.read_config().env)
    except ValueError as exc:  # an env without a core
        raise UsageError(f"--avoid {run_dir}: {exc}") from None
    ours = model.core
    if (type(core), core.agents, core.max_steps) != (type(ours), ours.agents, ours.max_steps) or (
        core.encode(core.reset(1)) != ours.encode(ours.reset(1))
    ).any():
        raise UsageError(f"--avoid {run_dir}: a run of another world than the design's")
    try:
        traps = best_response.traps(run_dir, lambda o: not policies.want.holds(o))
    except best_response.UnsupportedRunError as exc:
        raise UsageError(f"--avoid {run_dir}: {exc}") from None
    seeds = f"{len(traps)} seed{'s' if len(traps) != 1 else ''}"
    print(f"--avoid: {seeds} of {run_dir} stuck short of the want", file=sys.stderr)
    return design.away_from(model, result, policies, traps) if traps else result


def _equilibria(run_dir: Path) -> dict:
    """Which trained seeds are at an equilibrium of their team game (``{}`` where best
    responses cannot be computed, with a note)."""
    from relnet_marl import best_response
    from relnet_marl.run.session import load_trainers

    trainers = load_trainers(run_dir)
    try:
        found = best_response.of_trainers(trainers)
    except best_response.UnsupportedRunError as exc:
        print(f"relnet: note: no best responses: {exc}", file=sys.stderr)
        return {}
    return {"equilibrium_per_seed": [r.equilibrium for r in found]}


def _experiment_outcome(config: TrainConfig, core: VectorCore, gamma: float) -> Want:
    """The outcome an experiment's own graph makes optimal, as a want (``design``'s
    default with ``--experiment``: a graph with more margin for the same behaviour)."""
    from relnet_envs.solver import solve
    from relnet_marl import design

    weights = resolve_graph(config.reward.graph).for_agents(core.agents).weights()
    outcomes = solve(core, weights.tolist(), gamma=gamma).outcomes
    if len(outcomes) != 1:
        raise UsageError(
            f"graph {config.reward.graph!r} has {len(outcomes)} tied optima: say which is"
            " wanted (--want, --order)"
        )
    want = design.exactly(outcomes[0])
    print(f"wanted: the outcome graph {config.reward.graph!r} makes optimal", file=sys.stderr)
    return want


def _checked_world(args: argparse.Namespace, flag: str) -> tuple[TrainConfig, float]:
    """The world (and, to train, the preset) of ``solve``-like commands that can check
    their answer by training: ``--experiment``'s, else the env flags' with its defaults;
    and the discount the solver uses (the one training would)."""
    from relnet_marl.envs import resolve_config
    from relnet_marl.experiments import EXPERIMENTS

    if args.train and not args.out:
        raise UsageError(f"{flag} needs --out DIR for the training runs")
    if args.address and args.backend != "ray":
        raise UsageError("--address needs --backend ray")
    seeds = tuple(range(args.seeds))
    if args.experiment:
        if args.experiment not in EXPERIMENTS:
            raise UsageError(f"no experiment {args.experiment!r} (relnet reproduce --list)")
        config = EXPERIMENTS[args.experiment].config(seeds=seeds)
    else:
        config = TrainConfig()
        config.env = _env_config(args)
        config.run.seeds = seeds
    if args.episodes is not None:  # 0 too: refused by the config's checks, not ignored
        config.run.episodes = args.episodes
    _apply_sets(config, args.set)
    resolved = resolve_config(config)
    validate(resolved)  # before any training: one line, nothing written
    gamma = resolved.learner.gamma if args.gamma is None else args.gamma
    return config, gamma


def _train_resumable(args: argparse.Namespace, config: TrainConfig, run_dir: Path) -> dict:
    """Train ``config`` into ``run_dir`` (resumed, or kept when finished), split over the
    planned workers on ``--backend``; its summary."""
    from relnet_marl.run.directory import RunDir
    from relnet_marl.workers import planned_workers, train_split

    if RunDir(run_dir).is_finished_run_of(config):
        return RunDir(run_dir).read_summary()
    workers = planned_workers(config, run_dir, resume=True)
    log = functools.partial(print, file=sys.stderr)
    return train_split(
        config, run_dir, True, log, backend=args.backend, address=args.address, workers=workers
    )


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from relnet_marl.experiments import EXPERIMENTS
    from relnet_marl.reproduce import reproduce

    if args.check:
        from relnet_marl.compare import check, table

        checks = check(Path(args.check), Path(args.against))
        print(table(checks))
        differ = [c.id for c in checks if c.verdict == "DIFFERS"]
        if differ:
            print(
                f"relnet: {len(differ)} experiment(s) differ: {', '.join(differ)}", file=sys.stderr
            )
        return 1 if differ else 0
    if args.list:
        for exp in EXPERIMENTS.values():
            where = exp.scenario or f"{exp.n_agents} agents"
            freeze = f", freeze {','.join(exp.freeze)}" if exp.freeze else ""
            print(f"{exp.id:18} {exp.env} {where}, graph {exp.graph}, {exp.episodes} ep{freeze}")
        return 0
    if args.episodes is not None and args.episodes < 1:
        raise UsageError(f"--episodes must be positive, got {args.episodes}")
    seeds = [int(s) for s in _seeds(args.seeds).split(",")]
    outcomes = reproduce(
        args.ids,
        seeds,
        args.out,
        backend=args.backend,
        address=args.address,
        episodes=args.episodes,
        merged=args.merged,
    )
    print((Path(args.out) / "results.md").read_text())
    failed = [o for o in outcomes if o.status == "failed"]
    for o in failed:
        print(f"relnet: experiment {o.id} failed: {o.error}", file=sys.stderr)
    return 0


def _cmd_report(args: argparse.Namespace) -> None:
    from relnet_marl.report import build_report

    for directory in args.dirs:
        if not (Path(directory) / "runs").is_dir():
            raise UsageError(f"{directory!r} holds no runs/ (not a reproduce output directory)")
        build_report(Path(directory))
        print((Path(directory) / "results.md").read_text())


COMMANDS = {
    "train": _cmd_train,
    "eval": _cmd_eval,
    "graphs": _cmd_graphs,
    "solve": _cmd_solve,
    "sweep": _cmd_sweep,
    "design": _cmd_design,
    "reproduce": _cmd_reproduce,
    "report": _cmd_report,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``relnet`` console script; returns the exit status."""
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        status = COMMANDS[args.command](args)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
    except BrokenPipeError:
        # The reader went away (``relnet ... | head``): nothing is wrong, nothing to say.
        # Point stdout at devnull so the interpreter's own final flush fails no more.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # as a shell reports a command ended by SIGPIPE
    except (UsageError, ConfigError, ValueError, OSError) as exc:
        message = first_line(exc) or type(exc).__name__
        print(f"relnet: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("relnet: interrupted", file=sys.stderr)
        return 130
    return status or 0


if __name__ == "__main__":
    sys.exit(main())
