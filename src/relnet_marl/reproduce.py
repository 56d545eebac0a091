"""``relnet reproduce``: run the paper's experiments, locally or on a Ray cluster, then report.

Each experiment's run is in ``OUT/runs/ID``. Experiments that differ only in their
graph (the same world, budget and settings) train as one population in
``OUT/populations/ID+ID...`` (``relnet_marl.merge``), then each is split into its own run
directory, byte for byte what training it alone writes; ``merged=False`` (``relnet
reproduce --no-merge``) trains each alone. A finished run of exactly the requested config
and graph (preset, seeds and budget) is kept and skipped; an interrupted one resumes from
its last checkpoint (bit-identical to an uninterrupted run); anything else is trained from
scratch. One failing job does not stop the others: its experiments are listed in the report.

Backends (``relnet_marl.workers.run_in_dirs``)
    ``local`` runs one experiment per process, as many at once as the machine has
    cores (each trainer uses one thread); if a worker process dies (killed, out of
    memory), the experiments it took down resume from their checkpoints in fresh
    workers, up to ``MAX_RETRIES`` times. ``ray`` makes every experiment a Ray task
    (``--address`` joins a running cluster) that needs no shared file system.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import date
from pathlib import Path

from relnet_marl import merge
from relnet_marl.config import BACKENDS, TrainConfig
from relnet_marl.experiments import EXPERIMENTS
from relnet_marl.report import build_report
from relnet_marl.run.directory import RunDir, json_bytes, write_atomic
from relnet_marl.run.session import open_or_resume
from relnet_marl.workers import Trained, available_cores, run_in_dirs, train_timed

TIMING = "timing.json"
"""What each job of a reproduction cost, in its output directory (``Timing``)."""


@dataclass(frozen=True)
class Outcome:
    id: str
    status: str
    """``done`` (trained now), ``kept`` (already finished) or ``failed``."""
    error: str = ""


def _config(exp_id: str, seeds: Sequence[int], episodes: int | None) -> TrainConfig:
    config = EXPERIMENTS[exp_id].config(tuple(seeds))
    if episodes is not None:
        config.run.episodes = episodes
    return config


def train_local(exp_id: str, seeds: Sequence[int], episodes: int | None, run_dir: str) -> Trained:
    """Train one experiment into its run directory, resuming it if it was interrupted
    (a stale run is replaced)."""
    return train_timed(open_or_resume(_config(exp_id, seeds, episodes), run_dir, "replace"))


def train_merged(
    ids: Sequence[str], seeds: Sequence[int], episodes: int | None, run_dir: str
) -> Trained:
    """Train the experiments ``ids`` as one population (``merge.merged_config``) into
    ``run_dir``, resuming it if it was interrupted."""
    config = merge.merged_config([_config(i, seeds, episodes) for i in ids])
    return train_timed(open_or_resume(config, run_dir, "replace"))


class Timing:
    """``OUT/timing.json``: what each job of a reproduction cost, written as each finishes
    (so a reproduction killed later keeps them). Per job: its episodes and its wall and CPU
    time over every sitting that trained it, each up to its last checkpoint (the
    checkpoint carries the count: ``RunLogger.cost``); ``episodes`` below the budget: the
    count starts at a checkpoint of an older relnet, which did not carry it. Per sitting:
    its date, backend, workers and wall time (None: it was interrupted)."""

    def __init__(self, out: Path, backend: str, workers: int) -> None:
        self.path = out / TIMING
        self.data = json.loads(self.path.read_text()) if self.path.exists() else {}
        self.data.setdefault("jobs", {})
        self.data.setdefault("sittings", [])
        sitting = {"date": date.today().isoformat(), "backend": backend, "workers": workers}
        self.sitting = {**sitting, "jobs": [], "wall_s": None}
        self.data["sittings"].append(self.sitting)
        self.started = time.perf_counter()
        self._write()

    def job(self, key: str, trained: Trained) -> None:
        cost = trained.cost
        job = {
            "episodes": trained.resumed_from + trained.episodes - cost["from"],
            "wall_s": cost["wall_s"],
            "cpu_s": cost["cpu_s"],
        }
        # a finished job of an older relnet, opened again, counts nothing: keep its count
        if job["episodes"] > 0 or key not in self.data["jobs"]:
            self.data["jobs"][key] = job
        self.sitting["jobs"].append(key)
        self._write()

    def finish(self) -> None:
        self.sitting["wall_s"] = round(time.perf_counter() - self.started, 2)
        self._write()

    def _write(self) -> None:
        write_atomic(self.path, json_bytes(self.data))


def _job_name(group: Sequence[str]) -> str:
    """A job's name: its experiment's id, or a population's ``ID+ID...`` (its directory)."""
    return "+".join(group)


