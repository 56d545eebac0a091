"""``relnet_marl.best_response``: each agent's exact best response to the others' fixed
policies, through ``relnet eval --best-response`` and ``relnet design --verify``."""

from __future__ import annotations

import dataclasses
import functools
import json
import re

import numpy as np
import pytest
import torch

from relnet_envs.solver import solve
from relnet_marl import best_response
from relnet_marl.cli import main
from relnet_marl.config import EnvConfig
from relnet_marl.envs import make_core
from relnet_marl.graphs import resolve_graph
from relnet_marl.run.directory import RunDir
from relnet_marl.run.session import load_trainer

_OPEN = {(r, c) for r in range(3) for c in (0, 1, 5, 6)} | {(1, c) for c in range(7)}
_GOALS = [(0, 6), (0, 0)]  # red, blue
_MOVES = {3: (0, 1), 1: (0, -1), 0: (1, 0), 2: (-1, 0)}  # RIGHT, LEFT, DOWN, UP: tried in order


def _distances(goal: tuple[int, int]) -> dict[tuple[int, int], int]:
    dist, frontier = {goal: 0}, [goal]
    while frontier:
        r, c = frontier.pop(0)
        for dr, dc in _MOVES.values():
            cell = (r + dr, c + dc)
            if cell in _OPEN and cell not in dist:
                dist[cell] = dist[(r, c)] + 1
                frontier.append(cell)
    return dist


_DIST = [_distances(goal) for goal in _GOALS]


def _walkers(blue_waits: bool):
    """Switch-2: each agent steps along a shortest path to its goal; with ``blue_waits``
    blue stays put until red is home (else they meet head-on on the bridge)."""

    def policy(obs_BAO: np.ndarray, mask_BAK: np.ndarray) -> np.ndarray:
        act_BA = np.full(obs_BAO.shape[:2], 4)  # NOOP
        for b in range(obs_BAO.shape[0]):
            pos = [
                (round(obs_BAO[b, 0, 2 * i] * 2), round(obs_BAO[b, 0, 2 * i + 1] * 6))
                for i in (0, 1)
            ]
            for i in (0, 1):
                if blue_waits and i == 1 and pos[0] != _GOALS[0]:
                    continue
                here = _DIST[i].get(pos[i], 0)
                for k, (dr, dc) in _MOVES.items():
                    if _DIST[i].get((pos[i][0] + dr, pos[i][1] + dc), 99) == here - 1:
                        act_BA[b, i] = k
                        break
        return act_BA

    return policy


def _episode_value(core, policy, c_A: np.ndarray) -> float:
    state, total = core.reset(1), 0.0
    for _ in range(core.max_steps):
        state, result = core.step(state, policy(core.observe(state), core.action_mask(state)))
        total += float(result.reward_BA[0] @ c_A)
        if state.done_BA.all():
            break
    return total


@pytest.mark.parametrize("blue_waits", [False, True])
def test_greedy_value_is_the_policys_episode_and_best_responses_lie_below_the_optimum(
    blue_waits: bool,
) -> None:
    core = make_core(EnvConfig(name="switch", kwargs={"n_agents": 2, "full_observable": True}))
    c_A = np.array([1.0, 2.0])
    optimum = solve(core, c_A, gamma=1.0).team_value
    policy = _walkers(blue_waits)
    episode = _episode_value(core, policy, c_A)
    gains = []
    for agent in (0, 1):
        best, greedy = best_response.start_values(core, policy, agent, c_A, gamma=1.0)
        assert greedy == pytest.approx(episode)  # undiscounted: the policy's own episode
        assert greedy - 1e-9 <= best <= optimum + 1e-9
        gains.append(best - greedy)
    if blue_waits:  # both cross; red's walk is already its best, blue waits too long
        assert episode > 0
        assert gains[0] == pytest.approx(0.0, abs=1e-9)
        assert gains[1] > 0.1
    else:  # head-on on the bridge: either agent alone gains by backing off
        assert episode < 0
        assert min(gains) > 1.0
    # one agent that gains is enough to leave an equilibrium; red alone at its best is one
    response = best_response.Response(0, episode, dict(zip("rb", gains, strict=True)))
    assert not response.equilibrium
    assert best_response.Response(0, episode, {"r": gains[0]}).equilibrium == blue_waits


TINY = ["--env", "switch", "--episodes", "20", "--no-progress", "--workers", "1"]
TINY += ["--set", "network.hidden=16,16"]


