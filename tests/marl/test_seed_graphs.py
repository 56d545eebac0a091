"""Per-seed graphs (``reward.seed_graphs``): one population whose members carry different
reward weights. Each member's numbers are those of a run of its seed with its graph alone,
whatever else shares the population and however the population is split over workers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from relnet_marl.cli import main
from relnet_marl.config import ConfigError, TrainConfig
from relnet_marl.envs import resolve_config
from relnet_marl.graphs import graph_with_weights
from tests.conftest import interrupted_then_resumed

BASE = ["--env", "switch", "--episodes", "80", "--no-progress", "--workers", "1"]
BASE += ["--set", "network.hidden=32,32", "--set", "run.test_every=20"]


@pytest.fixture(scope="module")
def weights_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("graph") / "half_blue.json"
    graph = graph_with_weights(("red", "blue"), (1.0, 0.5), "half blue")
    path.write_text(json.dumps(graph.to_dict()))
    return path


@pytest.fixture(scope="module")
def mixed(tmp_path_factory, weights_file: Path) -> Path:
    """Seeds 0, 3, 11: seed 0 on the base graph (b), 3 on graph c, 11 on a file's weights."""
    out = tmp_path_factory.mktemp("mixed") / "run"
    seeds = ["--seeds", "0,3,11", "--graph", "b"]
    seeds += ["--set", f"reward.seed_graphs.11={weights_file}", "--set", "reward.seed_graphs.3=c"]
    assert main(["train", *BASE, *seeds, "--out", str(out)]) == 0
    return out


def _alone(tmp_path: Path, seed: int, graph: str) -> bytes:
    out = tmp_path / f"alone{seed}-{Path(graph).stem}"
    args = ["--set", f"run.seeds={seed}", "--graph", graph, "--out", str(out)]
    assert main(["train", *BASE, *args]) == 0
    return (out / f"metrics_seed{seed}.csv").read_bytes()


def test_each_member_has_the_bytes_of_its_seed_and_graph_alone(
    mixed: Path, weights_file: Path, tmp_path: Path
) -> None:
    for seed, graph in [(0, "b"), (3, "c"), (11, str(weights_file))]:
        assert (mixed / f"metrics_seed{seed}.csv").read_bytes() == _alone(tmp_path, seed, graph)
    # the graph mattered: seed 3 on the base graph learns something else
    assert (mixed / "metrics_seed3.csv").read_bytes() != _alone(tmp_path, 3, "b")


def test_the_summary_and_config_record_every_members_graph(mixed: Path, weights_file: Path) -> None:
    """Listed in the population's order, not the order the graphs were set in (11's
    before 3's in ``mixed``'s command)."""
    summary = json.loads((mixed / "summary.json").read_text())
    assert list(summary["seed_weights"]) == ["3", "11"]
    assert summary["weights"] == {"red": 1.0, "blue": 2.0}  # graph b
    assert summary["seed_weights"] == {
        "3": {"red": 2.0, "blue": 1.0},
        "11": {"red": 1.0, "blue": 0.5},
    }
    config = json.loads((mixed / "config.json").read_text())
    assert config["reward"]["seed_graphs"]["11"] == json.loads(weights_file.read_text())
    assert config["reward"]["seed_graphs"]["3"]["name"] == "c"


MEMBERS = ["metrics_seed0.csv", "metrics_seed3.csv", "metrics_seed11.csv"]


def _members(tmp_path: Path) -> list[str]:
    """A merged population's settings: per-member graphs (a name, a file's weights), and
    streams drawn from other seeds (``run.stream_seeds``, merge's: set in a config file),
    checkpoints every 20."""
    config = tmp_path / "streams.json"
    config.write_text(json.dumps({"run": {"stream_seeds": {"11": 3, "0": 7}}}))
    weights = tmp_path / "half_blue.json"
    graph = graph_with_weights(("red", "blue"), (1.0, 0.5), "half blue")
    weights.write_text(json.dumps(graph.to_dict()))
    args = ["--seeds", "0,3,11", "--graph", "b", "--set", "reward.seed_graphs.11=c"]
    args += ["--set", f"reward.seed_graphs.3={weights}"]
    return [*args, "--config", str(config), "--set", "run.checkpoint_every=20"]


