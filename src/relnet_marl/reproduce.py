"""``relnet reproduce``: run the paper's experiments, locally or on a Ray cluster, then report.

Each experiment is one population (all its seeds train together) in
``OUT/runs/ID``. A finished run of exactly the requested config and graph (preset,
seeds and budget) is kept and skipped; an interrupted one resumes from its last
checkpoint (bit-identical to an uninterrupted run); anything else is trained from
scratch. One failing experiment does not stop the others: it is listed in the report.

Backends (``relnet_marl.workers.run_in_dirs``)
    ``local`` runs one experiment per process, as many at once as the machine has
    cores (each trainer uses one thread); if a worker process dies (killed, out of
    memory), the experiments it took down resume from their checkpoints in fresh
    workers, up to ``MAX_RETRIES`` times. ``ray`` makes every experiment a Ray task
    (``--address`` joins a running cluster) that needs no shared file system.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from relnet_marl.config import BACKENDS, TrainConfig
from relnet_marl.experiments import EXPERIMENTS
from relnet_marl.report import build_report
from relnet_marl.run.directory import RunDir
from relnet_marl.run.session import open_or_resume
from relnet_marl.workers import available_cores, run_in_dirs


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


def train_local(exp_id: str, seeds: Sequence[int], episodes: int | None, run_dir: str) -> int:
    """Train one experiment into its run directory, resuming it if it was interrupted
    (a stale run is replaced); returns the episode it resumed from (0: from scratch)."""
    run = open_or_resume(_config(exp_id, seeds, episodes), run_dir, "replace")
    start = run.trainer.episode
    run.train()
    return start


def reproduce(
    ids: Sequence[str] | None = None,
    seeds: Sequence[int] = tuple(range(10)),
    out: str | Path = "results/paper",
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    episodes: int | None = None,
    log: Callable[[str], None] = lambda msg: print(msg, file=sys.stderr),
) -> list[Outcome]:
    """Run the experiments not yet finished in ``out``, then rebuild its whole report.

    ``episodes`` overrides every experiment's budget (for smoke tests and previews).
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
    # Longest first: the last experiment to start then delays the end the least.
    todo.sort(key=lambda i: episodes or EXPERIMENTS[i].episodes, reverse=True)
    if todo:
        jobs = {i: (train_local, (i, list(seeds), episodes), runs / i) for i in todo}
        (mode,) = {_config(i, seeds, episodes).run.numerics for i in todo}  # one per pool
        errors = run_in_dirs(jobs, backend, workers, address, log, mode)
        outcomes += [
            Outcome(i, "failed", errors[i]) if i in errors else Outcome(i, "done") for i in todo
        ]
    build_report(out, errors={o.id: o.error for o in outcomes if o.error})
    return outcomes
