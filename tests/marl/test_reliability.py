"""Interruption, resume, failing seeds and failing disks: nothing lost, nothing different."""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from relnet_marl.cli import main
from relnet_marl.config import TrainConfig
from relnet_marl.run import directory
from relnet_marl.run.session import load_trainer, new_run, open_or_resume
from relnet_marl.trainer import CHECKPOINT_FORMAT, Trainer

TRAIN = [
    "train",
    "--env",
    "switch",
    "--n-agents",
    "2",
    "--seeds",
    "2",
    "--graph",
    "b",
    "--set",
    "network.hidden=32,32",
    "--set",
    "run.test_every=5",
    "--no-progress",
    "--workers",  # in this process: these tests interrupt and patch it (split runs:
    "1",  # tests/marl/test_workers.py)
]


def _one_error(capsys) -> str:
    """The single ``relnet: error:`` line on stderr (and no traceback)."""
    err = capsys.readouterr().err
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if line.startswith("relnet: error:")]
    assert len(errors) == 1, err
    return errors[0]


def _run_files(run_dir: Path) -> dict[str, bytes]:
    """What a finished run says: metrics and summary, byte for byte."""
    names = ["summary.json", *sorted(p.name for p in run_dir.glob("metrics_seed*.csv"))]
    return {name: (run_dir / name).read_bytes() for name in names}


def _final_params(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / "checkpoint.pt", weights_only=True)["learner"]["net"]


def _assert_same_run(a: Path, b: Path) -> None:
    assert _run_files(a) == _run_files(b)
    for key, value in _final_params(a).items():
        assert torch.equal(value, _final_params(b)[key]), key


@pytest.mark.parametrize(
    ("kind", "episodes", "every"),
    [
        pytest.param("mlp", 100, 20, id="mlp"),
        pytest.param("gru", 60, 10, id="gru", marks=pytest.mark.slow),  # in-process: below
    ],
)
def test_sigkill_then_resume_is_bit_identical_to_an_uninterrupted_run(
    tmp_path, capsys, kind: str, episodes: int, every: int
) -> None:
    """Killed somewhere after its first checkpoint, resumed: the uninterrupted run's
    metrics, summary and weights (for GRU agents: their episode replay too)."""
    args = [*TRAIN, "--episodes", str(episodes), "--set", f"run.checkpoint_every={every}"]
    args += ["--set", f"network.kind={kind}"]
    reference = tmp_path / "reference"
    assert main([*args, "--out", str(reference)]) == 0

    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "relnet_marl.cli", *args, "--out", str(killed)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 300
    while not (killed / "checkpoint.pt").exists() and proc.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint within 300 s"
        time.sleep(0.02)
    time.sleep(random.uniform(0.0, 0.3))  # somewhere after the first checkpoint
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, "the run finished before it could be killed"
    assert not (killed / "summary.json").exists()
    episode = torch.load(killed / "checkpoint.pt", weights_only=True)["episode"]
    assert every <= episode < episodes

    capsys.readouterr()
    assert main([*args, "--out", str(killed), "--resume"]) == 0
    assert f"from episode {episode}" in capsys.readouterr().err
    _assert_same_run(reference, killed)
    assert not list(killed.glob(".*.tmp"))


@pytest.mark.parametrize("kind", ["mlp", "gru"])
def test_interrupt_at_each_point_of_the_checkpoint_cycle_resumes_exactly(
    tmp_path, monkeypatch, kind: str
) -> None:
    """In-process: stop right after, just before and between checkpoints (GRU agents:
    their episode replay too)."""
    config = TrainConfig()
    for key, value in {
        "network.kind": kind,
        "run.seeds": "0,1",
        "run.episodes": 24,
        "run.checkpoint_every": 6,
        "run.test_every": 4,
        "network.hidden": "16,16",
        "run.freeze": "red@10",
        "exploration.anneal_fraction": 0.5,
    }.items():
        config.set(key, value)
    new_run(Trainer(config), tmp_path / "reference").train()
    for stop_after in (6, 11, 12, 17):
        run_dir = tmp_path / f"stop{stop_after}"
        trainer = Trainer(config)
        original = trainer.train_episode

        def interrupted(trainer=trainer, original=original, stop_after=stop_after):
            if trainer.episode == stop_after:
                raise KeyboardInterrupt
            return original()

        monkeypatch.setattr(trainer, "train_episode", interrupted)
        with pytest.raises(KeyboardInterrupt):
            new_run(trainer, run_dir).train()
        resumed = open_or_resume(config, run_dir)
        assert resumed.trainer.episode == stop_after // 6 * 6
        resumed.train()
        _assert_same_run(tmp_path / "reference", run_dir)