@pytest.fixture(scope="module")
def members_one_process(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("members") / "run"
    argv = ["train", *BASE, *_members(out.parent), "--out", str(out)]
    assert main(argv) == 0
    return out


def test_a_split_population_writes_the_bytes_of_one_process(
    members_one_process: Path, tmp_path: Path
) -> None:
    """Two groups, [0, 3] and [11]: each worker gets its own members' graphs and
    ``run.stream_seeds`` (a merged population's members drawing another seed's streams)."""
    out = tmp_path / "w2"
    assert main(["train", *BASE, *_members(tmp_path), "--workers", "2", "--out", str(out)]) == 0
    for name in ["summary.json", *MEMBERS]:
        assert (out / name).read_bytes() == (members_one_process / name).read_bytes(), name


def test_an_interrupted_population_of_members_resumes_to_its_bytes(
    members_one_process: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    """Killed after episode 50 (its last checkpoint at 40), resumed: each member's graph
    and streams come back from the checkpoint, to the uninterrupted run's bytes."""
    out = tmp_path / "killed"
    argv = ["train", *BASE, *_members(tmp_path), "--out", str(out)]
    assert "from episode 40" in interrupted_then_resumed(argv, 50, monkeypatch, capsys)
    for name in ["summary.json", *MEMBERS]:
        assert (out / name).read_bytes() == (members_one_process / name).read_bytes(), name


def test_a_graph_for_a_seed_not_in_the_population_is_refused(tmp_path: Path, capsys) -> None:
    args = ["--seeds", "0,1", "--set", "reward.seed_graphs.2=c", "--out", str(tmp_path / "r")]
    assert main(["train", *BASE, *args]) == 2
    err = capsys.readouterr().err
    assert "reward.seed_graphs names seeds not in run.seeds: 2" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_a_seed_graph_that_is_no_graph_is_refused_by_name() -> None:
    config = TrainConfig()
    config.run.seeds = (0, 1)
    config.reward.seed_graphs = {"1": 5}
    with pytest.raises(ConfigError, match=r"reward\.seed_graphs\.1: expected a graph name"):
        resolve_config(config)


ODD = ["--env", "tests.odd_env:OddEnv", "--episodes", "4", "--no-progress"]
ODD += [
    "--set",
    "network.hidden=8",
    "--set",
    "learner.grad_steps=2",
    "--set",
    "replay.batch_size=4",
]


def _eval_rows(run: Path, capsys) -> list[list[str]]:
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "2"]) == 0
    return [line.split() for line in capsys.readouterr().out.splitlines()[1:-2]]


def test_eval_plays_each_member_on_its_own_streams_labelled_in_the_configs_order(
    tmp_path: Path, capsys
) -> None:
    """A member drawing seed 3's streams (seeds 13, 2 out of order, over two workers) is
    evaluated as seed 3 alone is, in an env whose resets depend on their seeds, and each
    row carries its own seed's label."""
    config = tmp_path / "streams.json"
    config.write_text(json.dumps({"run": {"stream_seeds": {"13": 3}}}))
    merged, alone = tmp_path / "merged", tmp_path / "alone"
    args = ["--seeds", "13,2", "--config", str(config), "--workers", "2", "--out", str(merged)]
    assert main(["train", *ODD, *args]) == 0
    assert main(["train", *ODD, "--seeds", "3,2", "--workers", "1", "--out", str(alone)]) == 0
    rows, rows_alone = _eval_rows(merged, capsys), _eval_rows(alone, capsys)
    assert [r[0] for r in rows] == ["13", "2"]
    assert rows[0][1:] == rows_alone[0][1:]
    assert rows[1] == rows_alone[1]
    assert rows[0][1:] != rows[1][1:]  # the seeds' episodes differ: the labels are tested