def test_each_member_of_a_population_is_judged_under_its_own_graph(tmp_path, capsys) -> None:
    """A merged population (seed 3 on graph c, seed 0 on the base graph b): each seed's
    row carries the values under its own weights."""
    out = tmp_path / "run"
    args = ["--seeds", "0,3", "--graph", "b", "--set", "reward.seed_graphs.3=c"]
    assert main(["train", *TINY, *args, "--out", str(out)]) == 0
    trainer = load_trainer(out)
    capsys.readouterr()
    assert main(["eval", str(out), "--best-response"]) == 0
    header, *rows = capsys.readouterr().out.splitlines()[-3:]
    assert header.split() == ["seed", "team", "value", *trainer.agents, "equilibrium"]
    # a table: each number ends where its column's name ends, the verdict starts with its
    ends = [m.end() for m in re.finditer(r"\S+", header)]
    for row in rows:
        cells = list(re.finditer(r"\S+", row))
        assert [c.end() for c in cells[:4]] == [ends[0], *ends[2:5]]
        assert cells[4].start() == header.index("equilibrium")
    core = make_core(trainer.config.env)
    for s, (seed, graph) in enumerate([(0, "b"), (3, "c")]):
        c_A = resolve_graph(graph).weights()
        policy = functools.partial(best_response.greedy_BA, trainer, s)
        values = [best_response.start_values(core, policy, a, c_A, 0.99) for a in (0, 1)]
        gains = [best - greedy for best, greedy in values]
        verdict = "yes" if max(gains) <= best_response.TOLERANCE else "no"
        expected = [str(seed), f"{values[0][1]:.4f}", *(f"{g:+.4f}" for g in gains), verdict]
        assert rows[s].split() == expected
    assert resolve_graph("b").weights().tolist() != resolve_graph("c").weights().tolist()


