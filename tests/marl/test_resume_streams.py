"""A trainer restored from ``state_dict()`` at any episode continues exactly as the
original would have, for every random stream and every schedule.

The run exercises everything a resume must carry: an env whose resets depend on their
seeds (``tests/odd_env.py``: the env stream matters), exploration and replay picks,
greedy tests and checkpoints at intervals that interleave, an agent frozen mid-run that
then acts greedily, exploration restarted at the freeze, reward scaling's statistics and
hard target copies. Hypothesis picks the kill point and the intervals.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from relnet_marl.config import TrainConfig
from relnet_marl.run.metrics import EpisodeRecord
from relnet_marl.trainer import Trainer

EPISODES = 12


class StopError(Exception):
    """Raised by the log to stop a run after a given episode."""


class MemoryLog:
    """An ``EpisodeLog`` that keeps what it is given; stops after ``stop_after``, as a
    kill right before that episode's checkpoint would (the state it would have saved is
    kept)."""

    def __init__(self, trainer: Trainer, stop_after: int | None = None) -> None:
        self.trainer, self.stop_after = trainer, stop_after
        self.records: list[EpisodeRecord] = []
        self.checkpoints: dict[int, dict[str, Any]] = {}
        self.summary: dict[str, Any] | None = None
        self.state_at_stop: dict[str, Any] | None = None

    def episode(self, record: EpisodeRecord) -> None:
        self.records.append(record)
        if record.episode == self.stop_after:
            # A copy: the state's tensors are the live ones (a checkpoint serialises them).
            self.state_at_stop = copy.deepcopy(self.trainer.state_dict())
            if self.trainer.schedule.checkpoints_after(record.episode):
                self.checkpoints[record.episode] = self.state_at_stop
            raise StopError

    def checkpoint(self, state: dict[str, Any]) -> None:
        self.checkpoints[state["episode"]] = copy.deepcopy(state)

    def finish(self, summary: dict[str, Any]) -> None:
        self.summary = summary


def _config(checkpoint_every: int, test_every: int, mixer: str = "vdn") -> TrainConfig:
    config = TrainConfig()
    for key, value in {
        "mixer.name": mixer,
        "env.name": "tests.odd_env:OddEnv",
        "run.seeds": "3,0",
        "run.episodes": EPISODES,
        "run.checkpoint_every": checkpoint_every,
        "run.test_every": test_every,
        "run.test_episodes": 2,
        "run.freeze": "b@5",
        "run.tensorboard": False,
        "network.shared": False,  # freezing one agent needs per-agent networks
        "network.hidden": "8",
        "learner.grad_steps": 2,
        "learner.target_every": 3,
        "replay.batch_size": 4,
        "exploration.restart_at_freeze": True,
        "exploration.frozen_greedy": True,
    }.items():
        config.set(key, value)
    return config


def _equal(a: Any, b: Any) -> bool:
    """Exact equality of nested states: tensors and arrays bit for bit."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and np.array_equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _same_record(a: EpisodeRecord, b: EpisodeRecord) -> bool:
    return (
        a.episode == b.episode
        and np.array_equal(a.train_SA, b.train_SA)
        and _equal(a.test_SA, b.test_SA)
        and a.epsilon == b.epsilon
        and np.array_equal(a.loss_S, b.loss_S)
    )


_REFERENCE: dict[tuple[int, int, str], MemoryLog] = {}


def _reference(checkpoint_every: int, test_every: int, mixer: str = "vdn") -> MemoryLog:
    key = (checkpoint_every, test_every, mixer)
    if key not in _REFERENCE:
        trainer = Trainer(_config(*key))
        log = MemoryLog(trainer)
        trainer.train(log)
        _REFERENCE[key] = log
    return _REFERENCE[key]


@settings(max_examples=12, deadline=None, derandomize=True)
@given(
    kill=st.integers(1, EPISODES - 1),
    checkpoint_every=st.integers(1, 5),
    test_every=st.integers(1, 4),
)
def test_a_restored_trainer_continues_exactly(
    kill: int, checkpoint_every: int, test_every: int
) -> None:
    _continues_exactly(kill, checkpoint_every, test_every)


@pytest.mark.parametrize("kill", [4, 7])
def test_a_restored_qmix_trainer_continues_exactly(kill: int) -> None:
    """QMIX's mixer and its target network carry weights of their own (VDN's sum none)."""
    _continues_exactly(kill, 2, 3, "qmix")


