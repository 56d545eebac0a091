"""``relnet design``: the weights it finds make the want the solver's unique optimum,
with the margin it states; wants no weights can meet are refused in one line."""

from __future__ import annotations

import functools
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from relnet_envs import make_core
from relnet_envs.solver import enumerate_states, solve
from relnet_marl import best_response, design
from relnet_marl.cli import main
from relnet_marl.experiments import EXPERIMENTS
from relnet_marl.graphs import GraphError, graph_with_weights, resolve_graph
from relnet_marl.run.directory import RunDir
from relnet_marl.run.session import load_trainer


def _model(env: str, **kwargs):
    return enumerate_states(make_core(env, **kwargs))


def _unique(model, weights, want: design.Want, gamma: float = 0.99) -> bool:
    outcomes = solve(model, list(weights), gamma=gamma).outcomes
    return all(want.holds(o) for o in outcomes)


def test_the_chebyshev_centre_of_a_hand_drawn_region() -> None:
    """Two agents, weights summing to 2: the wanted policy (1, 0) beats (0, 1) where
    c_red > c_blue, and the simplex ends where c_blue = 0. Halfway between, in the plane:
    (1.5, 0.5), at sqrt(2)/2 from both."""
    c_A, radius = design._chebyshev(np.array([1.0, 0.0]), np.array([[0.0, 1.0]]))
    assert c_A == pytest.approx([1.5, 0.5], abs=1e-7)
    assert radius == pytest.approx(math.sqrt(2) / 2, abs=1e-7)
    # beaten everywhere: no region
    assert design._chebyshev(np.array([0.0, 0.0]), np.array([[1.0, 1.0]]))[1] <= 0


def test_dominated_policies_are_left_out() -> None:
    found = np.array([[1.0, 1.0], [0.5, 1.0], [2.0, 0.0], [1.0, 1.0 - 1e-3], [0.0, 2.0]])
    kept = {tuple(v) for v in design.undominated(found)}
    assert kept == {(1.0, 1.0), (2.0, 0.0), (0.0, 2.0)}


@pytest.mark.parametrize("seed", range(5))
def test_a_graph_carries_the_weights_it_was_made_for(seed: int) -> None:
    agents = ("red", "blue", "green", "yellow")
    rng = np.random.default_rng(seed)
    c_A = rng.dirichlet(np.full(4, 0.5)) * 4
    graph = graph_with_weights(agents, c_A, "x")
    assert graph.weights() == pytest.approx(c_A, abs=1e-5)
    assert all(0 < w <= 1 for _, _, w in graph.edges)


def test_weights_no_graph_can_carry_are_refused() -> None:
    with pytest.raises(GraphError, match=r"red's weight 2\.5 is not a relational graph's"):
        graph_with_weights(("red", "blue"), [2.5, 1.0], "x")


WANTS = [
    # (world, conditions, order): the outcomes the paper's graphs steer to, and others
    (("switch", {"n_agents": 2}), ["red=3.8", "blue=4.4"], None),
    (("switch", {"n_agents": 3}), [], "green,blue,red"),
    (("switch", {"n_agents": 3}), ["blue=4.4", "red>3.5"], None),
    (("resource_grid", {"scenario": "rc_bc"}), ["red=5", "blue=8"], None),
    (("resource_grid", {"scenario": "rc_rm"}), ["red=7", "blue=-4"], None),
]


@pytest.mark.parametrize(("world", "conditions", "order"), WANTS)
def test_the_design_is_the_unique_optimum_within_its_radius(world, conditions, order) -> None:
    env, kwargs = world
    model = _model(env, **kwargs)
    want = design.parse_want(conditions, order, model.core.agents)
    result = design.design(model, want, gamma=0.99)
    c_A = result.graph.weights()
    assert c_A.sum() == pytest.approx(len(c_A), abs=1e-4)
    assert result.outcomes
    assert all(want.holds(o) for o in result.outcomes)
    assert _unique(model, c_A, want)
    assert result.radius > 0
    assert result.value_margin > 0 or math.isnan(result.value_margin)
    # anywhere within half the radius, in the plane, the want is still the optimum
    rng = np.random.default_rng(0)
    for _ in range(6):
        u_A = rng.normal(size=c_A.size)
        u_A -= u_A.mean()
        u_A /= np.linalg.norm(u_A)
        assert _unique(model, np.clip(c_A + 0.5 * result.radius * u_A, 0, None), want)


