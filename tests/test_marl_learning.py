"""Learning outcomes: RA-VDN's graph decides the team behaviour, as the exact solver says.

These train real populations (one batched run per graph), so they are the slowest tests
of the trainer; each seed must reach the optimum the graph implies.
"""

from __future__ import annotations

import pytest

from relnet_envs.solver import solve
from relnet_marl.config import TrainConfig
from relnet_marl.graphs import resolve_graph
from relnet_marl.runner import Trainer


def _train(graph: str, **settings: object) -> tuple[Trainer, dict]:
    config = TrainConfig()
    config.set("reward.graph", graph)
    for key, value in settings.items():
        config.set(key, value)
    trainer = Trainer(config)
    return trainer, trainer.train()


def _optimum(trainer: Trainer) -> dict[str, float]:
    weights = resolve_graph(trainer.config.reward.graph).for_agents(trainer.agents).weights()
    (outcome,) = solve(trainer.core, weights, gamma=trainer.config.learner.gamma).outcomes
    return outcome


@pytest.mark.parametrize(
    ("graph", "expected"),
    [("b", {"red": -4.0, "blue": 7.0}), ("c", {"red": 9.0, "blue": -2.0})],
)
def test_ravdn_on_rc_the_graph_decides_who_consumes(graph: str, expected: dict) -> None:
    """Graph (b): red cares about blue and leaves the resource to it; (c): red consumes."""
    trainer, summary = _train(
        graph,
        **{"env.name": "resource_grid", "env.scenario": "rc", "run.seeds": "0,1,2,3,4"},
        **{"run.episodes": 1200},
    )
    assert _optimum(trainer) == expected  # the paper's Table I entries
    for agent, value in expected.items():
        assert summary["final"][agent]["per_seed"] == [value] * 5, summary["final"]
        assert summary["final"][agent]["ci95"] == 0.0
