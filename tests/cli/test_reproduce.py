"""`relnet reproduce`: tiny experiments through both backends, skipping, failures, reports."""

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
import torch

from relnet_marl.envs import resolve_config
from relnet_marl.experiments import EXPERIMENTS
from relnet_marl.report import build_report
from relnet_marl.reproduce import reproduce
from relnet_marl.run.directory import RunDir
from relnet_marl.run.session import open_or_resume
from relnet_marl.trainer import Trainer
from tests import processes

TINY = {"seeds": (0, 1), "episodes": 20}


def per_seed(out: Path) -> dict[str, dict]:
    data = json.loads((out / "results.json").read_text())
    return {e["id"]: {a: v["per_seed"] for a, v in e["final"].items()} for e in data["experiments"]}


def _preset(exp_id: str, episodes: int):
    config = EXPERIMENTS[exp_id].config(TINY["seeds"])
    config.run.episodes = episodes
    return config


def _run_bytes(run_dir: Path) -> dict[str, bytes]:
    """A run's metrics, byte for byte (they hold every episode's losses and returns)."""
    return {p.name: p.read_bytes() for p in sorted(run_dir.glob("metrics_seed*.csv"))}


def _learner_state(run_dir: Path) -> dict[str, torch.Tensor]:
    """The final checkpoint's learner: agent networks and mixer, online and target."""
    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)["learner"]
    return {
        f"{part}.{key}": value
        for part in ("net", "mixer", "target_net", "target_mixer")
        for key, value in state[part].items()
    }


def assert_same_runs(out: Path, reference: Path, ids: list[str], episodes: int) -> None:
    """Same metrics bytes and bit-identical learners, after ``episodes`` real episodes
    whose training moved every learner away from its initial weights."""
    for exp_id in ids:
        run, ref = out / "runs" / exp_id, reference / "runs" / exp_id
        assert json.loads((run / "summary.json").read_text())["episodes"] == episodes
        metrics = _run_bytes(run)
        assert metrics == _run_bytes(ref), exp_id
        for data in metrics.values():
            assert data.decode().count("\n") == episodes + 1  # header and one row each
        state, ref_state = _learner_state(run), _learner_state(ref)
        assert state.keys() == ref_state.keys()
        for key, value in state.items():
            assert torch.equal(value, ref_state[key]), (exp_id, key)
        initial = Trainer(_preset(exp_id, episodes)).learner.net.state_dict()
        assert any(not torch.equal(state[f"net.{k}"], v) for k, v in initial.items()), exp_id


def test_every_paper_experiment_is_a_preset() -> None:
    grid = ["rc-b", "rc-c", "rc_rm-c", "rc_rm-b", "drc_rm-vdn", "drc_rm-c", "rc_bc-vdn", "rc_bc-b"]
    switch = ["switch2-vdn", "switch2-b", "switch2-c", "switch3-vdn", "switch3-e", "switch3-f"]
    switch += ["switch3-g", "switch4-vdn", "switch4-i", "switch4-i-frozen"]
    assert list(EXPERIMENTS) == grid + switch
    assert EXPERIMENTS["rc_rm-c"].episodes == 25_000
    assert EXPERIMENTS["drc_rm-c"].episodes == 40_000
    assert EXPERIMENTS["rc_bc-b"].episodes == 10_000
    assert EXPERIMENTS["switch4-i-frozen"].freeze == ("yellow@1000",)
    assert EXPERIMENTS["switch4-i-frozen"].episodes == 10_000
    switch = resolve_config(EXPERIMENTS["switch3-g"].config(seeds=(0, 1)))
    assert switch.env.kwargs["full_observable"]
    assert switch.learner.target_every == 20
    assert switch.run.seeds == (0, 1)
    assert switch.exploration.anneal_fraction * 20_000 == pytest.approx(400)
    assert switch.learner.lr == 5e-4
    switch2 = resolve_config(EXPERIMENTS["switch2-b"].config(seeds=(0,)))
    assert (switch2.exploration.anneal_fraction, switch2.learner.lr) == (0.3, 1e-3)
    frozen = resolve_config(EXPERIMENTS["switch4-i-frozen"].config(seeds=(0,)))
    assert frozen.exploration.anneal_fraction * 10_000 == pytest.approx(500)  # greedy before
    assert frozen.learner.lr == 5e-4
    assert frozen.exploration.restart_at_freeze
    assert frozen.exploration.frozen_greedy
    assert not switch.exploration.restart_at_freeze
    assert not switch.exploration.frozen_greedy
    assert resolve_config(EXPERIMENTS["rc-b"].config(seeds=(0,))).learner.target_every == 200
    assert resolve_config(EXPERIMENTS["rc-b"].config(seeds=(0,))).learner.lr == 1e-3
    assert resolve_config(EXPERIMENTS["rc_bc-vdn"].config(seeds=(0,))).learner.lr == 5e-4
    assert resolve_config(EXPERIMENTS["rc_bc-b"].config(seeds=(0,))).learner.lr == 5e-4