def test_a_wants_ranking_puts_each_return_above_the_next_lower_ones() -> None:
    """Exact returns descending, agents wanted at the same return unranked between them;
    an order ranks each agent above the next."""
    agents = ("yellow", "green", "blue", "red")
    want = design.exactly({"red": 4.4, "blue": 3.8, "green": 3.8, "yellow": 3.2})
    assert set(want.ranking(agents)) == {(3, 2), (3, 1), (2, 0), (1, 0)}
    assert design.parse_want([], "green,red,blue", agents).ranking(agents) == ((1, 3), (3, 2))
    assert design.parse_want(["blue>4"], None, agents).ranking(agents) == ()


def test_a_ranked_design_keeps_the_wanted_order_as_far_from_a_tie_as_from_a_boundary() -> None:
    """Switch-3, red then blue then green: the plain design weights red and blue nearly
    alike (a learner's order follows its weights); ranked, each weight stays above the
    next by at least the radius in the plane, and the want is still the unique optimum."""
    model = _model("switch", n_agents=3)
    want = design.parse_want([], "red,blue,green", model.core.agents)
    ties = [(0, 1), (1, 2)]

    def tie_distance(c_A: np.ndarray) -> float:
        return min((c_A[i] - c_A[j]) / math.sqrt(2) for i, j in ties)

    plain = design.design(model, want, gamma=0.99)
    assert tie_distance(plain.graph.weights()) < plain.radius  # else ranking changes nothing
    assert "ranked" not in plain.to_dict()
    policies = design.Policies(model.core.agents, want, ranked=True)
    ranked = design.design(model, want, gamma=0.99, policies=policies)
    c_A = ranked.graph.weights()
    assert ranked.radius > 0
    assert tie_distance(c_A) >= ranked.radius - 1e-4
    assert ranked.radius == pytest.approx(policies.radius(c_A), abs=1e-4)
    assert _unique(model, c_A, want)
    assert ranked.to_dict()["ranked"] is True


def test_relnet_design_ranked_writes_descending_weights_and_refuses_a_want_without_order(
    tmp_path, capsys
) -> None:
    out = tmp_path / "g.json"
    argv = ["design", "--env", "switch", "--n-agents", "3", "--ranked"]
    assert main([*argv, "--order", "green,red,blue", "--out", str(out)]) == 0
    red, blue, green = resolve_graph(str(out)).weights()
    assert green > red > blue
    capsys.readouterr()
    assert main([*argv, "--want", "blue>4"]) == 2
    err = capsys.readouterr().err
    assert "ranks no agents" in err
    assert err.count("\n") == 1


def test_a_want_no_weights_can_meet_is_refused_with_the_nearest() -> None:
    model = _model("switch", n_agents=2)
    want = design.parse_want(["red=4.4", "blue=4.4"], None, model.core.agents)
    with pytest.raises(design.DesignError, match=r"no weights make .* nearest .* red=4\.4"):
        design.design(model, want, gamma=0.99)


@pytest.mark.parametrize(
    ("conditions", "order", "message"),
    [
        (["pink=1"], None, "no agent 'pink'"),
        (["red~1"], None, "expected AGENT=VALUE"),
        ([], "red", "at least two agents"),
        ([], "red,red", "twice"),
        ([], None, "say what is wanted"),
    ],
)
def test_bad_wants_name_the_problem(conditions, order, message) -> None:
    with pytest.raises(design.DesignError, match=message):
        design.parse_want(conditions, order, ("red", "blue"))


def test_relnet_design_writes_a_graph_the_solver_agrees_with(tmp_path, capsys) -> None:
    out = tmp_path / "g.json"
    argv = ["design", "--env", "switch", "--n-agents", "3", "--want", "blue=4.4,green>3.8"]
    assert main([*argv, "--out", str(out)]) == 0
    assert "margin:" in capsys.readouterr().out
    graph = resolve_graph(str(out))
    [outcome] = solve(make_core("switch", n_agents=3), graph.weights().tolist()).outcomes
    assert outcome["blue"] == 4.4
    assert outcome["green"] > 3.8


