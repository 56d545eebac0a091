"""One population over several worker processes (``relnet train --workers N``).

Seeds are independent and a seed's numbers do not depend on which other seeds share
its population, so a population split into N contiguous groups of seeds, each trained
in its own process, gives every seed exactly the metrics it has in one process. The
run directory keeps its usual top level (``config.json``, ``graph.json``,
``metrics_seed{S}.csv``, ``summary.json``); each group is a complete run directory of
its own under ``workers/{k}/`` (its checkpoint included), so a killed worker's group
resumes from its checkpoint, in the same run or with ``--resume``.

Backends (``run_in_dirs``): ``local`` runs the jobs in worker processes on this machine
(on Linux forked from a server process that has imported torch once, spawned elsewhere);
``ray`` makes each job a Ray task (``address`` joins a running cluster; without it a local
Ray instance is started) that trains in its worker's scratch directory from the files the
driver sends and sends the run directory's files back, so workers need no shared file
system; a task whose worker died is retried from the files it was sent.
"""

from __future__ import annotations

import copy
import functools
import multiprocessing.connection
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_all_start_methods, get_context, reduction
from multiprocessing.context import BaseContext
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from relnet_marl import numerics
from relnet_marl.config import BACKENDS, ConfigError, TrainConfig
from relnet_marl.envs import resolve_config
from relnet_marl.run import summary
from relnet_marl.run.directory import RunDir

if TYPE_CHECKING:
    from relnet_marl.run.logger import Cost
    from relnet_marl.run.session import OpenRun

MAX_RETRIES = 3
"""How often one job may lose its worker process before it is given up."""

WORKER_ENV = {"RAY_worker_niceness": "0"}
"""What every Ray task's worker process starts with. Ray starts its workers at niceness 15
to keep a driver responsive; a relnet task is the training itself, and at 15 it gets a
few percent of a core beside any other busy process (a 40-episode run: 12 s on an idle
machine, 206 s beside one busy loop per core)."""


@dataclass(frozen=True)
class Trained:
    """What a training job reports: where it started and what its training cost."""

    resumed_from: int
    """The episode it resumed from (0: from scratch)."""
    episodes: int
    """Episodes it trained now (its budget less ``resumed_from``)."""
    cost: Cost
    """The run's whole cost, this sitting's and the earlier ones' (``RunLogger.cost``):
    its processes' CPU time (with one torch thread, its wall time on a core of its own,
    whatever else the machine ran beside it) and their wall time."""


def train_timed(run: OpenRun, progress: bool = False) -> Trained:
    """Train the rest of ``run``'s budget; what it trained and what it cost."""
    start = run.trainer.episode
    cost = run.train_costed(progress=progress)
    return Trained(start, run.trainer.episode - start, cost)


DirJob = tuple[Callable[..., Trained], tuple, Path]
"""``(fn, args, run_dir)``: a job that trains ``fn(*args, run_dir)`` into a run directory
and reports it (``Trained``)."""


FORK_SERVER_PRELOAD = ["torch", "numpy", "gymnasium", "pettingzoo", "tqdm", "relnet_marl.cli"]
"""What the fork server imports once (``_pool_context``), so that no worker imports it
again: the libraries under relnet, 3.3 s of a core per process here (torch 3.1 s), and
relnet itself (0.4 s more). None of them computes at import."""

_fork_server_owner: list[int] = []
"""The process whose fork server this module's workers come from (the first to start a
pool): a process forked from it inherits the record of a server that is not its child."""


def _pool_context() -> BaseContext:
    """Where local workers come from. A spawned process imports torch and relnet anew (2-3 s
    of a core each, more than many jobs train); ``forkserver`` forks each worker from one
    server process that imported the libraries once (``FORK_SERVER_PRELOAD``) before torch
    computed anything, so each worker still picks its kernels (``relnet_marl.numerics``)
    at its first operation. Linux only, where Python 3.14 makes it the default too
    (macOS's system libraries are not safe to fork), and spawn in a process forked from
    one that started a server; ``fork`` itself is never used: it would copy a parent
    whose torch may already have computed."""
    linux = sys.platform.startswith("linux") and "forkserver" in get_all_start_methods()
    if not _fork_server_owner:
        _fork_server_owner.append(os.getpid())
    if not linux or _fork_server_owner[0] != os.getpid():
        return get_context("spawn")
    context = get_context("forkserver")
    # a driver run with -E or -I passes it on, and its server cannot be given its path
    own = sys.flags.ignore_environment
    context.set_forkserver_preload([m for m in FORK_SERVER_PRELOAD if not own or "relnet" not in m])
    _ensure_fork_server(sys.path)
    return context


