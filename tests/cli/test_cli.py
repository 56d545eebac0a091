"""The ``relnet`` command line: subcommands, and bad input as one line with status 2."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from relnet_marl.cli import main
from relnet_marl.graphs import resolve_graph
from tests.conftest import cli_parsers

SMALL = ["--episodes", "3", "--seeds", "2", "--no-progress", "--set", "network.hidden=16,16"]


def _one_line_error(capsys, argv: list[str], needle: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("relnet: error: ")
    assert needle in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["train", "--graph", "zz"], "unknown graph 'zz'"),
        (["train", "--mixer", "nope"], "unknown mixer 'nope'"),
        (["train", "--env", "nope"], "unknown env 'nope'"),
        (["train", "--n-agents", "7"], "n_agents"),
        (["train", "--episodes", "0"], "run.episodes must be positive"),
        (["train", "--episodes", "many"], "run.episodes: expected int"),
        (["train", "--graph", "e"], "env has"),
        (["train", "--seeds", "-1"], "--seeds"),
        (["train", "--set", "learner.nope=1"], "unknown config key 'learner.nope'"),
        (["train", "--set", "lr"], "KEY=VALUE"),
        (["train", "--freeze", "purple@1"], "bad freeze"),
        (["train", "--config", "/nonexistent/c.yaml"], "cannot read config file"),
        (["train", "--unknown-flag"], "unrecognized arguments"),
        (["train", "--experiment", "switch9-z"], "unknown experiment 'switch9-z'"),
        (["graphs", "show", "missing.json"], "cannot read graph file"),
        (["eval", "/nonexistent/run"], "not a complete run directory"),
        (["solve", "--weights", "1,x"], "--weights"),
        (["solve", "--weights", "1,2,3"], "one weight per agent"),
        ([], "required"),
    ],
)
def test_bad_input_is_one_line_and_status_2(capsys, argv: list[str], needle: str) -> None:
    _one_line_error(capsys, argv, needle)


def test_bad_graph_files(capsys, tmp_path) -> None:
    weight = tmp_path / "w.json"
    weight.write_text(json.dumps({"agents": ["red", "blue"], "edges": [["red", "blue", 2]]}))
    _one_line_error(capsys, ["train", "--graph", str(weight)], "not in [0, 1]")
    agent = tmp_path / "agent.yaml"
    agent.write_text("agents: [red, purple]\nedges: [[red, purple, 1.0]]\n")
    _one_line_error(capsys, ["train", "--graph", str(agent)], "env has")
    broken = tmp_path / "broken.yaml"
    broken.write_text("agents: [red\n")
    _one_line_error(capsys, ["graphs", "show", str(broken)], "malformed")


def test_graphs_list_and_show(capsys) -> None:
    assert main(["graphs", "list"]) == 0
    out = capsys.readouterr().out
    assert "g          red=0.2, blue=2, green=3" in out
    assert main(["graphs", "show", "b"]) == 0
    out = capsys.readouterr().out
    assert "blue: 2" in out
    assert "red: 1" in out


def test_graphs_show_prints_rows_as_carers_in_the_envs_order(tmp_path, capsys) -> None:
    """Graph (b): red cares about blue (row red: 1 1), blue about itself (row blue: 0 1);
    a file listing its agents the other way round is shown in the env's order."""
    assert main(["graphs", "show", "b"]) == 0
    assert _matrix(capsys.readouterr().out) == [
        ["red", "blue"],
        ["red", "1", "1"],
        ["blue", "0", "1"],
    ]
    path = tmp_path / "b_reversed.json"
    graph = resolve_graph("b").to_dict()
    path.write_text(json.dumps(graph | {"agents": ["blue", "red"]}))
    assert main(["graphs", "show", str(path), "--env", "switch"]) == 0
    assert _matrix(capsys.readouterr().out) == [
        ["red", "blue"],
        ["red", "1", "1"],
        ["blue", "0", "1"],
    ]


