"""Learning outcomes: RA-VDN's graph decides the team behaviour, as the exact solver says;
QMIX (bounded) learns Switch's coordination in some seeds.

"In every seed" is asserted only for outcomes that held in every seed under each of the
three arithmetic paths measured (portable, an AMD EPYC's native kernels, MKL COMPATIBLE
with ATen's scalar kernels: ``benchmarks/arithmetic_paths.py``, which trains these very
runs, and docs/reproduction.md#claims-under-other-arithmetic); the suite itself computes
in portable numerics (conftest).

These train real populations, so they are the slowest tests of the trainer. The five
runs (two worlds x two graphs, and QMIX on Switch) are independent processes, two at a
time: one per core.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from relnet_envs.solver import solve
from relnet_marl.cli import main
from relnet_marl.config import TrainConfig
from relnet_marl.envs import make_core, resolve_config
from relnet_marl.graphs import resolve_graph
from relnet_marl.trainer import Trainer
from tests import EVERY_CORE

pytestmark = pytest.mark.slow  # minutes: real populations to convergence

RC = {"env.name": "resource_grid", "env.kwargs.scenario": "rc", "run.seeds": "0,1,2,3,4"}
RC_EPISODES = 1200
# Switch's registry entry trains with every agent seeing all positions (ma-gym's v1) and
# target copies every 20 episodes: with own-position observations and the paper's
# 200-episode copies, red's waiting for blue is learnt far more slowly than a test can afford.
SWITCH = {"run.seeds": "0,1,2,3"}
SWITCH_EPISODES = 3000
# Graph (c): red first is settled by ~2700 episodes, blue's exact timing behind it (3.9,
# stepping into the cell red leaves; 3.8 is one step late) only by ~3500 (seeds 0-3).
SWITCH_C_EPISODES = 6000

# What a new user types, with nothing else: the env's defaults must be settings that work.
CLI_DEFAULTS = ["--env", "switch", "--n-agents", "2", "--graph", "b", "--seeds", "3"]

RUNS = {  # the long ones first, so both cores stay busy
    ("switch", "c"): {**SWITCH, "run.episodes": SWITCH_C_EPISODES, "reward.graph": "c"},
    ("switch", "b"): {"reward.graph": "b"},  # trained by CLI_DEFAULTS
    ("switch", "qmix"): {**SWITCH, "run.episodes": SWITCH_EPISODES, "mixer.name": "qmix_bounded"},
    ("rc", "b"): {**RC, "run.episodes": RC_EPISODES, "reward.graph": "b"},
    ("rc", "c"): {**RC, "run.episodes": RC_EPISODES, "reward.graph": "c"},
}


def _config(settings: dict) -> TrainConfig:
    config = TrainConfig()
    for key, value in settings.items():
        config.set(key, value)
    return config


def _train(settings: dict) -> dict:
    return Trainer(_config(settings)).train()


def _train_cli(argv: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        assert main(["train", *argv, "--no-progress", "--out", tmp]) == 0
        return json.loads((Path(tmp) / "summary.json").read_text())


def _optimum(settings: dict) -> dict[str, float]:
    config = resolve_config(_config(settings))
    core = make_core(config.env)
    weights = resolve_graph(config.reward.graph).for_agents(core.agents).weights()
    (outcome,) = solve(core, weights, gamma=config.learner.gamma).outcomes
    return outcome


@pytest.fixture(scope="module")
def finals() -> dict[tuple[str, str], dict]:
    """The final greedy rewards of every run: ``{(world, graph): summary["final"]}``."""
    pool = ProcessPoolExecutor(
        max_workers=2,
        mp_context=multiprocessing.get_context("spawn"),
        # these runs are the suite's longest: over both cores, not only this test's own
        initializer=os.sched_setaffinity if EVERY_CORE else None,
        initargs=(0, EVERY_CORE) if EVERY_CORE else (),
    )
    with pool:
        futures = {
            key: pool.submit(_train_cli, CLI_DEFAULTS)
            if key == ("switch", "b")
            else pool.submit(_train, settings)
            for key, settings in RUNS.items()
        }
        return {key: future.result()["final"] for key, future in futures.items()}


@pytest.mark.parametrize(
    ("graph", "expected"),
    [("b", {"red": -4.0, "blue": 7.0}), ("c", {"red": 9.0, "blue": -2.0})],
)
def test_ravdn_on_rc_the_graph_decides_who_consumes(finals, graph: str, expected: dict) -> None:
    """Graph (b): red cares about blue and leaves the resource to it; (c): red consumes."""
    assert _optimum(RUNS["rc", graph]) == expected  # the paper's Table I entries
    final = finals["rc", graph]
    for agent, value in expected.items():
        assert final[agent]["per_seed"] == [value] * 5, final
        assert final[agent]["ci95"] == 0.0


@pytest.mark.parametrize(
    ("graph", "first", "expected"),
    [("b", "blue", {"red": 3.8, "blue": 4.4}), ("c", "red", {"red": 4.4, "blue": 3.9})],
)
def test_ravdn_on_switch_the_graph_decides_who_crosses_first(
    finals, graph: str, first: str, expected: dict
) -> None:
    """Graph (b) makes blue cross first, (c) red, in every seed, as the solver's optimum says;
    (b) trained from the CLI with nothing but the env, the graph and three seeds.

    The agent that crosses first gets 4.4 (6 steps, then the goal); the other one exactly
    the optimum's return: (b) red 3.8, (c) blue 3.9, which needs blue to step into each
    cell in the step red leaves it (red is resolved first).
    """
    assert _optimum(RUNS["switch", graph]) == expected
    final = finals["switch", graph]
    n = len(final[first]["per_seed"])
    assert n == (3 if graph == "b" else 4)
    assert final[first]["per_seed"] == pytest.approx([4.4] * n), final
    for agent, value in expected.items():
        assert final[agent]["per_seed"] == pytest.approx([value] * n), final


def test_qmix_bounded_on_switch_reaches_the_collective_optimum(finals) -> None:
    """The team's return (red's plus blue's) is the optimum's 8.2 or more in some seeds.

    The optimum is 8.2 (blue first: 3.8 + 4.4) or 8.3 (red first: 4.4 + 3.9); a deadlock
    is -5 each. Reference ``qmix`` deadlocks here within this budget (measured collective
    -0.6, -0.7, -10, -10 for seeds 0-3 on an Intel Xeon). ``qmix_bounded`` (mixing slope
    below 1, see its docstring) reaches the optimum in 4 of these 4 seeds in portable
    numerics (what this test computes), but in 3 of 4 on an AMD EPYC's native kernels and
    1 of 4 with MKL's COMPATIBLE branch and ATen's scalar kernels
    (docs/reproduction.md#claims-under-other-arithmetic): "every seed" hangs on the
    rounding, so the test asserts the share that held on every path measured.
    """
    final = finals["switch", "qmix"]
    collective = [
        r + b for r, b in zip(final["red"]["per_seed"], final["blue"]["per_seed"], strict=True)
    ]
    assert len(collective) == 4
    assert sum(c >= 8.2 - 1e-6 for c in collective) >= 1, final
