"""The paper's experiments (Tables I and II) as presets, with the paper's numbers beside them.

Each id names one setting: a world, a relational graph, a mixer, an episode budget
and a freeze schedule. ``x-vdn`` is VDN (graph a, d or h: self-loops only); the
letter is the graph preset (``relnet graphs show b``). The paper's budgets are used
where it names them (RC-RM 25000, DRC-RM 40000, RC-BC 10000, frozen 1000 + 9000);
elsewhere the trainer's default budget for that world, except switch3-g (20000: red,
which must cross last on a weight of 0.2, first crossed between episodes 3950 and 9100
and was across in 9 seeds of 10 at episode 10,000, in all 10 at 20,000).

Switch experiments deviate from the paper's stated settings in measured ways
(``switch_settings``): agents observe every agent's position (ma-gym's v1), and
targets are copied every 20 episodes. With own-position observations and a copy
every 200 episodes, RA-VDN (b) on Switch-2 learnt nothing in 1800 episodes; with
these two changes every seed reached the optimum by episode 2700. With 3 and 4
agents, epsilon also reaches its floor after the first 400 episodes (instead of 30%
of the budget) and the learning rate is 5e-4 (instead of 1e-3). A random move of any
one agent blocks the bridge for all, so little is learnt while epsilon is high; and
the two together decide which crossing order a seed settles into: on switch3-e the
four seeds of ten that held the wrong order with 1e-3 and a 1000-episode anneal all
found the optimum with both changes, one with either change alone. The frozen
experiment anneals over the first 500 episodes, so that the agent frozen at episode
1000 has been trained greedily before it is frozen; from then on the frozen agent
acts greedily and the others anneal again from epsilon 1 (blue, which must follow
yellow, did so in 5 seeds of 10 this way, in 1 when training simply went on).

The RC-BC experiments (VDN and (b)) also learn at rate 5e-4: with 1e-3 the greedy
policy kept switching away from the optimum late in training (over the last 60 greedy
tests of each seed, at the optimum in 512 of 600 with (b), 450 with VDN; with 5e-4 in
538 and 529), and a seed's final test could catch it off the optimum. The other grid
scenarios keep the paper's settings; they reach their optima with them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from relnet_marl.config import TrainConfig
from relnet_marl.envs import GRID_EPISODES, SWITCH_EPISODES


@dataclass(frozen=True)
class Experiment:
    id: str
    table: str
    """``I`` (grid world) or ``II`` (Switch)."""
    env: str
    graph: str
    episodes: int
    n_agents: int = 2
    scenario: str | None = None
    mixer: str = "vdn"
    freeze: tuple[str, ...] = ()
    paper: dict[str, tuple[float, float]] = field(default_factory=dict)
    """The paper's (mean, 95% CI half-width) per agent."""
    settings: dict[str, Any] = field(default_factory=dict)
    """Config keys (``section.name``) that differ from the trainer's defaults."""

    @property
    def is_vdn(self) -> bool:
        """Self-loops only: success is judged on the collective reward."""
        return self.id.endswith("-vdn")

    def config(self, seeds: tuple[int, ...]) -> TrainConfig:
        cfg = TrainConfig()
        cfg.env.name = self.env
        cfg.env.n_agents = self.n_agents
        cfg.env.scenario = self.scenario
        cfg.reward.graph = self.graph
        cfg.mixer.name = self.mixer
        cfg.run.episodes = self.episodes
        cfg.run.freeze = self.freeze
        cfg.run.seeds = seeds
        cfg.run.tensorboard = False
        for key, value in self.settings.items():
            cfg.set(key, value)
        return cfg


GRID_SETTINGS: dict[str, dict[str, Any]] = {"rc_bc": {"learner.lr": 5e-4}}
"""Per scenario, the measured deviations from the paper's settings (module docstring)."""