def _ensure_fork_server(path: Sequence[str]) -> None:
    """Start the fork server (if it is not running) on ``path``, the driver's ``sys.path``,
    so that it imports the driver's copy of relnet: Python 3.11's server ignores the
    driver's path and would find whatever its own finds first (an installed release beside
    the checkout a driver put on its path). ``PYTHONPATH`` is the one way in."""
    from multiprocessing import forkserver

    with _ENVIRON_LOCK:  # two threads opening pools must not restore each other's value
        saved = os.environ.get("PYTHONPATH")
        os.environ["PYTHONPATH"] = os.pathsep.join(os.path.abspath(p) for p in path)
        try:
            forkserver.ensure_running()
        finally:
            if saved is None:
                del os.environ["PYTHONPATH"]
            else:
                os.environ["PYTHONPATH"] = saved


_ENVIRON_LOCK = threading.Lock()


class _DriverFd:
    """One of the driver's file descriptors, duplicated into a forked worker as it starts
    (in its start's pickle, where ``multiprocessing`` can pass descriptors); a closed one
    becomes ``os.devnull``, as a spawned worker would have none."""

    def __init__(self, fd: int) -> None:
        self.fd = fd

    def __reduce__(self) -> tuple:
        try:
            os.fstat(self.fd)
        except OSError:
            return (os.open, (os.devnull, os.O_WRONLY))
        return (_detached, (reduction.DupFd(self.fd),))


def _detached(dup: Any) -> int:
    return dup.detach()


def _start_worker(stdout: int | None, stderr: int | None) -> None:
    """Every local worker's initializer. It ends itself once its driver is gone (killed
    with SIGKILL, say), idle or not: an orphan would go on writing into the run directory
    while a resumed run trains the same group again, and would keep the fork server alive.
    A forked worker also writes where its driver wrote as its pool started (``stdout``,
    ``stderr``), not where the fork server did at its own start (a progress bar lost once
    the driver's stderr is elsewhere)."""
    driver = multiprocessing.parent_process()  # forked or spawned, the driver's pipe
    if driver is not None:

        def watch() -> None:
            multiprocessing.connection.wait([driver.sentinel])
            os._exit(1)

        threading.Thread(target=watch, name="relnet-driver-watch", daemon=True).start()
    for fd, target in ((stdout, 1), (stderr, 2)):
        if fd is not None:
            os.dup2(fd, target)
            os.close(fd)


def _pool(workers: int) -> ProcessPoolExecutor:
    context = _pool_context()
    forked = context.get_start_method() == "forkserver"
    fds = (_DriverFd(1), _DriverFd(2)) if forked else (None, None)  # spawned: its own
    return ProcessPoolExecutor(workers, context, _start_worker, fds)


def _in_environment(
    environ: dict[str, str], relnet_at: str, fn: Callable[..., Any], *args: Any
) -> Any:
    """``fn(*args)`` in the environment of the process that submitted it. A forked worker
    starts with the fork server's, taken when it started; a spawned worker's is its
    driver's of the moment, and so must a forked one's be (numerics, mutation testing).
    A job refuses to run on another copy of relnet than its driver's (``relnet_at``), one
    the fork server could have imported: a job's error, named, not a worker's death."""
    here = sys.modules["relnet_marl"].__file__
    if here != relnet_at:
        raise RuntimeError(f"this worker runs the relnet at {here}, its driver {relnet_at}")
    os.environ.clear()
    os.environ.update(environ)
    return fn(*args)