def test_a_restored_trainer_keeps_its_failed_seeds() -> None:
    """A seed that failed stays failed, named with the episode it failed at."""
    trainer = Trainer(_config(2, 2))
    trainer.failed = {3: "non-finite loss at episode 1"}
    restored = Trainer(_config(2, 2))
    restored.load_state_dict(copy.deepcopy(trainer.state_dict()))
    assert restored.failed == trainer.failed


def _continues_exactly(kill: int, checkpoint_every: int, test_every: int, mixer: str = "vdn"):
    reference = _reference(checkpoint_every, test_every, mixer)
    config = _config(checkpoint_every, test_every, mixer)
    original = Trainer(config)
    stopped = MemoryLog(original, stop_after=kill)
    with pytest.raises(StopError):
        original.train(stopped)
    assert stopped.state_at_stop is not None

    restored = Trainer(config)
    restored.load_state_dict(stopped.state_at_stop)
    rest = MemoryLog(restored)
    restored.train(rest)

    records = stopped.records + rest.records
    assert len(records) == EPISODES
    for mine, theirs in zip(records, reference.records, strict=True):
        assert _same_record(mine, theirs), mine.episode
    checkpoints = {**stopped.checkpoints, **rest.checkpoints}
    assert checkpoints.keys() == reference.checkpoints.keys()
    for episode, state in checkpoints.items():
        assert _equal(state, reference.checkpoints[episode]), episode
    assert rest.summary == reference.summary


def test_restoring_leaves_the_given_state_as_it_was() -> None:
    """The restored trainer trains on its own tensors, not the state's (torch's optimizer
    would otherwise keep the state's moment tensors and update them in place)."""
    trainer = Trainer(_config(2, 2))
    log = MemoryLog(trainer, stop_after=4)
    with pytest.raises(StopError):
        trainer.train(log)
    state = log.state_at_stop
    kept = copy.deepcopy(state)
    restored = Trainer(_config(2, 2))
    restored.load_state_dict(state)
    restored.train()
    assert _equal(state, kept)


def test_the_run_really_uses_every_stream_and_schedule() -> None:
    """The property above would be empty if the run never drew from a stream: here each
    one changes what happens (another env seed, another exploration seed...)."""
    log = _reference(4, 3)
    assert len({r.epsilon for r in log.records}) > 5  # annealed, restarted at the freeze
    assert log.records[5].epsilon > log.records[4].epsilon  # the restart after episode 5
    tests = [r.test_SA for r in log.records if r.test_SA is not None]
    assert len(tests) == 4  # after episodes 3, 6, 9 and 12 (the last)
    assert not np.array_equal(tests[0][0], tests[0][1])  # seeds differ (reset seeds)


def _gru_config() -> TrainConfig:
    """A GRU on ResourceGrid, whose episodes end on different steps: seed 1's first three
    take 4, 20 and 7, so the third's buffers held the second's steps past its end (one
    seed: a population's episodes run until its last copy ends)."""
    config = TrainConfig()
    for key, value in {
        "env.name": "resource_grid",
        "network.kind": "gru",
        "network.hidden": "8,8",
        "run.seeds": "1",
        "run.episodes": 8,
        "run.checkpoint_every": 2,
        "run.test_every": 3,
        "run.tensorboard": False,
        "learner.grad_steps": 1,
        "replay.batch_size": 2,
        "exploration.eps_end": 0.3,
    }.items():
        config.set(key, value)
    return config


@pytest.mark.parametrize("kill", [2, 5])
def test_a_restored_gru_trainer_checkpoints_the_originals_replay(kill: int) -> None:
    """Episode replay keeps whole buffers: a restored trainer's (zeros past the end) and
    the original's (an earlier episode's steps there, had they not been cleared) must
    store the same bytes, or every later checkpoint differs."""
    reference = MemoryLog(Trainer(_gru_config()))
    reference.trainer.train(reference)
    lengths = reference.checkpoints[8]["replay"]["length_SC"]
    assert len(set(lengths.flatten().tolist())) > 1  # episodes of different lengths
    original = Trainer(_gru_config())
    stopped = MemoryLog(original, stop_after=kill)
    with pytest.raises(StopError):
        original.train(stopped)
    restored = Trainer(_gru_config())
    restored.load_state_dict(stopped.state_at_stop)
    rest = MemoryLog(restored)
    restored.train(rest)
    checkpoints = {**stopped.checkpoints, **rest.checkpoints}
    assert checkpoints.keys() == reference.checkpoints.keys()
    for episode, state in checkpoints.items():
        assert _equal(state, reference.checkpoints[episode]), episode
