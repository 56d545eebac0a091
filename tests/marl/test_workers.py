"""A population split over worker processes: the same bytes as one process, and a
killed worker's group resumes from its checkpoint."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from relnet_marl.cli import main
from relnet_marl.config import ConfigError, TrainConfig
from relnet_marl.envs import resolve_config
from relnet_marl.run import summary
from relnet_marl.run.directory import RunDir
from relnet_marl.workers import (
    planned_workers,
    split_seeds,
    train_part,
    train_split,
)
from tests import processes

ARGS = ["--env", "switch", "--graph", "b", "--seeds", "0,1,2", "--episodes", "40"]
ARGS += ["--set", "network.hidden=32,32", "--set", "run.checkpoint_every=10", "--no-progress"]


def files(run: Path) -> dict[str, bytes]:
    names = ["summary.json", "graph.json", *(f"metrics_seed{s}.csv" for s in (0, 1, 2))]
    return {name: (run / name).read_bytes() for name in names}


def train_in_one_process(out: Path, *extra: str) -> Path:
    """The reference every split is held to: ``ARGS`` (and ``extra``) trained in this
    process."""
    assert main(["train", *ARGS, *extra, "--workers", "1", "--out", str(out)]) == 0
    assert not (out / "workers").exists()
    return out


@pytest.fixture(scope="module")
def one_process(tmp_path_factory) -> Path:
    return train_in_one_process(tmp_path_factory.mktemp("one") / "run")


def test_two_workers_write_the_bytes_of_one_process(one_process: Path, tmp_path, capfd) -> None:
    """Metrics, summary and config.json (which says what a run computes, not how it was
    split), and one progress bar: worker 0's, from its own process, run to the end."""
    out = tmp_path / "run"
    args = [a for a in ARGS if a != "--no-progress"]
    assert main(["train", *args, "--workers", "2", "--out", str(out)]) == 0
    err = capfd.readouterr().err
    assert "40/40" in err
    # one bar, not one per worker: tqdm draws a bar's start once and may redraw its end
    assert err.count("| 0/40 [") == 1, err
    assert files(out) == files(one_process)
    assert (out / "config.json").read_bytes() == (one_process / "config.json").read_bytes()
    assert json.loads((out / "config.json").read_text())["run"]["workers"] is None
    assert [p.name for p in sorted((out / "workers").iterdir())] == ["0", "1"]
    seeds = [json.loads((out / "workers" / k / "summary.json").read_text())["seeds"] for k in "01"]
    assert seeds == [[0, 1], [2]]
    rows = (one_process / "metrics_seed0.csv").read_text().splitlines()
    assert len({row.split(",")[-1] for row in rows[1:]}) > 30  # losses that differ: it learnt
    assert main(["eval", str(out)]) == 0
    split_eval = capfd.readouterr().out
    assert main(["eval", str(one_process)]) == 0
    assert capfd.readouterr().out == split_eval


def _die_after_first_checkpoint(config: dict, part_dir: str) -> int:
    """A worker's job that kills its own process right after its first checkpoint,
    the first time only (the marker file says it already died)."""
    from relnet_marl.run.logger import RunLogger

    marker = Path(part_dir).parents[1] / f"died-{Path(part_dir).name}"
    if not marker.exists():
        checkpoint = RunLogger.checkpoint

        def checkpoint_then_die(self, state: dict) -> None:
            checkpoint(self, state)
            marker.write_text("died")
            os.kill(os.getpid(), signal.SIGKILL)

        RunLogger.checkpoint = checkpoint_then_die
    return train_part(config, part_dir)