def run_jobs(
    jobs: dict[str, tuple[Callable[..., Any], tuple]],
    workers: int,
    log: Callable[[str], None],
    done: Callable[[str, Any], None] | None = None,
) -> tuple[dict[str, Any], dict[str, str]]:
    """Run ``{key: (fn, args)}`` in ``workers`` processes (``_pool_context``), each in this
    process's environment as it is now; a job whose worker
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
        environ, relnet_at = dict(os.environ), sys.modules["relnet_marl"].__file__
        with _pool(workers) as pool:
            futures = {
                pool.submit(_in_environment, environ, relnet_at, jobs[key][0], *jobs[key][1]): key
                for key in todo
            }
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


@functools.cache  # one watcher per process (a Ray worker runs many jobs)
def _exit_with_parent() -> None:
    """End this Ray worker once the process that started it is gone: the raylet (Ray ends
    a job's workers itself; this is for a raylet killed outright)."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="relnet-parent-watch", daemon=True).start()


def in_scratch(fn: Callable[..., Any], args: tuple, files: dict[str, bytes]) -> tuple[Any, dict]:
    """``fn(*args, run_dir)`` in a scratch run directory holding ``files`` (a Ray task: the
    driver's copy of the run, so it resumes on any worker); its result and the files."""
    _exit_with_parent()
    with tempfile.TemporaryDirectory(prefix="relnet-") as tmp:
        run_dir = RunDir(Path(tmp) / "run")
        run_dir.write_files(files)
        result = fn(*args, str(run_dir))
        return result, run_dir.files()


def run_ray_jobs(
    jobs: dict[str, tuple[Callable[..., Any], tuple]],
    address: str | None,
    log: Callable[[str], None],
    done: Callable[[str, Any], None] | None = None,
    env: dict[str, str] | None = None,
) -> tuple[dict[str, Any], dict[str, str]]:
    """``run_jobs`` on Ray: each job a task of one CPU, retried if its worker dies, in a
    worker process started with ``env`` in its environment (a cluster's workers do not
    inherit the driver's)."""
    try:
        import ray  # an optional extra
    except ImportError:
        raise ValueError("the ray backend needs Ray: pip install 'relnet[ray]'") from None
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=available_cores(), include_dashboard=False)
    try:
        refs = {}
        for key, (fn, args) in jobs.items():
            task = ray.remote(
                num_cpus=1,
                max_retries=MAX_RETRIES,
                retry_exceptions=False,
                runtime_env={"env_vars": {**(env or {}), **WORKER_ENV}},
            )(fn)
            refs[task.remote(*args)] = key
        results: dict[str, Any] = {}
        errors: dict[str, str] = {}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            key = refs[ready[0]]
            try:
                results[key] = ray.get(ready[0])
                if done is not None:
                    done(key, results[key])
            except Exception as exc:  # one failure must not stop the others
                errors[key] = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
                log(f"{key}: FAILED ({errors[key]})")
        return results, errors
    finally:
        if started:
            ray.shutdown()


def run_in_dirs(
    jobs: dict[str, DirJob],
    backend: str,
    workers: int,
    address: str | None,
    log: Callable[[str], None],
    numerics_mode: str = "native",
    on_done: Callable[[str, Trained], None] | None = None,
) -> dict[str, str]:
    """Run jobs that each train into a run directory, on either backend, logging each as it
    finishes (its files already in its run directory) and handing its report to
    ``on_done``. Every job's process computes in ``numerics_mode`` from its start
    (``relnet_marl.numerics``). Returns errors."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    numerics.request(numerics_mode)  # inherited by the processes started from here

    def done(key: str, trained: Trained) -> None:
        start = trained.resumed_from
        log(f"{key}: done" + (f" (resumed from episode {start})" if start else ""))
        if on_done is not None:
            on_done(key, trained)

    if backend == "local":
        local = {key: (fn, (*args, str(run_dir))) for key, (fn, args, run_dir) in jobs.items()}
        return run_jobs(local, workers, log, done)[1]

    def landed(key: str, result_files: tuple[Trained, dict[str, bytes]]) -> None:
        result, files = result_files
        RunDir(jobs[key][2]).write_files(files)
        done(key, result)

    remote = {
        key: (in_scratch, (fn, args, RunDir(run_dir).files()))
        for key, (fn, args, run_dir) in jobs.items()
    }
    return run_ray_jobs(remote, address, log, landed, numerics.environment(numerics_mode))[1]


def split_seeds(seeds: Sequence[int], workers: int) -> list[tuple[int, ...]]:
    """``workers`` contiguous, non-empty groups of seeds (as even as possible)."""
    if not 1 <= workers <= len(seeds):
        raise ConfigError(f"run.workers must be in [1, {len(seeds)}] (one seed each at least)")
    return [tuple(int(s) for s in group) for group in np.array_split(list(seeds), workers)]


def available_cores() -> int:
    """The cores this process may run on: its CPU affinity where the OS keeps one (a batch
    scheduler's allocation, ``taskset``), which ``os.cpu_count()`` ignores (a job given 4
    cores of a 128-core node would otherwise start 128 workers); else every core."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # no affinity outside Linux
        return os.cpu_count() or 1


