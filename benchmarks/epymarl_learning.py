"""EPyMARL's own learning curves on this machine, to draw beside relnet's in the standard figures.

    python benchmarks/epymarl_learning.py --epymarl ~/epymarl --epymarl-python ~/epy/bin/python \\
        --task lbforaging:Foraging-10x10-3p-3f-v3 --steps 2000000 --seeds 1,2
    python benchmarks/epymarl_learning.py --task lbforaging:Foraging-10x10-3p-3f-v3 \\
        --ingest ~/epymarl/results/sacred/vdn/lbforaging:Foraging-10x10-3p-3f-v3/1

The paper's tables (arXiv 2006.07869) were made with hyperparameters tuned per task, which
EPyMARL's repository does not ship; what a user gets from it is ``--config=vdn`` (an MLP,
double Q, rewards standardised, target copies every 200 episodes, epsilon to 0.05 over
50,000 steps). This runs exactly that (``against_epymarl.epymarl_argv``: greedy tests of
``--test-episodes`` episodes every ``--test-every`` steps), one process per seed, and reads
each run's test returns from its sacred ``info.json`` (``--ingest`` reads runs made
earlier). Written: ``results/standard/epymarl_learning.json``, per task and algorithm the
seeds' curves against environment steps and training episodes, and EPyMARL's maximum
and average returns over them (``benchmarks/standard.py`` draws them in its figures).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from against_epymarl import ONE_THREAD, epymarl_argv
from standard import maximum_and_average

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "standard" / "epymarl_learning.json"


def _values(series: list[Any]) -> list[float]:
    """Sacred's logged values: numbers, or jsonpickled numpy scalars."""
    return [float(v["value"] if isinstance(v, dict) else v) for v in series]


def read_run(info_json: Path) -> dict[str, list]:
    """One EPyMARL run's greedy test curve: steps, training episodes so far, returns."""
    info = json.loads(info_json.read_text())
    steps = [int(t) for t in info["test_return_mean_T"]]
    episodes = np.interp(steps, info["episode_T"], _values(info["episode"]))
    return {
        "steps": steps,
        "episode": [int(e) for e in np.rint(episodes)],
        "return": [round(r, 4) for r in _values(info["test_return_mean"])],
    }


def summarise(runs: list[dict[str, list]]) -> dict[str, Any]:
    """EPyMARL's maximum and average returns over the tests all the seeds have."""
    T = min(len(r["return"]) for r in runs)
    best, maximum, average = maximum_and_average(np.array([r["return"][:T] for r in runs]))
    return {
        "maximum": maximum,
        "maximum_at_step": runs[0]["steps"][best],
        "average": average,
        "steps": runs[0]["steps"][T - 1],
    }


def _new_run_dir(sacred: Path, before: set[Path]) -> Path:
    after = {p for p in sacred.iterdir() if p.is_dir() and p.name.isdigit()}
    [run] = after - before
    return run


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--epymarl", type=Path, help="an EPyMARL checkout (to train)")
    parser.add_argument("--epymarl-python", default=sys.executable, help="EPyMARL's Python")
    parser.add_argument("--epymarl-commit", help="the checkout's commit, for the record")
    parser.add_argument("--task", required=True, help="a Gymnasium id, lbforaging:Foraging-...")
    parser.add_argument("--algo", default="vdn", help="an EPyMARL --config (vdn, qmix, iql)")
    parser.add_argument("--limit", type=int, default=50, help="the task's step limit")
    parser.add_argument("--steps", type=int, default=2_000_000)
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--test-every", type=int, default=25_000)
    parser.add_argument("--test-episodes", type=int, default=20)
    parser.add_argument("--ingest", type=Path, nargs="+", help="sacred run dirs made earlier")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    if args.ingest:
        run_dirs = args.ingest
    elif args.epymarl is None:
        parser.error("give --epymarl DIR (to train) or --ingest RUN_DIR ...")
    else:
        sacred = args.epymarl / "results" / "sacred" / args.algo / args.task
        run_dirs = []
        for seed in args.seeds.split(","):
            sacred.mkdir(parents=True, exist_ok=True)
            before = {p for p in sacred.iterdir() if p.is_dir()}
            command = epymarl_argv(args.epymarl_python, args.algo, args.task, args.limit)
            command += [f"t_max={args.steps}", f"test_interval={args.test_every}"]
            command += [f"test_nepisode={args.test_episodes}", f"seed={seed}"]
            command += [f"log_interval={args.test_every}"]
            env = {**os.environ, **ONE_THREAD}
            subprocess.run(command, cwd=args.epymarl / "src", env=env, check=True)
            run_dirs.append(_new_run_dir(sacred, before))
    runs, configs = [], []
    for run_dir in run_dirs:
        configs.append(json.loads((run_dir / "config.json").read_text()))
        runs.append({"seed": configs[-1]["seed"], **read_run(run_dir / "info.json")})
    how = {(c["test_interval"], c["test_nepisode"]) for c in configs}
    if len(how) != 1:
        parser.error(f"the runs were tested differently (every, episodes): {sorted(how)}")
    [(test_every, test_episodes)] = how
    results = json.loads(args.out.read_text()) if args.out.exists() else {"tasks": {}}
    results["tasks"].setdefault(args.task, {})[args.algo] = {
        "date": datetime.date.today().isoformat(),
        "epymarl_commit": args.epymarl_commit,
        "config": f"--config={args.algo} --env-config=gymma (its defaults)",
        "test_every": test_every,
        "test_episodes": test_episodes,
        **summarise(runs),
        "runs": runs,
    }
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(json.dumps(results["tasks"][args.task][args.algo] | {"runs": len(runs)}, indent=1))


if __name__ == "__main__":
    main()