def _jobs(
    groups: Sequence[Sequence[str]], out: Path, seeds: list[int], episodes: int | None
) -> dict[str, tuple]:
    """``run_in_dirs``'s jobs: an experiment alone into its run directory, a group as one
    population into ``out/populations/ID+ID...``."""
    jobs = {}
    for group in groups:
        name = _job_name(group)
        if len(group) == 1:
            jobs[name] = (train_local, (name, seeds, episodes), out / "runs" / name)
        else:
            jobs[name] = (train_merged, (list(group), seeds, episodes), out / "populations" / name)
    return jobs


def _split_populations(
    out: Path,
    groups: Sequence[Sequence[str]],
    configs: Mapping[str, TrainConfig],
    job_errors: Mapping[str, str],
    log: Callable[[str], None],
) -> dict[str, str]:
    """Split every trained population into its experiments' run directories; returns
    each failed experiment's error (its job's, or its own directory's)."""
    errors = {}
    for group in groups:
        key = _job_name(group)
        if key in job_errors:
            errors |= {i: job_errors[key] for i in group}
        elif len(group) > 1:
            members = [configs[i] for i in group]
            failed = merge.split(
                out / "populations" / key, members, [out / "runs" / i for i in group]
            )
            for k, msg in failed.items():
                errors[group[k]] = msg
                log(f"{group[k]}: FAILED ({msg})")
    return errors


def reproduce(
    ids: Sequence[str] | None = None,
    seeds: Sequence[int] = tuple(range(10)),
    out: str | Path = "results/paper",
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    episodes: int | None = None,
    log: Callable[[str], None] = lambda msg: print(msg, file=sys.stderr),
    merged: bool = True,
) -> list[Outcome]:
    """Run the experiments not yet finished in ``out``, then rebuild its whole report.

    ``episodes`` overrides every experiment's budget (for smoke tests and previews).
    ``merged``: experiments that differ only in their graph train as one population in
    ``out/populations/ID+ID...`` (``relnet_marl.merge``), each then split into its own
    run directory with the bytes a separate run writes.
    """
    ids = list(ids) if ids else list(EXPERIMENTS)
    unknown = [i for i in ids if i not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiment id(s) {unknown}; known: {', '.join(EXPERIMENTS)}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    workers = workers or available_cores()
    out = Path(out)
    runs = out / "runs"
    try:
        runs.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create output directory {str(out)!r}: {exc.strerror}") from None
    todo, outcomes = [], []
    for exp_id in ids:
        if RunDir(runs / exp_id).is_finished_run_of(_config(exp_id, seeds, episodes)):
            outcomes.append(Outcome(exp_id, "kept"))
            log(f"{exp_id}: finished earlier, kept")
        else:
            todo.append(exp_id)
    configs = {i: _config(i, seeds, episodes) for i in todo}
    groups = merge.groups(configs) if merged else [[i] for i in todo]
    # Longest first: the last job to start then delays the end the least.
    groups.sort(key=lambda g: len(g) * (episodes or EXPERIMENTS[g[0]].episodes), reverse=True)
    if groups:
        jobs = _jobs(groups, out, list(seeds), episodes)
        (mode,) = {c.run.numerics for c in configs.values()}  # one per pool
        timing = Timing(out, backend, workers)
        errors = run_in_dirs(jobs, backend, workers, address, log, mode, timing.job)
        timing.finish()
        errors = _split_populations(out, groups, configs, errors, log)
        outcomes += [
            Outcome(i, "failed", errors[i]) if i in errors else Outcome(i, "done")
            for group in groups
            for i in group
        ]
    build_report(out, errors={o.id: o.error for o in outcomes if o.error})
    return outcomes
