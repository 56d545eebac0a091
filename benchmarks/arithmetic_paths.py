"""Claims of the form "in every seed", measured under several arithmetic paths.

Switch amplifies the last bit of a floating-point result into another policy, so a claim
measured on one machine's rounding may not hold on another's. Each path below is a
stand-in for another machine, runnable on this one: portable numerics (every machine's
path, ``relnet_marl.numerics``), the machine's own kernels, and MKL's portable branch
with ATen's scalar kernels. Every claim's run is trained under every path, as a fresh
``relnet train`` process with ``run.numerics=native`` and the path's variables in its
environment (so relnet leaves them as they are), and the share of seeds for which the
claim holds is recorded.

The claims: the README's main job (switch2-b, 10 seeds: red 3.8, blue 4.4), the runs of
``tests/marl/test_learning.py`` (taken from that module, so they are the tests' own), and
every "in every seed" claim the README and docs/reproduction.md make of a paper experiment.
An experiment's portable column is read from its committed run in results/paper (a fresh
portable run gives those bytes, tests/cli/test_results.py checks it), unless ``--rerun``.

    python benchmarks/arithmetic_paths.py                 # writes results/numerics/
    python benchmarks/arithmetic_paths.py --claims qmix --paths native
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from relnet_marl import numerics

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.marl.test_learning import CLI_DEFAULTS, RUNS  # noqa: E402 (the tests' own runs)

PATHS = {
    "portable": numerics.PORTABLE_ENV,
    "native": {},
    "mkl_compatible_aten_default": {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "default"},
}
"""Arithmetic paths: the environment each run starts with (native: neither variable)."""

Final = dict[str, dict]


def _each(values: dict[str, float]) -> Callable[[Final], list[bool]]:
    """Per seed: every named agent's final greedy reward is exactly its value."""

    def holds(final: Final) -> list[bool]:
        seeds = zip(*(final[a]["per_seed"] for a in values), strict=True)
        targets = list(values.values())
        return [all(abs(v - t) < 1e-6 for v, t in zip(s, targets, strict=True)) for s in seeds]

    return holds


def _collective_at_least(floor: float) -> Callable[[Final], list[bool]]:
    def holds(final: Final) -> list[bool]:
        seeds = zip(*(f["per_seed"] for f in final.values()), strict=True)
        return [None not in s and sum(s) >= floor - 1e-6 for s in seeds]

    return holds


def _order(*agents: str) -> Callable[[Final], list[bool]]:
    """Per seed: every agent crosses, in the given order (an earlier arrival earns more)."""

    def holds(final: Final) -> list[bool]:
        seeds = zip(*(final[a]["per_seed"] for a in agents), strict=True)
        return [all(v > 0 for v in s) and list(s) == sorted(s, reverse=True) for s in seeds]

    return holds


def _all_cross(final: Final) -> list[bool]:
    """Per seed: every agent crosses (an agent left behind ends the episode below zero)."""
    seeds = zip(*(f["per_seed"] for f in final.values()), strict=True)
    return [all(v is not None and v > 0 for v in s) for s in seeds]


def _settings_argv(settings: dict) -> list[str]:
    return [a for key, value in settings.items() for a in ("--set", f"{key}={value}")]


CLAIMS = {
    "main_job": (
        ["--experiment", "switch2-b", "--seeds", "10"],
        _each({"red": 3.8, "blue": 4.4}),
        "README's main job: red 3.8, blue 4.4",
    ),
    "switch_b_cli": (
        CLI_DEFAULTS,
        _each({"red": 3.8, "blue": 4.4}),
        "Switch (b): red 3.8, blue 4.4",
    ),
    "switch_c": (
        _settings_argv(RUNS["switch", "c"]),
        _each({"red": 4.4, "blue": 3.9}),
        "Switch (c): red 4.4, blue 3.9",
    ),
    "qmix": (
        _settings_argv(RUNS["switch", "qmix"]),
        _collective_at_least(8.2),
        "qmix_bounded on Switch: collective >= 8.2",
    ),
    "rc_b": (_settings_argv(RUNS["rc", "b"]), _each({"red": -4.0, "blue": 7.0}), "RC (b): -4 / 7"),
    "rc_c": (_settings_argv(RUNS["rc", "c"]), _each({"red": 9.0, "blue": -2.0}), "RC (c): 9 / -2"),
}

EXPERIMENT_CLAIMS = {
    "switch2-c": (_each({"red": 4.4, "blue": 3.9}), "switch2-c: red 4.4, blue 3.9"),
    "rc-b": (_each({"red": -4.0, "blue": 7.0}), "rc-b: -4 / 7"),
    "rc-c": (_each({"red": 9.0, "blue": -2.0}), "rc-c: 9 / -2"),
    "rc_bc-b": (_each({"red": 5.0, "blue": 8.0}), "rc_bc-b: red 5, blue 8"),
    "switch3-vdn": (_collective_at_least(12.4), "switch3-vdn: the collective optimum 12.4"),
    "switch3-g": (_order("green", "blue", "red"), "switch3-g: the order green, blue, red"),
    "switch4-vdn": (_all_cross, "switch4-vdn: every agent crosses"),
    "switch4-i": (_each({"yellow": 4.4}), "switch4-i: yellow 4.4"),
    "rc_rm-b": (_each({"red": -4.0, "blue": 7.0}), "rc_rm-b: -4 / 7"),
    "rc_rm-c": (_each({"red": 7.0, "blue": -4.0}), "rc_rm-c: 7 / -4"),
    "drc_rm-vdn": (_each({"red": 6.0, "blue": 6.0}), "drc_rm-vdn: 6 / 6"),
}
"""Experiments whose text claims an outcome in every seed: its check and its wording."""

