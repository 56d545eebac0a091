"""``relnet sweep``: the solver over a grid of reward weights, from a joint model built once."""

from __future__ import annotations

import csv
import json

import pytest

from relnet_envs.solver import enumerate_states, solve
from relnet_envs.switch.env import SwitchEnv
from relnet_marl import sweep
from relnet_marl.cli import main

AGENTS = ("red", "blue")


def test_every_point_is_what_the_solver_gives_on_its_own() -> None:
    """One joint model for all points: each point's optima are a fresh solve's."""
    core = SwitchEnv(n_agents=2, full_observable=True).core
    _, points = sweep.weight_grid(AGENTS, {}, ["red=0:3:7", "blue=1"])
    result = sweep.sweep(enumerate_states(core), points, 0.99)
    assert [p["weights"] for p in result["points"]] == [
        {"red": r, "blue": 1.0} for r in (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
    ]
    for row in result["points"]:
        alone = solve(core, [row["weights"][a] for a in AGENTS], gamma=0.99)
        assert row["outcomes"] == alone.outcomes
        assert row["team_value"] == pytest.approx(alone.team_value, abs=1e-9)
    # Who crosses first flips with red's weight: blue first below 1 (graph b is 1, 2).
    by_red = {row["weights"]["red"]: row["outcomes"] for row in result["points"]}
    assert by_red[0.5] == [{"red": 3.8, "blue": 4.4}]
    assert by_red[2.0] == [{"red": 4.4, "blue": 3.9}]
    assert len(by_red[0.0]) > 1  # red's reward counts for nothing: every red timing ties
    regions = {row["region"] for row in result["points"]}
    assert regions == set(range(len(result["regions"])))


def test_a_two_dimensional_grid_varies_its_last_axis_fastest() -> None:
    axes, points = sweep.weight_grid(("red", "blue", "green"), {"green": 3.0},
                                     ["red=0:1:2", "blue=1:2:3"])  # fmt: skip
    assert [a.agent for a in axes] == ["red", "blue"]
    assert [(p["red"], p["blue"], p["green"]) for p in points] == [
        (0.0, 1.0, 3.0), (0.0, 1.5, 3.0), (0.0, 2.0, 3.0),
        (1.0, 1.0, 3.0), (1.0, 1.5, 3.0), (1.0, 2.0, 3.0),
    ]  # fmt: skip


def test_the_command_writes_the_table_and_the_figure(tmp_path, capsys) -> None:
    out = tmp_path / "sweep"
    argv = ["sweep", "--env", "switch", "--n-agents", "2", "--weight", "red=0.25:2:8"]
    assert main([*argv, "--graph", "b", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("8 points, 2 region(s)")
    data = json.loads((out / "sweep.json").read_text())
    assert [p["weights"]["blue"] for p in data["points"]] == [2.0] * 8  # from graph (b)
    assert {tuple(p["weights"]) for p in data["points"]} == {("red", "blue")}  # env's order
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert len(rows) == 8
    assert {r["region"] for r in rows} == {"0", "1"}
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("gamma", [0.0, 0.5])
def test_an_explicit_gamma_is_the_one_solved_with_zero_too(tmp_path, gamma: float) -> None:
    """``--gamma 0`` is a discount like any other, not "unset": every point's team value
    is the solver's at that gamma."""
    out = tmp_path / "sweep"
    argv = ["sweep", "--env", "switch", "--n-agents", "2", "--weight", "red=0.5:2:3"]
    assert main([*argv, "--gamma", str(gamma), "--out", str(out)]) == 0
    data = json.loads((out / "sweep.json").read_text())
    assert data["gamma"] == gamma
    core = SwitchEnv(n_agents=2, full_observable=True).core
    for point in data["points"]:
        weights = [point["weights"][a] for a in ("red", "blue")]
        assert point["team_value"] == pytest.approx(solve(core, weights, gamma=gamma).team_value)


@pytest.mark.parametrize(
    ("weights", "message"),
    [
        (["red=0:1"], "--weight 'red=0:1': a range is START:STOP:N with N >= 2 points"),
        (["purple=1"], "--weight 'purple=1': no agent 'purple' (agents: red, blue)"),
        (["red=1"], "sweep one or two agents' weights (AGENT=START:STOP:N), got 0"),
        (["red=0:1:3", "red=2"], "--weight: 'red' is given twice"),
        (["red=a:1:3"], "--weight 'red=a:1:3': 'a' is not a number"),
    ],
)
def test_bad_weights_are_one_line_and_status_2(weights, message, capsys) -> None:
    argv = ["sweep", "--env", "switch", "--n-agents", "2"]
    for w in weights:
        argv += ["--weight", w]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip() == f"relnet: error: {message}"


def test_a_trained_sweep_counts_each_points_seeds_and_keeps_finished_points(
    tmp_path, capsys
) -> None:
    """Every point is trained in one population, its seeds carrying a graph of its
    weights; its share is its own seeds' finals at that point's optimum; run again,
    nothing is retrained."""
    out = tmp_path / "s"
    argv = ["sweep", "--env", "switch", "--n-agents", "2", "--weight", "red=0.5:2:3"]
    argv += ["--train", "--seeds", "2", "--episodes", "40", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    result = json.loads((out / "sweep.json").read_text())
    config = json.loads((out / "population" / "config.json").read_text())
    summary = json.loads((out / "population" / "summary.json").read_text())
    assert config["run"]["seeds"] == summary["seeds"] == [0, 1, 2, 3, 4, 5]
    for k, row in enumerate(result["points"]):
        graph = json.loads((out / "graphs" / f"point{k}.json").read_text())
        weights = {a: sum(w for _, dst, w in graph["edges"] if dst == a) for a in AGENTS}
        assert weights == pytest.approx(row["weights"])
        seeds = [2 * k, 2 * k + 1]
        assert row["trained"]["seed_ids"] == seeds
        for seed in seeds:
            assert config["reward"]["seed_graphs"][str(seed)] == graph
            assert summary["seed_weights"][str(seed)] == pytest.approx(row["weights"])
        finals = zip(
            *(summary["final"][a]["per_seed"][2 * k : 2 * k + 2] for a in AGENTS), strict=True
        )
        optima = [tuple(o[a] for a in AGENTS) for o in row["outcomes"]]
        expected = [tuple(f) in optima for f in finals]
        assert row["trained"] == {
            "seeds": 2,
            "at_optimum": sum(expected),
            "per_seed": expected,
            "seed_ids": seeds,
        }
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [int(r["trained_at_optimum"]) for r in rows] == [
        p["trained"]["at_optimum"] for p in result["points"]
    ]
    metrics = {p: p.read_bytes() for p in out.glob("population/metrics_seed*.csv")}
    assert len(metrics) == 6
    stamps = {p: p.stat().st_mtime_ns for p in metrics}
    assert main(argv) == 0
    again = json.loads((out / "sweep.json").read_text())
    assert again["points"] == result["points"]
    assert {p: p.stat().st_mtime_ns for p in metrics} == stamps


def test_a_trained_sweep_refuses_what_it_cannot_train_in_one_line(tmp_path, capsys) -> None:
    base = ["sweep", "--env", "switch", "--n-agents", "2", "--train", "--seeds", "1"]
    assert main([*base, "--weight", "red=0:1:2"]) == 2
    assert "--train needs --out DIR" in capsys.readouterr().err
    out = tmp_path / "s"
    assert main([*base, "--weight", "red=1:3:3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "red's weight 3 is not a relational graph's" in err
    assert not (out / "population").exists()


def test_train_every_trains_a_coarser_grid_under_the_full_solver_map(tmp_path, capsys) -> None:
    """``--train-every 2`` on a 3 x 3 grid trains its four corners, each with its own
    seeds and graph; the solver still answers at all nine points, and the untrained
    points carry no trained count (nor a graph file). ``--set`` reaches the trained runs."""
    out = tmp_path / "s"
    argv = ["sweep", "--env", "switch", "--n-agents", "2"]
    argv += ["--weight", "red=0.5:2:3", "--weight", "blue=0.5:2:3", "--train-every", "2"]
    argv += ["--train", "--seeds", "1", "--episodes", "20", "--out", str(out)]
    argv += ["--set", "learner.lr=0.0025"]
    assert main(argv) == 0
    capsys.readouterr()
    result = json.loads((out / "sweep.json").read_text())
    config = json.loads((out / "population" / "config.json").read_text())
    assert len(result["points"]) == 9
    corners = [0, 2, 6, 8]
    assert [k for k, row in enumerate(result["points"]) if "trained" in row] == corners
    assert config["run"]["seeds"] == [0, 1, 2, 3]
    assert config["learner"]["lr"] == 0.0025
    assert sorted(p.name for p in (out / "graphs").iterdir()) == [f"point{k}.json" for k in corners]
    for seed, k in enumerate(corners):
        row = result["points"][k]
        assert row["trained"]["seed_ids"] == [seed]
        graph = config["reward"]["seed_graphs"][str(seed)]
        weights = {a: sum(w for _, dst, w in graph["edges"] if dst == a) for a in AGENTS}
        assert weights == pytest.approx(row["weights"])
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [r["trained_seeds"] for r in rows] == ["1", "", "1", "", "", "", "1", "", "1"]


def test_train_every_below_one_is_refused_in_one_line(capsys) -> None:
    argv = ["sweep", "--env", "switch", "--n-agents", "2", "--weight", "red=0:1:3"]
    assert main([*argv, "--train-every", "0"]) == 2
    assert (
        capsys.readouterr().err.strip() == "relnet: error: --train-every must be at least 1, got 0"
    )


ODD = "tests.odd_env:parallel_env"  # three agents a, b, c; no vectorised core


def test_an_env_without_a_core_is_swept_by_training_alone(tmp_path, capsys) -> None:
    """No solver map: each point's seeds carry its graph, and it records their final
    returns (mean, CI, per seed) read from its own seeds of the one population."""
    assert main(["sweep", "--env", ODD, "--weight", "a=0:1:2"]) == 2
    assert "has no vectorised core, so no solver map" in capsys.readouterr().err
    out = tmp_path / "s"
    argv = ["sweep", "--env", ODD, "--weight", "a=0:2:2", "--weight", "b=0.5:1:2", "--train"]
    argv += [
        "--seeds",
        "2",
        "--episodes",
        "20",
        "--set",
        "run.workers=1",
        "--set",
        "network.hidden=16",
    ]
    argv += ["--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    result = json.loads((out / "sweep.json").read_text())
    config = json.loads((out / "population" / "config.json").read_text())
    summary = json.loads((out / "population" / "summary.json").read_text())
    assert not result["solved"]
    assert result["regions"] == []
    assert [p["weights"] for p in result["points"]] == [
        {"a": a, "b": b, "c": 1.0} for a in (0.0, 2.0) for b in (0.5, 1.0)
    ]
    assert summary["seeds"] == list(range(8))
    for k, row in enumerate(result["points"]):
        seeds = [2 * k, 2 * k + 1]
        assert row["trained"]["seed_ids"] == seeds
        for seed in seeds:
            assert summary["seed_weights"][str(seed)] == pytest.approx(row["weights"])
        for agent in ("a", "b", "c"):
            own = summary["final"][agent]["per_seed"][2 * k : 2 * k + 2]
            assert row["trained"]["returns"][agent]["per_seed"] == own
            assert row["trained"]["returns"][agent]["mean"] == pytest.approx(sum(own) / 2)
    assert len(config["reward"]["seed_graphs"]) == 8
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [float(r["return_b"]) for r in rows] == pytest.approx(
        [p["trained"]["returns"]["b"]["mean"] for p in result["points"]], abs=1e-5
    )
    assert "4 points trained (no exact solver for this env)" in printed
    assert (out / "sweep.png").stat().st_size > 0
    assert main([*argv, "--train-every", "2"]) == 2
    assert "--train-every thins a solver map's trained points" in capsys.readouterr().err


def test_failed_seeds_of_a_trained_sweep_are_left_out_not_a_crash(tmp_path) -> None:
    """A point with one failed seed of two is the other's return; one whose seeds all
    failed has none, and the table, the figure and the printed lines say so."""
    axes, points = sweep.weight_grid(("a", "b"), {}, ["a=0:1:2"])
    per_seed = {"a": [1.0, None, None, None], "b": [2.0, None, None, None]}
    summary = {"seeds": [0, 1, 2, 3], "final": {a: {"per_seed": v} for a, v in per_seed.items()}}
    result = sweep.unsolved(("a", "b"), points, 0.99)
    for row, seeds in zip(result["points"], ([0, 1], [2, 3]), strict=True):
        row["trained"] = sweep.final_returns(summary, ("a", "b"), seeds) | {"seed_ids": seeds}
    first, second = (row["trained"] for row in result["points"])
    assert (first["failed"], first["returns"]["b"]["mean"], first["returns"]["b"]["ci95"]) == (
        1,
        2.0,
        0.0,
    )
    assert (second["failed"], second["returns"]["a"]["mean"]) == (2, None)
    sweep.write(tmp_path, result, axes)
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    assert [(r["return_a"], r["return_b"]) for r in rows] == [("1", "2"), ("", "")]
    assert (tmp_path / "sweep.png").stat().st_size > 0
    lines = sweep.summary_lines(result)
    assert lines[1:] == [
        "  a=0 b=1: a 1 ±0, b 2 ±0 (1 of 2 seeds failed)",
        "  a=1 b=1: a failed, b failed (2 of 2 seeds failed)",
    ]


@pytest.mark.parametrize(
    "argv",
    [
        ["sweep", "--env", "switch", "--n-agents", "2", "--weight", "red=0.5:2:2", "--train"],
        ["design", "--env", "switch", "--n-agents", "2", "--order", "red,blue", "--verify"],
    ],
    ids=["sweep", "design"],
)
def test_an_explicit_zero_budget_is_refused_before_anything_trains(tmp_path, capsys, argv) -> None:
    """``--episodes 0`` is a budget like any other, so it is refused (as by ``relnet
    train``), in one line, with nothing written; not read as unset (the preset's)."""
    out = tmp_path / "out"
    assert main([*argv, "--episodes", "0", "--out", str(out)]) == 2
    assert capsys.readouterr().err == "relnet: error: run.episodes must be positive, got 0\n"
    assert not out.exists()