def reproduce_locally(out: Path) -> Path:
    """The reference the other backend and every resume are held to: rc-c and switch2-b,
    ``TINY``, on the local backend."""
    outcomes = reproduce(["rc-c", "switch2-b"], out=out, backend="local", **TINY)
    assert [o.status for o in outcomes] == ["done", "done"]
    return out


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> Path:
    return reproduce_locally(tmp_path_factory.mktemp("paper"))


def test_local_backend_writes_results_tables_and_figures(local_run: Path) -> None:
    data = json.loads((local_run / "results.json").read_text())
    by_id = {e["id"]: e for e in data["experiments"]}
    rc = by_id["rc-c"]
    assert rc["optimal"] == {"red": 9.0, "blue": -2.0}
    assert rc["paper"] == {"red": [9.0, 0.0], "blue": [-2.0, 0.0]}
    assert rc["seeds"] == [0, 1]
    assert rc["episodes"] == 20
    assert 0.0 <= rc["success_rate"] <= 1.0
    assert by_id["switch2-b"]["optimal"] == {"red": 3.8, "blue": 4.4}
    table = (local_run / "results.md").read_text()
    assert "## Table I: grid world" in table
    assert "## Table II: Switch" in table
    assert "(9.00 ± 0.00)" in table
    assert "RA-VDN (b)" in table
    for exp_id in ("rc-c", "switch2-b"):
        png = (local_run / "figures" / f"{exp_id}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(png) > 5000


def test_timing_records_each_jobs_episodes_and_cost(local_run: Path) -> None:
    """``timing.json``: each job's episodes, wall and CPU time, and the sitting that ran
    them (what the README's reproduction time is read from)."""
    timing = json.loads((local_run / "timing.json").read_text())
    assert sorted(timing["jobs"]) == ["rc-c", "switch2-b"]
    for job in timing["jobs"].values():
        assert job["episodes"] == TINY["episodes"]
        assert job["wall_s"] > 0
        assert job["cpu_s"] > 0
    (sitting,) = timing["sittings"]  # runs kept later add none
    assert sorted(sitting["jobs"]) == ["rc-c", "switch2-b"]
    assert sitting["wall_s"] >= max(job["wall_s"] for job in timing["jobs"].values())


def test_timing_counts_a_jobs_whole_cost_and_keeps_an_older_relnets_count(tmp_path) -> None:
    """A job resumed from episode 12 and finished at 20 counts all 20 episodes' cost (its
    checkpoint carried the first sitting's); a finished job of an older relnet, opened
    again, counts nothing from its checkpoint on, so its count stays; a stale job trained
    anew replaces its old count; the next sitting keeps them all."""
    from relnet_marl.reproduce import Timing
    from relnet_marl.workers import Trained

    timing = Timing(tmp_path, "local", 2)
    timing.data["jobs"]["old"] = {"episodes": 40, "wall_s": 9.0, "cpu_s": 8.0}
    timing.data["jobs"]["rerun"] = {"episodes": 20000, "wall_s": 900.0, "cpu_s": 800.0}
    timing.job("old", Trained(40, 0, {"cpu_s": 0.1, "wall_s": 0.1, "from": 40}))
    timing.job("new", Trained(12, 8, {"cpu_s": 4.0, "wall_s": 5.0, "from": 0}))
    timing.job("rerun", Trained(0, 200, {"cpu_s": 7.0, "wall_s": 8.0, "from": 0}))  # stale: anew
    jobs = json.loads((tmp_path / "timing.json").read_text())["jobs"]
    assert jobs["old"] == {"episodes": 40, "wall_s": 9.0, "cpu_s": 8.0}
    assert jobs["new"] == {"episodes": 20, "wall_s": 5.0, "cpu_s": 4.0}
    assert jobs["rerun"] == {"episodes": 200, "wall_s": 8.0, "cpu_s": 7.0}
    # a later sitting in the same directory keeps the jobs and the sittings before it
    timing.finish()
    Timing(tmp_path, "ray", 4)
    data = json.loads((tmp_path / "timing.json").read_text())
    assert data["jobs"] == jobs
    assert [(s["backend"], s["jobs"]) for s in data["sittings"]] == [
        ("local", ["old", "new", "rerun"]),
        ("ray", []),
    ]
    assert data["sittings"][0]["wall_s"] >= 0
    assert data["sittings"][1]["wall_s"] is None  # under way, or interrupted


def test_finished_runs_are_kept(local_run: Path) -> None:
    before = (local_run / "runs" / "rc-c" / "summary.json").stat().st_mtime_ns
    outcomes = reproduce(["rc-c"], out=local_run, backend="local", **TINY)
    assert [o.status for o in outcomes] == ["kept"]
    assert (local_run / "runs" / "rc-c" / "summary.json").stat().st_mtime_ns == before


def _stale_config(run: Path) -> None:
    config = json.loads((run / "config.json").read_text())
    config["learner"]["lr"] = 0.5
    (run / "config.json").write_text(json.dumps(config))


def _stale_graph(run: Path) -> None:
    graph = json.loads((run / "graph.json").read_text())
    graph["edges"] = [[i, j, w / 2] for i, j, w in graph["edges"]]
    (run / "graph.json").write_text(json.dumps(graph))


@pytest.mark.parametrize("make_stale", [_stale_config, _stale_graph])
def test_a_finished_run_of_an_older_preset_is_rerun(
    local_run: Path, tmp_path: Path, make_stale
) -> None:
    """A run made under an older preset (another learning rate; other graph weights under
    the same graph name) is stale, not kept."""
    out = tmp_path / "paper"
    shutil.copytree(local_run / "runs" / "rc-c", out / "runs" / "rc-c")
    make_stale(out / "runs" / "rc-c")
    outcomes = reproduce(["rc-c"], out=out, backend="local", **TINY)
    assert [o.status for o in outcomes] == ["done"]
    for name in ("config.json", "graph.json"):
        assert (out / "runs" / "rc-c" / name).read_bytes() == (
            local_run / "runs" / "rc-c" / name
        ).read_bytes()
    assert per_seed(out)["rc-c"] == per_seed(local_run)["rc-c"]
    assert_same_runs(out, local_run, ["rc-c"], TINY["episodes"])


def test_a_run_from_before_a_new_config_field_is_kept(local_run: Path, tmp_path: Path) -> None:
    """A field added since (here ``learner.grad_clip``, at its default) is no change."""
    out = tmp_path / "paper"
    shutil.copytree(local_run / "runs" / "rc-c", out / "runs" / "rc-c")
    config_file = out / "runs" / "rc-c" / "config.json"
    config = json.loads(config_file.read_text())
    del config["learner"]["grad_clip"]
    config_file.write_text(json.dumps(config))
    outcomes = reproduce(["rc-c"], out=out, backend="local", **TINY)
    assert [o.status for o in outcomes] == ["kept"]


def test_report_rebuild_gives_the_same_results(local_run: Path, tmp_path: Path) -> None:
    before = json.loads((local_run / "results.json").read_text())
    (local_run / "results.json").unlink()
    (local_run / "results.md").unlink()
    build_report(local_run)
    assert json.loads((local_run / "results.json").read_text()) == before
    assert (local_run / "results.md").exists()


def test_a_failing_experiment_does_not_stop_the_others(tmp_path: Path) -> None:
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "rc-b").write_text("a file where the run directory should be")
    outcomes = reproduce(["rc-b", "rc-c"], out=tmp_path, backend="local", **TINY)
    status = {o.id: o.status for o in outcomes}
    assert status == {"rc-b": "failed", "rc-c": "done"}
    (error,) = [o.error for o in outcomes if o.error]
    assert error.startswith("FileExistsError: ")
    assert str(tmp_path / "runs" / "rc-b") in error
    data = json.loads((tmp_path / "results.json").read_text())
    assert [e["id"] for e in data["experiments"]] == ["rc-c"]
    assert data["failed"][0]["id"] == "rc-b"
    assert "rc-b" in (tmp_path / "results.md").read_text()


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="unknown experiment id"):
        reproduce(["rc-z"])
    with pytest.raises(ValueError, match="unknown backend"):
        reproduce(["rc-c"], backend="slurm")


