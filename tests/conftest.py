"""Shared fixtures: every env variant the API tests run over."""

from __future__ import annotations

import itertools

from relnet_envs.resource_grid.scenarios import SCENARIOS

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