def _seed_params(trainer: Trainer, s: int) -> list[torch.Tensor]:
    """Seed ``s``'s agent and mixer parameters, online and target."""
    learner, out = trainer.learner, []
    for net in (learner.net, learner.target_net):
        out += [v.view(len(trainer.seeds), -1)[s] for v in net.views(net.flat_P)]
    for mixer in (learner.mixer, learner.target_mixer):
        out += [p.detach()[s] for p in mixer.parameters()]
    return out


@pytest.mark.parametrize(
    "settings",
    [{}, {"mixer.name": "qmix", "learner.grad_clip": 1.0}],
    ids=["vdn", "qmix-clipped"],
)
def test_a_seed_whose_loss_turns_nan_fails_alone(capsys, settings: dict) -> None:
    """Seed 1's network is poisoned: it fails, named; seeds 0 and 2 end with exactly the
    weights of a clean run (which moved them: 40 episodes, targets copied every 10)."""
    config = TrainConfig()
    for key, value in {
        "run.seeds": "0,1,2",
        "run.episodes": 40,
        "network.hidden": "16,16",
        "learner.target_every": 10,
        "replay.batch_size": 8,
        "learner.grad_steps": 4,
        **settings,
    }.items():
        config.set(key, value)
    clean = Trainer(config)
    initial = [[p.clone() for p in _seed_params(clean, s)] for s in range(3)]
    clean_summary = clean.train()
    poisoned = Trainer(config)
    poisoned.learner.net.views(poisoned.learner.net.flat_P)[2].view(3, 2, -1)[1].fill_(torch.nan)
    summary = poisoned.train()
    err = capsys.readouterr().err
    assert "seed 1 failed: non-finite loss at episode 1" in err
    assert summary["failed"] == {"1": "non-finite loss at episode 1"}
    assert clean_summary["failed"] == {}
    for s in (0, 2):
        trained, start = _seed_params(clean, s), initial[s]
        assert all(torch.isfinite(p).all() for p in trained)
        assert not torch.equal(trained[0], start[0])  # training changed the weights
        for p_clean, p_poisoned in zip(trained, _seed_params(poisoned, s), strict=True):
            assert torch.equal(p_clean, p_poisoned)
    for agent, stats in summary["final"].items():
        expected = clean_summary["final"][agent]["per_seed"]
        assert stats["per_seed"] == [expected[0], None, expected[2]]
        assert stats["mean"] == pytest.approx((expected[0] + expected[2]) / 2)


def test_an_infinite_loss_fails_its_seed_as_a_nan_does(capsys) -> None:
    config = TrainConfig()
    config.set("run.seeds", "0,1,2")
    config.set("network.hidden", "8")
    trainer = Trainer(config)
    trainer._check_finite(torch.tensor([0.5, float("inf"), float("-inf")]))
    assert trainer.failed == {1: "non-finite loss at episode 1", 2: "non-finite loss at episode 1"}
    assert "seed 2 failed: non-finite loss at episode 1" in capsys.readouterr().err


