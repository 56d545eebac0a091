"""``RunLogger``: what a training run writes into its directory as it goes."""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from time import perf_counter, process_time
from typing import Any, TypedDict

from relnet_marl.run.directory import RunDir
from relnet_marl.run.metrics import EpisodeRecord, MetricsWriter

Cost = TypedDict("Cost", {"cpu_s": float, "wall_s": float, "from": int})
"""What a run has cost over the sittings that trained it (``RunLogger.cost``)."""


class RunLogger:
    """Metrics rows, TensorBoard scalars, checkpoints and the summary of one run.

    ``resume_at``: the metrics files' lengths at the checkpoint the run resumed from
    (``checkpoint.pt``'s ``metrics_bytes``); the rows after it are cut. ``episode``: the
    episode the run resumes at (its checkpoint's); TensorBoard drops the events after it.
    ``cost``: that checkpoint's (``checkpoint.pt``'s ``cost``, see ``cost``).
    """

    def __init__(
        self,
        run_dir: RunDir,
        seeds: Sequence[int],
        agents: Sequence[str],
        tensorboard: bool,
        resume_at: Sequence[int] | None = None,
        episode: int = 0,
        cost: Cost | None = None,
    ) -> None:
        self.dir, self.agents = run_dir, tuple(agents)
        # a checkpoint of relnet before 2026-12-23 (fourth sitting) has no cost: counted from it
        self._cost: Cost = cost or {"cpu_s": 0.0, "wall_s": 0.0, "from": episode}
        self._started = (process_time(), perf_counter())
        paths = [run_dir.metrics_path(s) for s in seeds]
        self._metrics = MetricsWriter(paths, agents, resume_at)
        self._tb = None
        if tensorboard and importlib.util.find_spec("tensorboard") is not None:
            from torch.utils.tensorboard import SummaryWriter

            # purge_step: a resumed run drops the events logged after its checkpoint, from
            # step episode + 1 on (step N is episode N's: the checkpoint's own stays).
            purge = episode + 1 if resume_at is not None else None
            self._tb = SummaryWriter(str(run_dir / run_dir.TENSORBOARD), purge_step=purge)

    def episode(self, record: EpisodeRecord) -> None:
        """The episode's metrics row of every seed (and its means in TensorBoard)."""
        self._metrics.write(record)
        if self._tb is not None:
            r = record
            for i, agent in enumerate(self.agents):
                self._tb.add_scalar(f"train/{agent}", float(r.train_SA[:, i].mean()), r.episode)
                if r.test_SA is not None:
                    self._tb.add_scalar(f"test/{agent}", float(r.test_SA[:, i].mean()), r.episode)
            self._tb.add_scalar("train/loss", float(r.loss_S.mean()), r.episode)

    def checkpoint(self, state: dict[str, Any]) -> None:
        """Save the trainer's state atomically, with the metrics' lengths.

        The metrics are flushed to disk first, so the checkpoint never points past what
        the files hold; a crash loses at most the episodes since this call.
        """
        self.dir.write_checkpoint(
            {**state, "metrics_bytes": self._metrics.sync(), "cost": self.cost()}
        )

    def cost(self) -> Cost:
        """What the run has cost so far, over every sitting that trained it (each up to
        its last checkpoint: what a killed sitting trained after that is not counted, and
        is trained again): its processes' CPU time (``cpu_s``: with one torch
        thread, the wall time it would take on a core of its own), their wall time, and
        the episode the count starts from (``from``: 0, or the checkpoint a run of an
        older relnet was resumed from)."""
        cpu, wall = process_time() - self._started[0], perf_counter() - self._started[1]
        return {
            "cpu_s": round(self._cost["cpu_s"] + cpu, 2),
            "wall_s": round(self._cost["wall_s"] + wall, 2),
            "from": self._cost["from"],
        }

    def finish(self, summary: dict[str, Any]) -> None:
        self._metrics.close()
        if self._tb is not None:
            self._tb.close()
        self.dir.write_summary(summary)