def test_cli_reproduce_and_report(local_run: Path, tmp_path: Path, capsys) -> None:
    from relnet_marl.cli import main

    assert main(["reproduce", "--list"]) == 0
    assert "switch4-i-frozen" in capsys.readouterr().out
    assert main(["reproduce", "rc-zz"]) == 2
    assert "unknown experiment id(s) ['rc-zz']" in capsys.readouterr().err
    assert main(["reproduce", "rc-c", "--episodes", "0"]) == 2
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2
    assert "holds no runs/" in err
    assert main(["report", str(local_run)]) == 0
    assert "## Table I: grid world" in capsys.readouterr().out


def test_an_interrupted_experiment_resumes_from_its_checkpoint(
    local_run: Path, tmp_path: Path, monkeypatch
) -> None:
    from relnet_marl.reproduce import _config
    from relnet_marl.run.logger import RunLogger

    config = _config("rc-c", TINY["seeds"], TINY["episodes"])
    run = open_or_resume(config, tmp_path / "runs" / "rc-c", "refuse")
    log_episode = RunLogger.episode

    def log_then_die(self, record):
        log_episode(self, record)
        if record.episode == 12:
            self.checkpoint(run.trainer.state_dict())
            raise KeyboardInterrupt  # stands for Ctrl-C or a lost machine

    monkeypatch.setattr(RunLogger, "episode", log_then_die)
    with pytest.raises(KeyboardInterrupt):
        run.train()
    monkeypatch.undo()
    first = torch.load(run.dir / RunDir.CHECKPOINT, weights_only=True)
    messages: list[str] = []
    outcomes = reproduce(["rc-c"], out=tmp_path, backend="local", log=messages.append, **TINY)
    assert [o.status for o in outcomes] == ["done"]
    assert "rc-c: done (resumed from episode 12)" in messages
    # its cost covers both sittings: the first's up to its checkpoint at 12, then the rest
    job = json.loads((tmp_path / "timing.json").read_text())["jobs"]["rc-c"]
    assert job["episodes"] == TINY["episodes"]
    assert job["cpu_s"] > first["cost"]["cpu_s"] > 0
    assert per_seed(tmp_path)["rc-c"] == per_seed(local_run)["rc-c"]
    for name in ("summary.json", "metrics_seed0.csv", "metrics_seed1.csv"):
        assert (run.dir / name).read_bytes() == (local_run / "runs" / "rc-c" / name).read_bytes()


