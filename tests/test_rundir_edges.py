"""The run directory's edges: what ``read_run`` returns and refuses (in full, naming the
directory), a checkpoint that is more than tensors refused, a run killed before its
first checkpoint cleared of exactly its own files, copies written into a new nested
directory with the summary last, the JSON format of the run files, and the writer's
refusals in full."""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from relnet_marl import rundir
from relnet_marl.config import TrainConfig
from relnet_marl.graphs import PRESETS


class NotATensor:
    """Anything a plain pickle could carry: ``weights_only`` loading must refuse it."""


def _refused(message: str):
    return pytest.raises(ValueError, match=f"^{re.escape(message)}$")


def _run_files(run_dir: Path, state: object) -> None:
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_bytes(rundir.json_bytes(TrainConfig().to_dict()))
    (run_dir / "graph.json").write_bytes(rundir.json_bytes(PRESETS["c"].to_dict()))
    torch.save(state, run_dir / "checkpoint.pt")


def test_read_run_returns_the_config_graph_and_checkpoint(tmp_path) -> None:
    _run_files(tmp_path / "run", {"episode": 3, "w": torch.ones(2)})
    config, graph, state = rundir.read_run(tmp_path / "run")
    assert config.to_dict() == TrainConfig().to_dict()
    assert graph == PRESETS["c"]
    assert state["episode"] == 3
    assert torch.equal(state["w"], torch.ones(2))


def test_read_run_names_the_directory_it_cannot_read(tmp_path) -> None:
    missing = str(tmp_path / "nowhere")
    with _refused(f"{missing!r} is not a complete run directory: No such file or directory"):
        rundir.read_run(missing)
    _run_files(tmp_path / "run", {"w": torch.ones(1)})
    (tmp_path / "run" / "graph.json").write_text("{")
    with pytest.raises(
        ValueError, match=f"^{re.escape(repr(str(tmp_path / 'run')))}: unreadable run files"
    ):
        rundir.read_run(tmp_path / "run")


def test_a_checkpoint_that_is_more_than_tensors_is_refused(tmp_path) -> None:
    _run_files(tmp_path / "run", {"w": torch.ones(1), "payload": NotATensor()})
    with pytest.raises(ValueError, match="unreadable run files"):
        rundir.read_run(tmp_path / "run")


def test_clearing_a_run_removes_its_own_files_only(tmp_path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    own = ["config.json", "graph.json", "summary.json", "metrics_seed0.csv", "metrics_seed12.csv"]
    for name in [*own, "notes.txt", "metrics.csv"]:
        (run / name).write_text("x")
    rundir.clear_run(run)
    assert sorted(p.name for p in run.iterdir()) == ["metrics.csv", "notes.txt"]
    rundir.clear_run(run)  # nothing left of the run: missing files are fine


def test_copies_land_in_a_new_nested_directory_with_the_summary_last(tmp_path, monkeypatch) -> None:
    files = {"summary.json": b"{}", "a.csv": b"1", "config.json": b"{}", "z.csv": b"2"}
    order: list[str] = []
    real = rundir.write_atomic
    monkeypatch.setattr(rundir, "write_atomic", lambda p, d: (order.append(p.name), real(p, d)))
    rundir.write_files(tmp_path / "a" / "b" / "run", files)
    assert order[-1] == "summary.json"
    assert rundir.read_files(tmp_path / "a" / "b" / "run") == dict(sorted(files.items()))


def test_run_files_are_indented_json_with_a_final_newline() -> None:
    data = {"b": [1, 2], "a": {"c": None}}
    assert rundir.json_bytes(data) == (json.dumps(data, indent=2) + "\n").encode()


def test_the_writer_refuses_in_full(tmp_path) -> None:
    trainer = SimpleNamespace(seeds=(0, 1), metrics_bytes=None)
    out = tmp_path / "run"
    with _refused(f"{str(out)!r}: resuming needs a trainer from its checkpoint"):
        rundir.RunWriter(out, trainer, resume=True)
    out.mkdir()
    (out / "config.json").write_text("{}")
    message = (
        f"{str(out)!r} already holds a run: resume it (relnet train --resume)"
        " or choose another directory"
    )
    with _refused(message):
        rundir.RunWriter(out, trainer)