def _matrix(out: str) -> list[list[str]]:
    """``graphs show``'s header and matrix rows, split into words."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("graph "))
    return [line.split() for line in lines[start + 1 : start + 4]]


def test_a_graph_files_weights_are_read_by_agent_name(tmp_path, capsys) -> None:
    """Graph (c) written with its agents the other way round solves as (c) does."""
    path = tmp_path / "c_reversed.json"
    path.write_text(json.dumps(resolve_graph("c").to_dict() | {"agents": ["blue", "red"]}))
    for graph in ("c", str(path)):
        assert (
            main(["solve", "--env", "switch", "--n-agents", "2", "--graph", graph, "--json"]) == 0
        )
        assert json.loads(capsys.readouterr().out)["outcomes"] == [{"red": 4.4, "blue": 3.9}]


def test_solve_prints_the_optimum_as_json(capsys) -> None:
    assert main(["solve", "--env", "switch", "--n-agents", "2", "--graph", "c", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["outcomes"] == [{"red": 4.4, "blue": 3.9}]
    assert main(["solve", "--n-agents", "3", "--weights", "0.1,2,3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["outcomes"] == [
        {"red": 3.2, "blue": 3.8, "green": 4.4}
    ]
    argv = ["solve", "--env", "resource_grid", "--scenario", "rc", "--graph", "b", "--json"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["outcomes"] == [{"red": -4.0, "blue": 7.0}]
    _one_line_error(capsys, ["solve", "--env", "resource_grid", "--scenario", "zz"], "zz")


def test_train_writes_a_run_that_eval_reads(capsys, tmp_path) -> None:
    config = tmp_path / "c.yaml"
    config.write_text("learner:\n  gamma: 0.9\nrun:\n  test_every: 2\n")
    out = tmp_path / "run"
    argv = ["train", "--graph", "b", "--config", str(config), "--out", str(out), *SMALL]
    assert main([*argv, "--set", "learner.lr=0.002", "--freeze", "red@1"]) == 0
    printed, err = capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [0, 1]
    assert summary["episodes"] == 3
    steps = summary["env_steps"]
    assert f"3 episodes: {sum(steps) / 2:,.0f} training steps per seed" in err
    resolved = json.loads((out / "config.json").read_text())
    assert resolved["learner"] == {
        "lr": 0.002,
        "gamma": 0.9,
        "grad_steps": 10,
        "target_every": 20,  # Switch's measured interval, from its registry entry
        "target_tau": None,
        "grad_clip": None,
        "reward_scale": False,
        "reward_center": False,
        "double_q": False,
        "n_step": 1,
        "truncation_terminal": False,
    }
    assert resolved["run"]["freeze"] == ["red@1"]
    assert resolved["run"]["test_every"] == 2
    assert "red" in printed
    assert main(["eval", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["seed", "red", "blue"]
    assert lines[-2].split()[0] == "mean"
    means = [float(v) for v in lines[-2].split()[1:]]
    assert means == pytest.approx([summary["final"][a]["mean"] for a in ("red", "blue")], abs=0.01)


def test_output_into_a_closed_pipe_ends_quietly() -> None:
    """``relnet ... | head -1``: no error line and no traceback when the reader leaves."""
    shell = f"{sys.executable} -m relnet_marl.cli sweep --weight red=0:2:400 | head -1"
    result = subprocess.run(shell, shell=True, capture_output=True, text=True, check=False)
    assert result.stdout.startswith("400 points")
    assert result.stderr == ""


def test_console_script_runs() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "relnet_marl.cli", "graphs", "show", "nope"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "relnet: error: unknown graph 'nope' (known: a, b, c, d, e, f, g, h, i; or a file)"
    )


@pytest.mark.parametrize("kind", ["mlp", "gru"])
def test_eval_renders_a_gif_of_the_greedy_episode(capsys, tmp_path, kind: str) -> None:
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *SMALL, "--set", f"network.kind={kind}"]) == 0
    gif = tmp_path / "episode.gif"
    assert main(["eval", str(out), "--render", str(gif)]) == 0
    data = gif.read_bytes()
    assert data[:6] == b"GIF89a"
    from PIL import Image

    with Image.open(gif) as image:
        assert image.n_frames >= 2


def test_the_rendered_frames_are_the_chosen_seeds_greedy_episode(tmp_path) -> None:
    """Seed 1's greedy episode, of the online network (moved away from the target here),
    replayed action by action through a fresh env: the same frames, one per step and the
    first, none after the seed's agents are done."""
    import torch

    from relnet_marl.envs import make_env
    from relnet_marl.render import greedy_frames
    from relnet_marl.run.session import load_trainer

    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *SMALL, "--seeds", "0,1", "--workers", "1"]) == 0
    trainer = load_trainer(out)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in trainer.learner.net.parameters():
            p.add_(torch.randn(p.shape, generator=gen))
    frames = greedy_frames(trainer, seed_index=1)
    trainer.collector.rollout([0, 0], 0.0, None)
    buffers = trainer.collector.buffers
    env = make_env(trainer.config.env, render_mode="rgb_array")
    env.reset(seed=0)
    expected = [env.render()]
    for t in range(len(frames) - 1):
        live = buffers.alive[1, t].tolist()
        actions = buffers.action[1, t].tolist()
        env.step({a: actions[i] for i, a in enumerate(env.possible_agents) if live[i]})
        expected.append(env.render())
    assert not env.agents or len(frames) == trainer.env.max_steps + 1
    assert len(frames) == len(expected) > 1
    assert all(np.array_equal(f, e) for f, e in zip(frames, expected, strict=True))