@pytest.mark.parametrize(
    ("extra", "why"),
    [
        (["--set", "network.kind=gru"], "a recurrent policy depends on its history"),
        (["--env-arg", "clock=true"], "a run with the clock has time-dependent policies"),
    ],
)
def test_policies_that_are_not_functions_of_the_state_are_refused(
    tmp_path, capsys, extra: list[str], why: str
) -> None:
    out = tmp_path / "run"
    args = ["train", *TINY, "--episodes", "2", "--seeds", "1", *extra, "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    assert main(["eval", str(out), "--best-response"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"--best-response: {why}" in err


def test_a_solvers_error_is_not_passed_off_as_a_run_it_cannot_judge(
    tmp_path, capsys, monkeypatch
) -> None:
    """Only ``UnsupportedRunError`` is the run's fault (``--best-response: why``); another
    error is named as relnet's own."""
    out = tmp_path / "run"
    assert main(["train", *TINY, "--episodes", "2", "--seeds", "1", "--out", str(out)]) == 0

    def broken(models, c_A, gamma):
        raise ValueError("a solver's own error")

    monkeypatch.setattr(best_response, "_solved", broken)
    capsys.readouterr()
    assert main(["eval", str(out), "--best-response"]) == 2
    assert capsys.readouterr().err.splitlines()[-1] == "relnet: error: a solver's own error"


@pytest.mark.parametrize("blue_waits", [False, True])
def test_a_trap_escapes_by_its_best_agents_gain_under_any_weights(blue_waits: bool) -> None:
    """One pair of agent models per agent, solved under other weights: the largest gain
    of ``start_values`` there."""
    core = make_core(EnvConfig(name="switch", kwargs={"n_agents": 2, "full_observable": True}))
    policy = _walkers(blue_waits)
    trap = best_response.Trap(0, tuple(best_response.agent_models(core, policy, a) for a in (0, 1)))
    for c_A in (np.array([1.0, 2.0]), np.array([1.7, 0.3])):
        values = [best_response.start_values(core, policy, a, c_A, 0.99) for a in (0, 1)]
        assert trap.escape(c_A, 0.99) == max(best - greedy for best, greedy in values)


def test_a_runs_traps_are_its_members_that_miss_at_an_equilibrium(tmp_path, monkeypatch) -> None:
    """Members 1 and 3 (of seeds given out of order, split over two workers) made
    equilibria by hand (this short run has none): the traps are those whose final outcome
    misses, by its own returns."""
    out = tmp_path / "run"
    args = ["train", *TINY, "--seeds", "3,0,2,1", "--workers", "2", "--out", str(out)]
    assert main(args) == 0
    assert len(RunDir(out).trained_dirs()) == 2
    real = best_response.responses

    def equilibria_1_and_3(trainer):
        return [
            dataclasses.replace(r, gains=dict.fromkeys(r.gains, 0.0 if r.seed % 2 else 1.0))
            for r in real(trainer)
        ]

    monkeypatch.setattr(best_response, "responses", equilibria_1_and_3)
    assert [t.seed for t in best_response.traps(out, lambda outcome: True)] == [3, 1]
    assert best_response.traps(out, lambda outcome: False) == []
    # seed 1 alone misses "red above 2" (its return rewritten): each member's own row
    summary = json.loads((out / "summary.json").read_text())
    summary["final"]["red"]["per_seed"] = [1.0 if s == 1 else 9.0 for s in summary["seeds"]]
    (out / "summary.json").write_text(json.dumps(summary))
    found = best_response.traps(out, lambda outcome: outcome["red"] < 2)
    assert [t.seed for t in found] == [1]
    assert len(found[0].models) == 2


def test_design_avoid_refuses_what_is_not_a_finished_run_of_its_world(tmp_path, capsys) -> None:
    other = tmp_path / "switch3"
    args = ["train", *TINY, "--n-agents", "3", "--episodes", "2", "--seeds", "1"]
    assert main([*args, "--out", str(other)]) == 0
    (tmp_path / "empty").mkdir()
    for run, why in [(other, "a run of another world"), (tmp_path / "empty", "not a finished")]:
        capsys.readouterr()
        argv = ["design", "--env", "switch", "--want", "red=3.8,blue=4.4", "--avoid", str(run)]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1
        assert why in err


def _rc_bc():
    """RC-BC: a battery-limited agent, so some states forbid some actions."""
    return make_core(EnvConfig(name="resource_grid", kwargs={"scenario": "rc_bc"}))


def _highest_allowed(obs_BAO: np.ndarray, mask_BAK: np.ndarray) -> np.ndarray:
    """A policy of the state that reads its mask: each agent's highest allowed action."""
    assert mask_BAK.dtype == bool
    assert mask_BAK.shape[:2] == obs_BAO.shape[:2]
    return mask_BAK.shape[2] - 1 - mask_BAK[:, :, ::-1].argmax(2)


def test_greedy_actions_are_the_best_allowed_ones_of_the_members_own_network(tmp_path) -> None:
    """Each member's argmax over its allowed actions, where the forbidden action is the
    one its Q values rank first: never a forbidden action, never another member's."""
    out = tmp_path / "run"
    args = ["--env", "resource_grid", "--env-arg", "scenario=rc_bc", "--seeds", "0,1"]
    assert main(["train", *TINY[2:], *args, "--episodes", "3", "--out", str(out)]) == 0
    trainer = load_trainer(out)
    core = make_core(trainer.config.env)
    rng = np.random.default_rng(0)
    state = core.reset(64)
    for _ in range(5):
        state, _ = core.step(state, rng.integers(0, core.n_actions, (64, core.n_agents)))
    obs_BAO = core.observe(state)
    x_SABO = torch.from_numpy(obs_BAO).float().transpose(0, 1).expand(2, -1, -1, -1)
    q_SABK = trainer.learner.net(x_SABO.contiguous()).detach().numpy()
    for member in (0, 1):
        q_BAK = q_SABK[member].transpose(1, 0, 2)
        mask_BAK = np.ones(q_BAK.shape, dtype=bool)
        np.put_along_axis(mask_BAK, q_BAK.argmax(2)[..., None], False, axis=2)
        act_BA = best_response.greedy_BA(trainer, member, obs_BAO, mask_BAK)
        assert np.take_along_axis(mask_BAK, act_BA[..., None], axis=2).all()
        np.testing.assert_array_equal(act_BA, np.where(mask_BAK, q_BAK, -np.inf).argmax(2))
    assert (q_SABK[0].argmax(2) != q_SABK[1].argmax(2)).any()  # the members differ


@pytest.mark.parametrize("agent", [0, 1])
def test_an_agents_model_is_every_state_it_reaches_each_with_its_own_transitions(
    agent: int,
) -> None:
    """The greedy model has one transition per state, the best response's one per allowed
    action of the agent; every transition is the world's own step from its state's key."""
    core = _rc_bc()
    best, greedy = best_response.agent_models(core, _highest_allowed, agent)
    keys_S = best.keys_S
    assert best.n_states == greedy.n_states == len(set(keys_S.tolist())) == len(keys_S) > 1
    assert keys_S[0] == core.encode(core.reset(1))[0]
    assert best.start == greedy.start == 0
    states = core.decode(keys_S)
    mask_SAK = core.action_mask(states)
    assert not mask_SAK.all()  # the battery forbids moves somewhere: masks matter here
    np.testing.assert_array_equal(np.diff(greedy.seg_start_S), 1)
    np.testing.assert_array_equal(np.diff(best.seg_start_S), mask_SAK[:, agent].sum(1))
    act_SA = _highest_allowed(core.observe(states), mask_SAK)
    nxt, result = core.step(states, act_SA)
    live_S = ~nxt.done_BA.all(axis=1)
    np.testing.assert_array_equal(greedy.live_T, live_S)
    np.testing.assert_array_equal(greedy.reward_TA, result.reward_BA)
    np.testing.assert_array_equal(keys_S[greedy.next_T][live_S], core.encode(nxt)[live_S])
