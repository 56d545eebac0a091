"""Third-party envs: the trained greedy policy against random play, over 10 seeds per env.

relnet trains on any PettingZoo ``ParallelEnv`` through its adapter; this measures
whether that training learns anything on three envs it was not written for:

* ``mpe2.simple_spread_v4`` (3 agents, 5 actions, 25 steps), with VDN and with a
  relational graph (``benchmarks/graphs/simple_spread_a0_cares_a1.json``: agent_0
  also cares about agent_1's reward at 0.5);
* ``mpe2.simple_speaker_listener_v4`` (speaker: 3 observations, 3 actions; listener:
  11 and 5, padded and masked by the adapter), VDN;
* ``pettingzoo.sisl.pursuit_v6`` (8 pursuers, 7x7x3 image observations, 5 actions),
  VDN, with ``max_cycles=100`` (not 500) to fit the time budget.

For every (env, method) a population of seeds is trained with ``relnet_marl.trainer.
Trainer`` into ``--out/<env>-<method>`` (a finished run there with the same config is
reused, a partial one resumed). Then, per seed:

* trained: each of ``load_trainers(run_dir)``'s ``evaluate(E)``, E greedy episodes of the policy at
  the end of training, env reset seeds from the trainer's dedicated evaluation stream;
* random: the same env (same keyword arguments and horizon) in a
  ``relnet_marl.adapter.ParallelVecEnv``, every live agent taking a uniformly random
  allowed action, E episodes, reset seeds and actions from fixed streams of that seed.

The team return of an episode is the sum of every agent's env reward (not the
relational reward the graph run optimises); a seed's value is the mean over its E
episodes; the table reports the mean over seeds with a Student-t 95% interval
(``relnet_marl.stats.mean_ci95``), and the per-seed difference trained - random with
its interval. Per-agent returns are in the JSON.

    python benchmarks/third_party.py                    # what results/third_party holds
    python benchmarks/third_party.py --envs simple_spread --seeds 3 --episodes 100 \\
        --out /tmp/tp --results /tmp/tp --json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from relnet_marl.adapter import ParallelVecEnv
from relnet_marl.config import UNSET_FALLBACKS, ConfigError, EnvConfig, TrainConfig
from relnet_marl.envs import GENERIC, make_env, resolve_config
from relnet_marl.run.directory import RunDir
from relnet_marl.run.session import load_trainers, open_or_resume
from relnet_marl.stats import mean_ci95
from relnet_marl.trainer import Trainer
from relnet_marl.workers import train_split

ROOT = Path(__file__).resolve().parent.parent
GRAPHS_DIR = Path(__file__).resolve().parent / "graphs"
_RESET_PURPOSE, _ACTION_PURPOSE = 101, 102  # the random player's streams, per seed


@dataclass(frozen=True)
class Method:
    """One way to train on an env: a relational graph file (None: self-loops, i.e. VDN)."""

    name: str
    graph: Path | None = None


@dataclass(frozen=True)
class Bench:
    """An env, its keyword arguments, the training budget and settings measured to learn."""

    env: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    episodes: int = 1000
    settings: dict[str, Any] = field(default_factory=dict)
    """Config keys (``section.name``) set on top of relnet's defaults."""
    methods: tuple[Method, ...] = (Method("vdn"),)


PAPER_SETTINGS: dict[str, Any] = {key: UNSET_FALLBACKS[key] for key in GENERIC.settings}
"""The paper's settings, relnet's defaults for every env when results/third_party was
made (since then an env without a registry entry trains with ``envs.GENERIC``;
benchmarks/standard.py measures those): every generic setting pinned back to the paper's
value, so that this benchmark reproduces it whatever the generic defaults become."""

BENCHES: dict[str, Bench] = {
    "simple_spread": Bench(
        env="mpe2.simple_spread_v4",
        episodes=1000,
        settings=PAPER_SETTINGS,
        methods=(
            Method("vdn"),
            Method("relational", GRAPHS_DIR / "simple_spread_a0_cares_a1.json"),
        ),
    ),
    "simple_speaker_listener": Bench(
        env="mpe2.simple_speaker_listener_v4", episodes=1000, settings=PAPER_SETTINGS
    ),
    "pursuit": Bench(
        env="pettingzoo.sisl.pursuit_v6",
        kwargs={"max_cycles": 100},
        episodes=200,
        settings={**PAPER_SETTINGS, "network.shared": True, "run.test_episodes": 2},
    ),
}


