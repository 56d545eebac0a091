"""The one way to train into a run directory: a new run, a resumed one, or a replaced one.

``open_or_resume`` is used by ``relnet train`` (one process), by each worker of a split
run (``relnet_marl.workers``) and by ``relnet reproduce``; ``load_trainer`` by
``relnet eval``; ``train`` is the library's one-call form.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from relnet_marl.config import ResolvedConfig, TrainConfig
from relnet_marl.envs import resolve_config
from relnet_marl.run.directory import RunDir
from relnet_marl.run.logger import Cost, RunLogger
from relnet_marl.trainer import Trainer

IfExists = Literal["refuse", "resume", "replace"]
"""What to do with a directory that already holds a run:

``refuse``
    a new run never overwrites another (``relnet train`` without ``--resume``);
``resume``
    continue it from its checkpoint; one killed before its first checkpoint is cleared
    and starts over; another config's run is refused (``--resume``, the workers);
``replace``
    resume it if it is a run of exactly this config and graph with a readable
    checkpoint, else delete it and start over (``relnet reproduce``'s stale runs).
"""


@dataclass
class OpenRun:
    """A trainer and the directory it trains into."""

    trainer: Trainer
    dir: RunDir
    resume_at: list[int] | None = None
    """The metrics files' lengths at the checkpoint resumed from (None: a new run)."""
    resume_cost: Cost | None = None
    """What the run had cost at that checkpoint (``RunLogger.cost``; None: a new run, or
    a checkpoint of an older relnet, which did not count it)."""

    @property
    def resumed(self) -> bool:
        return self.resume_at is not None

    @property
    def finished(self) -> bool:
        """Nothing left to train: the budget is spent and the summary written."""
        return self.trainer.episode == self.trainer.episodes and self.dir.is_finished()

    def train(self, progress: bool = False) -> dict[str, Any]:
        """Train the rest of the budget into the directory; the summary."""
        return self._train(progress)[0]

    def train_costed(self, progress: bool = False) -> Cost:
        """``train``; what the run has cost over every sitting that trained it."""
        return self._train(progress)[1]

    def _train(self, progress: bool) -> tuple[dict[str, Any], Cost]:
        trainer = self.trainer
        if not self.resumed:
            self.dir.start(trainer.config, trainer.graph)
        logger = RunLogger(
            self.dir,
            trainer.seeds,
            trainer.agents,
            trainer.config.run.tensorboard,
            self.resume_at,
            trainer.episode,
            self.resume_cost,
        )
        summary = trainer.train(logger, progress=progress)
        return summary, logger.cost()


def new_run(trainer: Trainer, directory: str | Path) -> OpenRun:
    """A new run directory for a trainer built by hand (a test's, a notebook's); a
    directory that holds a run is refused."""
    run_dir = RunDir(directory)
    run_dir.refuse_if_taken()
    return OpenRun(trainer, run_dir)


def _load(run_dir: RunDir) -> tuple[Trainer, dict[str, Any]]:
    """The trainer at the last checkpoint, and that checkpoint's own state."""
    config, graph, state = run_dir.read()
    trainer = Trainer(config, graph=graph)
    trainer.load_state_dict(state, source=str(run_dir / RunDir.CHECKPOINT))
    return trainer, state


def load_trainer(run_dir: str | Path) -> Trainer:
    """The trainer of a run directory exactly as at its last checkpoint (``relnet eval``)."""
    return _load(RunDir(run_dir))[0]


def load_trainers(run_dir: str | Path) -> list[Trainer]:
    """Every trainer of a run directory at its last checkpoint: one, or one per group of
    seeds of a split run, in seed order (``relnet eval``, best responses, benchmarks)."""
    return [load_trainer(part.path) for part in RunDir(run_dir).trained_dirs()]


def _resume(config: ResolvedConfig, run_dir: RunDir) -> OpenRun:
    if not run_dir.has_checkpoint():
        run_dir.clear()
        return OpenRun(Trainer(config), run_dir)
    run_dir.check_same_run(config)  # before the trainer is built: another run's is not
    trainer, state = _load(run_dir)
    if state.get("metrics_bytes") is None:
        raise ValueError(f"{str(run_dir)!r}: its checkpoint does not record the metrics' length")
    return OpenRun(trainer, run_dir, state["metrics_bytes"], state.get("cost"))


def open_or_resume(
    config: TrainConfig, directory: str | Path, if_exists: IfExists = "resume"
) -> OpenRun:
    """The run of ``config`` in ``directory``, ready to train (``OpenRun.train``)."""
    config = resolve_config(config)  # once, here: every check below reads these settings
    if if_exists == "refuse":
        return new_run(Trainer(config), directory)
    run_dir = RunDir(directory)
    if if_exists == "resume":
        return _resume(config, run_dir)
    if run_dir.is_current(config):
        try:
            return _resume(config, run_dir)
        except ValueError:  # an unreadable checkpoint: train again
            pass
    shutil.rmtree(run_dir.path, ignore_errors=True)
    return OpenRun(Trainer(config), run_dir)


def train(
    config: TrainConfig,
    directory: str | Path | None = None,
    resume: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Train ``config``'s population, into ``directory`` if given (continuing the run
    there with ``resume``); the summary (``relnet_marl.run.summary``)."""
    if directory is None:
        return Trainer(config).train(progress=progress)
    return open_or_resume(config, directory, "resume" if resume else "refuse").train(progress)
