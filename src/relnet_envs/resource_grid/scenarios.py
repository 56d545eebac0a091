"""The paper's four ResourceGrid scenarios as presets (layouts designed to meet Table I).

The paper's figures are lost; these 5 x 5 layouts are chosen so that its
deterministic Table I entries are the exact optima under the rules, which
``tests/test_scenarios.py`` proves with the exact solver.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    layout: tuple[str, ...]
    battery: dict[str, int] = field(default_factory=dict)
    vertical_only: tuple[str, ...] = ()
    max_steps: int = 20


SCENARIOS: dict[str, Scenario] = {
    "rc": Scenario(
        name="rc",
        description="Resource collection: one shared resource, red 2 steps away, blue 4.",
        layout=(
            "....B",
            ".....",
            "R.*..",
            ".....",
            ".....",
        ),
    ),
}