NOTES = """\
How the settings were chosen (measured on this machine, 2 cores shared with two other
jobs, before the committed runs; relnet's defaults then were the paper's settings, now
pinned as PAPER_SETTINGS):

- simple_spread and simple_speaker_listener: relnet's defaults (lr 1e-3, target copy
  every 200 episodes, epsilon 1 -> 0.05 over 30% of the budget, 10 gradient steps of
  batch 32 per episode, a 2x128 MLP per agent) at 1000 episodes already beat random in
  every seed; these are the committed runs. Greedy test returns were still improving
  at episode 1000 (simple_spread VDN, mean team test return over seeds: -115 at 50,
  -89 at 350, -69 at 650, -63 at 1000), so a larger budget would give higher numbers.
- pursuit (max_cycles=100, 8 pursuers): 3-seed probes of 150 episodes each (~4 min).
  Defaults (one network per pursuer): trained -62.1 +- 18.6 vs random -73.6 +- 1.1,
  difference 11.5 +- 19.8 (per seed -55.7, -60.2, -70.4). network.shared=true (one
  network for the 8 identical pursuers, one-hot id appended), same seeds: trained
  -50.5 +- 21.8, difference 23.0 +- 21.0 (per seed -50.8, -59.1, -41.6), at the same
  wall time. The committed run uses shared, 200 episodes (planned as ~20 minutes with
  10 seeds; it took 26 minutes, the machine's load was ~4 on 2 cores), and
  run.test_episodes=2 (the in-training greedy tests only; 10 would add ~25% to the wall
  time). Its greedy policy is unstable: the mean team test return over seeds was -67 at
  episode 50, -46 at 100, -51 at 150, -52 at 200, and seeds 0-2 were better at episode
  150 in the probe (-50.8, -59.1, -41.6) than at 200 here (-66.8, -71.8, -50.9).
"""


def train_config(
    bench: Bench, method: Method, seeds: Sequence[int], episodes: int, overrides: Sequence[str]
) -> TrainConfig:
    """The run's config: relnet's defaults, the bench's settings, then ``KEY=VALUE``s."""
    config = TrainConfig()
    config.set("env.name", bench.env)
    config.env.kwargs = dict(bench.kwargs)
    config.run.seeds = tuple(seeds)
    config.run.episodes = episodes
    config.run.tensorboard = False
    if method.graph is not None:
        config.reward.graph = str(method.graph)
    for key, value in bench.settings.items():
        config.set(key, value)
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        config.set(key, value)
    return config


def train(config: TrainConfig, run_dir: Path) -> float:
    """Train (or resume, or reuse) the run in ``run_dir``; its training wall time in s over
    every sitting that trained it, as its checkpoints count it (a run too long for one
    sitting is resumed in the next). ``run.workers`` above 1 splits the seeds over that
    many processes (``relnet train --workers``); the wall time is then the slowest
    group's."""
    wall_file = run_dir / "benchmark_wall.json"
    if (config.run.workers or 1) > 1:
        return _train_split(config, run_dir, wall_file)
    try:
        run = open_or_resume(config, run_dir)
    except ConfigError as exc:
        raise SystemExit(f"{exc} (pass another --out, or remove the directory)") from None
    trainer = run.trainer
    if run.resumed and trainer.episode >= trainer.episodes and wall_file.exists():
        print(f"  {run_dir}: finished run, reused", file=sys.stderr)
        return float(json.loads(wall_file.read_text())["train_wall_s"])
    what = f"resuming at episode {trainer.episode}" if run.resumed else "training"
    print(f"  {run_dir}: {what}, {trainer.episodes} episodes", file=sys.stderr)
    cost = run.train_costed(progress=sys.stderr.isatty())
    wall_file.write_text(
        json.dumps({"train_wall_s": round(cost["wall_s"], 1), "cpu_s": cost["cpu_s"]}) + "\n"
    )
    return cost["wall_s"]


