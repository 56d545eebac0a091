"""One population over several worker processes (``relnet train --workers N``).

Seeds are independent and a seed's numbers do not depend on which other seeds share
its population, so a population split into N contiguous groups of seeds, each trained
in its own process, gives every seed exactly the metrics it has in one process. The
run directory keeps its usual top level (``config.json``, ``graph.json``,
``metrics_seed{S}.csv``, ``summary.json``); each group is a complete run directory of
its own under ``workers/{k}/`` (its checkpoint included), so a killed worker's group
resumes from its checkpoint, in the same run or with ``--resume``.
"""

from __future__ import annotations

import copy
import json
import shutil
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from relnet_marl.config import ConfigError, TrainConfig, first_difference
from relnet_marl.envs import resolve_config
from relnet_marl.rundir import json_bytes, write_atomic
from relnet_marl.stats import mean_ci95

MAX_RETRIES = 3
"""How often one job may lose its worker process before it is given up."""


def run_jobs(
    jobs: dict[str, tuple[Callable[..., Any], tuple]],
    workers: int,
    log: Callable[[str], None],
    done: Callable[[str, Any], None] | None = None,
) -> tuple[dict[str, Any], dict[str, str]]:
    """Run ``{key: (fn, args)}`` in ``workers`` spawned processes; a job whose worker
    died (killed, out of memory) runs again in a fresh pool -- the job itself resumes
    from its checkpoint -- up to ``MAX_RETRIES`` times. ``done(key, result)`` is called
    as each job finishes. Returns results and errors."""
    results: dict[str, Any] = {}
    errors: dict[str, str] = {}
    retries = dict.fromkeys(jobs, 0)
    todo = list(jobs)
    while todo:
        # A worker that dies breaks its whole pool: every job it took down goes again.
        again = []
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(jobs[key][0], *jobs[key][1]): key for key in todo}
            for future in as_completed(futures):
                key = futures[future]
                try:
                    results[key] = future.result()
                    if done is not None:
                        done(key, results[key])
                except BrokenProcessPool:
                    retries[key] += 1
                    if retries[key] > MAX_RETRIES:
                        errors[key] = f"worker process died {retries[key]} times"
                        log(f"{key}: FAILED ({errors[key]})")
                    else:
                        again.append(key)
                        log(f"{key}: worker process died; resuming from its checkpoint")
                except Exception as exc:  # one failure must not stop the others
                    errors[key] = f"{type(exc).__name__}: {exc}"
                    log(f"{key}: FAILED ({errors[key]})")
        todo = [key for key in todo if key in again]
    return results, errors


def split_seeds(seeds: Sequence[int], workers: int) -> list[tuple[int, ...]]:
    """``workers`` contiguous, non-empty groups of seeds (as even as possible)."""
    if not 1 <= workers <= len(seeds):
        raise ConfigError(f"run.workers must be in [1, {len(seeds)}] (one seed each at least)")
    return [tuple(int(s) for s in group) for group in np.array_split(list(seeds), workers)]


def part_dirs(run_dir: Path) -> list[Path]:
    """The groups' run directories of a split run, in seed order (none: not split)."""
    parts = run_dir / "workers"
    if not parts.is_dir():
        return []
    return sorted((p for p in parts.iterdir() if p.name.isdigit()), key=lambda p: int(p.name))


def train_part(config: dict[str, Any], part_dir: str) -> int:
    """One group's training (a worker's job): from scratch, or resumed from the group's
    checkpoint; returns the episode it started from."""
    from relnet_marl.runner import Trainer

    trainer, resumed = Trainer.open(TrainConfig.from_dict(config), part_dir)
    start = trainer.episode
    trainer.train(part_dir, resume=resumed)
    return start


def train_split(
    config: TrainConfig,
    run_dir: str | Path,
    resume: bool = False,
    log: Callable[[str], None] = print,
    job: Callable[[dict[str, Any], str], int] = train_part,
) -> dict[str, Any]:
    """Train ``config``'s population over ``run.workers`` processes into ``run_dir``;
    returns the summary, byte for byte the one a single process writes."""
    config, run_dir = resolve_config(config), Path(run_dir)
    saved = run_dir / "config.json"
    if saved.exists() and not resume:
        raise ConfigError(
            f"{str(run_dir)!r} already holds a run: resume it (relnet train --resume)"
            " or choose another directory"
        )
    if saved.exists():
        theirs = resolve_config(TrainConfig.from_dict(json.loads(saved.read_text()))).to_dict()
        if theirs != config.to_dict():
            key = first_difference(theirs, config.to_dict())
            raise ConfigError(f"{str(run_dir)!r} holds another run: its config differs in {key}")
    run_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(saved, json_bytes(config.to_dict()))
    jobs = {}
    for k, seeds in enumerate(split_seeds(config.run.seeds, config.run.workers)):
        part = copy.deepcopy(config)  # already resolved
        part.run.seeds, part.run.workers = seeds, 1
        part_dir = str(run_dir / "workers" / str(k))
        jobs[f"worker {k} (seeds {list(seeds)})"] = (job, (part.to_dict(), part_dir))

    def done(key: str, start: int) -> None:
        log(f"{key}: done" + (f" (resumed from episode {start})" if start else ""))

    _, errors = run_jobs(jobs, config.run.workers, log, done)
    if errors:
        key, why = next(iter(errors.items()))
        raise ValueError(f"{key} failed: {why}; the others' progress is kept (--resume)")
    parts = part_dirs(run_dir)
    for part in parts:
        for metrics in sorted(part.glob("metrics_seed*.csv")):
            write_atomic(run_dir / metrics.name, metrics.read_bytes())
    shutil.copyfile(parts[0] / "graph.json", run_dir / "graph.json")
    summary = merge_summaries([json.loads((p / "summary.json").read_text()) for p in parts])
    write_atomic(run_dir / "summary.json", json_bytes(summary))
    return summary


def merge_summaries(summaries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One summary for the whole population from its groups' (in seed order)."""
    merged = dict(summaries[0])
    merged["seeds"] = [seed for s in summaries for seed in s["seeds"]]
    failed = [item for s in summaries for item in s["failed"].items()]
    merged["failed"] = dict(sorted(failed, key=lambda item: int(item[0])))
    final = {}
    for agent in summaries[0]["final"]:
        per_seed = [v for s in summaries for v in s["final"][agent]["per_seed"]]
        kept = [v for v in per_seed if v is not None]
        mean, half = (round(v, 6) for v in mean_ci95(kept)) if kept else (None, None)
        final[agent] = {"mean": mean, "ci95": half, "per_seed": per_seed}
    merged["final"] = final
    return merged