CLAIMS.update(
    {
        name: (["--experiment", name, "--seeds", "10"], holds, text)
        for name, (holds, text) in EXPERIMENT_CLAIMS.items()
    }
)

COMMITTED = ROOT / "results" / "paper" / "runs"


def committed(claim: str, path: str) -> Final | None:
    """The committed run's final rewards, when it is this claim's run under this path."""
    summary = COMMITTED / claim / "summary.json"
    if claim not in EXPERIMENT_CLAIMS or path != "portable" or not summary.exists():
        return None
    record = json.loads(summary.read_text())
    return record["final"] if record["numerics"]["mode"] == "portable" else None


def train(claim: str, path: str, runs: Path | None = None) -> tuple[Final, float]:
    """One claim's run under one path, in a fresh process; its final rewards and wall time.

    With ``runs``, the run lives in ``runs/<claim>/<path>``: a finished one is read back,
    a stopped one resumed from its last checkpoint (a cell takes up to two hours of a
    core, longer than a session may last); its wall time is then this process's share."""
    argv, _, _ = CLAIMS[claim]
    env = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENV}
    env.update(PATHS[path])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) if runs is None else runs / claim / path
        command = [sys.executable, "-m", "relnet_marl.cli", "train", *argv]
        command += ["--set", "run.numerics=native", "--workers", "1", "--no-progress"]
        command += ["--out", str(out)]
        start = time.perf_counter()
        if not (out / "summary.json").exists():
            resume = ["--resume"] if (out / "config.json").exists() else []
            subprocess.run([*command, *resume], env=env, check=True, capture_output=True)
        wall = time.perf_counter() - start
        summary = json.loads((out / "summary.json").read_text())
    return summary["final"], wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--claims", nargs="*", default=list(CLAIMS), choices=list(CLAIMS))
    parser.add_argument("--paths", nargs="*", default=list(PATHS), choices=list(PATHS))
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", default=str(ROOT / "results" / "numerics"))
    parser.add_argument(
        "--runs", type=Path, help="keep the run directories here, resuming stopped ones"
    )
    parser.add_argument(
        "--rerun", action="store_true", help="train portable runs the results commit as well"
    )
    parser.add_argument(
        "--merge", nargs="*", default=[], help="paths.json files of other runs to merge in"
    )
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path_json = out / "paths.json"
    record = json.loads(path_json.read_text()) if path_json.exists() else {}
    record.setdefault("paths", PATHS)
    runs = record.setdefault("runs", {})
    for other in args.merge:
        for claim, by_path in json.loads(Path(other).read_text())["runs"].items():
            runs.setdefault(claim, {}).update(by_path)

    def measure(claim: str, path: str, final: Final, wall: float | None) -> None:
        holds = CLAIMS[claim][1](final)
        runs.setdefault(claim, {})[path] = {
            "holds_per_seed": holds,
            "per_seed": {a: v["per_seed"] for a, v in final.items()},
            "wall_s": "committed" if wall is None else round(wall, 1),
        }
        print(f"{claim:14} {path:30} {sum(holds)}/{len(holds)}", file=sys.stderr)
        path_json.write_text(json.dumps(record, indent=1) + "\n")

    todo = []
    for claim, path in ((c, p) for c in args.claims for p in args.paths):
        final = None if args.rerun else committed(claim, path)
        if final is None:
            todo.append((claim, path))
        else:
            measure(claim, path, final, None)
    with ThreadPoolExecutor(args.jobs) as pool:  # each job is its own process
        jobs = {pool.submit(train, *cp, args.runs): cp for cp in todo}
        for done in as_completed(jobs):  # recorded as each ends: a stopped sweep keeps them
            measure(*jobs[done], *done.result())
    path_json.write_text(json.dumps(record, indent=1) + "\n")
    lines = ["| claim | " + " | ".join(PATHS) + " | all paths |", "|---" * (len(PATHS) + 2) + "|"]
    for claim, (_, _, text) in CLAIMS.items():
        measured = runs.get(claim, {})
        cells = []
        for path in PATHS:
            holds = measured.get(path, {}).get("holds_per_seed")
            cells.append("" if holds is None else f"{sum(holds)}/{len(holds)}")
        every = [h for m in measured.values() for h in m["holds_per_seed"]]
        cells.append(f"{sum(every)} of {len(every)} seed-paths" if every else "")
        lines.append(f"| {text} | " + " | ".join(cells) + " |")
    (out / "paths.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
