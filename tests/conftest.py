"""Shared fixtures: every env variant the API tests run over.

Every test computes in portable numerics (``relnet_marl.numerics``), set here before torch
computes anything, in this process and in every process it starts: the suite's numbers are
the same on every x86-64 machine with AVX2, whatever its vendor or the caller's
``MKL_CBWR`` / ``ATEN_CPU_CAPABILITY``.
"""

from __future__ import annotations

import argparse
import itertools
import os

import pytest

from relnet_marl import numerics

numerics.request("portable")

from relnet_envs.resource_grid.scenarios import SCENARIOS  # noqa: E402 (after the numerics)
from tests import EVERY_CORE  # noqa: E402

LONGEST_FIRST = (
    # by their seconds in the whole suite, slow tier included (--durations, 2026-12-23, 20
    # minutes on 2 cores); the fast tier's own in brackets (350 s in all). Handed out in
    # this order, the measured seconds sum to the same on both cores, in either tier; in
    # the fast tier's order the whole suite took 20.0 minutes, in this one 16.5 (both measured)
    "tests/marl/test_learning.py",  # 712, slow tier only; two processes of its own
    "tests/cli/test_results.py",  # 279
    "tests/test_standard_benchmarks.py",  # 255, slow tier only
    "tests/marl/test_numerics.py",  # 214 (23)
    "tests/marl/test_design.py",  # 132 (28)
    "tests/marl/test_workers.py",  # 85 (21)
    "tests/marl/test_reliability.py",  # 56 (36)
    "tests/marl/test_ray_backend.py",  # 49 (47)
    "tests/cli/test_reproduce.py",  # 44 (23)
    "tests/cli/test_examples.py",  # 42 (6)
    "tests/marl/test_seed_graphs.py",  # 21 (19)
    "tests/marl/test_adapter.py",  # 19 (14)
    "tests/cli/test_cli.py",  # 18 (19)
    "tests/marl/test_trainer.py",  # 14 (13)
    "tests/marl/test_third_party.py",  # 14 (12)
    "tests/envs/test_solver.py",  # 12 (12)
    "tests/cli/test_sweep.py",  # 10 (10)
    "tests/marl/test_n_step.py",  # 10 (10)
    "tests/envs/test_vector_core.py",  # 9 (12)
    "tests/cli/test_report.py",  # 5 (7)
    "tests/envs/test_gymma.py",  # 5 (7)
    "tests/marl/test_merge.py",  # 5 (5)
    "tests/envs/test_properties.py",  # 4 (6)
)
"""Modules longest first (longest processing time first: the two cores end together)."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The longest modules first. ``--dist loadscope`` hands each module to one worker,
    in collection order (see ``pytest_configure``): a long module handed out last runs
    alone at the end while the other core idles, as test_learning's 17 minutes did."""
    rank = {path: k for k, path in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist, each test process owns one core (its CPU affinity), and so do
    the processes its tests start. xdist already runs one test per core; a test's
    ``relnet train`` would otherwise split its seeds over every core by default
    (``workers.available_cores``), putting several busy processes on each core. Tests that
    split on purpose say ``--workers N``; their processes then share their test's core."""
    if hasattr(config.option, "loadscopereorder"):
        # xdist would hand out the modules with the most tests first, whatever their
        # length: keep the order above instead
        config.option.loadscopereorder = False
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
    if not worker.startswith("gw") or not hasattr(os, "sched_setaffinity"):
        return
    if count <= len(EVERY_CORE):  # more test processes than cores: the OS shares them
        os.sched_setaffinity(0, {EVERY_CORE[int(worker[2:]) % len(EVERY_CORE)]})


SWITCH_VARIANTS = [
    {"n_agents": n, "full_observable": full, "clock": clock}
    for n, full, clock in itertools.product((2, 3, 4), (False, True), (False, True))
]
GRID_VARIANTS = [{"scenario": name} for name in SCENARIOS] + [
    {"scenario": "rc", "clock": True},
    {"layout": ["R.g.", "#..*", "B.b.", "Y..y", "..G*"], "battery": {"green": 3}},
]


def variant_id(kwargs: dict) -> str:
    return "-".join(f"{k}={v}" for k, v in kwargs.items() if k != "layout") or "custom"


def built_or_one_line_error(build, error: type[Exception] = ValueError):
    """``build()``'s result, or None after checking its ``error`` is one non-empty line.

    For fuzzing parsers: any input either builds or is refused with a readable message.
    """
    try:
        return build()
    except error as exc:
        message = str(exc)
    assert message
    assert "\n" not in message
    return None


def interrupted_then_resumed(argv: list[str], kill_after: int, monkeypatch, capsys) -> str:
    """``relnet train ARGV`` interrupted right after logging episode ``kill_after``, then
    the same command with ``--resume``; returns what the resumed run printed on stderr."""
    from relnet_marl.cli import main
    from relnet_marl.run.logger import RunLogger

    log = RunLogger.episode

    def log_then_die(self, record):
        log(self, record)
        if record.episode == kill_after:
            raise KeyboardInterrupt

    monkeypatch.setattr(RunLogger, "episode", log_then_die)
    assert main(argv) == 130
    monkeypatch.setattr(RunLogger, "episode", log)
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 0
    return capsys.readouterr().err


def cli_parsers() -> dict[str, argparse.ArgumentParser]:
    """The ``relnet`` parser and each subcommand's, by the command that opens it
    (``"relnet"``, ``"relnet train"``, ``"relnet graphs show"``)."""
    from relnet_marl.cli import _build_parser

    found = {"relnet": _build_parser()}
    pending = list(found.items())
    while pending:
        name, parser = pending.pop()
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    found[f"{name} {sub_name}"] = sub
                    pending.append((f"{name} {sub_name}", sub))
    return found