def _grid(id_: str, graph: str, red: tuple[float, float], blue: tuple[float, float]) -> Experiment:
    scenario = id_.split("-")[0]
    return Experiment(
        id=id_,
        table="I",
        env="resource_grid",
        scenario=scenario,
        graph=graph,
        episodes=GRID_EPISODES[scenario],
        paper={"red": red, "blue": blue},
        settings=GRID_SETTINGS.get(scenario, {}),
    )


SWITCH_SETTINGS = {"env.full_observable": True, "learner.target_every": 20}


def switch_settings(n_agents: int, episodes: int, freeze_at: int | None = None) -> dict[str, Any]:
    """The measured Switch settings (see the module docstring) for ``n_agents`` and a
    budget of ``episodes``."""
    if n_agents == 2:
        return SWITCH_SETTINGS
    settings = {**SWITCH_SETTINGS, "learner.lr": 5e-4}
    if freeze_at is None:
        return {**settings, "exploration.anneal_fraction": 400 / episodes}
    return {
        **settings,
        "exploration.anneal_fraction": freeze_at // 2 / episodes,
        "exploration.restart_at_freeze": True,
        "exploration.frozen_greedy": True,
    }


def _switch(
    id_: str,
    graph: str,
    *paper: tuple[float, float],
    freeze_at: int | None = None,
    episodes: int | None = None,
) -> Experiment:
    """A Switch experiment; ``freeze_at``: the last agent (yellow) is frozen then."""
    n = len(paper)
    agents = ("red", "blue", "green", "yellow")[:n]
    episodes = episodes or SWITCH_EPISODES[n]
    return Experiment(
        id=id_,
        table="II",
        env="switch",
        n_agents=n,
        graph=graph,
        episodes=episodes,
        paper=dict(zip(agents, paper, strict=True)),
        settings=switch_settings(n, episodes, freeze_at),
        freeze=() if freeze_at is None else (f"{agents[-1]}@{freeze_at}",),
    )


EXPERIMENTS: dict[str, Experiment] = {
    e.id: e
    for e in (
        _grid("rc-b", "b", (-4.2, 0.4), (7.0, 0.0)),
        _grid("rc-c", "c", (9.0, 0.0), (-2.0, 0.0)),
        _grid("rc_rm-c", "c", (7.0, 0.0), (-3.0, 0.3)),
        _grid("rc_rm-b", "b", (-4.0, 0.0), (7.0, 0.0)),
        _grid("drc_rm-vdn", "a", (-7.4, 11.1), (-11.7, 11.6)),
        _grid("drc_rm-c", "c", (2.4, 6.3), (0.9, 3.1)),
        _grid("rc_bc-vdn", "a", (2.0, 1.0), (0.3, 2.3)),
        _grid("rc_bc-b", "b", (5.0, 0.0), (7.9, 0.2)),
        _switch("switch2-vdn", "a", (4.10, 0.19), (4.15, 0.15)),
        _switch("switch2-b", "b", (3.80, 0.00), (4.40, 0.00)),
        _switch("switch2-c", "c", (4.39, 0.02), (3.86, 0.06)),
        _switch("switch3-vdn", "d", (4.38, 0.04), (3.66, 0.04), (4.35, 0.02)),
        _switch("switch3-e", "e", (4.40, 0.00), (3.70, 0.00), (4.30, 0.00)),
        _switch("switch3-f", "f", (3.75, 0.03), (4.40, 0.00), (3.76, 0.07)),
        _switch("switch3-g", "g", (3.13, 0.03), (3.78, 0.02), (4.40, 0.00), episodes=20_000),
        _switch("switch4-vdn", "h", (3.70, 0.34), (3.78, 0.25), (3.77, 0.36), (3.80, 0.30)),
        _switch("switch4-i", "i", (3.43, 0.29), (3.61, 0.17), (3.54, 0.23), (4.34, 0.09)),
        _switch(
            "switch4-i-frozen",
            "i",
            (3.47, 0.15),
            (4.20, 0.00),
            (3.54, 0.14),
            (4.40, 0.00),
            freeze_at=1000,
        ),
    )
}
