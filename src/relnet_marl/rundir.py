"""The run directory, the one module that reads and writes it.

``config.json`` (the resolved config) and ``graph.json`` are written first,
``metrics_seed{S}.csv`` grows by one row per episode, ``checkpoint.pt`` is replaced
atomically every ``run.checkpoint_every`` episodes (after the metrics are flushed, so
it never points past them), and ``summary.json`` last: a directory with a summary is a
finished run. Resuming cuts the metrics back to the checkpoint's length.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import os
import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from relnet_marl.config import TrainConfig
from relnet_marl.graphs import RelationalGraph

if TYPE_CHECKING:
    from relnet_marl.runner import Trainer


def read_run(run_dir: str | Path) -> tuple[TrainConfig, RelationalGraph, dict[str, Any]]:
    """A run directory's config, graph and last checkpoint; ``ValueError`` naming what is
    missing or unreadable."""
    run_dir = Path(run_dir)
    try:
        config = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
        graph = RelationalGraph.from_dict(json.loads((run_dir / "graph.json").read_text()))
        state = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    except OSError as exc:
        raise ValueError(
            f"{str(run_dir)!r} is not a complete run directory: {exc.strerror}"
        ) from None
    except (json.JSONDecodeError, pickle.UnpicklingError, RuntimeError, EOFError) as exc:
        raise ValueError(f"{str(run_dir)!r}: unreadable run files ({exc})") from None
    return config, graph, state


def has_checkpoint(run_dir: Path) -> bool:
    return (run_dir / "checkpoint.pt").is_file()


def clear_run(run_dir: Path) -> None:
    """Remove a run that never reached its first checkpoint (nothing to resume from)."""
    for path in run_dir.glob("metrics_seed*.csv"):
        path.unlink()
    for name in ("config.json", "graph.json", "summary.json"):
        (run_dir / name).unlink(missing_ok=True)


def read_files(run_dir: Path) -> dict[str, bytes]:
    """A run directory's top-level files (what a Ray task sends back; no subdirectories)."""
    if not run_dir.is_dir():
        return {}
    return {p.name: p.read_bytes() for p in sorted(run_dir.iterdir()) if p.is_file()}


def write_files(run_dir: Path, files: dict[str, bytes]) -> None:
    """Write ``read_files``' result into ``run_dir``, the summary last: a directory with a
    summary is a complete one, even if this is interrupted."""
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in sorted(files, key=lambda n: n == "summary.json"):
        write_atomic(run_dir / name, files[name])


def write_atomic(path: Path, data: bytes) -> None:
    """Write via a temporary file and ``os.replace``: readers never see a partial file."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())  # on disk before it replaces the previous version
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # e.g. disk full: drop the partial copy, keep the old file
        raise


class RunWriter:
    """The run directory: config, graph, per-seed metrics CSVs, checkpoint, summary."""

    def __init__(self, out_dir: Path, trainer: Trainer, resume: bool = False) -> None:
        self.dir, self.trainer = out_dir, trainer
        metrics = [out_dir / f"metrics_seed{s}.csv" for s in trainer.seeds]
        if resume:
            if trainer.metrics_bytes is None:
                raise ValueError(f"{str(out_dir)!r}: resuming needs a trainer from its checkpoint")
            # Rows logged after the checkpoint are replayed by the resumed run: cut them.
            self._files = []
            for path, size in zip(metrics, trainer.metrics_bytes, strict=True):
                f = open(path, "r+", newline="")  # noqa: SIM115 -- closed in finish()
                f.truncate(size)
                f.seek(size)
                self._files.append(f)
        else:
            if (out_dir / "config.json").exists():
                raise ValueError(
                    f"{str(out_dir)!r} already holds a run: resume it (relnet train --resume)"
                    " or choose another directory"
                )
            out_dir.mkdir(parents=True, exist_ok=True)
            write_atomic(out_dir / "config.json", json_bytes(trainer.config.to_dict()))
            write_atomic(out_dir / "graph.json", json_bytes(trainer.graph.to_dict()))
            self._files = [open(p, "w", newline="") for p in metrics]  # noqa: SIM115 -- closed in finish()
        self._csv = [csv.writer(f) for f in self._files]
        if not resume:
            agents = trainer.agents
            header = ["episode", *(f"train_{a}" for a in agents), *(f"test_{a}" for a in agents)]
            for w in self._csv:
                w.writerow([*header, "epsilon", "loss"])
        self._tb = None
        if trainer.config.run.tensorboard and importlib.util.find_spec("tensorboard") is not None:
            from torch.utils.tensorboard import SummaryWriter

            # purge_step: a resumed run drops the events logged after its checkpoint.
            self._tb = SummaryWriter(
                str(out_dir / "tensorboard"), purge_step=trainer.episode if resume else None
            )

    def log(
        self,
        episode: int,
        train_SA: np.ndarray,
        test_SA: np.ndarray | None,
        eps: float,
        loss_S: np.ndarray,
    ) -> None:
        """One metrics row per seed (test columns empty between test episodes)."""
        blank = [""] * train_SA.shape[1]
        for s, w in enumerate(self._csv):
            test = blank if test_SA is None else [f"{v:.6g}" for v in test_SA[s]]
            w.writerow(
                [
                    episode,
                    *(f"{v:.6g}" for v in train_SA[s]),
                    *test,
                    f"{eps:.6g}",
                    f"{loss_S[s]:.6g}",
                ]
            )
        if self._tb is not None:
            for i, agent in enumerate(self.trainer.agents):
                self._tb.add_scalar(f"train/{agent}", float(train_SA[:, i].mean()), episode)
                if test_SA is not None:
                    self._tb.add_scalar(f"test/{agent}", float(test_SA[:, i].mean()), episode)
            self._tb.add_scalar("train/loss", float(loss_S.mean()), episode)

    def checkpoint(self) -> None:
        """Save the training state atomically (``checkpoint.pt``), with the metrics' length.

        The metrics are flushed to disk first, so the checkpoint never points past
        what the files hold; a crash loses at most the episodes since this call.
        """
        for f in self._files:
            f.flush()
            os.fsync(f.fileno())
        state = self.trainer.checkpoint_state()
        state["metrics_bytes"] = [f.tell() for f in self._files]
        buffer = io.BytesIO()
        torch.save(state, buffer)
        write_atomic(self.dir / "checkpoint.pt", buffer.getvalue())

    def finish(self, summary: dict[str, Any]) -> None:
        for f in self._files:
            f.close()
        if self._tb is not None:
            self._tb.close()
        write_atomic(self.dir / "summary.json", json_bytes(summary))


def json_bytes(data: Any) -> bytes:
    """What the run directory's JSON files hold: indented, with a final newline."""
    return (json.dumps(data, indent=2) + "\n").encode()
