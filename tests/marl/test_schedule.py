"""Schedules happen on the exact episode the docs name, not one early or late: each is
checked right before and right after the episode it is due on.

- target copies: after every ``learner.target_every``-th episode (``Trainer.train_episode``);
- freezing ``agent@E``: the agent still learns on episode E and never after it;
- greedy tests: every ``run.test_every`` episodes and after the last;
- checkpoints: every ``run.checkpoint_every`` episodes and after the last;
- epsilon: linear from ``eps_start`` over ``anneal_fraction`` of the budget, then ``eps_end``.
"""

from __future__ import annotations

import csv
import itertools
import re
from pathlib import Path

import pytest
import torch

from relnet_marl.config import TrainConfig
from relnet_marl.run.logger import RunLogger
from relnet_marl.run.session import new_run
from relnet_marl.schedule import parse_freeze
from relnet_marl.trainer import Trainer


def _config(**settings: object) -> TrainConfig:
    config = TrainConfig()
    base = {
        "run.seeds": "0,1",
        "run.episodes": 10,
        "network.hidden": "16",
        "run.tensorboard": False,
    }
    for key, value in {**base, **settings}.items():
        config.set(key, value)
    return config


def _online_and_target(trainer: Trainer) -> tuple[torch.Tensor, torch.Tensor]:
    learner = trainer.learner
    return learner.net.flat_P.detach().clone(), learner.target_net.flat_P.detach().clone()


@pytest.mark.parametrize("every", [1, 3, 4])
def test_target_networks_are_copied_after_every_nth_episode_exactly(every: int) -> None:
    trainer = Trainer(_config(**{"learner.target_every": every}))
    held = _online_and_target(trainer)[1]  # the initial target, until the first copy
    for episode in range(1, 10):
        trainer.train_episode()
        online, target = _online_and_target(trainer)
        if episode % every == 0:
            assert torch.equal(target, online), f"no copy after episode {episode}"
            held = online
        else:  # the online network moved on; the target holds the last copy
            assert not torch.equal(target, online), f"a copy after episode {episode}"
            assert torch.equal(target, held), f"episode {episode}"


def _agent_weights(trainer: Trainer, agent: int) -> list[torch.Tensor]:
    return [p[:, agent].detach().clone() for p in trainer.learner.net.parameters()]


def _moved(before: list[torch.Tensor], after: list[torch.Tensor]) -> bool:
    return not all(torch.equal(a, b) for a, b in zip(before, after, strict=True))


@pytest.mark.parametrize("at", [0, 1, 4])
def test_a_frozen_agent_learns_on_its_episode_and_never_after(at: int) -> None:
    """``blue@AT``: blue's weights change in each episode up to AT and in none after
    (``blue@0``: never trained); red's go on changing."""
    trainer = Trainer(_config(**{"run.freeze": f"blue@{at}"}))
    red, blue = [_agent_weights(trainer, 0)], [_agent_weights(trainer, 1)]
    for _ in range(at + 3):
        trainer.train_episode()
        red.append(_agent_weights(trainer, 0))
        blue.append(_agent_weights(trainer, 1))
    assert [_moved(a, b) for a, b in itertools.pairwise(blue)] == [True] * at + [False] * 3
    assert trainer.schedule.freezes_after(at + 1) == []
    assert all(_moved(a, b) for a, b in itertools.pairwise(red))


def test_freezes_are_parsed_per_episode_within_the_budget() -> None:
    """Agents frozen after one episode are listed together, in the order given; the
    freeze episode is in [0, episodes): 0 freezes before training, ``episodes`` never
    comes."""
    agents = ["red", "blue", "green"]
    assert parse_freeze(["green@3", "red@3", "blue@0"], agents, 10) == {3: [2, 0], 0: [1]}
    assert parse_freeze(["blue@9"], agents, 10) == {9: [1]}
    assert parse_freeze(["team@2@5"], ["team@1", "team@2"], 10) == {5: [1]}
    with pytest.raises(ValueError, match=re.escape("freeze 'blue@10': episode must be in [0, 10)")):
        parse_freeze(["blue@10"], agents, 10)
    for bad in ("blue", "blue@x", "purple@1", "blue@-1"):
        with pytest.raises(
            ValueError, match=re.escape(f"bad freeze {bad!r}: expected AGENT@EPISODE")
        ):
            parse_freeze([bad], agents, 10)


