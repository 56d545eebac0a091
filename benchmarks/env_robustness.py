"""Stress test: a million random steps over every Switch size and scenario, invariants checked.

Seeds are chosen by hypothesis (so a failure is shrunk and reported with its
seed); every step goes through ``relnet_envs.invariants.check_step``.

    python benchmarks/env_robustness.py [--steps 1000000]
"""

from __future__ import annotations

import argparse
import time

from hypothesis import given, settings
from hypothesis import strategies as st

from relnet_envs.invariants import stress


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000, help="total steps to run")
    parser.add_argument("--per-seed", type=int, default=2_000, help="steps per env and seed")
    args = parser.parse_args()
    n_envs = 7  # Switch with 2, 3, 4 agents and the four scenarios
    examples = max(1, -(-args.steps // (args.per_seed * n_envs)))  # at least --steps
    done = []

    @settings(max_examples=examples, deadline=None, database=None)
    @given(seed=st.integers(0, 2**32 - 1))
    def run(seed: int) -> None:
        done.append(stress(seed, steps_per_env=args.per_seed))

    start = time.perf_counter()
    run()
    elapsed = time.perf_counter() - start
    print(f"{sum(done):,} steps over {len(done)} seeds, every invariant held ({elapsed:.0f} s)")


if __name__ == "__main__":
    main()
