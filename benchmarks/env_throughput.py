"""Environment throughput: steps per second with random actions.

Measures the PettingZoo ParallelEnvs (Switch with 2 and 4 agents, every
ResourceGrid scenario) one joint step at a time, the vectorised cores at
batch 1, 64 and 1024 (env-steps/s = copies x steps per second), and the trainer's
adapter (``relnet_marl.adapter.ParallelVecEnv``, 10 copies in lock step) against
stepping the same 10 env copies directly, on Switch, RC and (if installed) MPE. With
``--ma-gym-python PY`` (an interpreter of a separate virtualenv holding ma-gym
and gym), ma-gym's own Switch4 is measured the same way for comparison.

    python benchmarks/env_throughput.py            # a table
    python benchmarks/env_throughput.py --json     # machine-readable
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import time

import numpy as np

from relnet_envs import make_core, resource_grid_v0, switch_v0
from relnet_envs.resource_grid.scenarios import SCENARIOS


def parallel_env_rate(env, seconds: float) -> float:
    """Joint steps per second of a ParallelEnv under uniformly random actions."""
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 5, size=(4096, len(env.possible_agents))).tolist()
    names = env.possible_agents
    env.reset(seed=0)
    steps, k = 0, 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(1000):
            row = actions[k % 4096]
            k += 1
            if not env.agents:
                env.reset()
            env.step({a: row[names.index(a)] for a in env.agents})
        steps += 1000
    return steps / (time.perf_counter() - start)


def core_rate(core, batch: int, seconds: float) -> float:
    """Env-steps per second of a vectorised core (all copies reset at the time limit)."""
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 5, size=(64, batch, core.n_agents))
    state = core.reset(batch)
    steps, k = 0, 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(50):
            state, _ = core.step(state, actions[k % 64])
            k += 1
            if k % core.max_steps == 0:
                state = core.reset(batch)
        steps += 50 * batch
    return steps / (time.perf_counter() - start)


def direct_rate(make, copies: int, seconds: float) -> float:
    """Env-steps per second of ``copies`` ParallelEnvs stepped one after another by hand."""
    envs = [make() for _ in range(copies)]
    rng = np.random.default_rng(0)
    for i, env in enumerate(envs):
        env.reset(seed=i)
    spaces = {a: envs[0].action_space(a).n for a in envs[0].possible_agents}
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for i, env in enumerate(envs):
            if not env.agents:
                env.reset(seed=i)
            env.step({a: int(rng.integers(spaces[a])) for a in env.agents})
        steps += copies
    return steps / (time.perf_counter() - start)


def adapter_rate(make, copies: int, seconds: float) -> float:
    """Env-steps per second of the same copies through the trainer's adapter."""
    from relnet_marl.adapter import ParallelVecEnv

    vec = ParallelVecEnv(make, copies)
    rng = np.random.default_rng(0)
    step, live = vec.reset(list(range(copies)))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        if not live.any():
            step, live = vec.reset(list(range(copies)))
        u = np.where(step.mask_SAK, rng.random(step.mask_SAK.shape), -1.0)
        step, _, terminated, truncated = vec.step(u.argmax(2))
        steps += int(live.any(axis=1).sum())
        live &= ~terminated & ~truncated
    return steps / (time.perf_counter() - start)


def adapter_envs() -> list[tuple[str, object]]:
    envs = [
        ("switch n_agents=2", lambda: switch_v0.parallel_env(n_agents=2)),
        ("resource_grid rc", lambda: resource_grid_v0.parallel_env(scenario="rc")),
    ]
    try:
        from mpe2 import simple_spread_v4
    except ImportError:
        return envs
    return [*envs, ("mpe2 simple_spread_v4", simple_spread_v4.parallel_env)]


# ma-gym pins gym<=0.20, which no longer installs beside gymnasium: it is measured in its own
# interpreter. Its package __init__ breaks on newer gym, so the Switch module is loaded directly.
_MA_GYM_SNIPPET = """
import os, site, sys, time, types
import numpy as np
root = next(os.path.join(p, "ma_gym") for p in site.getsitepackages()
            if os.path.isdir(os.path.join(p, "ma_gym")))
pkg = types.ModuleType("ma_gym"); pkg.__path__ = [root]; sys.modules["ma_gym"] = pkg
from ma_gym.envs.switch.switch_one_corridor import Switch
env = Switch(n_agents=4); env.reset()
actions = np.random.default_rng(0).integers(0, 5, size=(4096, 4)).tolist()
steps, start = 0, time.perf_counter()
while time.perf_counter() - start < SECONDS:
    for _ in range(1000):
        _, _, dones, _ = env.step(actions[steps % 4096]); steps += 1
        if all(dones): env.reset()
print(steps / (time.perf_counter() - start))
"""


def ma_gym_rate(python: str, seconds: float) -> float:
    """Joint steps per second of ma-gym's own Switch4, run by another interpreter."""
    code = _MA_GYM_SNIPPET.replace("SECONDS", repr(seconds))
    out = subprocess.run([python, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--ma-gym-python", help="python of a virtualenv with ma-gym installed")
    args = parser.parse_args()
    rows = []
    for n in (2, 4):
        rate = parallel_env_rate(switch_v0.parallel_env(n_agents=n), args.seconds)
        rows.append(
            {"env": f"switch n_agents={n}", "kind": "ParallelEnv", "batch": 1, "steps_per_s": rate}
        )
    for name in SCENARIOS:
        rate = parallel_env_rate(resource_grid_v0.parallel_env(scenario=name), args.seconds)
        rows.append(
            {"env": f"resource_grid {name}", "kind": "ParallelEnv", "batch": 1, "steps_per_s": rate}
        )
    cores = [("switch n_agents=2", make_core("switch", n_agents=2))]
    cores.append(("switch n_agents=4", make_core("switch", n_agents=4)))
    cores += [(f"resource_grid {s}", make_core("resource_grid", scenario=s)) for s in SCENARIOS]
    for label, core in cores:
        for batch in (1, 64, 1024):
            rate = core_rate(core, batch, args.seconds)
            rows.append({"env": label, "kind": "vector core", "batch": batch, "steps_per_s": rate})
    for label, make in adapter_envs():
        for kind, rate_of in (("10 envs", direct_rate), ("adapter", adapter_rate)):
            rate = rate_of(make, 10, args.seconds)
            rows.append({"env": label, "kind": kind, "batch": 10, "steps_per_s": rate})
    if args.ma_gym_python:
        reference = ma_gym_rate(args.ma_gym_python, args.seconds)
        rows.append(
            {"env": "ma-gym Switch4-v0", "kind": "gym env", "batch": 1, "steps_per_s": reference}
        )
    machine = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "numpy": np.__version__,
    }
    if args.json:
        print(json.dumps({"machine": machine, "results": rows}, indent=2))
        return
    print(f"{'env':<24} {'kind':<12} {'batch':>6} {'steps/s':>12}")
    for r in rows:
        print(f"{r['env']:<24} {r['kind']:<12} {r['batch']:>6} {r['steps_per_s']:>12,.0f}")


if __name__ == "__main__":
    main()
