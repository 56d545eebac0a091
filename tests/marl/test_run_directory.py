"""``RunDir``: what ``read`` returns and refuses (in full, naming the directory), a
checkpoint that is more than tensors refused, a run killed before its first checkpoint
cleared of exactly its own files, copies written into a new nested directory with the
summary last, the JSON format of the run files, files and groups listed in seed order,
and the refusals in full."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
import torch

from relnet_marl.config import TrainConfig
from relnet_marl.graphs import PRESETS
from relnet_marl.run import directory
from relnet_marl.run.directory import RunDir, json_bytes
from relnet_marl.run.session import open_or_resume


class NotATensor:
    """Anything a plain pickle could carry: ``weights_only`` loading must refuse it."""


def _refused(message: str):
    return pytest.raises(ValueError, match=f"^{re.escape(message)}$")


def _run_files(run_dir: Path, state: object) -> None:
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_bytes(json_bytes(TrainConfig().to_dict()))
    (run_dir / "graph.json").write_bytes(json_bytes(PRESETS["c"].to_dict()))
    torch.save(state, run_dir / "checkpoint.pt")


def test_read_returns_the_config_graph_and_checkpoint(tmp_path) -> None:
    _run_files(tmp_path / "run", {"episode": 3, "w": torch.ones(2)})
    config, graph, state = RunDir(tmp_path / "run").read()
    assert config.to_dict() == TrainConfig().to_dict()
    assert graph == PRESETS["c"]
    assert state["episode"] == 3
    assert torch.equal(state["w"], torch.ones(2))


def test_read_names_the_directory_it_cannot_read(tmp_path) -> None:
    missing = str(tmp_path / "nowhere")
    with _refused(f"{missing!r} is not a complete run directory: No such file or directory"):
        RunDir(missing).read()
    _run_files(tmp_path / "run", {"w": torch.ones(1)})
    (tmp_path / "run" / "graph.json").write_text("{")
    with pytest.raises(
        ValueError, match=f"^{re.escape(repr(str(tmp_path / 'run')))}: unreadable run files"
    ):
        RunDir(tmp_path / "run").read()


def test_a_checkpoint_that_is_more_than_tensors_is_refused(tmp_path) -> None:
    _run_files(tmp_path / "run", {"w": torch.ones(1), "payload": NotATensor()})
    with pytest.raises(ValueError, match="unreadable run files"):
        RunDir(tmp_path / "run").read()


def test_clearing_a_run_removes_its_own_files_only(tmp_path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    own = ["config.json", "graph.json", "summary.json", "metrics_seed0.csv", "metrics_seed12.csv"]
    for name in [*own, "notes.txt", "metrics.csv"]:
        (run / name).write_text("x")
    RunDir(run).clear()
    assert sorted(p.name for p in run.iterdir()) == ["metrics.csv", "notes.txt"]
    RunDir(run).clear()  # nothing left of the run: missing files are fine


def test_copies_land_in_a_new_nested_directory_with_the_summary_last(tmp_path, monkeypatch) -> None:
    files = {"summary.json": b"{}", "a.csv": b"1", "config.json": b"{}", "z.csv": b"2"}
    order: list[str] = []
    real = directory.write_atomic
    monkeypatch.setattr(directory, "write_atomic", lambda p, d: (order.append(p.name), real(p, d)))
    RunDir(tmp_path / "a" / "b" / "run").write_files(files)
    assert order[-1] == "summary.json"
    assert RunDir(tmp_path / "a" / "b" / "run").files() == dict(sorted(files.items()))


def test_run_files_are_indented_json_with_a_final_newline() -> None:
    data = {"b": [1, 2], "a": {"c": None}}
    assert json_bytes(data) == (json.dumps(data, indent=2) + "\n").encode()


def test_a_new_run_refuses_a_taken_directory_in_full(tmp_path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text("{}")
    message = (
        f"{str(out)!r} already holds a run: resume it (relnet train --resume)"
        " or choose another directory"
    )
    with _refused(message):
        open_or_resume(TrainConfig(), out, "refuse")


def test_metrics_files_and_groups_are_listed_in_seed_order(tmp_path) -> None:
    """By number, not by name: seed 10 after seed 9, group 10 after group 9."""
    run = RunDir(tmp_path / "run")
    for seed in (10, 2, 9, 0):
        run.metrics_path(seed).parent.mkdir(parents=True, exist_ok=True)
        run.metrics_path(seed).write_text("x")
    (run / "metrics_seedx.csv").write_text("not a seed's")
    assert [p.name for p in run.metrics_paths()] == [f"metrics_seed{s}.csv" for s in (0, 2, 9, 10)]
    for k in (10, 1, 9, 0):
        run.part(k).path.mkdir(parents=True)
    (run / "workers" / "notes").mkdir()
    assert [p.path.name for p in run.parts()] == ["0", "1", "9", "10"]


class _Clock:
    """A stand-in for ``time.process_time`` and ``perf_counter``: 1 s more at every read."""

    def __init__(self, start: float) -> None:
        self.now = start

    def __call__(self) -> float:
        self.now += 1.0
        return self.now


def test_a_runs_cost_adds_up_over_the_sittings_that_trained_it(tmp_path, monkeypatch) -> None:
    """Killed after episode 10 (last checkpoint at 8), resumed: the cost is the first
    sitting's up to its checkpoint plus the second's, each read on the logger's clock
    (its start and every checkpoint: 4, 8, then 12), counted from episode 0."""
    from relnet_marl.run import logger
    from relnet_marl.run.logger import RunLogger

    config = TrainConfig()
    for key, value in {"run.seeds": "0", "run.episodes": 12, "run.checkpoint_every": 4}.items():
        config.set(key, value)
    config.set("network.hidden", "8")
    monkeypatch.setattr(logger, "process_time", _Clock(100.0))
    monkeypatch.setattr(logger, "perf_counter", _Clock(500.0))
    log_episode = RunLogger.episode

    def killed_after_ten(self, record):
        log_episode(self, record)
        if record.episode == 10:
            raise KeyboardInterrupt

    run_dir, older = tmp_path / "run", tmp_path / "older"
    run = open_or_resume(config, run_dir, "refuse")
    with monkeypatch.context() as m:
        m.setattr(RunLogger, "episode", killed_after_ten)
        with pytest.raises(KeyboardInterrupt):
            run.train()
    first = torch.load(run_dir / RunDir.CHECKPOINT, weights_only=True)
    assert (first["episode"], first["cost"]) == (8, {"cpu_s": 2.0, "wall_s": 2.0, "from": 0})
    shutil.copytree(run_dir, older)  # as an older relnet would have left it: no cost
    torch.save({k: v for k, v in first.items() if k != "cost"}, older / RunDir.CHECKPOINT)
    cost = open_or_resume(config, older, "resume").train_costed()
    assert cost == {"cpu_s": 2.0, "wall_s": 2.0, "from": 8}  # counted from there
    cost = open_or_resume(config, run_dir, "resume").train_costed()
    assert cost == {"cpu_s": 4.0, "wall_s": 4.0, "from": 0}  # checkpoint 12, then the end
    assert torch.load(run_dir / RunDir.CHECKPOINT, weights_only=True)["cost"]["cpu_s"] == 3.0