def _train_split(config: TrainConfig, run_dir: Path, wall_file: Path) -> float:
    """``train`` over ``run.workers`` processes: each group's cost from its checkpoint."""

    def log(line: str) -> None:
        print(f"  {line}", file=sys.stderr)

    try:
        train_split(config, run_dir, resume=True, log=log)
    except (ConfigError, ValueError) as exc:
        raise SystemExit(f"{exc} (pass another --out, or remove the directory)") from None
    wall, cpu = checkpoint_cost(run_dir)
    wall_file.write_text(json.dumps({"train_wall_s": round(wall, 1), "cpu_s": cpu}) + "\n")
    return wall


def checkpoint_cost(run_dir: Path) -> tuple[float, float]:
    """What the run had cost at its last checkpoints, over every sitting: wall time (a
    split run's slowest group's) and CPU time (its groups' sum), in s."""
    dirs = RunDir(run_dir).trained_dirs()
    if not all(d.has_checkpoint() for d in dirs):
        raise SystemExit(f"{str(run_dir)!r}: no checkpoint of a run there to report")
    costs = [d.read()[2]["cost"] for d in dirs]
    return max(c["wall_s"] for c in costs), round(sum(c["cpu_s"] for c in costs), 2)


def evaluated(trainers: Sequence[Trainer], episodes: int) -> np.ndarray:
    """``(E, S, A)`` greedy returns of every seed of ``trainers``, in seed order."""
    return np.concatenate([trainer.evaluate(episodes) for trainer in trainers], axis=1)


def random_returns(env_config: EnvConfig, seeds: Sequence[int], episodes: int) -> np.ndarray:
    """``(E, S, A)`` returns of uniformly random allowed actions in one env copy per seed."""
    env = ParallelVecEnv(
        lambda: make_env(env_config),
        len(seeds),
        name=env_config.name,
        max_steps=env_config.max_steps,
    )
    reset_rngs = [np.random.default_rng([seed, _RESET_PURPOSE]) for seed in seeds]
    action_rngs = [np.random.default_rng([seed, _ACTION_PURPOSE]) for seed in seeds]
    S, A, K = len(seeds), len(env.agents), env.n_actions
    out = np.zeros((episodes, S, A))
    try:
        for e in range(episodes):
            step, live_SA = env.reset([int(rng.integers(2**31 - 1)) for rng in reset_rngs])
            for _ in range(env.max_steps):
                if not live_SA.any():
                    break
                u_SAK = np.stack([rng.random((A, K)) for rng in action_rngs])
                action_SA = np.where(step.mask_SAK, u_SAK, -1.0).argmax(2)
                step, reward_SA, term_SA, trunc_SA = env.step(action_SA)
                out[e] += reward_SA
                live_SA = live_SA & ~term_SA & ~trunc_SA
    finally:
        env.close()
    return out


def _ci(values: Sequence[float]) -> dict[str, Any]:
    mean, half = mean_ci95([float(v) for v in values])
    return {"mean": round(mean, 4), "ci95": round(half, 4)}


def compare(
    trained_ESA: np.ndarray, random_ESA: np.ndarray, agents: Sequence[str]
) -> dict[str, Any]:
    """Team and per-agent returns of both players, and the per-seed difference."""
    trained_S, random_S = trained_ESA.sum(2).mean(0), random_ESA.sum(2).mean(0)
    diff_S = trained_S - random_S
    per_agent = {
        agent: {
            "random": _ci(random_ESA[:, :, i].mean(0)),
            "trained": _ci(trained_ESA[:, :, i].mean(0)),
        }
        for i, agent in enumerate(agents)
    }
    return {
        "random": _ci(random_S),
        "trained": _ci(trained_S),
        "difference": _ci(diff_S),
        "seeds_above_random": int((diff_S > 0).sum()),
        "per_seed": {
            "random": [round(float(v), 4) for v in random_S],
            "trained": [round(float(v), 4) for v in trained_S],
        },
        "per_agent": per_agent,
    }


def _pm(d: dict[str, Any]) -> str:
    return f"{d['mean']:.2f} ± {d['ci95']:.2f}"