def test_a_killed_worker_resumes_from_its_checkpoint(one_process: Path, tmp_path) -> None:
    config = TrainConfig()
    for item in ARGS[ARGS.index("--set") :]:
        if "=" in item:
            config.set(*item.split("=", 1))
    config.set("env.name", "switch")
    config.set("reward.graph", "b")
    config.set("run.seeds", "0,1,2")
    config.set("run.episodes", 40)
    config.set("run.workers", 2)
    config.set("run.tensorboard", False)
    lines: list[str] = []
    out = tmp_path / "run"
    train_split(config, out, log=lines.append, job=_die_after_first_checkpoint)
    assert sum("worker process died; resuming from its checkpoint" in x for x in lines) >= 1
    assert any("resumed from episode 10" in x for x in lines), lines
    assert files(out) == files(one_process)


def test_address_without_ray_is_one_line(tmp_path, capsys) -> None:
    assert main(["train", *ARGS, "--address", "h:6379", "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err.strip() == "relnet: error: --address needs --backend ray"


@pytest.mark.slow  # a SIGKILLed process tree, then a resumed split
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_a_killed_driver_takes_its_workers_down_and_resumes(one_process: Path, tmp_path):
    """SIGKILL the ``relnet train --workers 2`` process itself: its workers must not go on
    training into the run directory (an orphan would race the resumed run), and the
    resumed run writes the bytes of one process."""
    out = tmp_path / "run"
    args = ["train", *ARGS, "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "relnet_marl.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 300
    while not (out / "workers" / "1" / "checkpoint.pt").exists():
        assert proc.poll() is None, "the run ended before it could be killed"
        assert time.monotonic() < deadline, "no checkpoint within 300 s"
        time.sleep(0.05)
    assert len(processes.workers(proc.pid)) == 2, "no worker processes found"
    processes.kill_driver(proc, within=60)
    assert not (out / "summary.json").exists()
    assert main([*args, "--resume"]) == 0
    assert files(out) == files(one_process)


IDLE_WORKER_DRIVER = """
from relnet_marl.workers import run_jobs
from tests.dying_job import ends_at_once, never_ends

jobs = {"busy": (never_ends, ()), "quick": (ends_at_once, ())}
run_jobs(jobs, 2, print, done=lambda key, result: print(key, flush=True))
"""


@pytest.mark.slow  # a SIGKILLed process tree
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_a_killed_driver_takes_its_idle_workers_down_too() -> None:
    """A worker waiting for a job has no job's code running to notice its driver's death:
    it must end all the same, and with it the fork server it keeps alive."""
    proc = subprocess.Popen(
        [sys.executable, "-c", IDLE_WORKER_DRIVER], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline() == "quick\n"  # one worker idle from now on, one busy
    assert len(processes.workers(proc.pid)) == 2
    processes.kill_driver(proc, within=30)


def _report_the_split_then_fail(config: dict, part_dir: str) -> int:
    parent = Path(part_dir).parent
    seen = sorted(p.name for p in parent.iterdir() if p.is_dir())
    (parent.parent / f"seen-by-{Path(part_dir).name}").write_text(",".join(seen))
    raise RuntimeError("stop here")


def test_the_split_is_on_disk_before_any_worker_starts(tmp_path) -> None:
    """A driver killed while its workers start must leave a directory that --resume reads
    as split the same way: every group's directory exists before the first job runs."""
    config = TrainConfig()
    config.set("run.seeds", "0,1,2")
    config.set("run.workers", 2)
    with pytest.raises(ValueError, match="stop here"):
        train_split(config, tmp_path / "run", log=lambda _: None, job=_report_the_split_then_fail)
    for k in "01":
        assert (tmp_path / "run" / f"seen-by-{k}").read_text() == "0,1"
    assert planned_workers(config, tmp_path / "run", resume=True) == 2


def test_splits_and_merges() -> None:
    assert split_seeds([5, 6, 7, 8, 9], 2) == [(5, 6, 7), (8, 9)]
    with pytest.raises(ValueError, match=r"run\.workers must be in \[1, 2\]"):
        split_seeds([1, 2], 3)
    a = {"seeds": [0, 1], "env_steps": [4, 5], "failed": {"1": "nan"}}
    a["final"] = {"red": {"per_seed": [1.0, None]}}
    b = {"seeds": [2], "env_steps": [6], "failed": {}, "final": {"red": {"per_seed": [3.0]}}}
    merged = summary.merge([a, b])
    assert merged["seeds"] == [0, 1, 2]
    assert merged["env_steps"] == [4, 5, 6]
    assert merged["final"]["red"] == {"mean": 2.0, "ci95": 12.706205, "per_seed": [1.0, None, 3.0]}
    assert merged["failed"] == {"1": "nan"}


def test_splits_and_merges_keep_the_configs_order_and_zeros() -> None:
    """Seeds out of order stay in the config's order; failed seeds 2 and 10 are listed as
    one process lists them (by number, not as text); a final return of exactly 0.0 is a
    return like any other, not a failed seed."""
    assert split_seeds([9, 3, 5], 2) == [(9, 3), (5,)]
    a = {"seeds": [10, 11], "env_steps": [7, 0], "failed": {"10": "nan"}}
    a["final"] = {"red": {"per_seed": [None, 0.0]}}
    b = {"seeds": [3, 2], "env_steps": [None, 9], "failed": {"2": "nan"}}
    b["final"] = {"red": {"per_seed": [3.0, None]}}
    merged = summary.merge([a, b])
    assert merged["seeds"] == [10, 11, 3, 2]
    assert merged["env_steps"] == [7, 0, None, 9]  # the seeds' order, a zero kept
    assert list(merged["failed"]) == ["2", "10"]
    assert merged["final"]["red"]["mean"] == 1.5


def test_a_merged_summary_lists_agents_in_the_envs_order() -> None:
    """Eleven agents, whose names sort otherwise (``agent_10`` before ``agent_2``)."""
    agents = [f"agent_{i}" for i in range(11)]
    part = {"seeds": [0], "env_steps": [1], "failed": {}}
    part["final"] = {a: {"per_seed": [1.0]} for a in agents}
    merged = summary.merge([part, {**part, "seeds": [1]}])
    assert list(merged["final"]) == agents


def test_a_job_is_rerun_after_each_of_max_retries_deaths_and_given_up_after_one_more(
    tmp_path,
) -> None:
    from relnet_marl.workers import MAX_RETRIES, run_jobs
    from tests.dying_job import die_then_finish

    lines: list[str] = []
    survives = (die_then_finish, (str(tmp_path / "survives"), MAX_RETRIES))
    dies = (die_then_finish, (str(tmp_path / "dies"), MAX_RETRIES + 1))
    results, errors = run_jobs({"survives": survives}, 1, lines.append)
    assert (results, errors) == ({"survives": f"finished after {MAX_RETRIES} deaths"}, {})
    results, errors = run_jobs({"dies": dies}, 1, lines.append)
    assert (results, errors) == ({}, {"dies": f"worker process died {MAX_RETRIES + 1} times"})
    assert lines[-1] == f"dies: FAILED (worker process died {MAX_RETRIES + 1} times)"


def _environment_and_kernels(name: str) -> tuple[str | None, dict]:
    from relnet_marl import numerics

    return os.environ.get(name), numerics.active()


@pytest.mark.parametrize(
    "platform",
    ["linux", pytest.param("darwin", marks=pytest.mark.slow)],  # spawned: 5 s of torch's import
)
def test_a_worker_runs_in_the_environment_its_job_was_submitted_in(platform, monkeypatch) -> None:
    """On Linux workers fork from a server started with the first pool, elsewhere they are
    spawned: either way each gets the environment of the moment its job is submitted and
    picks its kernels from it at its first operation."""
    from relnet_marl import numerics
    from relnet_marl.workers import run_jobs

    monkeypatch.setattr(sys, "platform", platform)

    probe = {"probe": (_environment_and_kernels, ("RELNET_TEST_PROBE",))}
    monkeypatch.setenv("RELNET_TEST_PROBE", "before")
    assert run_jobs(probe, 1, print)[0]["probe"][0] == "before"
    monkeypatch.setenv("RELNET_TEST_PROBE", "after")
    monkeypatch.delenv("MKL_CBWR")  # conftest's portable pin, lifted ...
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "default")  # ... and ATen's replaced
    value, kernels = run_jobs(probe, 1, print)[0]["probe"]
    assert value == "after"
    assert kernels["mkl"] != numerics.PORTABLE_ENV["MKL_CBWR"]
    assert kernels["aten"] == "DEFAULT"


@pytest.mark.slow  # a fork of the test process, then a spawned worker (torch's import)
@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_process_forked_from_a_driver_still_runs_jobs() -> None:
    """A fork inherits its parent's record of a fork server that is not its own child:
    it must start its workers otherwise (spawned), not fail."""
    from relnet_marl.workers import run_jobs
    from tests.dying_job import ends_at_once

    job = {"a": (ends_at_once, ())}
    assert run_jobs(job, 1, print)[0] == {"a": "done"}  # this process's server runs
    pid = os.fork()
    if pid == 0:  # the child: report through the exit status only
        code = 1
        try:
            code = 0 if run_jobs(job, 1, print)[0] == {"a": "done"} else 1
        finally:
            os._exit(code)
    assert os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 0


_DRIVER_OF_A_COPY = """
import sys
sys.path.insert(0, sys.argv[1])
import relnet_marl
from relnet_marl.workers import run_jobs
results, errors = run_jobs({"a": (eval, ("__import__('relnet_marl').__file__",))}, 1, print)
assert errors == {}, errors
print(relnet_marl.__file__, results["a"])
"""


@pytest.mark.slow  # a fresh driver and its fork server (torch's import, twice)
def test_workers_run_the_drivers_copy_of_relnet(tmp_path) -> None:
    """A driver that put a copy of relnet first on its path (a checkout beside an installed
    release) runs its jobs with that copy, though the copy on ``PYTHONPATH`` is another."""
    import relnet_marl

    src = Path(relnet_marl.__file__).parents[1]
    for package in ("relnet_marl", "relnet_envs"):
        shutil.copytree(src / package, tmp_path / "copy" / package)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(src), str(Path.cwd())])}
    out = subprocess.run(
        [sys.executable, "-c", _DRIVER_OF_A_COPY, str(tmp_path / "copy")],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    expected = str(tmp_path / "copy" / "relnet_marl" / "__init__.py")
    assert out.stdout.split() == [expected, expected]


def _to_stderr(text: str) -> str:
    print(text, file=sys.stderr, flush=True)
    return text


def test_a_worker_writes_to_its_drivers_stderr_of_the_moment(tmp_path) -> None:
    """A worker's progress bar reaches the driver's stderr as it is when the pool starts,
    not as it was when the fork server started (a test's captured stderr, long gone)."""
    from relnet_marl.workers import run_jobs

    assert run_jobs({"a": (_to_stderr, ("before",))}, 1, print)[1] == {}  # the server runs
    saved = os.dup(2)
    try:
        with open(tmp_path / "stderr", "w") as f:
            os.dup2(f.fileno(), 2)
            assert run_jobs({"a": (_to_stderr, ("now",))}, 1, print)[1] == {}
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    assert (tmp_path / "stderr").read_text() == "now\n"


def test_too_many_workers_is_one_line(tmp_path, capsys) -> None:
    assert main(["train", *ARGS, "--workers", "4", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == "relnet: error: run.workers must be in [1, 3] (one seed each at least)"


def test_the_default_split_is_one_worker_per_available_core_and_seed(tmp_path, monkeypatch) -> None:
    """Cores the process may run on (its affinity: a batch job's allocation), not the
    machine's count: a job given 2 cores of an 8-core node starts 2 workers."""
    config = TrainConfig()
    config.set("run.seeds", "0,1,2")
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    for cores, expected in ((1, 1), (2, 2), (8, 3)):
        monkeypatch.setattr(os, "sched_getaffinity", lambda _, n=cores: set(range(n)))
        assert planned_workers(config, tmp_path / "new", resume=False) == expected
    monkeypatch.delattr(os, "sched_getaffinity")  # as outside Linux: the machine's count
    assert planned_workers(config, tmp_path / "new", resume=False) == 3
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert planned_workers(config, tmp_path / "new", resume=False) == 1
    config.set("run.workers", 2)
    assert planned_workers(config, tmp_path / "new", resume=False) == 2


def _no_job(*args):
    raise AssertionError("no job may start")


def test_a_split_run_refuses_a_taken_directory_and_another_config_untouched(tmp_path) -> None:
    """As one process does: a new split run into a directory that holds a run, or a resume
    with another config, is refused before any file is written or any worker starts."""
    config = TrainConfig()
    config.set("run.seeds", "0,1")
    RunDir(tmp_path).start(resolve_config(config))
    before = (tmp_path / "config.json").read_bytes()
    with pytest.raises(ConfigError, match="already holds a run"):
        train_split(config, tmp_path, job=_no_job, workers=2)
    config.set("learner.lr", 0.01)
    with pytest.raises(ConfigError, match=r"differs in learner\.lr"):
        train_split(config, tmp_path, resume=True, job=_no_job, workers=2)
    assert (tmp_path / "config.json").read_bytes() == before
    assert not (tmp_path / "workers").exists()


def test_a_resumed_run_keeps_its_split(one_process: Path, tmp_path, monkeypatch) -> None:
    """Resuming on a machine with more cores (or with --workers) may not re-split a run:
    each group's checkpoint holds its own seeds."""
    monkeypatch.setattr(os, "sched_getaffinity", lambda _: set(range(8)))
    config = TrainConfig()
    config.set("run.seeds", "0,1,2")
    assert planned_workers(config, one_process, resume=True) == 1  # trained in one process
    split = tmp_path / "split"
    (split / "workers" / "0").mkdir(parents=True)
    (split / "workers" / "1").mkdir()
    (split / "config.json").write_text("{}")
    assert planned_workers(config, split, resume=True) == 2
    config.set("run.workers", 3)
    with pytest.raises(ValueError, match=r"was trained by 2 worker process\(es\): resume it"):
        planned_workers(config, split, resume=True)


@pytest.mark.slow  # eleven worker processes
def test_eleven_groups_of_seeds_out_of_order_merge_to_one_process_bytes(tmp_path, capsys) -> None:
    """Where orderings diverge: 11 groups (worker "10" sorts before "2" as text), seeds
    given out of order with one, two and three digits. The merged run lists the seeds in
    the config's order, byte for byte what one process writes, and eval agrees."""
    seeds = [12, 3, 105, 0, 7, 1, 9, 2, 44, 8, 6]
    args = ["--env", "switch", "--graph", "b", "--seeds", ",".join(map(str, seeds))]
    args += ["--episodes", "4", "--set", "network.hidden=8", "--set", "run.test_every=2"]
    args += ["--no-progress"]
    one, split = tmp_path / "one", tmp_path / "split"
    assert main(["train", *args, "--workers", "1", "--out", str(one)]) == 0
    assert main(["train", *args, "--workers", "11", "--out", str(split)]) == 0
    assert len(list((split / "workers").iterdir())) == 11
    summary = (one / "summary.json").read_bytes()
    assert json.loads(summary)["seeds"] == seeds
    assert (split / "summary.json").read_bytes() == summary
    for seed in seeds:
        name = f"metrics_seed{seed}.csv"
        assert (split / name).read_bytes() == (one / name).read_bytes()
    capsys.readouterr()
    assert main(["eval", str(one), "--episodes", "1"]) == 0
    printed = capsys.readouterr().out
    assert [line.split()[0] for line in printed.splitlines()[1:12]] == list(map(str, seeds))
    assert main(["eval", str(split), "--episodes", "1"]) == 0
    assert capsys.readouterr().out == printed