def planned_workers(config: TrainConfig, run_dir: str | Path, resume: bool) -> int:
    """How many processes train ``config`` into ``run_dir``: a resumed run keeps the split
    its directory was started with; otherwise ``run.workers``, unset meaning one per
    available core and at most one per seed."""
    run = RunDir(run_dir)
    wanted = config.run.workers
    if resume and run.holds_run():
        on_disk = len(run.parts()) or 1
        if wanted not in (None, on_disk):
            raise ConfigError(
                f"{str(run_dir)!r} was trained by {on_disk} worker process(es): resume it"
                f" with --workers {on_disk}, or without --workers"
            )
        return on_disk
    if wanted is not None:
        split_seeds(config.run.seeds, wanted)  # the range check
        return wanted
    return max(1, min(available_cores(), len(config.run.seeds)))


def train_part(config: dict[str, Any], part_dir: str, progress: bool = False) -> Trained:
    """One group's training (a worker's job): from scratch, or resumed from the group's
    checkpoint. ``progress``: a progress bar on stderr (the first group's: the groups run
    in step)."""
    from relnet_marl.run.session import open_or_resume

    run = open_or_resume(TrainConfig.from_dict(config), part_dir, "resume")
    return train_timed(run, progress)


def _members_of(by_member: dict[str, Any], seeds: Sequence[int]) -> dict[str, Any]:
    """The entries of a member-keyed setting (keys are seeds, as text) for ``seeds``."""
    return {seed: value for seed, value in by_member.items() if int(seed) in seeds}


def train_split(
    config: TrainConfig,
    run_dir: str | Path,
    resume: bool = False,
    log: Callable[[str], None] = print,
    job: Callable[[dict[str, Any], str], Trained] = train_part,
    backend: str = "local",
    address: str | None = None,
    progress: bool = False,
    workers: int | None = None,
) -> dict[str, Any]:
    """Train ``config``'s population over ``workers`` processes (default
    ``planned_workers``; ``backend`` local or ray) into ``run_dir``; returns the summary,
    byte for byte the one a single process writes. ``progress`` shows the first worker's
    progress bar (local backend)."""
    workers = workers or planned_workers(config, run_dir, resume)
    config, run = resolve_config(config), RunDir(run_dir)
    if not resume:
        run.refuse_if_taken()
    elif run.holds_run():
        run.check_same_run(config)
    run.start(config)
    jobs: dict[str, DirJob] = {}
    for k, seeds in enumerate(split_seeds(config.run.seeds, workers)):
        part = copy.deepcopy(config)  # already resolved
        part.run.seeds = seeds
        # what is keyed by member goes to the member's worker
        part.reward.seed_graphs = _members_of(config.reward.seed_graphs, seeds)
        part.run.stream_seeds = _members_of(config.run.stream_seeds, seeds)
        shows = progress and k == 0 and backend == "local" and job is train_part
        fn = functools.partial(train_part, progress=True) if shows else job
        part_dir = run.part(k).path
        part_dir.mkdir(parents=True, exist_ok=True)  # the split is on disk before any job
        jobs[f"worker {k} (seeds {list(seeds)})"] = (fn, (part.to_dict(),), part_dir)

    errors = run_in_dirs(jobs, backend, workers, address, log, config.run.numerics)
    if errors:
        key, why = next(iter(errors.items()))
        raise ValueError(f"{key} failed: {why}; the others' progress is kept (--resume)")
    merged = summary.merge([part.read_summary() for part in run.gather_parts()])
    run.write_summary(merged)
    return merged