def markdown(results: dict[str, Any]) -> str:
    """``results.md``: the table and how it was made."""
    rows = [
        "# Third-party envs: trained greedy policy vs random play",
        "",
        f"Generated by `python benchmarks/third_party.py` ({results['n_seeds']} seeds per run,"
        f" {results['eval_episodes']} evaluation episodes per seed). Team return = sum over"
        " agents of the env's rewards per episode; mean over seeds ± 95% CI (Student t);"
        " difference = per-seed trained − random. Wall time = training only, on a shared"
        " 2-core machine.",
        "",
        "| env | method | random | trained | trained − random | seeds above random"
        " | episodes | wall (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results["runs"]:
        rows.append(
            f"| {r['env']} | {r['method']} | {_pm(r['random'])} | {_pm(r['trained'])}"
            f" | {_pm(r['difference'])} | {r['seeds_above_random']}/{len(r['seeds'])}"
            f" | {r['episodes']} | {r['train_wall_s']:.0f} |"
        )
    rows += ["", "Settings on top of relnet's defaults (resolved config in `config`):", ""]
    for r in results["runs"]:
        extra = ", ".join(f"`{k}={v}`" for k, v in r["settings"].items()) or "none"
        kwargs = ", ".join(f"`{k}={v}`" for k, v in r["env_kwargs"].items()) or "none"
        graph = f", graph `{r['graph']}`" if r["graph"] else ""
        rows.append(f"- {r['env']} / {r['method']}: env kwargs {kwargs}; settings {extra}{graph}")
    return "\n".join(rows) + "\n\n" + NOTES


def _rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--envs", default=",".join(BENCHES), help=f"comma list of {', '.join(BENCHES)}"
    )
    parser.add_argument("--methods", help="comma list of methods to run (default: all)")
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    parser.add_argument("--episodes", type=int, help="training episodes (default: per env)")
    parser.add_argument("--eval-episodes", type=int, default=20, help="E per seed (default 20)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="config override"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results/third_party/runs")
    parser.add_argument("--results", type=Path, default=ROOT / "results/third_party")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)

    names = args.envs.split(",")
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        parser.error(f"unknown envs {unknown}; known: {list(BENCHES)}")
    seeds = list(range(args.seeds))
    runs = []
    for name in names:
        bench = BENCHES[name]
        methods = [
            m for m in bench.methods if args.methods is None or m.name in args.methods.split(",")
        ]
        random_ESA = None
        for method in methods:
            episodes = args.episodes or bench.episodes
            config = train_config(bench, method, seeds, episodes, args.set)
            run_dir = args.out / f"{name}-{method.name}"
            print(f"{name}/{method.name}:", file=sys.stderr)
            wall = train(config, run_dir)
            trainers = load_trainers(run_dir)
            trainer, trained_ESA = trainers[0], evaluated(trainers, args.eval_episodes)
            if random_ESA is None:  # the same env (kwargs, horizon) for every method
                random_ESA = random_returns(trainer.config.env, seeds, args.eval_episodes)
            run = {
                "env": bench.env,
                "bench": name,
                "method": method.name,
                "graph": _rel(method.graph) if method.graph else None,
                "env_kwargs": trainer.config.env.kwargs,
                "episodes": trainer.episodes,
                "seeds": seeds,
                "settings": {
                    **bench.settings,
                    **dict(s.partition("=")[::2] for s in args.set),
                },
                "train_wall_s": round(wall, 1),
                **compare(trained_ESA, random_ESA, trainer.agents),
                "config": resolve_config(config).to_dict(),
            }
            runs.append(run)
            print(
                f"{name}/{method.name}: random {_pm(run['random'])}, trained {_pm(run['trained'])},"
                f" difference {_pm(run['difference'])} ({wall:.0f} s)",
                file=sys.stderr,
            )
    results = {"n_seeds": len(seeds), "eval_episodes": args.eval_episodes, "runs": runs}
    args.results.mkdir(parents=True, exist_ok=True)
    (args.results / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (args.results / "results.md").write_text(markdown(results))
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print(markdown(results))
    return results


if __name__ == "__main__":
    main()