def test_greedy_tests_on_every_nth_episode_and_the_last(tmp_path: Path) -> None:
    new_run(Trainer(_config(**{"run.test_every": 4, "learner.grad_steps": 0})), tmp_path).train()
    rows = list(csv.DictReader((tmp_path / "metrics_seed0.csv").open()))
    assert [int(r["episode"]) for r in rows if r["test_red"]] == [4, 8, 10]


@pytest.mark.parametrize(
    ("every", "expected"), [(4, [4, 8, 10]), (5, [5, 10]), (1, list(range(1, 11)))]
)
def test_checkpoints_on_every_nth_episode_and_the_last(
    tmp_path: Path, monkeypatch, every: int, expected: list[int]
) -> None:
    saved: list[int] = []
    checkpoint = RunLogger.checkpoint

    def recording(self: RunLogger, state: dict) -> None:
        saved.append(state["episode"])
        checkpoint(self, state)

    monkeypatch.setattr(RunLogger, "checkpoint", recording)
    config = _config(**{"run.checkpoint_every": every, "learner.grad_steps": 0})
    new_run(Trainer(config), tmp_path).train()
    assert saved == expected


def test_epsilon_reaches_its_floor_on_the_last_annealing_episode() -> None:
    """anneal_fraction 0.4 of 10 episodes: 1.0 at episode 0, linear, 0.05 from episode 4 on."""
    trainer = Trainer(_config(**{"exploration.anneal_fraction": 0.4}))
    eps = [trainer.schedule.epsilon(e) for e in range(10)]
    assert eps[:5] == pytest.approx([1.0, 0.7625, 0.525, 0.2875, 0.05])
    assert eps[4:] == pytest.approx([0.05] * 6, abs=1e-15)  # then it stays


@pytest.mark.parametrize("fraction", [0.01, 0.09])
def test_an_anneal_shorter_than_one_episode_takes_one(fraction: float) -> None:
    """Epsilon falls over at least one episode: ``eps_start`` for the first, then the floor."""
    trainer = Trainer(_config(**{"exploration.anneal_fraction": fraction}))
    assert [trainer.schedule.epsilon(e) for e in range(3)] == pytest.approx([1.0, 0.05, 0.05])


def test_epsilon_anneals_again_from_each_freeze_with_restart_at_freeze() -> None:
    """``restart_at_freeze``: the annealing starts over after the freeze's episode (before
    it, as without a freeze)."""
    trainer = Trainer(
        _config(
            **{
                "exploration.anneal_fraction": 0.4,
                "exploration.restart_at_freeze": True,
                "run.freeze": "blue@4",
            }
        )
    )
    eps = [trainer.schedule.epsilon(e) for e in range(10)]
    ramp = [1.0, 0.7625, 0.525, 0.2875]
    assert eps == pytest.approx([*ramp, *ramp, 0.05, 0.05])


def test_epsilon_anneals_again_from_the_latest_of_several_freezes() -> None:
    """Freezes after episodes 2 and 5: the ramp starts over after each, the second from
    episode 5, not from the first freeze."""
    config = _config(
        **{
            "exploration.anneal_fraction": 0.4,
            "exploration.restart_at_freeze": True,
            "run.freeze": "blue@2,red@5",
        }
    )
    schedule = Trainer(config).schedule
    eps = [schedule.epsilon(e) for e in range(10)]
    ramp = [1.0, 0.7625, 0.525, 0.2875]
    assert eps == pytest.approx([*ramp[:2], *ramp[:3], *ramp, 0.05])