def test_relnet_design_refuses_in_one_line(capsys) -> None:
    assert main(["design", "--env", "switch", "--want", "red=4.4,blue=4.4"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("relnet: error: no weights make")
    assert main(["design", "--verify", "--order", "red,blue"]) == 2
    assert "--verify needs --out DIR" in capsys.readouterr().err


def test_relnet_design_verify_trains_the_preset_with_the_graph(tmp_path, capsys) -> None:
    """A short budget: what is checked is that the preset trains with the designed
    graph and the share is counted from its summary, seed by seed."""
    out = tmp_path / "d"
    argv = ["design", "--experiment", "rc-b", "--want", "red=-4,blue=7", "--verify"]
    assert main([*argv, "--seeds", "2", "--episodes", "40", "--out", str(out)]) == 0
    record = json.loads((out / "design.json").read_text())
    config = json.loads((out / "run" / "config.json").read_text())
    assert config["reward"]["graph"] == str(out / "designed.json")
    assert config["env"]["kwargs"]["scenario"] == EXPERIMENTS["rc-b"].scenario
    assert config["run"]["episodes"] == 40
    summary = json.loads((out / "run" / "summary.json").read_text())
    final = summary["final"]
    per_seed = zip(final["red"]["per_seed"], final["blue"]["per_seed"], strict=True)
    expected = [r == -4 and b == 7 for r, b in per_seed]
    assert record["verified"]["holds_per_seed"] == expected
    trained = [load_trainer(run.path) for run in RunDir(out / "run").trained_dirs()]
    found = [r for trainer in trained for r in best_response.responses(trainer)]
    assert record["verified"]["equilibrium_per_seed"] == [r.equilibrium for r in found]
    printed = capsys.readouterr().out
    assert f"verified: {sum(expected)} of 2 seeds" in printed
    at_equilibrium = sum(r.equilibrium for r, hit in zip(found, expected, strict=True) if not hit)
    if not all(expected):
        verb = "is" if at_equilibrium == 1 else "are"
        assert f"of the {2 - sum(expected)} that miss, {at_equilibrium} {verb} at an" in printed


@functools.cache
def _world(name: str, kwargs_json: str):
    """One joint model per world (Switch-4's takes a quarter of a minute to enumerate)."""
    return enumerate_states(make_core(name, **json.loads(kwargs_json)))


@functools.cache
def _designed(name: str, kwargs_json: str, want: design.Want, gamma: float):
    model = _world(name, kwargs_json)
    policies = design.Policies(tuple(model.core.agents), want)
    return design.design(model, want, gamma, policies=policies), policies


@pytest.mark.slow
@pytest.mark.parametrize("exp_id", list(EXPERIMENTS))
def test_every_paper_experiments_outcome_gets_a_design(exp_id: str) -> None:
    """The outcome each experiment's graph steers to (the solver's optimum under it) is
    the unique optimum under the designed weights, at least as far from a boundary.
    Experiments of one world and outcome share their design."""
    from relnet_marl.envs import resolve_config

    config = resolve_config(EXPERIMENTS[exp_id].config(seeds=(0,)))
    world = (config.env.name, json.dumps(config.env.kwargs, sort_keys=True))
    model, gamma = _world(*world), config.learner.gamma
    agents = tuple(model.core.agents)
    paper_A = resolve_graph(config.reward.graph).for_agents(agents).weights()
    [outcome] = solve(model, paper_A.tolist(), gamma=gamma).outcomes
    want = design.exactly(outcome)
    result, policies = _designed(*world, want, gamma)
    assert _unique(model, result.graph.weights(), want, gamma)
    paper_c = paper_A * len(agents) / paper_A.sum()
    policies.add(model, paper_c, gamma)
    designed = policies.radius(result.graph.weights())
    assert designed >= policies.radius(paper_c) - 1e-6


def test_with_an_experiment_and_no_want_the_want_is_its_graphs_outcome(capsys) -> None:
    assert main(["design", "--experiment", "switch2-b"]) == 0
    captured = capsys.readouterr()
    assert "want: red=3.8, blue=4.4" in captured.out
    assert "the outcome graph 'b' makes optimal" in captured.err
    assert main(["design", "--experiment", "nope"]) == 2
    assert "no experiment 'nope'" in capsys.readouterr().err


class _Trap:
    """A stand-in for ``best_response.Trap``: escapable where red's weight exceeds
    ``threshold``, by as much as it does (a best response never loses: 0 elsewhere)."""

    def __init__(self, threshold: float) -> None:
        self.threshold = threshold

    def escape(self, c_A: np.ndarray, gamma: float) -> float:
        return max(0.0, float(c_A[0]) - self.threshold)


def test_away_from_traps_takes_the_weights_that_free_the_most_then_the_largest_escape() -> None:
    """Switch-2, blue first (graph b's outcome, red's weight below blue's): of two traps
    the design's centre frees neither; the weights chosen free both, as far as they can
    while the want stays the unique optimum with at least half the radius."""
    model = _model("switch", n_agents=2)
    want = design.parse_want(["red=3.8", "blue=4.4"], None, model.core.agents)
    policies = design.Policies(tuple(model.core.agents), want)
    plain = design.design(model, want, gamma=0.99, policies=policies)
    red = plain.weights["red"]
    traps = [_Trap(red + 0.05), _Trap(red + 0.1)]
    moved = design.away_from(model, plain, policies, traps)
    c_A = moved.graph.weights()
    assert (moved.traps, moved.escaped) == (2, 2)
    assert (moved.to_dict()["traps"], moved.to_dict()["escaped"]) == (2, 2)
    assert "traps" not in plain.to_dict()  # design.json as before where nothing was avoided
    assert c_A[0] > red + 0.1
    assert _unique(model, c_A, want)
    assert moved.radius >= 0.5 * plain.radius - 1e-9
    # the candidates past it: out of the region, or under half the radius
    step = 2 / (2 * design.GRID_STEPS[2])
    further = np.array([c_A[0] + step, c_A[1] - step])
    assert not _unique(model, further, want) or policies.radius(further) < 0.5 * plain.radius
    # nothing to free anywhere: the centre, the largest radius, stays
    stuck = design.away_from(model, plain, policies, [_Trap(5.0)])
    assert stuck.weights == plain.weights
    assert (stuck.traps, stuck.escaped) == (1, 0)
    assert "traps: 0 of the 1 trained policies" in "\n".join(design.summary_lines(stuck))


def test_relnet_design_avoid_moves_the_written_graph_off_the_runs_traps(
    tmp_path, capsys, monkeypatch
) -> None:
    """End to end: the traps of a finished run of the same world (a stand-in here: the
    run is too short to have any) move the graph written, and the summary says so."""
    run = tmp_path / "run"
    args = ["--env", "switch", "--episodes", "2", "--seeds", "1", "--no-progress"]
    assert main(["train", *args, "--out", str(run)]) == 0
    want = ["--env", "switch", "--want", "red=3.8,blue=4.4"]
    assert main(["design", *want, "--out", str(tmp_path / "plain.json")]) == 0
    plain = resolve_graph(str(tmp_path / "plain.json")).weights()
    monkeypatch.setattr(best_response, "traps", lambda run_dir, misses: [_Trap(plain[0] + 0.1)])
    capsys.readouterr()
    out = tmp_path / "avoid.json"
    assert main(["design", *want, "--avoid", str(run), "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "--avoid: 1 seed of" in printed.err
    assert "traps: 1 of the 1 trained policies" in printed.out
    moved = resolve_graph(str(out)).weights()
    assert moved[0] > plain[0] + 0.1
    wanted = design.parse_want([want[3]], None, ("red", "blue"))
    assert _unique(_model("switch", n_agents=2), moved, wanted)


@pytest.mark.parametrize(
    ("want", "order"), [(["red=-4", "blue=7"], None), ([], "blue,red")], ids=["returns", "order"]
)
def test_a_failed_seed_misses_the_want_and_the_others_are_counted(want, order) -> None:
    """A failed seed's returns are None: it is no seed at the want (not a crash)."""
    agents = ("red", "blue")
    summary = {"final": {"red": {"per_seed": [-4.0, None]}, "blue": {"per_seed": [7.0, None]}}}
    result = SimpleNamespace(agents=agents)
    share = design.verified(result, design.parse_want(want, order, agents), summary)
    assert share == {"seeds": 2, "holds": 1, "holds_per_seed": [True, False]}
