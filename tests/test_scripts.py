"""Every benchmark and script still imports against the package as it is now.

They sit outside ``src`` and no other test runs most of them, so an API they use can be
renamed under them unnoticed (benchmarks/standard.py imported a report function that the
run package had moved away). Loading each as a module (not as ``__main__``) runs its
imports and definitions, not its work.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted([*ROOT.glob("benchmarks/*.py"), *ROOT.glob("scripts/*.py")])


def test_the_scripts_are_found() -> None:
    assert len(SCRIPTS) > 10, SCRIPTS


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_script_imports(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(path.parent))
    spec = importlib.util.spec_from_file_location(f"_script_{path.stem}", path)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)
    spec.loader.exec_module(module)
    assert callable(getattr(module, "main", None)), f"{path.name} has no main()"


def test_every_hand_bug_is_one_line_of_the_code_as_it_is(monkeypatch: pytest.MonkeyPatch) -> None:
    """A refactor that rewrites a line scripts/hand_bugs.py plants a bug in leaves that bug
    unrunnable (two had gone stale this way): each must still name one line of its file."""
    monkeypatch.syspath_prepend(str(ROOT / "scripts"))
    import hand_bugs

    stale = [
        (number, what)
        for number, (what, path, old, *_) in enumerate(hand_bugs.BUGS, start=1)
        if (ROOT / "src" / path).read_text().count(old) != 1
    ]
    assert not stale, stale


def test_a_benchmark_row_is_replaced_only_by_a_run_of_the_same_settings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """benchmarks/standard.py --merge: a rerun replaces its own row; a run with another
    setting (the same task, algorithm and budget) is a row of its own beside it, and so is
    one from before the algorithm's definition changed (IQL on each agent's own reward)."""
    import json

    monkeypatch.syspath_prepend(str(ROOT))
    from benchmarks.standard import merged

    def run(value: float, *overrides: str, algo: str = "vdn", aggregator: str = "") -> dict:
        row = {"task": "lbf-5x5", "algo": algo, "episodes": 1000, "overrides": list(overrides)}
        mixer = "none" if algo == "iql" else algo
        aggregator = aggregator or ("team" if algo == "iql" else "relational")
        config = {"mixer": {"name": mixer}, "reward": {"aggregator": aggregator}}
        return {**row, "value": value, "config": config}

    path = tmp_path / "results.json"
    path.write_text(json.dumps({"runs": [run(1.0), run(2.0, "exploration.kind=boltzmann")]}))
    rows = merged(path, [run(3.0, "exploration.kind=boltzmann")], 20)["runs"]
    assert sorted(r["value"] for r in rows) == [1.0, 3.0]
    path.write_text(json.dumps({"runs": [run(4.0, algo="iql", aggregator="relational")]}))
    rows = merged(path, [run(5.0, algo="iql")], 20)["runs"]
    assert sorted(r["value"] for r in rows) == [4.0, 5.0]
    assert [
        r["value"]
        for r in merged(path, [run(6.0, algo="iql", aggregator="relational")], 20)["runs"]
    ] == [6.0]


def test_epymarl_curves_are_read_from_sacred_and_summed_up_over_the_tests_all_seeds_have(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """benchmarks/epymarl_learning.py --ingest: returns as sacred stores them (jsonpickled
    numpy scalars), episodes at each test interpolated from the episode counter, and
    EPyMARL's maximum (the test with the best mean over seeds) and average taken over the
    tests every seed reached (a run stopped early does not shorten the others' records)."""
    import json

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import epymarl_learning

    def scalar(x: float) -> dict:
        return {"py/object": "numpy.float64", "dtype": "float64", "value": x}

    def sacred_run(name: str, seed: int, returns: list[float]) -> Path:
        run = tmp_path / name
        run.mkdir()
        steps = [50 + 1000 * t for t in range(len(returns))]
        info = {
            "test_return_mean": [scalar(r) for r in returns],
            "test_return_mean_T": steps,
            "episode": [scalar(0.0), scalar(100.0)],  # 100 episodes per 5000 steps
            "episode_T": [0, 5000],
        }
        (run / "info.json").write_text(json.dumps(info))
        config = {"seed": seed, "test_interval": 1000, "test_nepisode": 20}
        (run / "config.json").write_text(json.dumps(config))
        return run

    one = sacred_run("1", 7, [0.0, 0.2, 0.6, 0.4])
    two = sacred_run("2", 8, [0.0, 0.4, 0.2])  # stopped a test earlier
    out = tmp_path / "out.json"
    argv = ["--task", "lbforaging:Foraging-8x8-2p-2f-coop-v3", "--ingest", str(one), str(two)]
    epymarl_learning.main([*argv, "--out", str(out)])
    result = json.loads(out.read_text())["tasks"]["lbforaging:Foraging-8x8-2p-2f-coop-v3"]["vdn"]
    assert [run["seed"] for run in result["runs"]] == [7, 8]
    assert result["runs"][0]["episode"] == [1, 21, 41, 61]
    assert result["maximum"]["mean"] == pytest.approx(0.4)  # (0.6 + 0.2) / 2 at step 2050
    assert result["maximum_at_step"] == 2050
    assert result["average"]["mean"] == pytest.approx((0.8 / 3 + 0.6 / 3) / 2, abs=1e-4)
    assert result["steps"] == 2050


def test_the_paper_graphs_misses_are_judged_seed_by_seed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """benchmarks/design_paper.py --equilibria over a finished reproduction: each seed's
    share entry is the report's verdict and the best response of that seed's own run."""
    import numpy as np

    from relnet_marl import best_response
    from relnet_marl.experiments import EXPERIMENTS
    from relnet_marl.run.session import load_trainer
    from tests.cli.test_reproduce import reproduce_locally

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import design_paper

    out = reproduce_locally(tmp_path / "rep")
    found = design_paper.paper_equilibria(out)
    assert list(found) == [e for e in EXPERIMENTS if e in ("rc-c", "switch2-b")]
    results = {e["id"]: e for e in json.loads((out / "results.json").read_text())["experiments"]}
    for exp_id, share in found.items():
        trainer = load_trainer(out / "runs" / exp_id)
        assert share["seeds"] == [0, 1]
        assert share["equilibrium_per_seed"] == [
            r.equilibrium for r in best_response.responses(trainer)
        ]
        assert np.mean(share["holds_per_seed"]) == results[exp_id]["success_rate"]
    share = {"holds_per_seed": [True, False, False], "equilibrium_per_seed": [False, True, False]}
    assert design_paper.misses(share) == "; misses at an equilibrium: 1 of 2"
    assert design_paper.misses({"holds_per_seed": [True], "equilibrium_per_seed": [False]}) == ""


def test_the_share_curves_count_each_tests_seeds_at_the_want(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """benchmarks/design_paper.py --curves: test by test, the share of a run's seeds whose
    greedy outcome meets the experiment's want (switch2-vdn's: red 4.4, blue 3.9)."""
    from relnet_marl.run.metrics import header

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import design_paper

    agents = ["red", "blue"]
    tests = {0: [(4.4, 3.9), (4.4, 3.9)], 1: [(3.9, 4.4), (4.4, 3.9)], 2: [(4.4, 3.8), (4.4, 3.9)]}
    run = tmp_path / "run"
    run.mkdir()
    for seed, outcomes in tests.items():
        rows = [",".join(header(agents))]
        for k, (red, blue) in enumerate(outcomes):
            rows.append(f"{50 * k + 49},0,0,,,1,0.1")  # a training episode, no test
            rows.append(f"{50 * k + 50},0,0,{red},{blue},1,0.1")
        (run / f"metrics_seed{seed}.csv").write_text("\n".join(rows) + "\n")
    curves = design_paper.share_curves("switch2-vdn", {"one": run}, tmp_path / "c.png")
    assert curves == {"one": [[50, 100], [round(1 / 3, 3), 1.0]]}
    assert (tmp_path / "c.png").stat().st_size > 0


def _lbf_row(standard, out: Path, seeds: int, *sets: str, extra: Sequence[str] = ()) -> dict:
    """benchmarks/standard.py's row of VDN on LBF 5x5, 12 episodes, tests of 2 episodes,
    with ``--set`` ``sets``; its wall time left out (it differs between runs)."""
    argv = ["--tasks", "lbf-5x5", "--algos", "vdn", "--seeds", str(seeds), "--episodes", "12"]
    argv += ["--eval-episodes", "2", "--set", "run.test_episodes=2"]
    argv += [arg for item in sets for arg in ("--set", item)]
    standard.main([*argv, "--out", str(out), "--results", str(out), *extra])
    found = json.loads((out / "results.json").read_text())["runs"][0]
    del found["train_wall_s"]
    return found


def test_a_benchmark_split_over_workers_writes_the_one_process_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """benchmarks/standard.py with ``--set run.workers=2``: the seeds trained in two
    processes (it had trained one, silently), and the row (every seed's evaluation, curve
    and steps, in seed order) the one-process run's."""
    pytest.importorskip("lbforaging")
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import standard

    def row(workers: int) -> dict:
        out = tmp_path / str(workers)
        return _lbf_row(standard, out, 3, "run.test_every=4", f"run.workers={workers}")

    one, split = row(1), row(2)
    parts = tmp_path / "2" / "lbf-5x5-vdn" / "workers"
    assert sorted(p.name for p in parts.iterdir()) == ["0", "1"]
    assert not (tmp_path / "1" / "lbf-5x5-vdn" / "workers").exists()
    assert len(split["per_seed"]["trained"]) == len(split["env_steps"]) == 3
    assert split == one


def test_an_interim_benchmark_report_is_the_runs_last_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """benchmarks/standard.py --interim on a run stopped at episode 10 of 12 (checkpoints
    every 4): its row is the run at episode 8, the tests up to 8 those of the
    uninterrupted run, its table says how far it got; the run then resumes to the
    uninterrupted run's row."""
    pytest.importorskip("lbforaging")
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import standard
    from relnet_marl.run.logger import RunLogger

    def row(out: Path, *extra: str) -> dict:
        sets = ("run.test_every=2", "run.checkpoint_every=4", "run.workers=1")
        return _lbf_row(standard, out, 2, *sets, extra=extra)

    full = row(tmp_path / "full")
    log = RunLogger.episode

    def log_then_die(self, record) -> None:
        log(self, record)
        if record.episode == 10:
            raise KeyboardInterrupt

    monkeypatch.setattr(RunLogger, "episode", log_then_die)
    with pytest.raises(KeyboardInterrupt):
        row(tmp_path / "cut")
    monkeypatch.setattr(RunLogger, "episode", log)
    interim = row(tmp_path / "cut", "--interim")
    assert interim["reached"] == 8
    assert "reached" not in full
    assert "| 8 of 12 |" in (tmp_path / "cut" / "results.md").read_text()
    assert interim["curve"]["episode"] == [2, 4, 6, 8]
    assert [c[:4] for c in full["curve"]["per_seed"]] == interim["curve"]["per_seed"]
    assert interim["config"] == full["config"]
    assert row(tmp_path / "cut") == full
