"""CPU time of VDN on LBF per environment step: EPyMARL itself against relnet, same machine.

    python benchmarks/against_epymarl.py --epymarl ~/epymarl --epymarl-python ~/epy/bin/python

EPyMARL (github.com/uoe-agents/epymarl, its ``src/main.py`` with ``--config=vdn
--env-config=gymma``, tests switched off) and ``relnet train`` (its defaults, one process,
one seed and a population of three) each train ``--steps`` environment steps of
``--task``; each child's user + system CPU time is read from ``getrusage``, so other load
on the machine changes the wall time but hardly the count. EPyMARL runs in its own Python
(its pins differ from relnet's); both get one torch thread. The two are not the same
algorithm step for step (EPyMARL: one gradient step per episode on 32 whole episodes;
relnet: 20 on 32 transitions each, and a greedy test every 50 episodes), so this compares
what each costs for the budget the paper counts in, environment steps.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
OUT = ROOT / "results" / "standard" / "against_epymarl.json"


def _cpu_of(argv: list[str], cwd: Path | None = None) -> float:
    """The user + system CPU seconds of ``argv`` and its children."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(argv, cwd=cwd, env={**os.environ, **ONE_THREAD}, check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def epymarl_argv(python: str, algo: str, task: str, limit: int) -> list[str]:
    """EPyMARL's ``src/main.py`` training ``algo`` (its config file) on a Gymnasium id, CPU
    only; sacred's ``with`` settings may follow."""
    argv = [python, "main.py", f"--config={algo}", "--env-config=gymma", "with"]
    return [*argv, f"env_args.key={task}", f"env_args.time_limit={limit}", "use_cuda=False"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--epymarl", type=Path, required=True, help="an EPyMARL checkout")
    parser.add_argument("--epymarl-python", default=sys.executable, help="EPyMARL's Python")
    parser.add_argument("--task", default="lbforaging:Foraging-8x8-2p-2f-coop-v3")
    parser.add_argument("--limit", type=int, default=50, help="the task's step limit")
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--epymarl-commit", help="the checkout's commit, for the record")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    epymarl = epymarl_argv(args.epymarl_python, "vdn", args.task, args.limit)
    epymarl += [f"t_max={args.steps}", f"test_interval={10 * args.steps}"]
    result = {
        "date": datetime.date.today().isoformat(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "epymarl_commit": args.epymarl_commit,
        "task": args.task,
        "steps": args.steps,
        "cpu_s": {},
    }
    result["cpu_s"]["epymarl vdn, 1 seed"] = _cpu_of(epymarl, cwd=args.epymarl / "src")
    episodes = args.steps // args.limit
    for seeds in (1, 3):
        with tempfile.TemporaryDirectory() as tmp:
            relnet = [sys.executable, "-m", "relnet_marl.cli", "train", "--env", args.task]
            relnet += ["--seeds", str(seeds), "--episodes", str(episodes), "--no-progress"]
            relnet += ["--set", "run.workers=1", "--out", str(Path(tmp) / "run")]
            result["cpu_s"][f"relnet vdn, {seeds} seed(s) in one population"] = _cpu_of(relnet)
    per_seed = {
        "epymarl": result["cpu_s"]["epymarl vdn, 1 seed"],
        "relnet, 1 seed": result["cpu_s"]["relnet vdn, 1 seed(s) in one population"],
        "relnet, 3 seeds": result["cpu_s"]["relnet vdn, 3 seed(s) in one population"] / 3,
    }
    result["cpu_s_per_seed"] = {k: round(v, 1) for k, v in per_seed.items()}
    result["cpu_s"] = {k: round(v, 1) for k, v in result["cpu_s"].items()}
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
