"""The report's per-seed test returns, share of seeds at the optimum and comparison figures,
on run directories written by the trainer's own ``RunWriter`` with hand-made returns."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from relnet_marl.experiments import COMPARISONS, EXPERIMENTS
from relnet_marl.graphs import resolve_graph
from relnet_marl.report import (
    build_report,
    comparison_series,
    curves,
    optimal_outcomes,
    share_at_optimum,
    success_rate,
)
from relnet_marl.run.directory import RunDir
from relnet_marl.run.logger import RunLogger
from relnet_marl.run.metrics import EpisodeRecord

AGENTS = ["red", "blue"]
SEEDS = [0, 1]
TEST_EVERY, EPISODES = 2, 8  # greedy tests at episodes 2, 4, 6, 8
# RC-BC's optimum under both (a) = VDN and (b) is red 5, blue 8 (collective 13).
# Per seed, the (red, blue) greedy returns of the four tests: seed 1 reaches the optimum at
# test 2 and stays; seed 0 never does, but from test 3 on has the optimal collective reward
# (13) in another split, which is a VDN success only.
TESTS = {
    0: [(-3, -4), (5, 7.9), (8, 5), (8, 5)],
    1: [(0, 1), (5, 8), (5, 8), (5, 8)],
}
SHARE = {"rc_bc-b": [0.0, 0.5, 0.5, 0.5], "rc_bc-vdn": [0.0, 0.5, 1.0, 1.0]}


def _write_run(run_dir: Path, exp_id: str) -> None:
    """A finished run of ``exp_id`` as the trainer writes it, with ``TESTS`` as its greedy
    test returns (training returns differ from them and between seeds)."""
    exp = EXPERIMENTS[exp_id]
    config = exp.config(tuple(SEEDS))
    config.run.episodes, config.run.test_every = EPISODES, TEST_EVERY
    graph = resolve_graph(exp.graph).for_agents(AGENTS)
    run = RunDir(run_dir)
    run.start(config, graph)
    writer = RunLogger(run, SEEDS, AGENTS, tensorboard=False)
    for episode in range(1, EPISODES + 1):
        train_SA = np.array([[episode - 20.0, 0.5 * s - episode] for s in SEEDS])
        test_SA = None
        if episode % TEST_EVERY == 0:
            test_SA = np.array([TESTS[s][episode // TEST_EVERY - 1] for s in SEEDS], dtype=float)
        writer.episode(
            EpisodeRecord(episode, train_SA, test_SA, 1.0 / episode, np.array([0.1, 0.2]))
        )
    last = {s: TESTS[s][-1] for s in SEEDS}
    final = {
        a: {"mean": 0.0, "ci95": 0.0, "per_seed": [float(last[s][i]) for s in SEEDS]}
        for i, a in enumerate(AGENTS)
    }
    summary = {"env": exp.env, "n_agents": 2, "mixer": "vdn", "episodes": EPISODES}
    writer.finish(summary | {"seeds": SEEDS, "final": final})


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    for exp_id in ("rc_bc-vdn", "rc_bc-b"):
        _write_run(out / "runs" / exp_id, exp_id)
    build_report(out)
    return out


def test_results_list_experiments_in_the_papers_order(report: Path) -> None:
    """rc_bc-vdn before rc_bc-b, as the paper's tables list them (their names sort the
    other way)."""
    payload = json.loads((report / "results.json").read_text())
    assert [r["id"] for r in payload["experiments"]] == ["rc_bc-vdn", "rc_bc-b"]
    rows = [r for r in (report / "results.md").read_text().splitlines() if r.startswith("| RC-BC")]
    assert [r.split(" | ")[1] for r in rows] == ["(a) = VDN", "(b)"]


def _csv_tests(path: Path) -> tuple[list[int], dict[str, list[float]]]:
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["test_red"] != ""]
    return [int(r["episode"]) for r in rows], {
        a: [float(r[f"test_{a}"]) for r in rows] for a in AGENTS
    }


def test_the_training_band_is_each_windows_mean_and_95_ci_at_its_last_episode(
    tmp_path: Path,
) -> None:
    """40 episodes: a 2-episode moving average, drawn at each window's last episode, its
    band 1.96 standard errors over the seeds (sample standard deviation)."""
    exp = EXPERIMENTS["rc_bc-b"]
    config = exp.config(tuple(SEEDS))
    config.run.episodes, config.run.test_every = 40, 20
    run = RunDir(tmp_path / "run")
    run.start(config, resolve_graph(exp.graph).for_agents(AGENTS))
    writer = RunLogger(run, SEEDS, AGENTS, tensorboard=False)
    train_ESA = np.array([[[e * (s + 1) % 7, e % 3 - s] for s in SEEDS] for e in range(1, 41)])
    for e in range(1, 41):
        test_SA = np.zeros((2, 2)) if e % 20 == 0 else None
        writer.episode(EpisodeRecord(e, train_ESA[e - 1], test_SA, 0.5, np.array([0.1, 0.2])))
    final = {a: {"mean": 0.0, "ci95": 0.0, "per_seed": [0.0, 0.0]} for a in AGENTS}
    writer.finish({"env": exp.env, "seeds": SEEDS, "final": final})
    data = curves(run.path, {"final": final, "seeds": SEEDS})
    assert data["episodes"] == list(range(2, 41))
    smooth_ESA = (train_ESA[1:] + train_ESA[:-1]) / 2
    for i, agent in enumerate(AGENTS):
        mean = np.round(smooth_ESA[:, :, i].mean(1), 4)
        half = np.round(1.96 * smooth_ESA[:, :, i].std(1, ddof=1) / math.sqrt(2), 4)
        assert data["train_mean"][agent] == pytest.approx(mean.tolist(), abs=1e-9)
        assert data["train_ci95"][agent] == pytest.approx(half.tolist(), abs=1e-9)
    assert max(data["train_ci95"]["red"]) > 0


def test_curves_keep_every_seeds_test_rows(report: Path) -> None:
    for exp_id in ("rc_bc-vdn", "rc_bc-b"):
        run = report / "runs" / exp_id
        data = json.loads((run / "curves.json").read_text())
        assert data["test_episodes"] == [2, 4, 6, 8]
        assert list(data["test_per_seed"]) == ["0", "1"]
        for seed in SEEDS:
            episodes, tests = _csv_tests(run / f"metrics_seed{seed}.csv")
            assert episodes == data["test_episodes"]
            assert data["test_per_seed"][str(seed)] == tests
            assert tests["blue"] == [blue for _, blue in TESTS[seed]]  # the returns logged
        assert data["test_mean"]["red"] == [-1.5, 5.0, 6.5, 6.5]
    text = (report / "runs" / "rc_bc-b" / "curves.json").read_text()
    assert '"1":{"red":[0,5,5,5],"blue":[1,8,8,8]}' in text  # whole numbers, compact


def test_share_at_optimum_per_test(report: Path) -> None:
    cache: dict = {}
    for exp_id, expected in SHARE.items():
        exp = EXPERIMENTS[exp_id]
        data = json.loads((report / "runs" / exp_id / "curves.json").read_text())
        optima = optimal_outcomes(exp, cache)
        assert optima == [{"red": 5.0, "blue": 8.0}]
        assert share_at_optimum(exp, data, optima) == expected
        # The last test's share is the success rate of the same outcomes.
        final = {
            a: {"per_seed": [data["test_per_seed"][str(s)][a][-1] for s in SEEDS]} for a in AGENTS
        }
        assert success_rate(exp, final, optima) == expected[-1]
    # Another optimum moves it: with red 8 / blue 5 optimal, seed 0 is the one at it.
    exp = EXPERIMENTS["rc_bc-b"]
    data = json.loads((report / "runs" / "rc_bc-b" / "curves.json").read_text())
    assert share_at_optimum(exp, data, [{"red": 8.0, "blue": 5.0}]) == [0.0, 0.0, 0.5, 0.5]
    assert (
        share_at_optimum(exp, {k: v for k, v in data.items() if k != "test_per_seed"}, []) is None
    )


def test_a_failed_seed_is_never_at_the_optimum(tmp_path: Path) -> None:
    """From the first non-finite loss on (where the trainer marks the seed failed), the
    seed's tests are None in ``curves.json`` and never count as at the optimum."""
    run = tmp_path / "runs" / "rc_bc-b"
    _write_run(run, "rc_bc-b")
    path = run / "metrics_seed1.csv"
    lines = path.read_text().splitlines()
    lines[5] = lines[5].rsplit(",", 1)[0] + ",nan"  # seed 1's loss at episode 5
    path.write_text("\n".join(lines) + "\n")
    build_report(tmp_path)
    data = json.loads((run / "curves.json").read_text())
    assert data["test_per_seed"]["1"] == {"red": [0, 5, None, None], "blue": [1, 8, None, None]}
    assert data["test_per_seed"]["0"]["red"] == [-3, 5, 8, 8]
    exp = EXPERIMENTS["rc_bc-b"]
    assert share_at_optimum(exp, data, optimal_outcomes(exp)) == [0.0, 0.5, 0.0, 0.0]
    # the figure's mean line is over every seed's tests, as before: finite (valid JSON)
    assert all(math.isfinite(v) for a in ("red", "blue") for v in data["test_mean"][a])