def test_an_existing_run_is_never_overwritten(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    args = [*TRAIN, "--episodes", "6", "--out", str(out)]
    assert main(args) == 0
    before = _run_files(out)
    capsys.readouterr()
    assert main(args) == 2
    assert "already holds a run" in _one_error(capsys)
    assert _run_files(out) == before
    # --resume on a finished run: nothing to do, and nothing changes
    assert main([*args, "--resume"]) == 0
    assert _run_files(out) == before


def test_resume_with_another_config_is_refused(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main([*TRAIN, "--episodes", "6", "--out", str(out)]) == 0
    capsys.readouterr()
    assert (
        main([*TRAIN, "--episodes", "6", "--set", "learner.lr=0.01", "--out", str(out), "--resume"])
        == 2
    )
    assert "learner.lr" in _one_error(capsys)


@pytest.mark.parametrize("damage", ["format", "other_run", "truncated"])
def test_bad_checkpoints_are_refused_with_one_line(tmp_path, capsys, damage: str) -> None:
    out = tmp_path / "run"
    assert main([*TRAIN, "--episodes", "6", "--out", str(out)]) == 0
    path = out / "checkpoint.pt"
    if damage == "format":
        state = torch.load(path, weights_only=True)
        state["format"] += 1
        torch.save(state, path)
        expected = f"checkpoint format {CHECKPOINT_FORMAT + 1}, this relnet reads format"
    elif damage == "other_run":
        grid = tmp_path / "grid"
        args = ["train", "--env", "resource_grid", "--scenario", "rc", "--episodes", "2"]
        assert main([*args, "--no-progress", "--out", str(grid)]) == 0
        os.replace(grid / "checkpoint.pt", path)
        expected = "belongs to another run (env."
    else:
        path.write_bytes(path.read_bytes()[:1000])
        expected = "unreadable run files"
    capsys.readouterr()
    assert main(["eval", str(out)]) == 2
    assert expected in _one_error(capsys)


def test_disk_full_mid_run_keeps_the_previous_checkpoint(tmp_path, capsys, monkeypatch) -> None:
    out = tmp_path / "run"
    calls = {"n": 0}
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        calls["n"] += 1
        if calls["n"] > 6:  # the config, the graph and the first checkpoint got through
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(directory.os, "fsync", fsync)
    args = [*TRAIN, "--episodes", "12", "--set", "run.checkpoint_every=4", "--out", str(out)]
    assert main(args) == 2
    assert "No space left on device" in _one_error(capsys)
    assert not list(out.glob(".*.tmp"))
    monkeypatch.setattr(directory.os, "fsync", real_fsync)
    assert load_trainer(out).episode == 4  # the last complete checkpoint, still readable
    assert main([*args, "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text())["episodes"] == 12


def test_a_figure_is_on_disk_before_it_replaces_the_old_one(tmp_path, monkeypatch) -> None:
    """Figures are written as every other file: a full disk at the fsync leaves the old
    figure whole and no temporary file."""
    from relnet_marl.figures import pyplot, save_figure

    path = tmp_path / "curves.png"
    path.write_bytes(b"the old figure")
    fig, ax = pyplot().subplots()
    ax.plot([0, 1])

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(directory.os, "fsync", full)
    with pytest.raises(OSError, match="No space left on device"):
        save_figure(fig, path)
    assert path.read_bytes() == b"the old figure"
    assert [p.name for p in tmp_path.iterdir()] == ["curves.png"]


def test_an_unusable_out_directory_is_one_line(tmp_path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main([*TRAIN, "--episodes", "2", "--out", str(blocker / "run")]) == 2
    assert "Not a directory" in _one_error(capsys)
    assert blocker.read_text() == "not a directory"


def test_a_checkpoint_from_before_a_new_config_field_still_resumes(tmp_path) -> None:
    """A field added since the run was checkpointed reads as its default: the checkpoint
    still belongs to this run; a real difference is still refused."""
    out = tmp_path / "run"
    assert main([*TRAIN, "--episodes", "4", "--out", str(out)]) == 0
    state = torch.load(out / "checkpoint.pt", weights_only=True)
    del state["config"]["network"]["kind"], state["config"]["run"]["workers"]
    torch.save(state, out / "checkpoint.pt")
    assert load_trainer(out).episode == 4
    state["config"]["learner"]["gamma"] = 0.5
    torch.save(state, out / "checkpoint.pt")
    with pytest.raises(ValueError, match=r"another run \(learner\.gamma"):
        load_trainer(out)
