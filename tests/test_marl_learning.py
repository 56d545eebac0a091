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


# Switch with every agent seeing all positions (ma-gym's v1) and target copies every 20
# episodes: with own-position observations and the paper's 200-episode copies, red's
# waiting for blue is learnt far more slowly than a test can afford (see the README).
SWITCH_RECIPE = {
    "env.full_observable": True,
    "learner.target_every": 20,
    "run.episodes": 3000,
    "run.seeds": "0,1,2,3",
}


@pytest.mark.parametrize(
    ("graph", "first", "expected"),
    [("b", "blue", {"red": 3.8, "blue": 4.4}), ("c", "red", {"red": 4.4, "blue": 3.9})],
)
def test_ravdn_on_switch_the_graph_decides_who_crosses_first(
    graph: str, first: str, expected: dict
) -> None:
    """Graph (b) makes blue cross first, (c) red, in every seed, as the solver's optimum says.

    The agent that crosses first gets exactly 4.4 (6 steps, then the goal); the other one
    reaches the optimum's return or misses it by at most one step (0.1).
    """
    trainer, summary = _train(graph, **SWITCH_RECIPE)
    assert _optimum(trainer) == expected
    final = summary["final"]
    assert final[first]["per_seed"] == pytest.approx([4.4] * 4), final
    for agent, value in expected.items():
        assert all(value - 0.1 - 1e-6 <= v <= value + 1e-6 for v in final[agent]["per_seed"]), final