def test_the_comparison_figure_is_written(report: Path) -> None:
    results = {r["id"]: r for r in json.loads((report / "results.json").read_text())["experiments"]}
    runs = {i: json.loads((report / "runs" / i / "curves.json").read_text()) for i in results}
    rc_bc = next(c for c in COMPARISONS if c.name == "rc_bc")
    assert comparison_series(rc_bc, runs, results) == {
        exp_id: ([2, 4, 6, 8], SHARE[exp_id]) for exp_id in rc_bc.runs
    }
    assert comparison_series(COMPARISONS[0], runs, results) is None  # no DRC-RM runs
    figures = report / "figures"
    png = (figures / "compare_rc_bc.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(png) > 5000
    for exp_id in ("rc_bc-vdn", "rc_bc-b"):
        assert (figures / f"{exp_id}.png").exists()
    assert not (figures / "compare_drc_rm.png").exists()  # its runs are not there
    assert sorted(p.name for p in figures.iterdir()) == [
        "compare_rc_bc.png",
        "rc_bc-b.png",
        "rc_bc-vdn.png",
    ]


def test_runs_kept_without_metrics_or_per_seed_returns_still_report(
    report: Path, tmp_path: Path
) -> None:
    """As committed before ``test_per_seed``: JSON files only, curves without the field.
    The runs' own figures are drawn, the comparison is not."""
    for exp_id in ("rc_bc-vdn", "rc_bc-b"):
        run = tmp_path / "runs" / exp_id
        run.mkdir(parents=True)
        for path in (report / "runs" / exp_id).glob("*.json"):
            (run / path.name).write_bytes(path.read_bytes())
        data = json.loads((run / "curves.json").read_text())
        del data["test_per_seed"]
        (run / "curves.json").write_text(json.dumps(data))
    build_report(tmp_path)
    assert json.loads((tmp_path / "results.json").read_text()) == json.loads(
        (report / "results.json").read_text()
    )
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == [
        "rc_bc-b.png",
        "rc_bc-vdn.png",
    ]
    assert "test_per_seed" not in json.loads((run / "curves.json").read_text())  # not rewritten


def test_comparisons_name_experiments() -> None:
    assert [c.name for c in COMPARISONS] == ["drc_rm", "rc_bc", "switch4"]
    for comparison in COMPARISONS:
        assert len(comparison.runs) >= 2
        assert all(exp_id in EXPERIMENTS for exp_id in comparison.runs)
    assert COMPARISONS[0].runs == ("drc_rm-vdn", "drc_rm-c")
    assert COMPARISONS[2].runs == ("switch4-i", "switch4-i-frozen")