# ``relnet`` with every preset checkpointing every 2 episodes. It patches at import, so the
# workers (which import this script again as ``__mp_main__``) run with it too.
SMALL_CHECKPOINTS = """
import sys

from relnet_marl import experiments

_preset = experiments.Experiment.config


def config(self, seeds):
    cfg = _preset(self, seeds)
    cfg.run.checkpoint_every = 2
    return cfg


experiments.Experiment.config = config

if __name__ == "__main__":
    from relnet_marl.cli import main

    sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow  # a SIGKILLed process tree (in-process resume: the tests above)
def test_a_local_run_survives_a_killed_worker(local_run: Path, tmp_path: Path) -> None:
    """A worker is killed after its run's first checkpoint: the run resumes from that
    checkpoint (not from scratch) and ends with the uninterrupted run's metrics and weights."""
    if not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists():
        pytest.skip("needs /proc/PID/task/PID/children (Linux) to find the workers")
    script = tmp_path / "relnet_small_checkpoints.py"
    script.write_text(SMALL_CHECKPOINTS)
    out = tmp_path / "out"
    cmd = [sys.executable, str(script), "reproduce", "rc-c", "switch2-b"]
    cmd += ["--seeds", "2", "--episodes", str(TINY["episodes"]), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline, victim, interrupted = time.monotonic() + 300, None, []
    while victim is None and proc.poll() is None and time.monotonic() < deadline:
        # A checkpoint (episode >= 2) of a run not yet finished: kill a worker now.
        interrupted = [
            run.name
            for run in (out / "runs").glob("*")
            if (run / "checkpoint.pt").exists() and not (run / "summary.json").exists()
        ]
        if interrupted:
            victim = next(iter(processes.workers(proc.pid)), None)
        time.sleep(0.005)
    assert victim is not None, "no worker process found after a checkpoint"
    os.kill(victim, signal.SIGKILL)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert "worker process died; resuming from its checkpoint" in err
    resumed = {
        line.split(":")[0]: int(line.rsplit(" ", 1)[1].rstrip(")"))
        for line in err.splitlines()
        if "done (resumed from episode" in line
    }
    assert set(interrupted) <= set(resumed), err  # the resume path ran ...
    assert all(episode > 0 for episode in resumed.values()), err
    for exp_id in resumed:  # ... from the small checkpoints of the patched presets
        config = json.loads((out / "runs" / exp_id / "config.json").read_text())
        assert config["run"]["checkpoint_every"] == 2
    assert per_seed(out) == per_seed(local_run)  # nothing lost, nothing different
    assert_same_runs(out, local_run, ["rc-c", "switch2-b"], TINY["episodes"])


def test_report_rebuilds_from_the_kept_json_files_alone(local_run: Path, tmp_path: Path) -> None:
    """The committed results keep summary, config, graph and curves, not the metrics."""
    for run in (local_run / "runs").iterdir():
        (tmp_path / "runs" / run.name).mkdir(parents=True)
        for path in run.glob("*.json"):
            (tmp_path / "runs" / run.name / path.name).write_bytes(path.read_bytes())
    assert (tmp_path / "runs" / "rc-c" / "curves.json").exists()
    build_report(tmp_path)
    assert json.loads((tmp_path / "results.json").read_text()) == json.loads(
        (local_run / "results.json").read_text()
    )
    assert (tmp_path / "figures" / "rc-c.png").read_bytes()[:4] == b"\x89PNG"
    (tmp_path / "runs" / "rc-c" / "curves.json").unlink()
    with pytest.raises(ValueError, match=r"neither metrics nor curves\.json"):
        build_report(tmp_path)


def test_experiments_that_differ_in_their_graph_train_as_one_population(
    local_run: Path, tmp_path: Path
) -> None:
    """rc-b and rc-c: one population (``populations/rc-b+rc-c``), split into run
    directories holding a separate run's files: rc-c's (the population's second run,
    whose members draw seeds 0 and 1's streams under other ids) are byte for byte
    local_run's, trained alone, and its checkpoint holds the same state. A rerun keeps
    them; ``merged=False`` trains each alone."""
    from tests.marl.test_merge import differences

    messages: list[str] = []
    stale = tmp_path / "runs" / "rc-c" / "metrics_seed7.csv"  # an older, partial run's
    stale.parent.mkdir(parents=True)
    stale.write_text("episode\n")
    outcomes = reproduce(["rc-b", "rc-c"], out=tmp_path, log=messages.append, **TINY)
    assert not stale.exists()
    assert [o.status for o in outcomes] == ["done", "done"]
    assert "rc-b+rc-c: done" in messages
    population = json.loads((tmp_path / "populations" / "rc-b+rc-c" / "config.json").read_text())
    assert population["run"]["seeds"] == [0, 1, 2, 3]
    assert population["run"]["stream_seeds"] == {"2": 0, "3": 1}
    run, ref = tmp_path / "runs" / "rc-c", local_run / "runs" / "rc-c"
    names = ["config.json", "graph.json", "summary.json", "curves.json"]
    for name in [*names, "metrics_seed0.csv", "metrics_seed1.csv"]:
        assert (run / name).read_bytes() == (ref / name).read_bytes(), name
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    alone = torch.load(ref / "checkpoint.pt", weights_only=True)
    del alone["cost"]  # a separate run's own; a member's share of its population's has none
    assert differences(state, alone) == []
    again = reproduce(["rc-b", "rc-c"], out=tmp_path, log=messages.append, **TINY)
    assert [o.status for o in again] == ["kept", "kept"]


def test_no_merge_trains_each_experiment_alone(tmp_path: Path, monkeypatch) -> None:
    import relnet_marl.reproduce

    jobs = {}

    def record(todo, *args):
        jobs.update(todo)
        return {key: "not run (a test)" for key in todo}

    monkeypatch.setattr(relnet_marl.reproduce, "run_in_dirs", record)
    ids = ["rc-b", "rc-c", "switch2-b"]
    reproduce(ids, out=tmp_path / "merged", **TINY)
    assert list(jobs) == ["rc-b+rc-c", "switch2-b"]
    jobs.clear()
    outcomes = reproduce(ids, out=tmp_path / "alone", merged=False, **TINY)
    assert sorted(jobs) == ids
    assert [o.status for o in outcomes] == ["failed"] * 3