def test_train_from_an_experiment_preset() -> None:
    """``--experiment ID`` is the reproduction's own config; flags and --set override it."""
    from relnet_marl.cli import _build_parser, _train_config
    from relnet_marl.experiments import EXPERIMENTS

    parse = _build_parser().parse_args
    config = _train_config(parse(["train", "--experiment", "switch2-b", "--seeds", "10"]))
    assert config == EXPERIMENTS["switch2-b"].config(seeds=tuple(range(10)))
    config = _train_config(
        parse(
            [
                "train",
                "--experiment",
                "switch4-i-frozen",
                "--episodes",
                "7",
                "--set",
                "learner.lr=0.01",
            ]
        )
    )
    assert config.run.freeze == ("yellow@1000",)
    assert (config.run.episodes, config.learner.lr, config.env.kwargs["n_agents"]) == (7, 0.01, 4)


@pytest.mark.parametrize(
    ("text", "seeds"),
    [("3", "0,1,2"), ("7,", "7"), ("10-12", "10,11,12"), ("0,5-7", "0,5,6,7"), ("4,2", "4,2")],
)
def test_seeds_name_a_count_a_seed_a_list_or_ranges(text: str, seeds: str) -> None:
    from relnet_marl.cli import _seeds

    assert _seeds(text) == seeds


@pytest.mark.parametrize("text", ["0", "-1", "a", "5-3", ",", "1-"])
def test_bad_seeds_are_one_line(capsys, tmp_path, text: str) -> None:
    assert main(["train", "--seeds", text, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("relnet: error: --seeds")
    assert "\n" not in err


PARSERS = sorted(cli_parsers())
MARKUP = re.compile(r"`|:[a-z]+:|\*\*")


def test_every_subcommand_has_a_parser() -> None:
    from relnet_marl.cli import COMMANDS

    commands = {f"relnet {c}" for c in [*COMMANDS, "graphs list", "graphs show"]}
    assert commands | {"relnet"} == set(PARSERS)


@pytest.mark.parametrize("name", PARSERS)
def test_help_is_plain_text(name: str) -> None:
    """Docstrings become help without their reST markup (issue 18)."""
    text = cli_parsers()[name].format_help()
    assert not MARKUP.search(text), MARKUP.search(text)


@pytest.mark.parametrize("name", PARSERS)
def test_help_shows_an_example(name: str) -> None:
    text = cli_parsers()[name].format_help()
    assert re.search(rf"^\s+{name}(\s|$)", text, re.MULTILINE), text


def test_train_help_lists_every_config_key() -> None:
    from relnet_marl.config import TrainConfig

    text = cli_parsers()["relnet train"].format_help()
    keys = TrainConfig().to_dict()
    for section, values in keys.items():
        for key in values:
            assert f"  {section}.{key} = " in text


def _help_examples() -> list[str]:
    """Every example command printed by some --help (each once)."""
    examples: dict[str, None] = {}
    for parser in cli_parsers().values():
        help_text = parser.format_help()
        section = help_text.partition("\nexamples:\n")[2].partition("\n\n")[0]
        for line in section.splitlines():
            if line.strip().startswith("relnet "):
                examples[line.strip()] = None
    return list(examples)


@pytest.mark.parametrize("example", _help_examples())
def test_help_examples_parse(example: str) -> None:
    """Each example is a valid command: it parses, and a train example's experiment id and
    --set keys resolve to a config."""
    from relnet_marl.cli import _build_parser, _train_config

    argv = shlex.split(example)[1:]
    if "--help" in argv:
        with pytest.raises(SystemExit) as exit_:
            _build_parser().parse_args(argv)
        assert exit_.value.code == 0
        return
    args = _build_parser().parse_args(argv)
    if args.command == "train":
        _train_config(args)


QUICK = ("relnet graphs", "relnet solve", "relnet reproduce --list")


@pytest.mark.parametrize("example", [e for e in _help_examples() if e.startswith(QUICK)])
def test_quick_help_examples_run(capsys, monkeypatch, example: str) -> None:
    """The examples that neither train nor write files run as printed (from the checkout)."""
    if "mpe2" in example:
        pytest.importorskip("mpe2")
    monkeypatch.chdir(Path(__file__).parents[2])
    assert main(shlex.split(example)[1:]) == 0, capsys.readouterr().err


@pytest.mark.parametrize(
    ("doc", "text"),
    [
        ("``relnet``: train", "relnet: train"),
        ("see `relnet reproduce --list`", "see relnet reproduce --list"),
        ("bounded so ``dQ_tot / dQ_i < 1``", "bounded so dQ_tot / dQ_i < 1"),
        (":class:`TrainConfig`, :func:`~relnet_marl.envs.make_env`", "TrainConfig, make_env"),
        (":ref:`the graphs <graphs>`", "the graphs"),
        ("**exact** and *optimal*, but 2 * 3 * 4", "exact and optimal, but 2 * 3 * 4"),
    ],
)
def test_plain_text_drops_markup(doc: str, text: str) -> None:
    from relnet_marl.config import plain_text

    assert plain_text(doc) == text
